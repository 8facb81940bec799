<!-- One F450 in the arena, for `python -m mujoco.viewer --mjcf=models/f450/scene.xml`. -->
<mujoco model="f450 scene">
  <include file="../arena.xml"/>
  <include file="f450.xml"/>
  <keyframe>
    <!-- hover at 1 m: w^2 = m g / (4 c_T) = 1.4 * 9.81 / (4 * 1.105e-5) per rotor (557.4 rad/s, 5323 rpm) -->
    <key name="hover" qpos="0 0 1 1 0 0 0" qvel="0 0 0 0 0 0"
         ctrl="310723.9819004525 310723.9819004525 310723.9819004525 310723.9819004525"/>
  </keyframe>
</mujoco>
