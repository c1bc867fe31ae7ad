<?xml version="1.0"?>
<!-- A 6-joint arm from the UR5e's published standard DH parameters,
     link masses and centres of mass (Universal Robots); written by drakesync
     from those numbers (drakesync/models/README.md).  Link k's frame is DH frame
     k-1 turned by q_k about its z axis, so joint k's origin in link k-1 is
     Trans(a_{k-1}, 0, d_{k-1}) Rot_x(alpha_{k-1}) and the flange is DH frame 6.
     Universal Robots publish no inertia tensors: each link's is that of a solid
     cylinder of the link's mass about its centre of mass, radius r, length the
     link's DH offset (|a| along x for links 2 and 3, d along z for the others).
     No meshes: cylinders and spheres for the picture.  Gravity along -z. -->
<robot name="ur5e">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="0 -0.00193 0.13689"/>
      <mass value="3.761"/>
      <inertia ixx="0.01166105885" ixy="0" ixz="0" iyy="0.01166105885" iyz="0" izz="0.0067698"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.075"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 0.08125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1625"/></geometry>
    </visual>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="-0.2125 0 0.11336"/>
      <mass value="8.058"/>
      <inertia ixx="0.0145044" ixy="0" ixz="0" iyy="0.1285418875" iyz="0" izz="0.1285418875"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.075"/></geometry>
    </visual>
    <visual>
      <origin xyz="-0.2125 0 0" rpy="0 -1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.425"/></geometry>
    </visual>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="-0.2422 0 0.0265"/>
      <mass value="2.846"/>
      <inertia ixx="0.0035575" ixy="0" ixz="0" iyy="0.03825992589" iyz="0" izz="0.03825992589"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.0625"/></geometry>
    </visual>
    <visual>
      <origin xyz="-0.1961 0 0" rpy="0 -1.5707963267948966 0"/>
      <geometry><cylinder radius="0.05" length="0.3922"/></geometry>
    </visual>
  </link>
  <link name="link4">
    <inertial>
      <origin xyz="0 -0.01634 0.1315"/>
      <mass value="1.37"/>
      <inertia ixx="0.002722177442" ixy="0" ixz="0" iyy="0.002722177442" iyz="0" izz="0.001387125"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.05625"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 0.06665" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1333"/></geometry>
    </visual>
  </link>
  <link name="link5">
    <inertial>
      <origin xyz="0 0.01634 0.0979"/>
      <mass value="1.3"/>
      <inertia ixx="0.001734968083" ixy="0" ixz="0" iyy="0.001734968083" iyz="0" izz="0.00131625"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.05625"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 0.04985" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.0997"/></geometry>
    </visual>
  </link>
  <link name="link6">
    <inertial>
      <origin xyz="0 0 0.098441"/>
      <mass value="0.365"/>
      <inertia ixx="0.00048651945" ixy="0" ixz="0" iyy="0.00048651945" iyz="0" izz="0.0003695625"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.05625"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 0.0498" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.0996"/></geometry>
    </visual>
  </link>
  <link name="flange">
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307" upper="6.283185307" effort="150" velocity="3.141592654"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.1625" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307" upper="6.283185307" effort="150" velocity="3.141592654"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307" upper="6.283185307" effort="150" velocity="3.141592654"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="-0.3922 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307" upper="6.283185307" effort="28" velocity="3.141592654"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0.1333" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307" upper="6.283185307" effort="28" velocity="3.141592654"/>
  </joint>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0.0997" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307" upper="6.283185307" effort="28" velocity="3.141592654"/>
  </joint>
  <joint name="flange_weld" type="fixed">
    <parent link="link6"/>
    <child link="flange"/>
    <origin xyz="0 0 0.0996" rpy="0 0 0"/>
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
</robot>
