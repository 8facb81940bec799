<!-- An F450-class quadrotor (DJI Flame Wheel F450 frame, 2212/920 kV motors, 10x4.5 props):
     the identified parameter set of Quan Quan, "Introduction to Multicopter Design and Control",
     Springer 2017, the one RflySim ships for its F450.  README.md here gives the source of every
     number.  Body frame: x forward, y left, z up.
     Rotor layout: the X frame as it flies, the nose (+x) between the two front arms, arms at
     +-45 degrees, numbered and spun as PX4's quad X (src/lib/mixer/MultirotorMixer/geometries/quad_x.toml):
     rotor 1 front right and 2 rear left counter-clockwise seen from above, 3 front left and
     4 rear right clockwise.  Airframe.from_mjcf builds the mixer from these sites and gears
     (quadsim/sim/mixer.py).
     ctrl = c_T w^2, the squared rotor speed in units of 1/c_T, which is the rotor's thrust in
     newtons (c_T = 1.105e-5 N/(rad/s)^2): the actuator gain is then 1, and the controllers'
     input units are newtons, the same order as the paper airframe's.  The gear's yaw entry
     c_M/c_T = 0.0161 m gives the rotor drag torque [N m per N of thrust]: -z for rotors 1 and 2
     (counter-clockwise), +z for 3 and 4 (clockwise). -->
<mujoco model="f450">
  <compiler angle="radian"/>
  <default>
    <default class="f450">
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0" mass="0"/>
      </default>
      <default class="collision">
        <geom contype="1" conaffinity="1" group="3" density="0" mass="0"/>
      </default>
      <default class="rotor">
        <!-- thrust = ctrl = c_T w^2 [N], c_T = 1.105e-5 N/(rad/s)^2.  Range 0 .. c_T w_max^2 with
             4 c_T w_max^2 = 2 m g (thrust-to-weight 2): 6.867 N, w_max = 788.3 rad/s (7528 rpm). -->
        <general ctrllimited="true" ctrlrange="0 6.867" gaintype="fixed" biastype="none"
                 gainprm="1" gear="0 0 1 0 0 0"/>
      </default>
    </default>
  </default>
  <asset>
    <material name="frame" rgba="0.92 0.92 0.9 1"/>
    <material name="arm_front" rgba="0.85 0.15 0.12 1"/>
    <material name="arm" rgba="0.92 0.92 0.9 1"/>
    <material name="motor" rgba="0.2 0.2 0.22 1"/>
    <material name="rotor" rgba="0.1 0.1 0.1 0.6"/>
    <material name="battery" rgba="0.25 0.3 0.6 1"/>
  </asset>
  <worldbody>
    <body name="quad" pos="0 0 0" childclass="f450">
      <freejoint name="root"/>
      <!-- m = 1.4 kg; J = [Q17]'s diag(0.0211, 0.0219, 0.0366) kg m^2 in these (X frame) axes, with the
           products of inertia of the battery's estimated offset (README): J_xy = -3.3e-6, J_xz = 8.2e-5,
           J_yz = 1.6e-5 kg m^2.  MuJoCo keeps the principal moments and axes (body_inertia, body_iquat).
           Geoms carry no mass. -->
      <inertial pos="0 0 0" mass="1.4" fullinertia="0.0211 0.0219 0.0366 -3.3e-6 8.2e-5 1.6e-5"/>
      <geom name="hull" class="visual" type="box" size="0.07 0.07 0.012" material="frame"/>
      <geom name="battery" class="visual" type="box" size="0.07 0.022 0.018" pos="0 0 -0.032" material="battery"/>
      <!-- arms out to the motors at 0.225 m from the centre (450 mm motor-to-motor diagonal), at +-45 degrees
           from the nose: rotor k at (+-0.225/sqrt 2, +-0.225/sqrt 2) = (+-0.1590990257669732, ...); the two front arms are red -->
      <geom name="arm1" class="visual" type="box" size="0.0785 0.014 0.008" pos="0.1035911434438292 -0.1035911434438292 0" euler="0 0 -0.7853981633974483" material="arm_front"/>
      <geom name="arm2" class="visual" type="box" size="0.0785 0.014 0.008" pos="-0.1035911434438292 0.1035911434438292 0" euler="0 0 -0.7853981633974483" material="arm"/>
      <geom name="arm3" class="visual" type="box" size="0.0785 0.014 0.008" pos="0.1035911434438292 0.1035911434438292 0" euler="0 0 0.7853981633974483" material="arm_front"/>
      <geom name="arm4" class="visual" type="box" size="0.0785 0.014 0.008" pos="-0.1035911434438292 -0.1035911434438292 0" euler="0 0 0.7853981633974483" material="arm"/>
      <geom name="motor1" class="visual" type="cylinder" size="0.014 0.013" pos="0.1590990257669732 -0.1590990257669732 0.018" material="motor"/>
      <geom name="motor2" class="visual" type="cylinder" size="0.014 0.013" pos="-0.1590990257669732 0.1590990257669732 0.018" material="motor"/>
      <geom name="motor3" class="visual" type="cylinder" size="0.014 0.013" pos="0.1590990257669732 0.1590990257669732 0.018" material="motor"/>
      <geom name="motor4" class="visual" type="cylinder" size="0.014 0.013" pos="-0.1590990257669732 -0.1590990257669732 0.018" material="motor"/>
      <geom name="bumper" class="collision" type="box" size="0.35 0.35 0.045"/>
      <!-- 10 inch propellers: disc radius 0.127 m, 0.03 m above the centre of mass -->
      <geom name="rotor1_disc" class="visual" type="cylinder" size="0.127 0.002" pos="0.1590990257669732 -0.1590990257669732 0.03" material="rotor"/>
      <geom name="rotor2_disc" class="visual" type="cylinder" size="0.127 0.002" pos="-0.1590990257669732 0.1590990257669732 0.03" material="rotor"/>
      <geom name="rotor3_disc" class="visual" type="cylinder" size="0.127 0.002" pos="0.1590990257669732 0.1590990257669732 0.03" material="rotor"/>
      <geom name="rotor4_disc" class="visual" type="cylinder" size="0.127 0.002" pos="-0.1590990257669732 -0.1590990257669732 0.03" material="rotor"/>
      <!-- PX4 quad X: 1 front right, 2 rear left, 3 front left, 4 rear right -->
      <site name="rotor1" pos="0.1590990257669732 -0.1590990257669732 0.03" size="0.01"/>
      <site name="rotor2" pos="-0.1590990257669732 0.1590990257669732 0.03" size="0.01"/>
      <site name="rotor3" pos="0.1590990257669732 0.1590990257669732 0.03" size="0.01"/>
      <site name="rotor4" pos="-0.1590990257669732 -0.1590990257669732 0.03" size="0.01"/>
      <site name="imu" pos="0 0 0" size="0.005"/>
    </body>
  </worldbody>
  <actuator>
    <!-- yaw entry c = c_M / c_T = 1.779e-7 / 1.105e-5 = 0.016099547511312 m: the drag torque on the body,
         -z for the counter-clockwise rotors 1 and 2, +z for the clockwise 3 and 4 -->
    <general name="thrust1" class="rotor" site="rotor1" gear="0 0 1 0 0 -0.016099547511312"/>
    <general name="thrust2" class="rotor" site="rotor2" gear="0 0 1 0 0 -0.016099547511312"/>
    <general name="thrust3" class="rotor" site="rotor3" gear="0 0 1 0 0 0.016099547511312"/>
    <general name="thrust4" class="rotor" site="rotor4" gear="0 0 1 0 0 0.016099547511312"/>
  </actuator>
</mujoco>
