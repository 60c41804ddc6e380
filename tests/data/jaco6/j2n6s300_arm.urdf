<?xml version="1.0"?>
<!-- Kinova JACO2 6-DOF (j2n6s300) arm: RobotLocomotion/models jaco_description/urdf/j2n6s300.urdf (commit 8507d7e0c430c285a56ac1e2059003d2f690221c),
     visuals, fingers and transmissions stripped. -->
<robot name="j2n6s300">
  <link name="base"/>
  <link name="j2n6s300_link_base">
    <collision><origin rpy="0 0 0" xyz="0 0 0.1"/><geometry><cylinder length="0.075" radius="0.025"/></geometry></collision>
    <inertial><mass value="0.46784"/><origin rpy="0 0 0" xyz="0 0 0.1255"/>
      <inertia ixx="0.000951270861568" ixy="0" ixz="0" iyy="0.000951270861568" iyz="0" izz="0.000374272"/></inertial>
  </link>
  <joint name="j2n6s300_joint_base" type="fixed"><parent link="base"/><child link="j2n6s300_link_base"/><origin rpy="0 0 0" xyz="0 0 0"/></joint>
  <link name="j2n6s300_link_1">
    <collision><origin rpy="0 0 0" xyz="0 0 -0.06"/><geometry><cylinder length="0.06" radius="0.025"/></geometry></collision>
    <inertial><mass value="0.7477"/><origin xyz="0 -0.002 -0.0605"/>
      <inertia ixx="0.00152031725204" ixy="0" ixz="0" iyy="0.00152031725204" iyz="0" izz="0.00059816"/></inertial>
  </link>
  <joint name="j2n6s300_joint_1" type="continuous"><parent link="j2n6s300_link_base"/><child link="j2n6s300_link_1"/>
    <axis xyz="0 0 1"/><limit effort="2000" lower="-6.28318530718" upper="6.28318530718" velocity="1"/>
    <origin rpy="0 3.14159265359 0" xyz="0 0 0.15675"/></joint>
  <link name="j2n6s300_link_2">
    <collision><origin rpy="1.57079632679 0 0" xyz="0 -0.21 0"/><geometry><cylinder length="0.3" radius="0.025"/></geometry></collision>
    <inertial><mass value="0.99"/><origin xyz="0 -0.2065 -0.01"/>
      <inertia ixx="0.010502207991" ixy="0" ixz="0" iyy="0.000792" iyz="0" izz="0.010502207991"/></inertial>
  </link>
  <joint name="j2n6s300_joint_2" type="revolute"><parent link="j2n6s300_link_1"/><child link="j2n6s300_link_2"/>
    <axis xyz="0 0 1"/><limit effort="2000" lower="-2.618" upper="2.613" velocity="1"/>
    <origin rpy="-1.57079632679 3.1415 3.14159265359" xyz="0 0.0016 -0.11875"/></joint>
  <link name="j2n6s300_link_3">
    <collision><origin rpy="1.57079632679 0 0" xyz="0 0.12 0"/><geometry><cylinder length="0.17" radius="0.025"/></geometry></collision>
    <inertial><mass value="0.6763"/><origin xyz="0 0.081 -0.0086"/>
      <inertia ixx="0.00142022431908" ixy="0" ixz="0" iyy="0.000304335" iyz="0" izz="0.00142022431908"/></inertial>
  </link>
  <joint name="j2n6s300_joint_3" type="revolute"><parent link="j2n6s300_link_2"/><child link="j2n6s300_link_3"/>
    <axis xyz="0 0 1"/><limit effort="2000" lower="-2.618" upper="2.613" velocity="1"/>
    <origin rpy="0 3.14159265359 3.1415" xyz="0 -0.410 0"/></joint>
  <link name="j2n6s300_link_4">
    <collision><origin rpy="0 0 0" xyz="0 -0.01 -0.02"/><geometry><cylinder length="0.01" radius="0.025"/></geometry></collision>
    <inertial><mass value="0.1785"/><origin xyz="0 -0.037 -0.0642"/>
      <inertia ixx="7.73496906e-05" ixy="0" ixz="0" iyy="7.73496906e-05" iyz="0" izz="0.0001428"/></inertial>
  </link>
  <joint name="j2n6s300_joint_4" type="continuous"><parent link="j2n6s300_link_3"/><child link="j2n6s300_link_4"/>
    <axis xyz="0 0 1"/><limit effort="2000" lower="-6.28318530718" upper="6.28318530718" velocity="1"/>
    <origin rpy="-1.57079632679 0 3.14159265359" xyz="0 0.2073 -0.0114"/></joint>
  <link name="j2n6s300_link_5">
    <collision><geometry><cylinder length="0.01" radius="0.025"/></geometry></collision>
    <inertial><mass value="0.1785"/><origin xyz="0 -0.037 -0.0642"/>
      <inertia ixx="7.73496906e-05" ixy="0" ixz="0" iyy="7.73496906e-05" iyz="0" izz="0.0001428"/></inertial>
  </link>
  <joint name="j2n6s300_joint_5" type="continuous"><parent link="j2n6s300_link_4"/><child link="j2n6s300_link_5"/>
    <axis xyz="0 0 1"/><limit effort="2000" lower="-6.28318530718" upper="6.28318530718" velocity="1"/>
    <origin rpy="1.0471975512 0 3.14159265359" xyz="0 -0.03703 -0.06414"/></joint>
  <link name="j2n6s300_link_6">
    <collision><geometry><cylinder length="0.01" radius="0.025"/></geometry></collision>
    <inertial><mass value="0.727"/><origin xyz="0 0 -0.06"/>
      <inertia ixx="0.0003453236187" ixy="0" ixz="0" iyy="0.0003453236187" iyz="0" izz="0.0005816"/></inertial>
  </link>
  <joint name="j2n6s300_joint_6" type="continuous"><parent link="j2n6s300_link_5"/><child link="j2n6s300_link_6"/>
    <axis xyz="0 0 1"/><limit effort="2000" lower="-6.28318530718" upper="6.28318530718" velocity="1"/>
    <origin rpy="1.0471975512 0 3.14159265359" xyz="0 -0.03703 -0.06414"/></joint>
  <link name="j2n6s300_end_effector"/>
  <joint name="j2n6s300_joint_end_effector" type="fixed"><parent link="j2n6s300_link_6"/><child link="j2n6s300_end_effector"/>
    <origin rpy="3.14159265359 0 0" xyz="0 0 -0.1600"/></joint>
</robot>
