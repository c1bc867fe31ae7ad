<?xml version="1.0"?>
<!-- A spatial 3-joint arm with joint damping, for the native engine's tests:
     joint1 turns about +z (yaw), joint2 and joint3 about -y (pitch); links
     are rods with unequal masses, lengths and inertias; every joint has
     viscous damping (N·m·s/rad).  Gravity along -z. -->
<robot name="damped_3joint">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.15"/>
      <mass value="1.2"/>
      <inertia ixx="0.011" ixy="0" ixz="0" iyy="0.011" iyz="0" izz="0.004"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.3 0 0.01"/>
      <mass value="0.8"/>
      <inertia ixx="0.002" ixy="0.0003" ixz="0" iyy="0.025" iyz="0" izz="0.024"/>
    </inertial>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="0.2 0.02 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0.0002" iyy="0.008" iyz="0" izz="0.0075"/>
    </inertial>
  </link>
  <joint name="joint1" type="continuous">
    <parent link="base"/>
    <child link="link1"/>
    <axis xyz="0 0 1"/>
    <dynamics damping="0.3"/>
  </joint>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.3"/>
    <axis xyz="0 -1 0"/>
    <dynamics damping="0.2"/>
  </joint>
  <joint name="joint3" type="continuous">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.6 0 0"/>
    <axis xyz="0 -1 0"/>
    <dynamics damping="0.1"/>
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
  <transmission type="SimpleTransmission" name="joint3_trans">
    <actuator name="joint3_motor"/>
    <joint name="joint3"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
