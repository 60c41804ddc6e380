<?xml version="1.0" ?>
<!-- Universal Robots UR3e, from RobotLocomotion/models ur_description/urdf/ur3e_cylinders_collision.urdf
     (commit 3fce97484bdb01cabf4b91e11ff0a4585ee2dcfb); visual elements (meshes, materials) removed,
     everything else (kinematics, inertias, limits, collision geometry, transmissions, the extra frames
     ur_base, ur_ee_link and ur_tool0) as in the source. See README.md. -->
<robot name="ur3e" xmlns:drake="http://drake.mit.edu">
  <!--
  Per https://github.com/ros-industrial/universal_robot/blob/melodic-devel/ur_description/package.xml
  the ur_description package from which these files are derived is BSD licensed.
-->
  <!--
  Author: Felix Messmer

  Per https://github.com/ros-industrial/universal_robot/blob/melodic-devel/ur_description/package.xml
  the ur_description package from which these files are derived is BSD licensed.
-->
  <!--
  TODO(calderpg-tri, sammy-tri, ggould-tri) The acceleration limits in this
  file are wrong. Try to find the right value.
-->
  <!-- measured from model -->
  <link name="ur_base_link">
    <!-- Base joint -->
    <collision>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.012"/>
      <geometry>
        <sphere radius="0.07"/>
      </geometry>
    </collision>
    <!-- Cable connector -->
    <collision>
      <origin rpy="0 0 0" xyz="0.0 -0.08 0.02"/>
      <geometry>
        <sphere radius="0.03"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="2.0"/>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0"/>
      <inertia ixx="0.0030531654454" ixy="0.0" ixz="0.0" iyy="0.0030531654454" iyz="0.0" izz="0.005625"/>
    </inertial>
  </link>
  <joint name="ur_shoulder_pan_joint" type="revolute">
    <parent link="ur_base_link"/>
    <child link="ur_shoulder_link"/>
    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.152"/>
    <axis xyz="0 0 1"/>
    <limit drake:acceleration="2.5" effort="330.0" lower="-3.141592653589793" upper="3.141592653589793" velocity="3.14"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="ur_shoulder_link">
    <collision>
      <origin rpy="0 0 0" xyz="0.0 0.0 -0.02"/>
      <geometry>
        <cylinder length="0.16" radius="0.05"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="2.0"/>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0"/>
      <inertia ixx="0.008093163429399999" ixy="0.0" ixz="0.0" iyy="0.008093163429399999" iyz="0.0" izz="0.005625"/>
    </inertial>
  </link>
  <joint name="ur_shoulder_lift_joint" type="revolute">
    <parent link="ur_shoulder_link"/>
    <child link="ur_upper_arm_link"/>
    <origin rpy="0.0 1.5707963267948966 0.0" xyz="0.0 0.12 0.0"/>
    <axis xyz="0 1 0"/>
    <limit drake:acceleration="2.5" effort="330.0" lower="-3.141592653589793" upper="3.141592653589793" velocity="3.14"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="ur_upper_arm_link">
    <collision>
      <origin rpy="1.5707963267948966 0 0" xyz="0.0 -0.02 0.0"/>
      <geometry>
        <cylinder length="0.16" radius="0.05"/>
      </geometry>
    </collision>
    <collision>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.045"/>
      <geometry>
        <cylinder length="0.051" radius="0.05"/>
      </geometry>
    </collision>
    <collision>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.127"/>
      <geometry>
        <cylinder length="0.21" radius="0.04"/>
      </geometry>
    </collision>
    <collision>
      <origin rpy="1.5707963267948966 0 0" xyz="0.0 0.005 0.243"/>
      <geometry>
        <cylinder length="0.11" radius="0.041"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="3.42"/>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.122"/>
      <inertia ixx="0.021777126289145996" ixy="0.0" ixz="0.0" iyy="0.021777126289145996" iyz="0.0" izz="0.00961875"/>
    </inertial>
  </link>
  <joint name="ur_elbow_joint" type="revolute">
    <parent link="ur_upper_arm_link"/>
    <child link="ur_forearm_link"/>
    <origin rpy="0.0 0.0 0.0" xyz="0.0 -0.093 0.244"/>
    <axis xyz="0 1 0"/>
    <limit drake:acceleration="2.5" effort="150.0" lower="-3.141592653589793" upper="3.141592653589793" velocity="3.14"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="ur_forearm_link">
    <collision>
      <origin rpy="1.5707963267948966 0 0" xyz="0.0 0.02 0.005"/>
      <geometry>
        <sphere radius="0.05"/>
      </geometry>
    </collision>
    <collision>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.1115"/>
      <geometry>
        <cylinder length="0.185" radius="0.034"/>
      </geometry>
    </collision>
    <collision>
      <origin rpy="1.5707963267948966 0 0" xyz="0.0 0.022 0.213"/>
      <geometry>
        <cylinder length="0.14" radius="0.034"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="1.26"/>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.1065"/>
      <inertia ixx="0.006535617385751999" ixy="0.0" ixz="0.0" iyy="0.006535617385751999" iyz="0.0" izz="0.00354375"/>
    </inertial>
  </link>
  <joint name="ur_wrist_1_joint" type="revolute">
    <parent link="ur_forearm_link"/>
    <child link="ur_wrist_1_link"/>
    <origin rpy="0.0 1.5707963267948966 0.0" xyz="0.0 0.0 0.213"/>
    <axis xyz="0 1 0"/>
    <limit drake:acceleration="2.5" effort="54.0" lower="-3.141592653589793" upper="3.141592653589793" velocity="6.28"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="ur_wrist_1_link">
    <collision>
      <origin rpy="0 0 0" xyz="0.0 0.105 0.012"/>
      <geometry>
        <cylinder length="0.12" radius="0.034"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="0.8"/>
      <origin rpy="0 0 0" xyz="0.0 0.104 0.0"/>
      <inertia ixx="0.002084999166" ixy="0.0" ixz="0.0" iyy="0.002084999166" iyz="0.0" izz="0.00225"/>
    </inertial>
  </link>
  <joint name="ur_wrist_2_joint" type="revolute">
    <parent link="ur_wrist_1_link"/>
    <child link="ur_wrist_2_link"/>
    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.104 0.0"/>
    <axis xyz="0 0 1"/>
    <limit drake:acceleration="2.5" effort="54.0" lower="-3.141592653589793" upper="3.141592653589793" velocity="6.28"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="ur_wrist_2_link">
    <collision>
      <origin rpy="1.5707963267948966 0 0" xyz="0.0 -0.001 0.086"/>
      <geometry>
        <cylinder length="0.092" radius="0.034"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="0.8"/>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.085"/>
      <inertia ixx="0.002084999166" ixy="0.0" ixz="0.0" iyy="0.002084999166" iyz="0.0" izz="0.00225"/>
    </inertial>
  </link>
  <joint name="ur_wrist_3_joint" type="revolute">
    <parent link="ur_wrist_2_link"/>
    <child link="ur_wrist_3_link"/>
    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.085"/>
    <axis xyz="0 1 0"/>
    <limit drake:acceleration="2.5" effort="54.0" lower="-3.141592653589793" upper="3.141592653589793" velocity="6.28"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="ur_wrist_3_link">
    <collision>
      <origin rpy="1.5707963267948966 0 0" xyz="0.0 0.07 0.0"/>
      <geometry>
        <cylinder length="0.05" radius="0.034"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="0.35"/>
      <origin rpy="1.5707963267948966 0 0" xyz="0.0 0.071 0.0"/>
      <inertia ixx="0.00014104994358" ixy="0.0" ixz="0.0" iyy="0.00014104994358" iyz="0.0" izz="0.0001792"/>
    </inertial>
  </link>
  <joint name="ur_ee_fixed_joint" type="fixed">
    <parent link="ur_wrist_3_link"/>
    <child link="ur_ee_link"/>
    <origin rpy="0.0 0.0 1.5707963267948966" xyz="0.0 0.092 0.0"/>
  </joint>
  <link name="ur_ee_link"/>
  <transmission name="ur_shoulder_pan_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="ur_shoulder_pan_joint">
      <hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface>
    </joint>
    <actuator name="ur_shoulder_pan_motor">
      <mechanicalReduction>1</mechanicalReduction>
    </actuator>
  </transmission>
  <transmission name="ur_shoulder_lift_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="ur_shoulder_lift_joint">
      <hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface>
    </joint>
    <actuator name="ur_shoulder_lift_motor">
      <mechanicalReduction>1</mechanicalReduction>
    </actuator>
  </transmission>
  <transmission name="ur_elbow_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="ur_elbow_joint">
      <hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface>
    </joint>
    <actuator name="ur_elbow_motor">
      <mechanicalReduction>1</mechanicalReduction>
    </actuator>
  </transmission>
  <transmission name="ur_wrist_1_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="ur_wrist_1_joint">
      <hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface>
    </joint>
    <actuator name="ur_wrist_1_motor">
      <mechanicalReduction>1</mechanicalReduction>
    </actuator>
  </transmission>
  <transmission name="ur_wrist_2_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="ur_wrist_2_joint">
      <hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface>
    </joint>
    <actuator name="ur_wrist_2_motor">
      <mechanicalReduction>1</mechanicalReduction>
    </actuator>
  </transmission>
  <transmission name="ur_wrist_3_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="ur_wrist_3_joint">
      <hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface>
    </joint>
    <actuator name="ur_wrist_3_motor">
      <mechanicalReduction>1</mechanicalReduction>
    </actuator>
  </transmission>
  <!-- ROS base_link to UR 'Base' Coordinates transform -->
  <link name="ur_base"/>
  <joint name="ur_base_link-base_fixed_joint" type="fixed">
    <!-- NOTE: this rotation is only needed as long as base_link itself is
                 not corrected wrt the real robot (ie: rotated over 180
                 degrees)
      -->
    <origin rpy="0 0 -3.141592653589793" xyz="0 0 0"/>
    <parent link="ur_base_link"/>
    <child link="ur_base"/>
  </joint>
  <!-- Frame coincident with all-zeros TCP on UR controller -->
  <link name="ur_tool0"/>
  <joint name="ur_wrist_3_link-tool0_fixed_joint" type="fixed">
    <origin rpy="-1.5707963267948966 0 0" xyz="0 0.092 0"/>
    <parent link="ur_wrist_3_link"/>
    <child link="ur_tool0"/>
  </joint>
</robot>
