<?xml version="1.0"?>
<!-- The default arm of docs/specification.md: a planar 2-link arm in the vertical x-z
     plane, revolute joints about -y (positive angle turns +x towards +z),
     uniform rods m = 1 kg, l = 1 m, centre of mass at half length, inertia
     m l^2 / 12 about it; q = 0 points the arm along +x. -->
<robot name="planar_2link">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.0833333333333333333" iyz="0" izz="0.0833333333333333333"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="1.0"/></geometry>
    </visual>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.0833333333333333333" iyz="0" izz="0.0833333333333333333"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="1.0"/></geometry>
    </visual>
  </link>
  <joint name="joint1" type="continuous">
    <parent link="base"/>
    <child link="link1"/>
    <axis xyz="0 -1 0"/>
  </joint>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1 0 0"/>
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
