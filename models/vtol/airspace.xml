<mujoco model="airspace">
  <!-- sky, ground 60 m below the flight level, light and a chase camera; no robot -->
  <!-- fixes the clip planes: znear = 0.05 extent, zfar = 200 extent -->
  <statistic center="0 0 0" extent="30"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.35 0.35 0.35" specular="0 0 0"/>
    <global azimuth="90" elevation="-10" offwidth="1920" offheight="1080"/>
    <map znear="0.05" zfar="200"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.95 0.97 1"
      width="256" height="256"/>
    <texture name="ground" type="2d" builtin="checker" rgb1="0.45 0.6 0.35" rgb2="0.4 0.55 0.3"
      width="300" height="300"/>
    <material name="ground" texture="ground" texrepeat="400 400" reflectance="0"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 100" dir="0.3 0.2 -1" directional="true"/>
    <!-- the ground is 60 m below the flight level; the aircraft body starts at z = 0 -->
    <geom name="ground" type="plane" pos="0 0 -60" size="20000 2000 100" material="ground"
      contype="0" conaffinity="0"/>
    <camera name="chase" pos="0 -40 5" xyaxes="1 0 0 0 0.1 1" mode="fixed"/>
  </worldbody>
</mujoco>
