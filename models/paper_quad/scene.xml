<!-- One paper airframe in the arena, for `python -m mujoco.viewer --mjcf=models/paper_quad/scene.xml`. -->
<mujoco model="paper_quad scene">
  <include file="../arena.xml"/>
  <include file="paper_quad.xml"/>
  <keyframe>
    <!-- hover at 1 m: sum of w^2 = m g / k_w = 9.81, shared equally -->
    <key name="hover" qpos="0 0 1 1 0 0 0" qvel="0 0 0 0 0 0" ctrl="2.4525 2.4525 2.4525 2.4525"/>
  </keyframe>
</mujoco>
