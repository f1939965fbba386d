<?xml version="1.0"?>
<!-- A small arm written for jaxkin's tests: rpy-rotated joint origins, a tilted and
     non-unit axis, a prismatic joint, a continuous joint, a chain of fixed joints ending
     in a fixed link ("tool"), a side branch and a gripper finger off the main path, and
     a mesh that does not exist (the loader drops mesh geometry). Not a real robot. -->
<robot name="arm6">
  <link name="base_link">
    <visual>
      <geometry><mesh filename="package://nowhere/meshes/base.stl"/></geometry>
    </visual>
    <inertial>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <link name="l1">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.002"/>
    </inertial>
  </link>
  <link name="l2">
    <collision>
      <geometry><mesh filename="meshes/l2.dae"/></geometry>
    </collision>
    <inertial>
      <mass value="1.0"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.002"/>
    </inertial>
  </link>
  <link name="l3">
    <visual>
      <geometry><box size="0.05 0.03 0.03"/></geometry>
    </visual>
    <inertial>
      <mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <link name="bracket">
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <link name="l4">
    <inertial>
      <mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <link name="l5">
    <inertial>
      <mass value="0.3"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <link name="flange"/>
  <link name="tool"/>
  <link name="side"/>
  <link name="finger">
    <inertial>
      <mass value="0.05"/>
      <inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00001"/>
    </inertial>
  </link>

  <joint name="j1" type="revolute">
    <parent link="base_link"/>
    <child link="l1"/>
    <origin xyz="0.1 -0.05 0.2" rpy="0 0 0.3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="10" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/>
    <child link="l2"/>
    <origin xyz="0.05 0 0.1" rpy="1.2 -0.4 0.2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.2" effort="10" velocity="1"/>
  </joint>
  <joint name="j3" type="prismatic">
    <parent link="l2"/>
    <child link="l3"/>
    <origin xyz="0.3 0 0.02" rpy="0 0.5 0"/>
    <axis xyz="1 0 0.3"/>
    <limit lower="-0.05" upper="0.2" effort="10" velocity="1"/>
  </joint>
  <joint name="jf" type="fixed">
    <parent link="l3"/>
    <child link="bracket"/>
    <origin xyz="0.02 0.01 0.05" rpy="0.4 0 -0.7"/>
  </joint>
  <joint name="j4" type="continuous">
    <parent link="bracket"/>
    <child link="l4"/>
    <origin xyz="0.1 0 0" rpy="-0.3 0.2 0.9"/>
    <axis xyz="0.3 -0.5 1"/>
  </joint>
  <joint name="j5" type="revolute">
    <parent link="l4"/>
    <child link="l5"/>
    <origin xyz="0 0.15 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/>
  </joint>
  <joint name="j_flange" type="fixed">
    <parent link="l5"/>
    <child link="flange"/>
    <origin xyz="0 0 0.08" rpy="0 0 -0.7853981633974483"/>
  </joint>
  <joint name="j_tool" type="fixed">
    <parent link="flange"/>
    <child link="tool"/>
    <origin xyz="0.01 0 0.1" rpy="0.1 0.2 0.3"/>
  </joint>
  <joint name="j_side" type="fixed">
    <parent link="l2"/>
    <child link="side"/>
    <origin xyz="0 0.1 0" rpy="0 0 1"/>
  </joint>
  <joint name="j_finger" type="prismatic">
    <parent link="flange"/>
    <child link="finger"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="10" velocity="1"/>
  </joint>
</robot>
