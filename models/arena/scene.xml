<mujoco model="arena scene">
  <!-- the arena alone; sim/scenes.py attaches N unicycles to it with prefixes agent0/, ... -->
  <include file="arena.xml"/>
</mujoco>
