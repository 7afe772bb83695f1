<?xml version="1.0"?>
<!--
  A serial 7-DOF arm with the holder's endoscope tool, for testing the stack on a redundant arm.

  Units: m, rad, kg, kg m^2, N m, rad/s.

  Kinematics from the publicly quoted figures of the KUKA LBR iiwa 14 R820: base to shoulder
  d_bs = 0.36 m, shoulder to elbow d_se = 0.42 m, elbow to wrist d_ew = 0.40 m, wrist to flange
  d_wf = 0.126 m; axes alternate z / y / z / y / z / y / z (J4 turns about -y, as the iiwa's
  elbow does), every joint origin has rpy = 0, so at the zero pose the arm stands straight up
  along base +z and the flange normal is link_7 +z. The joint origins split each segment the way
  the common iiwa descriptions do (0.1575 + 0.2025, 0.2045 + 0.2155, 0.1845 + 0.2155,
  0.081 + 0.045). Position limits +-170/120/170/120/170/120/175 deg, speed limits
  85/85/100/75/130/135/135 deg/s and torque limits 320/320/176/176/110/40/40 N m as in the
  iiwa 14 datasheet.

  ESTIMATES: the masses follow the published-style values of the open iiwa descriptions
  (4.0/4.0/3.0/2.7/1.7/1.8/0.3 kg, base 5 kg), with centres of mass and inertias placed for these
  z-up link frames. They are plausible, not identified. No armature is given: holder-model then
  uses 0 for every joint.

  This is a generic arm written from public figures; it is not a vendor model.
