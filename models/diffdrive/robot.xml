<mujoco model="diffdrive">
  <!--
    Differential-drive robot with real wheels (issue 7 item 4): a chassis on a free joint, two
    rubber-tyred wheels on hinges driven by velocity-servo motors, and a frictionless ball caster
    at the rear. Every force on it comes from the wheel/floor contacts and gravity. The LPV
    interface (sim/robots/diffdrive.py) commands the wheel speeds (v -+ omega b / 2) / r and
    reads the hand point, d = 0.1 m ahead of the axle, exactly as for the kinematic unicycle
    (MATH 7.1); the departures from that model (slip, motor lag, torque limits) are what the
    fidelity rig measures.
    Modelled on MuJoCo's model/car/car.xml (two hinge wheels on a free chassis plus a
    frictionless sphere); written anew, with different geometry, inertias and actuators.
    Units: SI (m, s, rad, kg). Frame: body x forward, y left (towards the left wheel), z up;
    the body origin is the axle midpoint; it starts at its rest height, 0.04968 m (the wheel
    radius r = 0.05 m less the tyres' static contact penetration).
  -->
  <compiler angle="radian" autolimits="true"/>

  <!-- elliptic friction cones: the wheels' sliding friction is isotropic, as for rubber -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic"/>

  <default>
    <default class="diffdrive">
      <joint damping="0" armature="0"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
        <default class="tyre_visual">
          <geom type="cylinder" size="0.05 0.012" quat="0.70710678 0.70710678 0 0"
            rgba="0.12 0.12 0.12 1"/>
        </default>
        <default class="hub_visual">
          <geom type="cylinder" size="0.03 0.0125" quat="0.70710678 0.70710678 0 0"
            rgba="0.75 0.75 0.78 1"/>
        </default>
      </default>
      <default class="collision">
        <geom group="3" density="0" rgba="0.8 0.3 0.3 0.5"/>
        <!-- rubber on the floor: mu = 1.0, condim 3 (sliding friction, no spin/roll friction).
             The collision tyre is a sphere of the wheel's radius: one contact point under the
             wheel centre, the limit of a crowned tyre's narrow patch. A collision cylinder (even
             8 mm wide) touches at its two rim edges, which scrub against each other when turning:
             the proportional servos then droop by a speed-dependent amount (measured 5 % of the
             yaw rate turning on the spot, 1 % at 1 m/s), which no hand-point model has. -->
        <default class="tyre">
          <geom type="sphere" size="0.05"
            condim="3" friction="1.0 0.005 0.0001" priority="1"/>
        </default>
        <!-- ball caster: condim 1 = frictionless contact, it only carries its share of the weight -->
        <default class="caster">
          <geom type="sphere" size="0.02" condim="1" priority="1"/>
        </default>
      </default>
      <!-- wheel hinge: reflected rotor inertia of a small gearmotor (its losses are inside the
           speed loop, which has no steady-state error: no joint damping) -->
      <default class="wheel">
        <joint type="hinge" axis="0 1 0" armature="0.0005" damping="0"/>
      </default>
      <!-- wheel speed servo: torque = kv (setpoint - wheel speed), clipped at the motor's
           0.4 N m (16 N of traction for both wheels, below the ~21 N the tyres can hold);
           setpoints up to 40 rad/s = 2 m/s of ground speed -->
      <default class="wheel_motor">
        <velocity kv="0.3" ctrlrange="-40 40" forcerange="-0.4 0.4"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0.04968" childclass="diffdrive">
      <freejoint name="root"/>
      <!-- chassis 2.4 kg: a 0.22 x 0.16 x 0.08 m box, centre of mass 3 cm behind the axle so
           that the wheels carry ~70 % of the weight and the caster the rest -->
      <inertial pos="-0.03 0 0.03" mass="2.4" diaginertia="0.0064 0.011 0.0148"/>
      <geom name="chassis" class="visual" type="box" size="0.11 0.065 0.035" pos="-0.03 0 0.03"
        rgba="0.85 0.45 0.15 1"/>
      <geom name="deck" class="visual" type="box" size="0.08 0.05 0.005" pos="-0.04 0 0.07"
        rgba="0.9 0.9 0.92 1"/>
      <geom name="nose" class="visual" type="capsule" size="0.006" fromto="0.08 0 0.03 0.1 0 0.03"
        rgba="0.2 0.45 0.85 1"/>
      <geom name="hand_marker" class="visual" type="sphere" size="0.015" pos="0.1 0 0.03"
        rgba="0.2 0.45 0.85 1"/>
      <geom name="caster_visual" class="visual" type="sphere" size="0.02" pos="-0.1 0 -0.03"
        rgba="0.3 0.3 0.3 1"/>
      <geom name="bumper" class="collision" type="box" size="0.11 0.065 0.035" pos="-0.03 0 0.03"/>
      <geom name="caster" class="caster" pos="-0.1 0 -0.03"/>
      <site name="hand" pos="0.1 0 0" size="0.01"/>
      <site name="axle" pos="0 0 0" size="0.01"/>
      <site name="imu" pos="0 0 0.03" size="0.01"/>
      <camera name="chase" mode="trackcom" pos="-0.9 0 0.5" xyaxes="0 -1 0 0.45 0 0.89"/>

      <!-- wheels: 0.25 kg, radius r = 0.05 m, width 0.024 m; track b = 0.17 m -->
      <body name="wheel_left" pos="0 0.085 0">
        <inertial pos="0 0 0" mass="0.25" diaginertia="0.000168 0.0003125 0.000168"/>
        <joint name="wheel_left" class="wheel"/>
        <geom name="tyre_left" class="tyre"/>
        <geom name="tyre_left_visual" class="tyre_visual"/>
        <geom name="hub_left" class="hub_visual"/>
        <geom name="spoke_left" class="visual" type="box" size="0.028 0.013 0.005"
          rgba="0.85 0.45 0.15 1"/>
      </body>
      <body name="wheel_right" pos="0 -0.085 0">
        <inertial pos="0 0 0" mass="0.25" diaginertia="0.000168 0.0003125 0.000168"/>
        <joint name="wheel_right" class="wheel"/>
        <geom name="tyre_right" class="tyre"/>
        <geom name="tyre_right_visual" class="tyre_visual"/>
        <geom name="hub_right" class="hub_visual"/>
        <geom name="spoke_right" class="visual" type="box" size="0.028 0.013 0.005"
          rgba="0.85 0.45 0.15 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="motor_left" class="wheel_motor" joint="wheel_left"/>
    <velocity name="motor_right" class="wheel_motor" joint="wheel_right"/>
  </actuator>

  <sensor>
    <framepos name="hand_pos" objtype="site" objname="hand"/>
    <gyro name="gyro" site="imu"/>
    <jointvel name="wheel_left_vel" joint="wheel_left"/>
    <jointvel name="wheel_right_vel" joint="wheel_right"/>
  </sensor>

  <keyframe>
    <!-- orbit operating point: hand on a 2 m circle, heading tangent (counter-clockwise),
         v = 1 m/s, yaw rate 0.5 rad/s, wheel speeds (v -+ omega b / 2) / r; axle height
         0.04968 m = r less the tyres' static contact penetration -->
    <key name="orbit"
      qpos="2 -0.1 0.04968 0.70710678 0 0 0.70710678 0 0"
      qvel="0 1 0 0 0 0.5 19.15 20.85"
      ctrl="19.15 20.85"/>
  </keyframe>
</mujoco>
