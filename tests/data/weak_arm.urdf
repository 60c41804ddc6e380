<?xml version="1.0"?>
<!--
  Written for the tests (tests/test_run_problems.py), no source: a yaw-pitch-
  pitch arm (tests/test_real_arms.py's arm_text) whose joints are limited to
  3 N·m and 0.05 rad/s, so a 200 N press saturates them and gravity drives
  them past their velocity limits (Drake applies effort limits, not velocity
  limits).
-->
<robot name="my_arm">
  <link name="base">
    <inertial><origin xyz="0 0 0.05"/><mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="l1">
    <inertial><origin xyz="0 0 0.1"/><mass value="1.5"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="0 0 0.2"/><mass value="1.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.002"/></inertial>
  </link>
  <link name="l3">
    <inertial><origin xyz="0 0 0.15"/><mass value="0.6"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.001"/></inertial>
  </link>
  <joint name="yaw" type="revolute">
    <parent link="base"/><child link="l1"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="3.0" velocity="0.05"/>
  </joint>
  <joint name="pitch1" type="revolute">
    <parent link="l1"/><child link="l2"/><origin xyz="0 0 0.2"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="3.0" velocity="0.05"/>
  </joint>
  <joint name="pitch2" type="revolute">
    <parent link="l2"/><child link="l3"/><origin xyz="0 0 0.4"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="3.0" velocity="0.05"/>
  </joint>
  <link name="tip"/>
  <joint name="tip_weld" type="fixed"><parent link="l3"/><child link="tip"/><origin xyz="0 0 0.3"/></joint>
</robot>