-->
<robot name="arm7" xmlns:holder="https://github.com/holder-robotics/holder/urdf">

  <material name="arm_grey"><color rgba="0.85 0.85 0.85 1"/></material>
  <material name="arm_orange"><color rgba="0.95 0.45 0.10 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.17 1"/></material>
  <material name="steel"><color rgba="0.60 0.62 0.65 1"/></material>
  <material name="aluminium"><color rgba="0.72 0.74 0.78 1"/></material>
  <link name="base_link">
    <!-- Estimate. -->
    <inertial>
      <origin xyz="-0.1 0 0.07" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.03"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.07875" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.1575"/></geometry>
      <material name="arm_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.07875" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.1575"/></geometry>
    </collision>
  </link>
  <link name="link_1">
    <!-- Estimate. -->
    <inertial>
      <origin xyz="0 -0.03 0.12" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.09" iyz="0" izz="0.02"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.10125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.2025"/></geometry>
      <material name="arm_orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.10125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.2025"/></geometry>
    </collision>
  </link>
  <link name="link_2">
    <!-- Estimate. -->
    <inertial>
      <origin xyz="0 0.04 0.06" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.044" iyz="0" izz="0.018"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.10225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.2045"/></geometry>
      <material name="arm_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.10225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.2045"/></geometry>
    </collision>
  </link>
  <link name="link_3">
    <!-- Estimate. -->
    <inertial>
      <origin xyz="0 0.03 0.13" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.08" ixy="0" ixz="0" iyy="0.075" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.10775" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.2155"/></geometry>
      <material name="arm_orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.10775" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.2155"/></geometry>
    </collision>
  </link>
  <link name="link_4">
    <!-- Estimate. -->
    <inertial>
      <origin xyz="0 -0.034 0.067" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.029" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.09225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1845"/></geometry>
      <material name="arm_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.09225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1845"/></geometry>
    </collision>
  </link>
  <link name="link_5">
    <!-- Estimate. -->
    <inertial>
      <origin xyz="0 0.021 0.076" rpy="0 0 0"/>
      <mass value="1.7"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.018" iyz="0" izz="0.005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.10775" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.2155"/></geometry>
      <material name="arm_orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.10775" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.2155"/></geometry>
    </collision>
  </link>
  <link name="link_6">
    <!-- Estimate. -->
    <inertial>
      <origin xyz="0 0.0006 0.0004" rpy="0 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.0036" iyz="0" izz="0.0047"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0405" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.081"/></geometry>
      <material name="arm_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0405" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.081"/></geometry>
    </collision>
  </link>
  <link name="link_7">
    <!-- Estimate. -->
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.045"/></geometry>
      <material name="arm_orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.045"/></geometry>
    </collision>
  </link>
  <joint name="joint_1" type="revolute">
    <origin xyz="0 0 0.1575" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="link_1"/>
    <axis xyz="0 0 1"/>
    <!-- +-170 deg, 85 deg/s, 320 N m. -->
    <limit lower="-2.9671" upper="2.9671" velocity="1.4835" effort="320"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <origin xyz="0 0 0.2025" rpy="0 0 0"/>
    <parent link="link_1"/>
    <child link="link_2"/>
    <axis xyz="0 1 0"/>
    <!-- +-120 deg, 85 deg/s, 320 N m. -->
    <limit lower="-2.0944" upper="2.0944" velocity="1.4835" effort="320"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <origin xyz="0 0 0.2045" rpy="0 0 0"/>
    <parent link="link_2"/>
    <child link="link_3"/>
    <axis xyz="0 0 1"/>
    <!-- +-170 deg, 100 deg/s, 176 N m. -->
    <limit lower="-2.9671" upper="2.9671" velocity="1.7453" effort="176"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <origin xyz="0 0 0.2155" rpy="0 0 0"/>
    <parent link="link_3"/>
    <child link="link_4"/>
    <axis xyz="0 -1 0"/>
    <!-- +-120 deg, 75 deg/s, 176 N m. -->
    <limit lower="-2.0944" upper="2.0944" velocity="1.3090" effort="176"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <origin xyz="0 0 0.1845" rpy="0 0 0"/>
    <parent link="link_4"/>
    <child link="link_5"/>
    <axis xyz="0 0 1"/>
    <!-- +-170 deg, 130 deg/s, 110 N m. -->
    <limit lower="-2.9671" upper="2.9671" velocity="2.2689" effort="110"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <origin xyz="0 0 0.2155" rpy="0 0 0"/>
    <parent link="link_5"/>
    <child link="link_6"/>
    <axis xyz="0 1 0"/>
    <!-- +-120 deg, 135 deg/s, 40 N m. -->
    <limit lower="-2.0944" upper="2.0944" velocity="2.3562" effort="40"/>
  </joint>
  <joint name="joint_7" type="revolute">
    <origin xyz="0 0 0.081" rpy="0 0 0"/>
    <parent link="link_6"/>
    <child link="link_7"/>
    <axis xyz="0 0 1"/>
    <!-- +-175 deg, 135 deg/s, 40 N m. -->
    <limit lower="-3.0543" upper="3.0543" velocity="2.3562" effort="40"/>
  </joint>
  <!-- ================================ tool ================================ -->
  <!--
    Tool geometry (all estimates):
    - flange: the flange face, 0.045 m along link_7 +z (normal = +z), axes as link_7.
    - ft_sensor: ATI Mini45-class load cell, 45 mm dia x 15.7 mm, 0.092 kg. Its frame is the
      measuring frame at the tool-side face, z along the flange normal (= link_7 +z), x = link_7 x.
      The sensor body's mass is robot side: it is not part of the payload the sensor measures.
    - holder_bracket: a 0.15 kg aluminium arm on the sensor face reaching 70 mm sideways along
      sensor +x, 20 mm thick.
    - endoscope: scope + camera head, 0.35 kg. The shaft axis is parallel to the sensor z axis and
      offset 70 mm along sensor +x; it leaves the bracket 20 mm past the sensor face. Shaft and
      eyepiece 0.15 kg (COM 160 mm down the shaft), camera head 0.20 kg (a 40 mm dia x 40 mm
      cylinder just proximal of the bracket, COM 40 mm behind the tool origin): the combined COM
      lies 45.7 mm down the shaft, 65.7 mm past the sensor face.
    - tool: on the shaft axis where the shaft leaves the bracket, z along the shaft into the patient.
    - scope_tip: on the shaft axis at the distal end, 0.32 m past tool.
    - view: the camera's line of sight at the tip; 0 degrees: along the shaft.
  -->

  <link name="flange"/>
  <joint name="flange_frame" type="fixed">
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
    <parent link="link_7"/>
    <child link="flange"/>
  </joint>

  <link name="ft_sensor">
    <inertial>
      <origin xyz="0 0 -0.00785" rpy="0 0 0"/>
      <mass value="0.092"/>
      <inertia ixx="1.3534e-5" ixy="0" ixz="0" iyy="1.3534e-5" iyz="0" izz="2.3287e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.00785" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0225" length="0.0157"/></geometry>
      <material name="steel"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.00785" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0225" length="0.0157"/></geometry>
    </collision>
  </link>
  <joint name="ft_sensor_mount" type="fixed">
    <origin xyz="0 0 0.0157" rpy="0 0 0"/>
    <parent link="flange"/>
    <child link="ft_sensor"/>
  </joint>

  <link name="holder_bracket">
    <inertial>
      <origin xyz="0.03125 0 0.01" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="2.5e-5" ixy="0" ixz="0" iyy="1.4945e-4" iyz="0" izz="1.6445e-4"/>
    </inertial>
    <visual>
      <origin xyz="0.03125 0 0.01" rpy="0 0 0"/>
      <geometry><box size="0.1075 0.04 0.02"/></geometry>
      <material name="aluminium"/>
    </visual>
    <collision>
      <origin xyz="0.03125 0 0.01" rpy="0 0 0"/>
      <geometry><box size="0.1075 0.04 0.02"/></geometry>
    </collision>
  </link>
  <joint name="bracket_mount" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="ft_sensor"/>
    <child link="holder_bracket"/>
  </joint>

  <link name="endoscope">
    <inertial>
      <origin xyz="0 0 0.045714" rpy="0 0 0"/>
      <mass value="0.35"/>
      <inertia ixx="4.7562e-3" ixy="0" ixz="0" iyy="4.7562e-3" iyz="0" izz="4.1875e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.16" rpy="0 0 0"/>
      <geometry><cylinder radius="0.005" length="0.32"/></geometry>
      <material name="steel"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.04"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.16" rpy="0 0 0"/>
      <geometry><cylinder radius="0.005" length="0.32"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="scope_clamp" type="fixed">
    <origin xyz="0.07 0 0.02" rpy="0 0 0"/>
    <parent link="holder_bracket"/>
    <child link="endoscope"/>
  </joint>

  <link name="tool"/>
  <joint name="tool_frame" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="endoscope"/>
    <child link="tool"/>
  </joint>

  <link name="scope_tip"/>
  <joint name="scope_tip_frame" type="fixed">
    <origin xyz="0 0 0.32" rpy="0 0 0"/>
    <parent link="tool"/>
    <child link="scope_tip"/>
  </joint>

  <!-- The view frame: 0-degree scope, line of sight along the shaft. -->
  <link name="view"/>
  <joint name="view_frame" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="scope_tip"/>
    <child link="view"/>
  </joint>

</robot>
