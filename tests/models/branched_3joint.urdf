<?xml version="1.0"?>
<!-- A 3-joint tree for the recursive dynamics' tests: link1 carries two
     branches (joint2 -> link2, joint3 -> link3), so a joint's parent is not
     always the joint before it. -->
<robot name="branched_3joint">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.2"/>
      <mass value="1.5"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.005"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.2 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.011" iyz="0" izz="0.011"/>
    </inertial>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="-0.15 0.02 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.001" ixy="0.0002" ixz="0" iyy="0.006" iyz="0" izz="0.006"/>
    </inertial>
  </link>
  <joint name="joint1" type="continuous">
    <parent link="base"/><child link="link1"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="joint2" type="continuous">
    <parent link="link1"/><child link="link2"/><origin xyz="0.05 0 0.4"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="joint3" type="continuous">
    <parent link="link1"/><child link="link3"/><origin xyz="-0.05 0 0.3" rpy="0.2 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <transmission type="SimpleTransmission" name="joint1_trans">
    <actuator name="joint1_motor"/><joint name="joint1"/><mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission type="SimpleTransmission" name="joint2_trans">
    <actuator name="joint2_motor"/><joint name="joint2"/><mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission type="SimpleTransmission" name="joint3_trans">
    <actuator name="joint3_motor"/><joint name="joint3"/><mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
