<mujoco model="diffdrive scene">
  <!-- one differential-drive robot on the arena's collision floor, at the orbit keyframe -->
  <include file="robot.xml"/>
  <include file="floor.xml"/>
</mujoco>
