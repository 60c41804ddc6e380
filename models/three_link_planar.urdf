<?xml version="1.0"?>
<!--
  A three-link planar arm, redundant for a 2-D position task (x, y).  Link
  lengths 0.40, 0.35, 0.25 m; masses 4.0, 3.0, 1.5 kg, each a thin rod with
  its centre of mass at mid-link and I = m l^2 / 12 about it (Iyy = Izz,
  Ixx small: Drake's triangle inequality holds).  All three joints rotate
  about z, parallel to gravity, so gravity does no work.  Joint limits
  ±160°, velocity limits 3 rad/s, effort limits 150, 100, 50 N·m.
-->
<robot name="three_link_planar">
  <link name="base"/>
  <joint name="base_weld" type="fixed">
    <parent link="world"/>
    <child link="base"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.2 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.053333333333" iyz="0" izz="0.053333333333"/>
    </inertial>
    <visual>
      <origin xyz="0.2 0 0"/>
      <geometry><box size="0.40 0.05 0.05"/></geometry>
      <material name="steel"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.7925268" upper="2.7925268" velocity="3.0" effort="150"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.175 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.030625" iyz="0" izz="0.030625"/>
    </inertial>
    <visual>
      <origin xyz="0.175 0 0"/>
      <geometry><box size="0.35 0.04 0.04"/></geometry>
      <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.40 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.7925268" upper="2.7925268" velocity="3.0" effort="100"/>
  </joint>

  <link name="link3">
    <inertial>
      <origin xyz="0.125 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0078125" iyz="0" izz="0.0078125"/>
    </inertial>
    <visual>
      <origin xyz="0.125 0 0"/>
      <geometry><box size="0.25 0.03 0.03"/></geometry>
      <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
    </visual>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.35 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.7925268" upper="2.7925268" velocity="3.0" effort="50"/>
  </joint>

  <!-- The end-effector frame E at the tip of link 3. -->
  <link name="end_effector"/>
  <joint name="end_effector_weld" type="fixed">
    <parent link="link3"/>
    <child link="end_effector"/>
    <origin xyz="0.25 0 0"/>
  </joint>

  <transmission name="joint1_transmission" type="SimpleTransmission">
    <actuator name="joint1_motor"/>
    <joint name="joint1"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission name="joint2_transmission" type="SimpleTransmission">
    <actuator name="joint2_motor"/>
    <joint name="joint2"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission name="joint3_transmission" type="SimpleTransmission">
    <actuator name="joint3_motor"/>
    <joint name="joint3"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
