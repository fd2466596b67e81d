<mujoco model="arena">
  <!--
    Flat arena with a central cylindrical obstacle (the orbit centre c = origin, MATH 7.1).
    Units: m. The obstacle does not collide: the agents are servo-driven kinematic bodies and
    the formation controller, not contact, keeps them on the orbit.
  -->
  <statistic center="0 0 0.2" extent="4"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.35 0.35 0.35" specular="0 0 0"/>
    <global azimuth="90" elevation="-55" offwidth="1920" offheight="1080"/>
  </visual>

  <default>
    <default class="arena_visual">
      <geom contype="0" conaffinity="0" group="0"/>
    </default>
  </default>

  <asset>
    <texture name="arena_grid" type="2d" builtin="checker" rgb1="0.86 0.87 0.88"
      rgb2="0.78 0.79 0.8" width="300" height="300" mark="edge" markrgb="0.62 0.63 0.65"/>
    <material name="arena_floor" texture="arena_grid" texrepeat="12 12" reflectance="0"/>
    <material name="obstacle" rgba="0.75 0.25 0.2 1"/>
    <material name="orbit" rgba="0.2 0.6 0.3 0.35"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 8" dir="0 0 -1" directional="true"/>
    <geom name="floor" class="arena_visual" type="plane" size="8 8 0.5" material="arena_floor"/>
    <geom name="obstacle" class="arena_visual" type="cylinder" size="0.6 0.25" pos="0 0 0.25"
      material="obstacle"/>
    <site name="orbit_centre" pos="0 0 0" size="0.02"/>
    <camera name="overview" pos="0 -4.5 5.5" xyaxes="1 0 0 0 0.77 0.64"/>
    <camera name="top" pos="0 0 8" xyaxes="1 0 0 0 1 0"/>
  </worldbody>
</mujoco>
