<?xml version="1.0"?>
<!-- drakesync/models/iiwa14.urdf with a payload at the flange: a solid sphere of
     5 kg, radius 0.08 m, its centre 0.08 m past the flange along
     the flange's z axis, welded to the flange (drakesync/models/README.md). -->
<robot name="iiwa14_payload_5kg">
  <link name="link0">
    <inertial>
      <origin xyz="-0.1 0 0.07"/>
      <mass value="5"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.03"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.0875"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 0.07875" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.1575"/></geometry>
    </visual>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0 -0.03 0.12"/>
      <mass value="5.76"/>
      <inertia ixx="0.033" ixy="0" ixz="0" iyy="0.0333" iyz="0" izz="0.0123"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.08125"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 0.10125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.2025"/></geometry>
    </visual>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.0003 0.059 0.042"/>
      <mass value="6.35"/>
      <inertia ixx="0.0305" ixy="0" ixz="0" iyy="0.0304" iyz="0" izz="0.011"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.075"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0.10225 0" rpy="-1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2045"/></geometry>
    </visual>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="0 0.03 0.13"/>
      <mass value="3.5"/>
      <inertia ixx="0.025" ixy="0" ixz="0" iyy="0.0238" iyz="0" izz="0.0076"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.075"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 0.10775" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2155"/></geometry>
    </visual>
  </link>
  <link name="link4">
    <inertial>
      <origin xyz="0 0.067 0.034"/>
      <mass value="3.5"/>
      <inertia ixx="0.017" ixy="0" ixz="0" iyy="0.0164" iyz="0" izz="0.006"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.06875"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0.09225 0" rpy="-1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.055" length="0.1845"/></geometry>
    </visual>
  </link>
  <link name="link5">
    <inertial>
      <origin xyz="0.0001 0.021 0.076"/>
      <mass value="3.5"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.0087" iyz="0" izz="0.00449"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.0625"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 0.10775" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.2155"/></geometry>
    </visual>
  </link>
  <link name="link6">
    <inertial>
      <origin xyz="0 0.0006 0.0004"/>
      <mass value="1.8"/>
      <inertia ixx="0.0049" ixy="0" ixz="0" iyy="0.0047" iyz="0" izz="0.0036"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.05625"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0.0405 0" rpy="-1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.081"/></geometry>
    </visual>
  </link>
  <link name="link7">
    <inertial>
      <origin xyz="0 0 0.02"/>
      <mass value="1.2"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.05"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.045"/></geometry>
    </visual>
  </link>
  <link name="flange">
  </link>
  <link name="payload">
    <inertial>
      <origin xyz="0 0 0.08"/>
      <mass value="5"/>
      <inertia ixx="0.0128" ixy="0" ixz="0" iyy="0.0128" iyz="0" izz="0.0128"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.08"/>
      <geometry><sphere radius="0.08"/></geometry>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="link0"/>
    <child link="link1"/>
    <origin xyz="0 0 0.1575" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967059728" upper="2.967059728" effort="320" velocity="1.483529864"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.2025" rpy="1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.094395102" upper="2.094395102" effort="320" velocity="1.483529864"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0.2045 0" rpy="1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967059728" upper="2.967059728" effort="176" velocity="1.745329252"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0 0 0.2155" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.094395102" upper="2.094395102" effort="176" velocity="1.308996939"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0.1845 0" rpy="-1.5707963267948966 3.141592653589793 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967059728" upper="2.967059728" effort="110" velocity="2.268928028"/>
  </joint>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0.2155" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.094395102" upper="2.094395102" effort="40" velocity="2.35619449"/>
  </joint>
  <joint name="joint7" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0 0.081 0" rpy="-1.5707963267948966 3.141592653589793 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.054326191" upper="3.054326191" effort="40" velocity="2.35619449"/>
  </joint>
  <joint name="flange_weld" type="fixed">
    <parent link="link7"/>
    <child link="flange"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
  </joint>
  <joint name="payload_weld" type="fixed">
    <parent link="flange"/>
    <child link="payload"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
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
  <transmission type="SimpleTransmission" name="joint4_trans">
    <actuator name="joint4_motor"/>
    <joint name="joint4"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission type="SimpleTransmission" name="joint5_trans">
    <actuator name="joint5_motor"/>
    <joint name="joint5"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission type="SimpleTransmission" name="joint6_trans">
    <actuator name="joint6_motor"/>
    <joint name="joint6"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission type="SimpleTransmission" name="joint7_trans">
    <actuator name="joint7_motor"/>
    <joint name="joint7"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
