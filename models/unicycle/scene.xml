<mujoco model="unicycle scene">
  <!-- one unicycle in the obstacle arena, at the orbit keyframe -->
  <include file="robot.xml"/>
  <include file="../arena/arena.xml"/>

</mujoco>
