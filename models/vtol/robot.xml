<mujoco model="vtol">
  <!--
    Planar VTOL helicopter (MATH 7.2): one rigid body on slide-x, slide-z and a pitch hinge about
    (0,-1,0), so qpos(pitch) > 0 is nose-up. The centre of mass is at the joint anchor, so the
    mass matrix is diag(m, m, Iyy). Aerodynamic forces, the rotor thrust and the control
    derivatives are applied by sim/vtol.py through qfrc_applied; gravity comes from MuJoCo.
    The rotor: collective and cyclic reach the airframe through a first-order lag, the actuators
    rotor_collective and rotor_cyclic below (dyntype "filter": act' = (ctrl - act) / dynprm[0]).
    ctrl is the commanded input, act the rotor's (LPV units: deviation from trim); they apply
    no force themselves (gain 0): sim/robots/vtol.py computes the aerodynamic forces from act.
    Their time constant (0.08 s) is the one lpvctrl/examples/vtol_physical.toml models (why 0.08 s:
    see that file); the envelope checks this file's value against the plant's.
    Units: SI (m, s, rad, kg). Frame: world X forward (flight direction), Z up.
    All geoms are visual only (no contacts: the aircraft flies far above the ground).
  -->
  <compiler angle="radian" autolimits="true"/>

  <!-- g = 32.174 ft/s^2 exactly as used by the LPV model's -g' theta term -->
  <option timestep="0.002" integrator="RK4" gravity="0 0 -9.80665"/>

  <default>
    <default class="vtol">
      <joint damping="0" armature="0" limited="false"/>
      <geom contype="0" conaffinity="0" density="0" group="2"/>
      <default class="hull">
        <geom rgba="0.85 0.82 0.2 1"/>
      </default>
      <default class="dark">
        <geom rgba="0.15 0.15 0.17 1"/>
      </default>
      <default class="glass">
        <geom rgba="0.35 0.55 0.75 0.8"/>
      </default>
      <default class="rotor">
        <geom type="cylinder" rgba="0.2 0.2 0.2 0.35"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="airframe" pos="0 0 0" childclass="vtol">
      <inertial pos="0 0 0" mass="2500" diaginertia="4000 10000 9000"/>
      <joint name="slide_x" type="slide" axis="1 0 0"/>
      <joint name="slide_z" type="slide" axis="0 0 1"/>
      <joint name="pitch" type="hinge" axis="0 -1 0"/>
      <geom name="fuselage" class="hull" type="ellipsoid" size="3.2 1.1 1.2" pos="0.4 0 0"/>
      <geom name="canopy" class="glass" type="ellipsoid" size="1.3 0.9 0.8" pos="2.3 0 0.25"/>
      <geom name="tail_boom" class="hull" type="capsule" size="0.28"
        fromto="-2.2 0 0.3 -8.2 0 0.7"/>
      <geom name="tail_fin" class="hull" type="box" size="0.6 0.06 0.9" pos="-8.1 0 1.3"
        euler="0 -0.35 0"/>
      <geom name="stabiliser" class="hull" type="box" size="0.35 1.0 0.05" pos="-7.2 0 0.65"/>
      <geom name="tail_rotor" class="rotor" size="1.0 0.03" pos="-8.3 0.35 1.4"
        euler="1.5708 0 0"/>
      <geom name="mast" class="dark" type="cylinder" size="0.15 0.45" pos="0 0 1.55"/>
      <geom name="rotor_hub" class="dark" type="sphere" size="0.3" pos="0 0 2.0"/>
      <geom name="rotor_disc" class="rotor" size="6.5 0.03" pos="0 0 2.05"/>
      <geom name="blade_a" class="dark" type="box" size="6.4 0.18 0.03" pos="0 0 2.1"/>
      <geom name="blade_b" class="dark" type="box" size="0.18 6.4 0.03" pos="0 0 2.1"/>
      <geom name="skid_left" class="dark" type="capsule" size="0.08" fromto="-1.8 0.9 -1.6 2.2 0.9 -1.6"/>
      <geom name="skid_right" class="dark" type="capsule" size="0.08" fromto="-1.8 -0.9 -1.6 2.2 -0.9 -1.6"/>
      <geom name="strut_fl" class="dark" type="capsule" size="0.06" fromto="1.2 0.6 -0.9 1.2 0.9 -1.6"/>
      <geom name="strut_fr" class="dark" type="capsule" size="0.06" fromto="1.2 -0.6 -0.9 1.2 -0.9 -1.6"/>
      <geom name="strut_rl" class="dark" type="capsule" size="0.06" fromto="-1.0 0.6 -0.9 -1.0 0.9 -1.6"/>
      <geom name="strut_rr" class="dark" type="capsule" size="0.06" fromto="-1.0 -0.6 -0.9 -1.0 -0.9 -1.6"/>
      <site name="cg" pos="0 0 0" size="0.1"/>
      <site name="rotor_centre" pos="0 0 2.05" size="0.1"/>
    </body>
  </worldbody>

  <actuator>
    <!-- the rotor lag (T = 0.08 s); force = gain * act = 0: the forces come from sim/robots/vtol.py -->
    <general name="rotor_collective" joint="slide_z" dyntype="filter" dynprm="0.08" gaintype="fixed"
      gainprm="0" biastype="none" ctrllimited="false"/>
    <general name="rotor_cyclic" joint="pitch" dyntype="filter" dynprm="0.08" gaintype="fixed"
      gainprm="0" biastype="none" ctrllimited="false"/>
  </actuator>

  <sensor>
    <framelinvel name="velocity" objtype="site" objname="cg"/>
    <jointpos name="pitch_angle" joint="pitch"/>
    <jointvel name="pitch_rate" joint="pitch"/>
  </sensor>

  <keyframe>
    <!-- trimmed level flight at 135 kn (rho = 0.6825): U0 = 69.45 m/s, no pitch, no climb -->
    <key name="trim_135kn" qpos="0 0 0" qvel="69.4500 0 0"/>
  </keyframe>
</mujoco>
