<?xml version="1.0"?>
<!-- quaid: a low-cost servo quadruped like the one in Bohm, Chapman, Pounds (ACRA).
     Frame: x forward, y left, z up; joint zero = leg straight down; positive hip/knee pitch
     (about +y) swings the lower link backwards (towards -x).
     Where the numbers come from (the paper gives no dimensions; these are a build of the same kind):
     - base: 3D-printed PLA frame (~0.28 kg) + ESP32-S2 board and buck converter (~0.05 kg) +
       2S 1000 mAh LiPo (~0.06 kg) + 4 hip servos (4 x 21.9 g, Hitec D85MG datasheet mass) +
       wiring, screws, mocap markers (~0.37 kg): 0.85 kg in a 0.20 x 0.11 x 0.05 m box;
       inertia of a uniform box of that mass and size.
     - thigh: 75 mm hip-to-knee; printed link (~25 g) + knee servo (21.9 g) + horn/screws (~8 g) = 55 g,
       centre of mass 45 mm below the hip (the knee servo sits near the knee); inertia of a
       12 mm-radius cylinder of that mass and length.
     - shank: 85 mm knee-to-foot centre; printed link + rubber foot = 25 g, centre of mass 50 mm
       below the knee; inertia of an 8 mm-radius cylinder.
     - total 0.85 + 4 x (0.055 + 0.025) = 1.17 kg (the issue asks for 1-1.5 kg).
     - limits: the mechanical stops of the printed links (hip +-1.6 rad, knee -0.3..2.6 rad: the knees bend forwards);
       effort = D85MG stall torque at 6.0 V (0.343 N m), velocity = its rated speed at 6.0 V
       (60 deg / 0.14 s = 7.48 rad/s). rapier3d-urdf ignores effort and velocity: the twin sets
       its servo model from the robot configuration; they are here for other tools.
     Collision: box body, capsule links (the `length` is the cylinder part, rapier-urdf convention),
     a 12 mm rubber-foot sphere at the end of each shank. -->
