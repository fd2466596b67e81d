<mujoco model="vtol scene">
  <include file="robot.xml"/>
  <include file="airspace.xml"/>
</mujoco>
