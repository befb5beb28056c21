<?xml version="1.0"?>
<!-- quaid-lite: the shipped quadruped as a builder with a torque margin in mind would build it
     (issue "An honest robot"): the same eight Hitec D85MG servos on legs an eighth shorter, in a
     frame that weighs what a printed frame of this size weighs. Its masses are the mass budget of
     quaid-lite.toml (every part with its source), summed per link; the twin checks them at load.
     Frame: x forward, y left, z up; joint zero = leg straight down; positive hip/knee pitch
     (about +y) swings the lower link backwards (towards -x).
     - base: 239.6 g (4 hip servos, frame, ESP32-S2 board, 2S 450 mAh LiPo, UBEC, current sensor,
       mocap markers, wiring: quaid-lite.toml [[mass_budget]]) in a 0.16 x 0.09 x 0.04 m box; inertia of a
       uniform box of that mass and size.
     - thigh: 65 mm hip-to-knee; knee servo + printed link + horn and screws = 33.9 g, centre of mass
       39 mm below the hip (the knee servo sits near the knee); inertia of a 12 mm-radius cylinder.
     - shank: 75 mm knee-to-foot centre; printed link + rubber foot = 8 g, centre of mass 45 mm
       below the knee; inertia of an 8 mm-radius cylinder.
     - total 239.6 + 4 x (33.9 + 8) = 407.2 g.
     - limits: as quaid.urdf (hip +-1.6 rad, knee -0.3..2.6 rad); effort and velocity the D85MG's at
       6.0 V (rapier3d-urdf ignores them: the twin takes its servo from the robot configuration).
     Collision: box body, capsule links (`length` is the cylinder part, rapier-urdf convention),
     a 10 mm rubber-foot sphere at the end of each shank. -->
<robot name="quaid-lite">
  <link name="base">
    <inertial><origin xyz="0 0 0"/><mass value="0.2396"/>
      <inertia ixx="0.000194" ixy="0" ixz="0" iyy="0.000543" iyz="0" izz="0.000673"/></inertial>
    <collision><origin xyz="0 0 0"/><geometry><box size="0.16 0.09 0.04"/></geometry></collision>
  </link>
  <link name="fl_thigh">
    <inertial><origin xyz="0 0 -0.039"/><mass value="0.0339"/>
      <inertia ixx="1.32e-05" ixy="0" ixz="0" iyy="1.32e-05" iyz="0" izz="2.44e-06"/></inertial>
    <collision><origin xyz="0 0 -0.0325"/><geometry><capsule radius="0.012" length="0.041"/></geometry></collision>
  </link>
  <link name="fl_shank">
    <inertial><origin xyz="0 0 -0.045"/><mass value="0.008"/>
      <inertia ixx="3.88e-06" ixy="0" ixz="0" iyy="3.88e-06" iyz="0" izz="2.56e-07"/></inertial>
    <collision><origin xyz="0 0 -0.0365"/><geometry><capsule radius="0.008" length="0.057"/></geometry></collision>
    <collision><origin xyz="0 0 -0.075"/><geometry><sphere radius="0.010"/></geometry></collision>
  </link>
  <joint name="fl_hip" type="revolute">
    <parent link="base"/><child link="fl_thigh"/><origin xyz="0.065 0.0575 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="0.343" velocity="7.48"/>
  </joint>
  <joint name="fl_knee" type="revolute">
    <parent link="fl_thigh"/><child link="fl_shank"/><origin xyz="0 0 -0.065"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="2.6" effort="0.343" velocity="7.48"/>
  </joint>
  <link name="fr_thigh">
    <inertial><origin xyz="0 0 -0.039"/><mass value="0.0339"/>
      <inertia ixx="1.32e-05" ixy="0" ixz="0" iyy="1.32e-05" iyz="0" izz="2.44e-06"/></inertial>
    <collision><origin xyz="0 0 -0.0325"/><geometry><capsule radius="0.012" length="0.041"/></geometry></collision>
  </link>
  <link name="fr_shank">
    <inertial><origin xyz="0 0 -0.045"/><mass value="0.008"/>
      <inertia ixx="3.88e-06" ixy="0" ixz="0" iyy="3.88e-06" iyz="0" izz="2.56e-07"/></inertial>
    <collision><origin xyz="0 0 -0.0365"/><geometry><capsule radius="0.008" length="0.057"/></geometry></collision>
    <collision><origin xyz="0 0 -0.075"/><geometry><sphere radius="0.010"/></geometry></collision>
  </link>
  <joint name="fr_hip" type="revolute">
    <parent link="base"/><child link="fr_thigh"/><origin xyz="0.065 -0.0575 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="0.343" velocity="7.48"/>
  </joint>
  <joint name="fr_knee" type="revolute">
    <parent link="fr_thigh"/><child link="fr_shank"/><origin xyz="0 0 -0.065"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="2.6" effort="0.343" velocity="7.48"/>
  </joint>
  <link name="rl_thigh">
    <inertial><origin xyz="0 0 -0.039"/><mass value="0.0339"/>
      <inertia ixx="1.32e-05" ixy="0" ixz="0" iyy="1.32e-05" iyz="0" izz="2.44e-06"/></inertial>
    <collision><origin xyz="0 0 -0.0325"/><geometry><capsule radius="0.012" length="0.041"/></geometry></collision>
  </link>
  <link name="rl_shank">
    <inertial><origin xyz="0 0 -0.045"/><mass value="0.008"/>
      <inertia ixx="3.88e-06" ixy="0" ixz="0" iyy="3.88e-06" iyz="0" izz="2.56e-07"/></inertial>
    <collision><origin xyz="0 0 -0.0365"/><geometry><capsule radius="0.008" length="0.057"/></geometry></collision>
    <collision><origin xyz="0 0 -0.075"/><geometry><sphere radius="0.010"/></geometry></collision>
  </link>
  <joint name="rl_hip" type="revolute">
    <parent link="base"/><child link="rl_thigh"/><origin xyz="-0.065 0.0575 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="0.343" velocity="7.48"/>
  </joint>
  <joint name="rl_knee" type="revolute">
    <parent link="rl_thigh"/><child link="rl_shank"/><origin xyz="0 0 -0.065"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="2.6" effort="0.343" velocity="7.48"/>
  </joint>
  <link name="rr_thigh">
    <inertial><origin xyz="0 0 -0.039"/><mass value="0.0339"/>
      <inertia ixx="1.32e-05" ixy="0" ixz="0" iyy="1.32e-05" iyz="0" izz="2.44e-06"/></inertial>
    <collision><origin xyz="0 0 -0.0325"/><geometry><capsule radius="0.012" length="0.041"/></geometry></collision>
  </link>
  <link name="rr_shank">
    <inertial><origin xyz="0 0 -0.045"/><mass value="0.008"/>
      <inertia ixx="3.88e-06" ixy="0" ixz="0" iyy="3.88e-06" iyz="0" izz="2.56e-07"/></inertial>
    <collision><origin xyz="0 0 -0.0365"/><geometry><capsule radius="0.008" length="0.057"/></geometry></collision>
    <collision><origin xyz="0 0 -0.075"/><geometry><sphere radius="0.010"/></geometry></collision>
  </link>
  <joint name="rr_hip" type="revolute">
    <parent link="base"/><child link="rr_thigh"/><origin xyz="-0.065 -0.0575 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="0.343" velocity="7.48"/>
  </joint>
  <joint name="rr_knee" type="revolute">
    <parent link="rr_thigh"/><child link="rr_shank"/><origin xyz="0 0 -0.065"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="2.6" effort="0.343" velocity="7.48"/>
  </joint>
</robot>
