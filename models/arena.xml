<!-- The world a team flies in: floor, light, cameras, rendering buffer.
     Airframes are attached to it in code (quadsim/team.py) under quad{i}/ prefixes. -->
<mujoco model="arena">
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler">
    <!-- Quadrotors do not touch each other or the floor unless a scenario asks (physics.contacts). -->
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="1920" offheight="1080" azimuth="135" elevation="-25"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512"
             rgb1="0.82 0.84 0.86" rgb2="0.74 0.76 0.78" mark="edge" markrgb="0.6 0.62 0.65"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.05"/>
  </asset>
  <worldbody>
    <light name="sun" pos="0 0 30" dir="0 0 -1" directional="true" castshadow="true"
           diffuse="0.6 0.6 0.6"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="1"/>
    <camera name="wide" pos="-14 -14 10" xyaxes="1 -1 0 0.35 0.35 1" fovy="50"/>
  </worldbody>
</mujoco>
