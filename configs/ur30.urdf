<?xml version="1.0"?>
<!--
  UR30 for ursafe, written from Universal Robots' published description
  (ROS 2 description package, release 2.4.5), as configs/ur10e.urdf was:
  joint origins from default_kinematics.yaml (values written exactly: pi/2 as
  1.5707963267948966, the ~1e-11 calibration offsets as 0), masses, centres of mass,
  inertia tensors and their rotated inertial frames from physical_parameters.yaml
  (UR's caveats: the base mass "might be incorrect"; some tensors are cylinder
  approximations), limits from joint_limits.yaml (effort N*m, velocity rad/s,
  position rad). The base inertia (a cylinder of the listed radius and length)
  does not move and has no effect on the joint torques.
-->
<robot name="ur30">
  <link name="base_link"/>
  <link name="base_link_inertia">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.0061063333333333325" ixy="0.0" ixz="0.0" iyy="0.0061063333333333325" iyz="0.0" izz="0.01125"/>
    </inertial>
  </link>
  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/>
    <child link="base_link_inertia"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>

  <link name="shoulder_link">
    <inertial>
      <origin xyz="-0.0001 -0.0069 -0.06" rpy="1.5707963267948966 0 0"/>
      <mass value="16.343"/>
      <inertia ixx="0.03351" ixy="2e-05" ixz="-1e-05" iyy="0.03374" iyz="0.00374" izz="0.021"/>
    </inertial>
  </link>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="-0.2476 0 0.2103" rpy="0 0 0"/>
      <mass value="28.542"/>
      <inertia ixx="0.02796" ixy="-0.0001" ixz="-0.0072" iyy="0.47558" iyz="3e-05" izz="0.47635"/>
    </inertial>
  </link>
  <link name="forearm_link">
    <inertial>
      <origin xyz="-0.278 0 0.0629" rpy="0 0 0"/>
      <mass value="7.156"/>
      <inertia ixx="0.01091" ixy="6e-05" ixz="0.01012" iyy="0.1206" iyz="1e-05" izz="0.11714"/>
    </inertial>
  </link>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 -0.0353 -0.0048" rpy="1.5707963267948966 0 0"/>
      <mass value="3.054"/>
      <inertia ixx="0.00609" ixy="-1e-05" ixz="0" iyy="0.00245" iyz="0.00083" izz="0.00579"/>
    </inertial>
  </link>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0.0341 -0.0046" rpy="-1.5707963267948966 0 0"/>
      <mass value="3.126"/>
      <inertia ixx="0.00389" ixy="1e-05" ixz="0" iyy="0.00219" iyz="-0.00045" izz="0.00363"/>
    </inertial>
  </link>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0 -0.0293" rpy="0 0 0"/>
      <mass value="0.926"/>
      <inertia ixx="0.00117" ixy="0" ixz="0" iyy="0.00118" iyz="0" izz="0.00084"/>
    </inertial>
  </link>
  <link name="flange"/>
  <link name="tool0"/>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link_inertia"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.2363" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="738.0" velocity="2.0943951023931953"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="738.0" velocity="2.0943951023931953"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.637 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="433.0" velocity="2.6179938779914944"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.5037 0 0.201" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="107.0" velocity="3.6651914291880923"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.1593 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="107.0" velocity="3.6651914291880923"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.1543 0" rpy="1.5707963267948966 3.141592653589793 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="107.0" velocity="3.6651914291880923"/>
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
