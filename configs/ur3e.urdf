<?xml version="1.0"?>
<!--
  UR3e for ursafe, written from Universal Robots' published description
  (ROS 2 description package, release 2.4.5), as configs/ur10e.urdf was:
  joint origins from default_kinematics.yaml (values written exactly: pi/2 as
  1.5707963267948966, the ~1e-11 calibration offsets as 0), masses, centres of mass,
  inertia tensors and their rotated inertial frames from physical_parameters.yaml
  (UR's caveats: the base mass "might be incorrect"; some tensors are cylinder
  approximations), limits from joint_limits.yaml (effort N*m, velocity rad/s,
  position rad). The base inertia (a cylinder of the listed radius and length)
  does not move and has no effect on the joint torques.
-->
<robot name="ur3e">
  <link name="base_link"/>
  <link name="base_link_inertia">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0030531666666666663" ixy="0.0" ixz="0.0" iyy="0.0030531666666666663" iyz="0.0" izz="0.005625"/>
    </inertial>
  </link>
  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/>
    <child link="base_link_inertia"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>

  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="1.98"/>
      <inertia ixx="0.008093166666666665" ixy="0" ixz="0" iyy="0.008093166666666665" iyz="0" izz="0.005625"/>
    </inertial>
  </link>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="-0.11355 0 0.1157" rpy="0 1.5707963267948966 0"/>
      <mass value="3.4445"/>
      <inertia ixx="0.021728491912499998" ixy="0" ixz="0" iyy="0.021728491912499998" iyz="0" izz="0.00961875"/>
    </inertial>
  </link>
  <link name="forearm_link">
    <inertial>
      <origin xyz="-0.1632 0 0.0238" rpy="0 1.5707963267948966 0"/>
      <mass value="1.437"/>
      <inertia ixx="0.006544570199999999" ixy="0" ixz="0" iyy="0.006544570199999999" iyz="0" izz="0.00354375"/>
    </inertial>
  </link>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 -0.01 0" rpy="0 0 0"/>
      <mass value="0.871"/>
      <inertia ixx="0.0020849999999999996" ixy="0" ixz="0" iyy="0.0020849999999999996" iyz="0" izz="0.00225"/>
    </inertial>
  </link>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0.01 0" rpy="0 0 0"/>
      <mass value="0.805"/>
      <inertia ixx="0.0020849999999999996" ixy="0" ixz="0" iyy="0.0020849999999999996" iyz="0" izz="0.00225"/>
    </inertial>
  </link>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="0.261"/>
      <inertia ixx="0.00013626666666666665" ixy="0" ixz="0" iyy="0.00013626666666666665" iyz="0" izz="0.0001792"/>
    </inertial>
  </link>
  <link name="flange"/>
  <link name="tool0"/>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link_inertia"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.15185" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="54.0" velocity="3.141592653589793"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="54.0" velocity="3.141592653589793"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.24355 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="28.0" velocity="3.141592653589793"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.2132 0 0.13105" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="9.0" velocity="6.283185307179586"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.08535 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="9.0" velocity="6.283185307179586"/>
  </joint>
  <joint name="wrist_3_joint" type="continuous">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.0921 0" rpy="1.5707963267948966 3.141592653589793 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit effort="9.0" velocity="6.283185307179586"/>
  </joint>
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/>
  </joint>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
  </joint>
</robot>
