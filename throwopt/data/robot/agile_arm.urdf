<?xml version="1.0"?>
<!--
  The agile arm of throwopt: 4 DoF (3 shoulder, 1 elbow), T-motor AK80 servos, lacrosse head.
  The single source of link lengths, masses, joint axes and limits. See robot/urdf/README.md for
  where every number comes from (paper / assumed) and how the inertias were chosen.

  Frame: origin at the shoulder centre (1.2 m above the floor, see throwopt/config.py),
  x forward (the operator's frontal direction), y left, z up. Zero pose: arm hanging straight down.
  Joint signs: shoulder_pitch + raises the arm forward (flexion), shoulder_roll + raises it to the
  right side (abduction of a right arm), shoulder_yaw + turns the forearm outwards (external
  rotation), elbow + flexes the elbow.
-->
<robot name="agile_arm">
  <material name="carbon"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="motor"><color rgba="0.6 0.6 0.65 1"/></material>
  <material name="ball_yellow"><color rgba="0.95 0.85 0.1 1"/></material>

  <!-- Base: shoulder-pitch motor (AK80-9, 0.485 kg) and its fixed bracket (0.415 kg). -->
  <link name="base_link">
    <inertial>
      <origin xyz="0 0.06 0" rpy="0 0 0"/>
      <mass value="0.9"/>
      <inertia ixx="2.0e-3" ixy="0" ixz="0" iyy="1.6e-3" iyz="0" izz="2.0e-3"/>
    </inertial>
    <visual>
      <origin xyz="0 0.06 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.049" length="0.0385"/></geometry>
      <material name="motor"/>
    </visual>
    <collision>
      <origin xyz="0 0.06 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.049" length="0.0385"/></geometry>
    </collision>
  </link>

  <!-- 1. shoulder pitch (flexion/extension, about y). -->
  <joint name="shoulder_pitch" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.0" upper="3.2" effort="18.0" velocity="25.64"/>
  </joint>

  <!-- Carries the shoulder-roll motor (AK80-9, 0.485 kg) and bracket (0.265 kg), behind the shoulder. -->
  <link name="shoulder_pitch_link">
    <inertial>
      <origin xyz="-0.05 0 0" rpy="0 0 0"/>
      <mass value="0.75"/>
      <inertia ixx="1.0e-3" ixy="0" ixz="0" iyy="1.3e-3" iyz="0" izz="1.3e-3"/>
    </inertial>
    <visual>
      <origin xyz="-0.05 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.049" length="0.0385"/></geometry>
      <material name="motor"/>
    </visual>
    <collision>
      <origin xyz="-0.05 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.049" length="0.0385"/></geometry>
    </collision>
  </link>

  <!-- 2. shoulder roll (abduction/adduction, about x). -->
  <joint name="shoulder_roll" type="revolute">
    <parent link="shoulder_pitch_link"/>
    <child link="shoulder_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.6" upper="2.8" effort="18.0" velocity="25.64"/>
  </joint>

  <!-- Carries the shoulder-yaw motor (AK80-9, 0.485 kg) and bracket (0.265 kg), above the upper arm. -->
  <link name="shoulder_roll_link">
    <inertial>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <mass value="0.75"/>
      <inertia ixx="1.3e-3" ixy="0" ixz="0" iyy="1.3e-3" iyz="0" izz="1.0e-3"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.049" length="0.0385"/></geometry>
      <material name="motor"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.049" length="0.0385"/></geometry>
    </collision>
  </link>

  <!-- 3. shoulder yaw (internal/external rotation, about the upper arm's long axis). -->
  <joint name="shoulder_yaw" type="revolute">
    <parent link="shoulder_roll_link"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-1.4" upper="2.0" effort="18.0" velocity="25.64"/>
  </joint>

  <!-- Upper arm, 337.5 mm: carbon tube and clamps (0.515 kg) and the elbow motor (AK80-6,
       0.485 kg) at the elbow. COM = mass-weighted mean; inertia = tube as a rod + motor as a
       disc, moved to the COM with the parallel-axis rule. -->
  <link name="upper_arm">
    <inertial>
      <origin xyz="0 0 -0.251" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="1.12e-2" ixy="0" ixz="0" iyy="1.14e-2" iyz="0" izz="5.0e-4"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.16875" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.3375"/></geometry>
      <material name="carbon"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.3375" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.049" length="0.0385"/></geometry>
      <material name="motor"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.16875" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.3375"/></geometry>
    </collision>
  </link>

  <!-- 4. elbow pitch (flexion, about the elbow axis; y in the zero pose). -->
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0 0 -0.3375" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="2.6" effort="12.0" velocity="38.2"/>
  </joint>

  <!-- Forearm, 284 mm to the fingertip: tube and clamps (0.4 kg) and the lacrosse head with its
       mount (0.3 kg). The ball (not part of the arm) is added by the planner while held. -->
  <link name="forearm">
    <inertial>
      <origin xyz="0 0 -0.1857" rpy="0 0 0"/>
      <mass value="0.7"/>
      <inertia ixx="6.2e-3" ixy="0" ixz="0" iyy="6.2e-3" iyz="0" izz="5.0e-4"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.142" rpy="0 0 0"/>
      <geometry><cylinder radius="0.015" length="0.284"/></geometry>
      <material name="carbon"/>
    </visual>
    <visual>
      <origin xyz="0.0 0 -0.26" rpy="0 0 0"/>
      <geometry><box size="0.02 0.12 0.10"/></geometry>
      <material name="carbon"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.142" rpy="0 0 0"/>
      <geometry><cylinder radius="0.015" length="0.284"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.0 0 -0.26" rpy="0 0 0"/>
      <geometry><box size="0.02 0.12 0.10"/></geometry>
    </collision>
  </link>

  <!-- Fingertip: the end of the forearm, 284 mm from the elbow axis. Turned half a turn about z so
       that its x axis is the normal of the lacrosse head's pocket: the forearm's -x side, the side
       the hand moves to when the elbow extends (the throwing side). -->
  <joint name="fingertip_joint" type="fixed">
    <parent link="forearm"/>
    <child link="fingertip"/>
    <origin xyz="0 0 -0.284" rpy="0 0 3.141592653589793"/>
  </joint>
  <link name="fingertip"/>

  <!-- Ball centre while held: in the pocket, one ball radius (34 mm) in front of the head on the
       throwing side; frame x = the pocket normal (the way the ball leaves), as the fingertip's. -->
  <joint name="ball_joint" type="fixed">
    <parent link="forearm"/>
    <child link="ball"/>
    <origin xyz="-0.034 0 -0.26" rpy="0 0 3.141592653589793"/>
  </joint>
  <link name="ball">
    <visual>
      <geometry><sphere radius="0.034"/></geometry>
      <material name="ball_yellow"/>
    </visual>
  </link>

  <!-- Actuators: the reduction names the motor (9: AK80-9, 6: AK80-6). -->
  <transmission name="shoulder_pitch_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder_pitch"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="shoulder_pitch_motor"><mechanicalReduction>9</mechanicalReduction></actuator>
  </transmission>
  <transmission name="shoulder_roll_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder_roll"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="shoulder_roll_motor"><mechanicalReduction>9</mechanicalReduction></actuator>
  </transmission>
  <transmission name="shoulder_yaw_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder_yaw"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="shoulder_yaw_motor"><mechanicalReduction>9</mechanicalReduction></actuator>
  </transmission>
  <transmission name="elbow_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="elbow"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="elbow_motor"><mechanicalReduction>6</mechanicalReduction></actuator>
  </transmission>
</robot>
