<mujoco model="vtol scene">
  <include file="robot.xml"/>
  <include file="airspace.xml"/>

  <statistic center="0 0 0" extent="25"/>
</mujoco>
