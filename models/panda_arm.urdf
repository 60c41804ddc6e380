<?xml version="1.0"?>
<!--
  Franka Emika Panda, 7 joints, with its published kinematic and inertial
  parameters (joint origins, link masses, centres of mass and inertias about
  them, joint position/velocity/effort limits, as franka_description and
  Drake's panda_arm model carry them) and frames named as franka_description
  names them (panda_link0 ... panda_link8).  Geometry: primitive cylinders
  (no meshes, nothing downloaded); the links carry no collision geometry, only
  the tool does (added by the contact scenarios).  panda_link8 is the flange
  (0.107 m beyond joint 7); panda_tool, 0.10 m further along its z axis, is
  the centre of the spherical tool: the end-effector frame of the tasks.
-->
<robot name="panda">
  <joint name="panda_base_weld" type="fixed">
    <parent link="world"/>
    <child link="panda_link0"/>
  </joint>
  <link name="panda_link0">
    <inertial>
      <origin xyz="-0.025566 -2.88e-05 0.057332" rpy="0 0 0"/>
      <mass value="2.92"/>
      <inertia ixx="0.00782229414331" ixy="-1.56191622996e-05" ixz="-0.00126005738123" iyy="0.0109027971813" iyz="1.08233858202e-05" izz="0.0102355503949"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.14"/></geometry>
      <material name="panda_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
  </link>
  <link name="panda_link1">
    <inertial>
      <origin xyz="0.0 -0.0324958 -0.0675818" rpy="0 0 0"/>
      <mass value="2.74"/>
      <inertia ixx="0.0180416958283" ixy="0.0" ixz="0.0" iyy="0.0159136071891" iyz="0.0046758424612" izz="0.00620690827127"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.19" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.26"/></geometry>
      <material name="panda_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
  </link>
  <link name="panda_link2">
    <inertial>
      <origin xyz="0.0 -0.06861 0.0322285" rpy="0 0 0"/>
      <mass value="2.74"/>
      <inertia ixx="0.0182856182281" ixy="0.0" ixz="0.0" iyy="0.00621358421175" iyz="-0.00472844221905" izz="0.0161514346309"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.12"/></geometry>
      <material name="panda_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
  </link>
  <link name="panda_link3">
    <inertial>
      <origin xyz="0.0469893 0.0316374 -0.031704" rpy="0 0 0"/>
      <mass value="2.38"/>
      <inertia ixx="0.00771376630908" ixy="-0.00248490625138" ixz="-0.00332147581033" iyy="0.00989108008727" iyz="-0.00217796151484" izz="0.00811723558464"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.145" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.15"/></geometry>
      <material name="panda_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
  </link>
  <link name="panda_link4">
    <inertial>
      <origin xyz="-0.0360446 0.0336853 0.031882" rpy="0 0 0"/>
      <mass value="2.38"/>
      <inertia ixx="0.00799663881132" ixy="0.00347095570217" ixz="-0.00241222942995" iyy="0.00825390705278" iyz="0.00235774044121" izz="0.0102515004345"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.12"/></geometry>
      <material name="panda_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
  </link>
  <link name="panda_link5">
    <inertial>
      <origin xyz="0.0 0.0610427 -0.104176" rpy="0 0 0"/>
      <mass value="2.74"/>
      <inertia ixx="0.030371374513" ixy="6.50283587108e-07" ixz="-1.05129179916e-05" iyy="0.0288752887402" iyz="-0.00775653445787" izz="0.00444134056164"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.22" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="panda_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
  </link>
  <link name="panda_link6">
    <inertial>
      <origin xyz="0.0510509 0.009108 0.0106343" rpy="0 0 0"/>
      <mass value="1.55"/>
      <inertia ixx="0.00303336450376" ixy="-0.000437276865508" ixz="0.000629257294877" iyy="0.00404479911567" iyz="0.000130472021025" izz="0.00558234286039"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.08"/></geometry>
      <material name="panda_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
  </link>
  <link name="panda_link7">
    <inertial>
      <origin xyz="0.0109695 0.0107965 0.0650411" rpy="0 0 0"/>
      <mass value="0.54"/>
      <inertia ixx="0.000888868887021" ixy="-0.00012239074652" ixz="3.98699829666e-05" iyy="0.000888001373233" iyz="-9.33825115206e-05" izz="0.0007176834609"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.12"/></geometry>
      <material name="panda_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
  </link>
  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>
  <link name="panda_link8"/>
  <joint name="panda_joint8" type="fixed">
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
  <link name="panda_tool">
    <visual>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.01" length="0.10"/></geometry>
      <material name="panda_grey"><color rgba="0.3 0.3 0.3 1"/></material>
    </visual>
  </link>
  <joint name="panda_tool_weld" type="fixed">
    <parent link="panda_link8"/>
    <child link="panda_tool"/>
    <origin xyz="0 0 0.10" rpy="0 0 0"/>
  </joint>
  <transmission name="panda_transmission1" type="SimpleTransmission">
    <actuator name="panda_motor1"/>
    <joint name="panda_joint1"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission name="panda_transmission2" type="SimpleTransmission">
    <actuator name="panda_motor2"/>
    <joint name="panda_joint2"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission name="panda_transmission3" type="SimpleTransmission">
    <actuator name="panda_motor3"/>
    <joint name="panda_joint3"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission name="panda_transmission4" type="SimpleTransmission">
    <actuator name="panda_motor4"/>
    <joint name="panda_joint4"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission name="panda_transmission5" type="SimpleTransmission">
    <actuator name="panda_motor5"/>
    <joint name="panda_joint5"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission name="panda_transmission6" type="SimpleTransmission">
    <actuator name="panda_motor6"/>
    <joint name="panda_joint6"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission name="panda_transmission7" type="SimpleTransmission">
    <actuator name="panda_motor7"/>
    <joint name="panda_joint7"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