<robot name="quaid">
  <link name="base">
    <inertial><origin xyz="0 0 0"/><mass value="0.85"/>
      <inertia ixx="0.001034" ixy="0" ixz="0" iyy="0.003010" iyz="0" izz="0.003690"/></inertial>
    <collision><origin xyz="0 0 0"/><geometry><box size="0.20 0.11 0.05"/></geometry></collision>
  </link>
  <link name="fl_thigh">
    <inertial><origin xyz="0 0 -0.045"/><mass value="0.055"/>
      <inertia ixx="2.78e-5" ixy="0" ixz="0" iyy="2.78e-5" iyz="0" izz="3.96e-6"/></inertial>
    <collision><origin xyz="0 0 -0.0375"/><geometry><capsule radius="0.012" length="0.051"/></geometry></collision>
  </link>
  <link name="fl_shank">
    <inertial><origin xyz="0 0 -0.05"/><mass value="0.025"/>
      <inertia ixx="1.55e-5" ixy="0" ixz="0" iyy="1.55e-5" iyz="0" izz="8.0e-7"/></inertial>
    <collision><origin xyz="0 0 -0.0405"/><geometry><capsule radius="0.008" length="0.065"/></geometry></collision>
    <collision><origin xyz="0 0 -0.085"/><geometry><sphere radius="0.012"/></geometry></collision>
  </link>
  <joint name="fl_hip" type="revolute">
    <parent link="base"/><child link="fl_thigh"/><origin xyz="0.085 0.0675 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="0.343" velocity="7.48"/>
  </joint>
  <joint name="fl_knee" type="revolute">
    <parent link="fl_thigh"/><child link="fl_shank"/><origin xyz="0 0 -0.075"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="2.6" effort="0.343" velocity="7.48"/>
  </joint>
  <link name="fr_thigh">
    <inertial><origin xyz="0 0 -0.045"/><mass value="0.055"/>
      <inertia ixx="2.78e-5" ixy="0" ixz="0" iyy="2.78e-5" iyz="0" izz="3.96e-6"/></inertial>
    <collision><origin xyz="0 0 -0.0375"/><geometry><capsule radius="0.012" length="0.051"/></geometry></collision>
  </link>
  <link name="fr_shank">
    <inertial><origin xyz="0 0 -0.05"/><mass value="0.025"/>
      <inertia ixx="1.55e-5" ixy="0" ixz="0" iyy="1.55e-5" iyz="0" izz="8.0e-7"/></inertial>
    <collision><origin xyz="0 0 -0.0405"/><geometry><capsule radius="0.008" length="0.065"/></geometry></collision>
    <collision><origin xyz="0 0 -0.085"/><geometry><sphere radius="0.012"/></geometry></collision>
  </link>
  <joint name="fr_hip" type="revolute">
    <parent link="base"/><child link="fr_thigh"/><origin xyz="0.085 -0.0675 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="0.343" velocity="7.48"/>
  </joint>
  <joint name="fr_knee" type="revolute">
    <parent link="fr_thigh"/><child link="fr_shank"/><origin xyz="0 0 -0.075"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="2.6" effort="0.343" velocity="7.48"/>
  </joint>
  <link name="rl_thigh">
    <inertial><origin xyz="0 0 -0.045"/><mass value="0.055"/>
      <inertia ixx="2.78e-5" ixy="0" ixz="0" iyy="2.78e-5" iyz="0" izz="3.96e-6"/></inertial>
    <collision><origin xyz="0 0 -0.0375"/><geometry><capsule radius="0.012" length="0.051"/></geometry></collision>
  </link>
  <link name="rl_shank">
    <inertial><origin xyz="0 0 -0.05"/><mass value="0.025"/>
      <inertia ixx="1.55e-5" ixy="0" ixz="0" iyy="1.55e-5" iyz="0" izz="8.0e-7"/></inertial>
    <collision><origin xyz="0 0 -0.0405"/><geometry><capsule radius="0.008" length="0.065"/></geometry></collision>
    <collision><origin xyz="0 0 -0.085"/><geometry><sphere radius="0.012"/></geometry></collision>
  </link>
  <joint name="rl_hip" type="revolute">
    <parent link="base"/><child link="rl_thigh"/><origin xyz="-0.085 0.0675 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="0.343" velocity="7.48"/>
  </joint>
  <joint name="rl_knee" type="revolute">
    <parent link="rl_thigh"/><child link="rl_shank"/><origin xyz="0 0 -0.075"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="2.6" effort="0.343" velocity="7.48"/>
  </joint>
  <link name="rr_thigh">
    <inertial><origin xyz="0 0 -0.045"/><mass value="0.055"/>
      <inertia ixx="2.78e-5" ixy="0" ixz="0" iyy="2.78e-5" iyz="0" izz="3.96e-6"/></inertial>
    <collision><origin xyz="0 0 -0.0375"/><geometry><capsule radius="0.012" length="0.051"/></geometry></collision>
  </link>
  <link name="rr_shank">
    <inertial><origin xyz="0 0 -0.05"/><mass value="0.025"/>
      <inertia ixx="1.55e-5" ixy="0" ixz="0" iyy="1.55e-5" iyz="0" izz="8.0e-7"/></inertial>
    <collision><origin xyz="0 0 -0.0405"/><geometry><capsule radius="0.008" length="0.065"/></geometry></collision>
    <collision><origin xyz="0 0 -0.085"/><geometry><sphere radius="0.012"/></geometry></collision>
  </link>
  <joint name="rr_hip" type="revolute">
    <parent link="base"/><child link="rr_thigh"/><origin xyz="-0.085 -0.0675 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="0.343" velocity="7.48"/>
  </joint>
  <joint name="rr_knee" type="revolute">
    <parent link="rr_thigh"/><child link="rr_shank"/><origin xyz="0 0 -0.075"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="2.6" effort="0.343" velocity="7.48"/>
  </joint>
</robot>
