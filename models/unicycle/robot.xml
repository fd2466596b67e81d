<mujoco model="unicycle">
  <!--
    Kinematic unicycle (MATH 7.1, realization a): a planar body on slide-x, slide-y and hinge-z
    joints, driven by three high-gain velocity servos. The control law commands the servo
    setpoints (v cos(phi), v sin(phi), omega); the servo time constant is mass/kv = 0.01 s.
    Units: SI (m, s, rad, kg). Frame: world X east, Y north, Z up; body x forward, y left.
  -->
  <compiler angle="radian" autolimits="true"/>

  <!-- RK4: the velocity servos are then integrated as the first-order lags the physical plant
       models (implicitfast makes a 10 ms servo an 11 ms one at this step: the fidelity rig's
       model-error gain was 4.6 1/s with it, 0.8 with RK4; issue 19) -->
  <option timestep="0.002" integrator="RK4"/>

  <default>
    <default class="unicycle">
      <joint damping="0" armature="0" limited="false"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="wheel">
        <geom type="cylinder" size="0.05 0.015" euler="1.5708 0 0" rgba="0.15 0.15 0.15 1"
          contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="servo_lin">
        <velocity kv="100" ctrlrange="-10 10"/>
      </default>
      <default class="servo_yaw">
        <velocity kv="0.5" ctrlrange="-20 20"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0" childclass="unicycle">
      <!-- mass 1 kg, Izz 0.005 kg m^2; both servo time constants are 0.01 s -->
      <inertial pos="0 0 0" mass="1" diaginertia="0.005 0.005 0.005"/>
      <joint name="slide_x" type="slide" axis="1 0 0"/>
      <joint name="slide_y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <geom name="chassis" class="visual" type="box" size="0.09 0.07 0.03" pos="-0.02 0 0.06"
        rgba="0.2 0.45 0.85 1"/>
      <geom name="deck" class="visual" type="box" size="0.06 0.05 0.005" pos="-0.03 0 0.095"
        rgba="0.9 0.9 0.92 1"/>
      <geom name="wheel_left" class="wheel" pos="0 0.085 0.05"/>
      <geom name="wheel_right" class="wheel" pos="0 -0.085 0.05"/>
      <geom name="caster" class="visual" type="sphere" size="0.02" pos="-0.09 0 0.02"
        rgba="0.3 0.3 0.3 1"/>
      <geom name="nose" class="visual" type="capsule" size="0.006" fromto="0 0 0.06 0.1 0 0.06"
        rgba="0.95 0.6 0.1 1"/>
      <geom name="hand_marker" class="visual" type="sphere" size="0.015" pos="0.1 0 0.06"
        rgba="0.95 0.6 0.1 1"/>
      <site name="hand" pos="0.1 0 0" size="0.01"/>
      <site name="axle" pos="0 0 0" size="0.01"/>
    </body>
  </worldbody>

  <actuator>
    <velocity name="servo_x" class="servo_lin" joint="slide_x"/>
    <velocity name="servo_y" class="servo_lin" joint="slide_y"/>
    <velocity name="servo_yaw" class="servo_yaw" joint="yaw"/>
  </actuator>

  <sensor>
    <framepos name="hand_pos" objtype="site" objname="hand"/>
    <jointvel name="yaw_rate" joint="yaw"/>
  </sensor>

  <keyframe>
    <!-- orbit operating point: hand on a 2 m circle, heading tangent, yaw rate 0.5 rad/s -->
    <key name="orbit" qpos="2 -0.1 1.5708" qvel="0 1 0.5" ctrl="0 1 0.5"/>
  </keyframe>
</mujoco>
