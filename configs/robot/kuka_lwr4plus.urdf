<?xml version="1.0"?>
<!--
  KUKA LWR 4+ for teleimp, written for this project from published figures (ROBOT.md of the
  teleimp design):
  - kinematics: the LWR 4+ standard DH parameters (alpha = [pi/2, -pi/2, -pi/2, pi/2, pi/2,
    -pi/2, 0], a = 0, d = [0.3105, 0, 0.4, 0, 0.39, 0, 0.078] m), written as a URDF chain with
    joint origins on the z axis at 0.11, 0.2005, 0.20, 0.20, 0.20, 0.19, 0.078 m and axes
    z, -y, z, +y, z, -y, z; the flange is at (0, 0, 1.1785) m for q = 0;
  - masses, centres of mass and box-approximation inertias: the model used by the paper's lab
    (the CentroEPiaggio kuka-lwr description), as tabulated in ROBOT.md;
  - limits: KUKA's LWR 4+ specification (position, velocity, torque) as tabulated in ROBOT.md.
  - visuals: a cylinder per link from its origin to the next joint's (for viewers such as
    Foxglove's URDF layer; no effect on the model, which reads only the inertials).
  No third-party URDF file was copied. The payload (peg, F/T sensor) is not part of this file:
  it is configured in software (default 1.0 kg at 0.06 m along the flange z axis).
-->
<robot name="kuka_lwr4plus">
  <link name="world"/>
  <joint name="world_to_base" type="fixed">
    <parent link="world"/>
    <child link="lwr_base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="lwr_base_link">
    <visual>
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.11"/></geometry>
      <material name="lwr_orange"><color rgba="1.0 0.5 0.0 1.0"/></material>
    </visual>
    <inertial>
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.00381667" ixy="0" ixz="0" iyy="0.0036" iyz="0" izz="0.00381667"/>
    </inertial>
  </link>
  <joint name="lwr_1_joint" type="revolute">
    <parent link="lwr_base_link"/>
    <child link="lwr_1_link"/>
    <origin xyz="0 0 0.11" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" effort="176" velocity="1.9198621772"/>
  </joint>
  <link name="lwr_1_link">
    <visual>
      <origin xyz="0 0 0.10025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2005"/></geometry>
      <material name="lwr_orange"><color rgba="1.0 0.5 0.0 1.0"/></material>
    </visual>
    <inertial>
      <origin xyz="0 -0.06 0.13" rpy="0 0 0"/>
      <mass value="2.35"/>
      <inertia ixx="0.016058" ixy="0" ixz="0" iyy="0.003525" iyz="0" izz="0.013943"/>
    </inertial>
  </link>
  <joint name="lwr_2_joint" type="revolute">
    <parent link="lwr_1_link"/>
    <child link="lwr_2_link"/>
    <origin xyz="0 0 0.2005" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.0943951024" upper="2.0943951024" effort="176" velocity="1.9198621772"/>
  </joint>
  <link name="lwr_2_link">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="lwr_orange"><color rgba="1.0 0.5 0.0 1.0"/></material>
    </visual>
    <inertial>
      <origin xyz="0 0.06 0.07" rpy="0 0 0"/>
      <mass value="2.35"/>
      <inertia ixx="0.016058" ixy="0" ixz="0" iyy="0.003525" iyz="0" izz="0.013943"/>
    </inertial>
  </link>
  <joint name="lwr_3_joint" type="revolute">
    <parent link="lwr_2_link"/>
    <child link="lwr_3_link"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" effort="100" velocity="2.2340214426"/>
  </joint>
  <link name="lwr_3_link">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="lwr_orange"><color rgba="1.0 0.5 0.0 1.0"/></material>
    </visual>
    <inertial>
      <origin xyz="0 0.06 0.13" rpy="0 0 0"/>
      <mass value="2.35"/>
      <inertia ixx="0.016058" ixy="0" ixz="0" iyy="0.003525" iyz="0" izz="0.013943"/>
    </inertial>
  </link>
  <joint name="lwr_4_joint" type="revolute">
    <parent link="lwr_3_link"/>
    <child link="lwr_4_link"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951024" upper="2.0943951024" effort="100" velocity="2.2340214426"/>
  </joint>
  <link name="lwr_4_link">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="lwr_orange"><color rgba="1.0 0.5 0.0 1.0"/></material>
    </visual>
    <inertial>
      <origin xyz="0 -0.06 0.07" rpy="0 0 0"/>
      <mass value="2.35"/>
      <inertia ixx="0.016058" ixy="0" ixz="0" iyy="0.003525" iyz="0" izz="0.013943"/>
    </inertial>
  </link>
  <joint name="lwr_5_joint" type="revolute">
    <parent link="lwr_4_link"/>
    <child link="lwr_5_link"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" effort="100" velocity="3.5604716741"/>
  </joint>
  <link name="lwr_5_link">
    <visual>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.19"/></geometry>
      <material name="lwr_orange"><color rgba="1.0 0.5 0.0 1.0"/></material>
    </visual>
    <inertial>
      <origin xyz="0 0 0.124" rpy="0 0 0"/>
      <mass value="2.35"/>
      <inertia ixx="0.014865" ixy="0" ixz="0" iyy="0.003525" iyz="0" izz="0.01275"/>
    </inertial>
  </link>
  <joint name="lwr_6_joint" type="revolute">
    <parent link="lwr_5_link"/>
    <child link="lwr_6_link"/>
    <origin xyz="0 0 0.19" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.0943951024" upper="2.0943951024" effort="38" velocity="3.2114058237"/>
  </joint>
  <link name="lwr_6_link">
    <visual>
      <origin xyz="0 0 0.039" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.078"/></geometry>
      <material name="lwr_orange"><color rgba="1.0 0.5 0.0 1.0"/></material>
    </visual>
    <inertial>
      <origin xyz="0 0 0.0625" rpy="0 0 0"/>
      <mass value="1.1"/>
      <inertia ixx="0.0028646" ixy="0" ixz="0" iyy="0.0028646" iyz="0" izz="0.0028646"/>
    </inertial>
  </link>
  <joint name="lwr_7_joint" type="revolute">
    <parent link="lwr_6_link"/>
    <child link="lwr_7_link"/>
    <origin xyz="0 0 0.078" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" effort="38" velocity="3.2114058237"/>
  </joint>
  <link name="lwr_7_link">
    <visual>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
      <material name="lwr_orange"><color rgba="1.0 0.5 0.0 1.0"/></material>
    </visual>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.25"/>
      <inertia ixx="0.00041667" ixy="0" ixz="0" iyy="0.00041667" iyz="0" izz="0.00041667"/>
    </inertial>
  </link>
  <!-- The flange (ISO 9409 mounting face) coincides with the joint 7 frame. -->
  <joint name="lwr_flange_joint" type="fixed">
    <parent link="lwr_7_link"/>
    <child link="lwr_flange_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="lwr_flange_link"/>
</robot>
