<?xml version="1.0"?>
<!--
  HIWIN RA605-710 six-axis arm carrying the holder's endoscope tool: a six-axis load cell on the
  flange, a holder bracket and a 10 mm x 320 mm rigid endoscope with its camera head.

  Units: m, rad, kg, kg m^2, N m, rad/s.

  Kinematics: joint origins, axes, position and speed limits as published in HIWIN's own ROS 2
  description (hiwin_description, configuration ra605_710). Every joint origin has rpy = 0, so
  all link frames are parallel at the zero pose: upper arm vertical, forearm horizontal along
  base +y, flange at (0, 0.4545, 0.755) m with its normal along link_6 +y.

  Effort: the servo drive's PEAK torque (about 3 x rated), which is the saturation a controller
  must respect. The rated continuous output torques (motor rated torque x gear ratio) are
  J1 102, J2 127, J3 51, J4 34, J5 13, J6 8 N m (motors 1.27/1.27/0.64/0.32/0.16/0.16 N m,
  gear ratios 80/100/80/108/80/50).

  ESTIMATES: HIWIN does not publish masses or inertias. Every <inertial> of the robot links
  below is an engineering estimate (24.5 kg in all, consistent with the motor sizes); the tool
  inertials are estimates from catalogue masses and simple solids. Identify them on the real
  arm before trusting torque-mode control.

  Extension: <holder:armature value="..."/> inside a <joint> is the reflected rotor inertia of
  that joint's drive (motor inertia x gear ratio squared), kg m^2. URDF has no standard field for
  it; ROS tools ignore the namespaced element and holder-model reads it (see models/README.md).
  The armature values are estimates from the middle of the plausible range for these motors.
