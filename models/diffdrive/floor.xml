<mujoco model="diffdrive arena">
  <!--
    The obstacle arena (../arena/arena.xml) with a floor the wheels can stand on. The arena's own
    floor is visual only (the kinematic unicycles need no contact); this adds a collision plane
    at z = 0 under it (group 3, hidden like the robots' collision geoms). The obstacle stays
    non-colliding: the formation controller, not contact, keeps the agents on their orbit.
  -->
  <include file="../arena/arena.xml"/>

  <!-- the environment's options are the assembled scene's: keep the robot file's contact cone -->
  <option cone="elliptic"/>

  <default>
    <default class="ground">
      <geom type="plane" group="3" condim="3" friction="1.0 0.005 0.0001" rgba="0.5 0.5 0.5 0"/>
    </default>
  </default>

  <worldbody>
    <geom name="ground" class="ground" size="8 8 0.05"/>
  </worldbody>
</mujoco>
