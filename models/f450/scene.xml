<!-- One F450 in the arena, for `python -m mujoco.viewer --mjcf=models/f450/scene.xml`. -->
<mujoco model="f450 scene">
  <include file="../arena.xml"/>
  <include file="f450.xml"/>
  <keyframe>
    <!-- hover at 1 m: c_T w^2 = m g / 4 = 1.4 * 9.81 / 4 N per rotor (w = 557.4 rad/s, 5323 rpm) -->
    <key name="hover" qpos="0 0 1 1 0 0 0" qvel="0 0 0 0 0 0"
         ctrl="3.4335 3.4335 3.4335 3.4335"/>
  </keyframe>
</mujoco>