-->
<robot name="ra605_710" xmlns:holder="https://github.com/holder-robotics/holder/urdf">

  <material name="hiwin_grey"><color rgba="0.80 0.80 0.82 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.17 1"/></material>
  <material name="steel"><color rgba="0.60 0.62 0.65 1"/></material>
  <material name="aluminium"><color rgba="0.72 0.74 0.78 1"/></material>

  <!-- ============================ robot links ============================ -->

  <link name="base_link">
    <!-- Estimate. -->
    <inertial>
      <origin xyz="0 0 0.10" rpy="0 0 0"/>
      <mass value="6.5"/>
      <inertia ixx="0.045" ixy="0" ixz="0" iyy="0.045" iyz="0" izz="0.040"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.10" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.20"/></geometry>
      <material name="hiwin_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.10" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.20"/></geometry>
    </collision>
  </link>

  <link name="link_1">
    <!-- Estimate. -->
    <inertial>
      <origin xyz="0 0.01 -0.06" rpy="0 0 0"/>
      <mass value="6.0"/>
      <inertia ixx="0.032" ixy="0" ixz="0" iyy="0.032" iyz="0" izz="0.024"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.0875" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.175"/></geometry>
      <material name="hiwin_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.0875" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.175"/></geometry>
    </collision>
  </link>

  <link name="link_2">
    <!-- Estimate. -->
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="5.5"/>
      <inertia ixx="0.060" ixy="0" ixz="0" iyy="0.060" iyz="0" izz="0.011"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.17" rpy="0 0 0"/>
      <geometry><box size="0.08 0.09 0.42"/></geometry>
      <material name="hiwin_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.17" rpy="0 0 0"/>
      <geometry><box size="0.08 0.09 0.42"/></geometry>
    </collision>
  </link>

  <link name="link_3">
    <!-- Estimate. -->
    <inertial>
      <origin xyz="0 0.03 0.03" rpy="0 0 0"/>
      <mass value="3.5"/>
      <inertia ixx="0.010" ixy="0" ixz="0" iyy="0.008" iyz="0" izz="0.010"/>
    </inertial>
    <visual>
      <origin xyz="0 0.02 0.02" rpy="0 0 0"/>
      <geometry><box size="0.10 0.12 0.10"/></geometry>
      <material name="hiwin_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0.02 0.02" rpy="0 0 0"/>
      <geometry><box size="0.10 0.12 0.10"/></geometry>
    </collision>
  </link>

  <link name="link_4">
    <!-- Estimate. The forearm runs along link_4 +y. -->
    <inertial>
      <origin xyz="0 0.18 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.016" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.016"/>
    </inertial>
    <visual>
      <origin xyz="0 0.15 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.28"/></geometry>
      <material name="hiwin_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0.15 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.28"/></geometry>
    </collision>
  </link>

  <link name="link_5">
    <!-- Estimate. The wrist pitch housing, its axis along link_5 x. -->
    <inertial>
      <origin xyz="0 0.03 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.00075" ixy="0" ixz="0" iyy="0.00064" iyz="0" izz="0.00075"/>
    </inertial>
    <visual>
      <origin xyz="0 0.02 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.08"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0.02 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.08"/></geometry>
    </collision>
  </link>

  <link name="link_6">
    <!-- Estimate. The flange disc; its normal is link_6 +y and its face is the link_6 origin. -->
    <inertial>
      <origin xyz="0 -0.008 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="5e-5" ixy="0" ixz="0" iyy="9e-5" iyz="0" izz="5e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.008 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0315" length="0.016"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 -0.008 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0315" length="0.016"/></geometry>
    </collision>
  </link>

  <!-- ============================ robot joints =========================== -->

  <joint name="joint_1" type="revolute">
    <origin xyz="0 0 0.375" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="link_1"/>
    <axis xyz="0 0 1"/>
    <!-- Peak 300 N m; rated continuous 102 N m. -->
    <limit lower="-2.8798" upper="2.8798" velocity="6.2832" effort="300"/>
    <dynamics damping="0" friction="0"/>
    <holder:armature value="0.45"/>
  </joint>

  <joint name="joint_2" type="revolute">
    <origin xyz="0 0.030 0" rpy="0 0 0"/>
    <parent link="link_1"/>
    <child link="link_2"/>
    <axis xyz="1 0 0"/>
    <!-- Peak 380 N m; rated continuous 127 N m. -->
    <limit lower="-2.1817" upper="1.4835" velocity="5.0265" effort="380"/>
    <dynamics damping="0" friction="0"/>
    <holder:armature value="0.45"/>
  </joint>

  <joint name="joint_3" type="revolute">
    <origin xyz="0 0 0.340" rpy="0 0 0"/>
    <parent link="link_2"/>
    <child link="link_3"/>
    <axis xyz="1 0 0"/>
    <!-- Peak 150 N m; rated continuous 51 N m. -->
    <limit lower="-0.9599" upper="3.2289" velocity="7.3304" effort="150"/>
    <dynamics damping="0" friction="0"/>
    <holder:armature value="0.09"/>
  </joint>

  <joint name="joint_4" type="revolute">
    <origin xyz="0 0 0.040" rpy="0 0 0"/>
    <parent link="link_3"/>
    <child link="link_4"/>
    <axis xyz="0 1 0"/>
    <!-- Peak 100 N m; rated continuous 34 N m. -->
    <limit lower="-3.3161" upper="3.3161" velocity="7.7493" effort="100"/>
    <dynamics damping="0" friction="0"/>
    <holder:armature value="0.06"/>
  </joint>

  <joint name="joint_5" type="revolute">
    <origin xyz="0 0.338 0" rpy="0 0 0"/>
    <parent link="link_4"/>
    <child link="link_5"/>
    <axis xyz="1 0 0"/>
    <!-- Peak 38 N m; rated continuous 13 N m. -->
    <limit lower="-2.0071" upper="2.0071" velocity="7.8540" effort="38"/>
    <dynamics damping="0" friction="0"/>
    <holder:armature value="0.016"/>
  </joint>

  <joint name="joint_6" type="revolute">
    <origin xyz="0 0.0865 0" rpy="0 0 0"/>
    <parent link="link_5"/>
    <child link="link_6"/>
    <axis xyz="0 1 0"/>
    <!-- Peak 24 N m; rated continuous 8 N m. -->
    <limit lower="-6.2832" upper="6.2832" velocity="12.566" effort="24"/>
    <dynamics damping="0" friction="0"/>
    <holder:armature value="0.006"/>
  </joint>

  <!-- ================================ tool ================================ -->
  <!--
    Tool geometry (all estimates):
    - flange: the flange face, identical to the link_6 frame (normal = +y).
    - ft_sensor: ATI Mini45-class load cell, 45 mm dia x 15.7 mm, 0.092 kg. Its frame is the
      measuring frame at the tool-side face, z along the flange normal (= link_6 +y), x = link_6 x.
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
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="link_6"/>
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
    <origin xyz="0 0.0157 0" rpy="-1.5707963267948966 0 0"/>
    <parent link="link_6"/>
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
