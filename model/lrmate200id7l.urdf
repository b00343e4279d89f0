<?xml version="1.0"?>
<!--
  FANUC LR Mate 200iD/7L with the workcell tool: ATI Mini45 F/T sensor, SMC LEHF20K2 parallel
  gripper and the lead-through handle.

  Published facts (FANUC data sheet): joint origins, axes, position and speed limits, 7 kg payload,
  about 27 kg robot mass. Angles below are those limits in radians.

  CHOSEN, NOT PUBLISHED: every <inertial> (masses split to total about 27 kg, centres of mass and
  inertias of plausible shells along each link), the <limit effort> values, and the tool
  dimensions beyond the Mini45 data sheet (mass 0.0917 kg, 15.7 mm thick), and every <visual>:
  primitives drawn by the browser view (workcell.view), roughly the outline of the collision
  capsules, which the C++ model and the planners read instead. The drive train lives in
  lrmate200id7l_drivetrain.yaml, the collision capsules in lrmate200id7l_collision.yaml.
  Every process (controller, emulator, planners, Python) reads these three files.
-->
<robot name="fanuc_lrmate200id7l">
  <link name="base_link">
    <visual name="base">
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <geometry><box size="0.26 0.26 0.11"/></geometry>
      <material name="fanuc_yellow"><color rgba="0.95 0.68 0.0 1"/></material>
    </visual>
    <visual name="base_plate">
      <origin xyz="0 0 0.005" rpy="0 0 0"/>
      <geometry><box size="0.3 0.3 0.01"/></geometry>
      <material name="tool_grey"><color rgba="0.32 0.33 0.36 1"/></material>
    </visual>
    <inertial>
      <origin xyz="-0.020 0 0.090" rpy="0 0 0"/>
      <mass value="11.2"/>
      <inertia ixx="0.080" ixy="0" ixz="0" iyy="0.085" iyz="0" izz="0.070"/>
    </inertial>
  </link>

  <link name="link_1">
    <visual name="turret">
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <geometry><cylinder radius="0.085" length="0.21"/></geometry>
      <material name="fanuc_yellow"><color rgba="0.95 0.68 0.0 1"/></material>
    </visual>
    <visual name="shoulder">
      <origin xyz="0.05 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.072" length="0.19"/></geometry>
      <material name="fanuc_yellow"><color rgba="0.95 0.68 0.0 1"/></material>
    </visual>
    <inertial>
      <origin xyz="0.018 0.002 -0.070" rpy="0 0 0"/>
      <mass value="4.20"/>
      <inertia ixx="0.0300" ixy="0.0004" ixz="-0.0020" iyy="0.0320" iyz="0.0001" izz="0.0220"/>
    </inertial>
  </link>
  <link name="link_2">
    <visual name="upper_arm">
      <origin xyz="0 0 0.22" rpy="0 0 0"/>
      <geometry><box size="0.1 0.12 0.4"/></geometry>
      <material name="fanuc_yellow"><color rgba="0.95 0.68 0.0 1"/></material>
    </visual>
    <visual name="elbow_joint">
      <origin xyz="0 0 0.44" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.066" length="0.17"/></geometry>
      <material name="fanuc_yellow"><color rgba="0.95 0.68 0.0 1"/></material>
    </visual>
    <inertial>
      <origin xyz="0.004 -0.012 0.205" rpy="0 0 0"/>
      <mass value="5.10"/>
      <inertia ixx="0.0950" ixy="0" ixz="0.0010" iyy="0.0920" iyz="-0.0008" izz="0.0120"/>
    </inertial>
  </link>
  <link name="link_3">
    <visual name="elbow">
      <origin xyz="0.045 0 0.025" rpy="0 0 0"/>
      <geometry><box size="0.17 0.12 0.12"/></geometry>
      <material name="fanuc_yellow"><color rgba="0.95 0.68 0.0 1"/></material>
    </visual>
    <inertial>
      <origin xyz="0.030 0.004 0.022" rpy="0 0 0"/>
      <mass value="2.90"/>
      <inertia ixx="0.0100" ixy="0.0002" ixz="0.0009" iyy="0.0160" iyz="0" izz="0.0140"/>
    </inertial>
  </link>
  <link name="link_4">
    <visual name="forearm">
      <origin xyz="0.24 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.32"/></geometry>
      <material name="fanuc_yellow"><color rgba="0.95 0.68 0.0 1"/></material>
    </visual>
    <!-- A forearm tube along x; its inertia is given in a frame turned about x to exercise rpy. -->
    <inertial>
      <origin xyz="0.250 0.001 0.002" rpy="0.3 0 0"/>
      <mass value="2.60"/>
      <inertia ixx="0.0040" ixy="0" ixz="0" iyy="0.0350" iyz="0.0002" izz="0.0345"/>
    </inertial>
  </link>
  <link name="link_5">
    <visual name="wrist">
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.047" length="0.105"/></geometry>
      <material name="fanuc_yellow"><color rgba="0.95 0.68 0.0 1"/></material>
    </visual>
    <visual name="wrist_neck">
      <origin xyz="0.045 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.034" length="0.07"/></geometry>
      <material name="fanuc_yellow"><color rgba="0.95 0.68 0.0 1"/></material>
    </visual>
    <inertial>
      <origin xyz="0.030 0 0.001" rpy="0 0 0"/>
      <mass value="0.90"/>
      <inertia ixx="0.00080" ixy="0" ixz="0" iyy="0.00100" iyz="0" izz="0.00110"/>
    </inertial>
  </link>
  <link name="link_6">
    <visual name="flange_disc">
      <origin xyz="-0.005 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.032" length="0.01"/></geometry>
      <material name="tool_grey"><color rgba="0.32 0.33 0.36 1"/></material>
    </visual>
    <inertial>
      <origin xyz="-0.007 0 0" rpy="0 0 0"/>
      <mass value="0.12"/>
      <inertia ixx="0.00006" ixy="0" ixz="0" iyy="0.00004" iyz="0" izz="0.00004"/>
    </inertial>
  </link>

  <!-- Tool: fixed links, merged into link_6 by every consumer (and by Pinocchio). -->
  <link name="flange"/>
  <link name="ft_sensor">
    <visual name="mini45">
      <origin xyz="0 0 -0.00785" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0225" length="0.0157"/></geometry>
      <material name="sensor_silver"><color rgba="0.72 0.73 0.75 1"/></material>
    </visual>
    <!-- ATI Mini45: 0.0917 kg, 45 mm diameter, 15.7 mm thick; sensing frame on its tool face. -->
    <inertial>
      <origin xyz="-0.00785 0 0" rpy="0 0 0"/>
      <mass value="0.0917"/>
      <inertia ixx="0.0000232" ixy="0" ixz="0" iyy="0.0000135" iyz="0" izz="0.0000135"/>
    </inertial>
  </link>
  <link name="gripper">
    <visual name="lehf20">
      <origin xyz="0.0475 0 0" rpy="0 0 0"/>
      <geometry><box size="0.095 0.072 0.046"/></geometry>
      <material name="tool_grey"><color rgba="0.32 0.33 0.36 1"/></material>
    </visual>
    <!-- SMC LEHF20K2 body with adapter plate. -->
    <inertial>
      <origin xyz="0.060 0 0" rpy="0 0 0"/>
      <mass value="0.45"/>
      <inertia ixx="0.00040" ixy="0" ixz="0" iyy="0.00060" iyz="0" izz="0.00060"/>
    </inertial>
  </link>
  <link name="handle">
    <visual name="bar">
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.012" length="0.1"/></geometry>
      <material name="handle_black"><color rgba="0.08 0.08 0.09 1"/></material>
    </visual>
    <!-- 3D-printed lead-through handle bar. -->
    <inertial>
      <origin xyz="0 0 0.050" rpy="0 0 0"/>
      <mass value="0.12"/>
      <inertia ixx="0.00010" ixy="0" ixz="0" iyy="0.00010" iyz="0" izz="0.00002"/>
    </inertial>
  </link>
  <link name="tool0"/>
  <link name="tcp"/>

  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.330" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" velocity="6.457718" effort="280"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.050 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.745329" upper="2.530727" velocity="5.410521" effort="280"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.440" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.22173" upper="3.717551" velocity="7.15585" effort="120"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0 0 0.035" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-3.316126" upper="3.316126" velocity="9.599311" effort="44"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0.420 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.181662" upper="2.181662" velocity="9.512044" effort="44"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0.080 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-6.283185" upper="6.283185" velocity="17.453293" effort="20"/>
  </joint>

  <!-- The mounting face of the wrist; x points out of the robot. -->
  <joint name="link_6-flange" type="fixed">
    <parent link="link_6"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- ROS-Industrial convention: z out of the flange. -->
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
  <!-- Sensing frame of the Mini45 at its tool face, z out of the flange. -->
  <joint name="flange-ft_sensor" type="fixed">
    <parent link="flange"/>
    <child link="ft_sensor"/>
    <origin xyz="0.0157 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
  <joint name="ft_sensor-gripper" type="fixed">
    <parent link="flange"/>
    <child link="gripper"/>
    <origin xyz="0.0157 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="flange-handle" type="fixed">
    <parent link="flange"/>
    <child link="handle"/>
    <origin xyz="0.030 0 0.040" rpy="0 0 0"/>
  </joint>
  <!-- Tool centre point between the gripper fingertips, z out of the flange. -->
  <joint name="flange-tcp" type="fixed">
    <parent link="flange"/>
    <child link="tcp"/>
    <origin xyz="0.1657 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
</robot>
