<?xml version="1.0"?>
<!-- A second planar 2-link arm (same joints as drakesync/models/planar_2link.urdf,
     other rods: 1.5 kg and 0.8 m, then 0.7 kg and 0.9 m), so that a network
     can mix two arm models with the same joint count (native engine tests). -->
<robot name="planar_2link_heavy">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.4 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.08" iyz="0" izz="0.08"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.45 0 0"/>
      <mass value="0.7"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.04725" iyz="0" izz="0.04725"/>
    </inertial>
  </link>
  <joint name="joint1" type="continuous">
    <parent link="base"/>
    <child link="link1"/>
    <axis xyz="0 -1 0"/>
  </joint>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.8 0 0"/>
    <axis xyz="0 -1 0"/>
  </joint>
  <transmission type="SimpleTransmission" name="joint1_trans">
    <actuator name="joint1_motor"/>
    <joint name="joint1"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission type="SimpleTransmission" name="joint2_trans">
    <actuator name="joint2_motor"/>
    <joint name="joint2"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
