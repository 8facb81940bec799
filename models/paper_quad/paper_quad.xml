<!-- The "paper airframe": the quadrotor of Zhao, Liu, Lewis, Section 4 (see README.md here
     for the source of every number).  Body frame: x forward, y left, z up.
     Rotor layout (docs/decisions.md E1, allocation (4)): rotor 1 on -x, rotor 2 on +y,
     rotor 3 on +x, rotor 4 on -y.  ctrl = squared rotor speed w^2; the actuator gain is
     the thrust coefficient k_w [N per unit w^2]; the gear's yaw entry c = l_tau/k_w gives the
     rotor drag torque [N m per N of thrust], +z for rotors 1 and 3, -z for rotors 2 and 4. -->
<mujoco model="paper_quad">
  <compiler angle="radian"/>
  <default>
    <default class="paper_quad">
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0" mass="0"/>
      </default>
      <default class="collision">
        <geom contype="1" conaffinity="1" group="3" density="0" mass="0"/>
      </default>
      <default class="rotor">
        <!-- A rotor cannot push: w^2 >= 0.  No practical upper saturation (the paper has none,
             docs/paper-notes.md §4): 1000 is ~400x the hover command of one rotor. -->
        <motor ctrllimited="true" ctrlrange="0 1000" gear="0 0 1 0 0 0"/>
      </default>
    </default>
  </default>
  <asset>
    <material name="frame" rgba="0.15 0.17 0.2 1"/>
    <material name="arm" rgba="0.35 0.37 0.4 1"/>
    <material name="rotor" rgba="0.75 0.78 0.82 0.9"/>
    <material name="nose" rgba="0.95 0.55 0.1 1"/>
  </asset>
  <worldbody>
    <body name="quad" pos="0 0 0" childclass="paper_quad">
      <freejoint name="root"/>
      <!-- m = 1 kg, J = diag(4, 4, 8)e-3 kg m^2 (Section 4). Geoms carry no mass. -->
      <inertial pos="0 0 0" mass="1" diaginertia="0.004 0.004 0.008"/>
      <geom name="hull" class="visual" type="box" size="0.05 0.05 0.018" material="frame"/>
      <geom name="nose" class="visual" type="sphere" size="0.014" pos="0.055 0 0" material="nose"/>
      <geom name="arm_x" class="visual" type="box" size="0.164 0.008 0.006" material="arm"/>
      <geom name="arm_y" class="visual" type="box" size="0.008 0.164 0.006" material="arm"/>
      <geom name="bumper" class="collision" type="box" size="0.2 0.2 0.03"/>
      <!-- arm length k_t = 0.164 m: k_t k_w / J_phi = 41 = b_tau(1,1) -->
      <geom name="rotor1_disc" class="visual" type="cylinder" size="0.07 0.004" pos="-0.164 0 0.02" material="rotor"/>
      <geom name="rotor2_disc" class="visual" type="cylinder" size="0.07 0.004" pos="0 0.164 0.02" material="rotor"/>
      <geom name="rotor3_disc" class="visual" type="cylinder" size="0.07 0.004" pos="0.164 0 0.02" material="rotor"/>
      <geom name="rotor4_disc" class="visual" type="cylinder" size="0.07 0.004" pos="0 -0.164 0.02" material="rotor"/>
      <site name="rotor1" pos="-0.164 0 0.02" size="0.01"/>
      <site name="rotor2" pos="0 0.164 0.02" size="0.01"/>
      <site name="rotor3" pos="0.164 0 0.02" size="0.01"/>
      <site name="rotor4" pos="0 -0.164 0.02" size="0.01"/>
      <site name="imu" pos="0 0 0" size="0.005"/>
    </body>
  </worldbody>
  <actuator>
    <!-- yaw coefficient c = l_tau / k_w = 113 * J_psi / 1 = 0.904 N m per N -->
    <motor name="thrust1" class="rotor" site="rotor1" gear="0 0 1 0 0 0.904"/>
    <motor name="thrust2" class="rotor" site="rotor2" gear="0 0 1 0 0 -0.904"/>
    <motor name="thrust3" class="rotor" site="rotor3" gear="0 0 1 0 0 0.904"/>
    <motor name="thrust4" class="rotor" site="rotor4" gear="0 0 1 0 0 -0.904"/>
  </actuator>
</mujoco>
