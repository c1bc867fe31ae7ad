<?xml version="1.0"?>
<!-- A spatial 3-joint arm for the recursive dynamics' tests: a massive link
     welded between joint2 and joint3 (a fixed joint in the middle of the
     chain, joint frames turned off the axes), joint axes that are not
     frame axes, damping and geared actuators with rotor inertia (reflected inertia ρ = I_r k²). -->
<robot name="welded_geared_3joint" xmlns:drake="http://drake.mit.edu">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.02 -0.01 0.12" rpy="0.1 0.2 0.3"/>
      <mass value="1.7"/>
      <inertia ixx="0.02" ixy="0.001" ixz="-0.002" iyy="0.018" iyz="0.0005" izz="0.006"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.25 0.01 -0.02"/>
      <mass value="1.1"/>
      <inertia ixx="0.003" ixy="0.0004" ixz="0" iyy="0.03" iyz="0.0002" izz="0.029"/>
    </inertial>
  </link>
  <link name="elbow_block">
    <inertial>
      <origin xyz="0.03 0.02 0.01"/>
      <mass value="0.9"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.0015" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="0.15 0.03 0.01"/>
      <mass value="0.6"/>
      <inertia ixx="0.001" ixy="0" ixz="0.0002" iyy="0.007" iyz="0" izz="0.0068"/>
    </inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0.05 0.02 0.1" rpy="0.05 -0.1 0.2"/>
    <axis xyz="0.1 0.2 0.97"/>
    <limit lower="-3" upper="3" effort="80"/>
    <dynamics damping="0.4"/>
  </joint>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0.03 0.28" rpy="1.2 0.3 -0.4"/>
    <axis xyz="0 -1 0"/>
    <dynamics damping="0.25"/>
  </joint>
  <joint name="block_weld" type="fixed">
    <parent link="link2"/>
    <child link="elbow_block"/>
    <origin xyz="0.5 0 0.02" rpy="0.3 -0.2 0.7"/>
  </joint>
  <joint name="joint3" type="continuous">
    <parent link="elbow_block"/>
    <child link="link3"/>
    <origin xyz="0.06 0.01 0" rpy="-0.5 0.1 0.2"/>
    <axis xyz="0.6 0 0.8"/>
  </joint>
  <transmission type="SimpleTransmission" name="joint1_trans">
    <actuator name="joint1_motor">
      <drake:rotor_inertia value="0.0002"/>
      <drake:gear_ratio value="40"/>
    </actuator>
    <joint name="joint1"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission type="SimpleTransmission" name="joint2_trans">
    <actuator name="joint2_motor">
      <drake:rotor_inertia value="0.0001"/>
      <drake:gear_ratio value="30"/>
    </actuator>
    <joint name="joint2"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission type="SimpleTransmission" name="joint3_trans">
    <actuator name="joint3_motor"/>
    <joint name="joint3"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
