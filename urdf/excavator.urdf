<?xml version="1.0"?>
<!-- GENERATED from excavator.yaml by excavator_ros.model.urdf (`excavator urdf`). Do not edit: edit config/excavator.yaml. -->
<robot name="excavator">
  <material name="body_yellow"><color rgba="0.95 0.75 0.1 1.0"/></material>
  <material name="steel_grey"><color rgba="0.35 0.35 0.38 1.0"/></material>
  <link name="base_link">
    <visual>
      <origin xyz="0.0 0.0 1.6" rpy="0.0 0.0 0.0"/>
      <geometry><box size="6.4 4.8 3.2"/></geometry>
      <material name="body_yellow"/>
    </visual>
  </link>
  <link name="boom">
    <inertial>
      <origin xyz="3.6 0.0 0.35" rpy="0.0 0.0 0.0"/>
      <mass value="36420.0"/>
      <inertia ixx="18500.0" ixy="0.0" ixz="0.0" iyy="185000.0" iyz="0.0" izz="185000.0"/>
    </inertial>
    <visual>
      <origin xyz="3.841 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <geometry><box size="7.682 0.7682000000000001 0.7682000000000001"/></geometry>
      <material name="body_yellow"/>
    </visual>
  </link>
  <joint name="boom_joint" type="revolute">
    <parent link="base_link"/>
    <child link="boom"/>
    <origin xyz="1.2 0.0 3.2" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.05" upper="1.12" effort="30000000.0" velocity="1.0"/>
  </joint>
  <link name="stick">
    <inertial>
      <origin xyz="2.2 0.0 0.15" rpy="0.0 0.0 0.0"/>
      <mass value="21310.0"/>
      <inertia ixx="4810.0" ixy="0.0" ixz="0.0" iyy="48100.0" iyz="0.0" izz="48100.0"/>
    </inertial>
    <visual>
      <origin xyz="2.667 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <geometry><box size="5.334 0.5334 0.5334"/></geometry>
      <material name="body_yellow"/>
    </visual>
  </link>
  <joint name="stick_joint" type="revolute">
    <parent link="boom"/>
    <child link="stick"/>
    <origin xyz="7.682 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.8" upper="-0.62" effort="15000000.0" velocity="1.5"/>
  </joint>
  <link name="bucket">
    <inertial>
      <origin xyz="1.9 0.0 0.6" rpy="0.0 0.0 0.0"/>
      <mass value="40800.0"/>
      <inertia ixx="4567.0" ixy="0.0" ixz="0.0" iyy="45670.0" iyz="0.0" izz="45670.0"/>
    </inertial>
    <visual>
      <origin xyz="1.975 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <geometry><box size="3.95 4.8 0.395"/></geometry>
      <material name="steel_grey"/>
    </visual>
  </link>
  <joint name="bucket_joint" type="revolute">
    <parent link="stick"/>
    <child link="bucket"/>
    <origin xyz="5.334 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.15" upper="2.25" effort="10000000.0" velocity="2.0"/>
  </joint>
  <link name="bucket_tip"/>
  <joint name="bucket_tip_joint" type="fixed">
    <parent link="bucket"/>
    <child link="bucket_tip"/>
    <origin xyz="3.95 0.0 0.0" rpy="0.0 0.0 0.0"/>
  </joint>
</robot>
