<?xml version="1.0"?>
<!--
  The two-link planar arm of An & Hollerbach (1987), as given in Fisher &
  Mujtaba (1991), Appendix B: l1 = 0.462 m, l2 = 0.4445 m, m1 = 120.1 kg,
  m2 = 2.104 kg, I1 = 8.095 kg m^2, I2 = 0.253 kg m^2 about each link's centre
  of mass at mid-link.  Both joints rotate about z, parallel to gravity, so
  gravity does no work.  Each link is modelled as a thin rod along its x axis:
  Ixx small, Iyy = Izz = I (Drake's triangle inequality holds).
-->
<robot name="two_link_an_hollerbach">
  <link name="base"/>
  <joint name="base_weld" type="fixed">
    <parent link="world"/>
    <child link="base"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.231 0 0"/>
      <mass value="120.1"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="8.095" iyz="0" izz="8.095"/>
    </inertial>
    <visual>
      <origin xyz="0.231 0 0"/>
      <geometry><box size="0.462 0.05 0.05"/></geometry>
      <material name="steel"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
  </link>
  <joint name="joint1" type="continuous">
    <parent link="base"/>
    <child link="link1"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.22225 0 0"/>
      <mass value="2.104"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.253" iyz="0" izz="0.253"/>
    </inertial>
    <visual>
      <origin xyz="0.22225 0 0"/>
      <geometry><box size="0.4445 0.04 0.04"/></geometry>
      <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
  </link>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.462 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <!-- The end-effector frame E at the tip of link 2. -->
  <link name="end_effector"/>
  <joint name="end_effector_weld" type="fixed">
    <parent link="link2"/>
    <child link="end_effector"/>
    <origin xyz="0.4445 0 0"/>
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
</robot>
