<?xml version="1.0"?>
<!--
  so101_class.urdf with mesh visuals, for the UI's mesh loading (tests/e2e): the same chain and
  joints; the base, upper arm and forearm visuals are meshes in every format the UI reads:
    base       meshes/base.stl, binary STL in mm (scale 0.001), yawed 0.2 rad
    upper arm  meshes/upper_arm_mm_zup.dae, Collada <unit meter="0.001"/> Z_UP (scale 1)
    forearm    meshes/lower_arm_m_yup.dae, Collada <unit meter="1"/> Y_UP (scale 1; <up_axis> is
               ignored, as RViz does: the vertices are the link's coordinates)
    gripper    meshes/gripper.stl, ASCII STL in metres (as in so101_class.urdf)
  The meshes are written by meshes/make_meshes.py.
-->
<robot name="so101_class_meshes">
  <material name="printed"><color rgba="0.95 0.85 0.1 1"/></material>
  <link name="world"/>
  <joint name="world_to_base" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.005" rpy="0 0 0"/>
  </joint>
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0.2"/>
      <geometry><mesh filename="package://so101_class/meshes/base.stl" scale="0.001 0.001 0.001"/></geometry>
      <material name="printed"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://so101_class/meshes/base.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>
  <joint name="shoulder_pan" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.0402" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.92" upper="1.92" effort="3" velocity="5.2"/>
  </joint>
  <link name="shoulder_link">
    <visual>
      <origin xyz="0.015 0 0.027" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.054"/></geometry>
    </visual>
  </link>
  <joint name="shoulder_lift" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0.0304 0 0.0542" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.75" upper="1.75" effort="3" velocity="5.2"/>
  </joint>
  <link name="upper_arm_link">
    <visual>
      <origin xyz="0.014 0 -0.0037" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/upper_arm_mm_zup.dae"/></geometry>
    </visual>
  </link>
  <joint name="elbow_flex" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="lower_arm_link"/>
    <origin xyz="0.028 0 0.1126" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.69" upper="1.69" effort="3" velocity="5.2"/>
  </joint>
  <link name="lower_arm_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/lower_arm_m_yup.dae"/></geometry>
    </visual>
  </link>
  <joint name="wrist_flex" type="revolute">
    <parent link="lower_arm_link"/>
    <child link="wrist_link"/>
    <origin xyz="0.1349 0 0.0052" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.66" upper="1.66" effort="3" velocity="5.2"/>
  </joint>
  <link name="wrist_link">
    <visual>
      <origin xyz="0.03 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </visual>
  </link>
  <!-- The roll axis runs along the forearm: its frame is pitched by 90 deg so that local z = +x. -->
  <joint name="wrist_roll" type="revolute">
    <parent link="wrist_link"/>
    <child link="gripper_link"/>
    <origin xyz="0.0611 0 0" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.74" upper="2.74" effort="3" velocity="5.2"/>
  </joint>
  <link name="gripper_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/gripper.stl"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><box size="0.04 0.06 0.09"/></geometry>
    </collision>
  </link>
  <joint name="gripper_tip" type="fixed">
    <parent link="gripper_link"/>
    <child link="gripper_frame"/>
    <origin xyz="0 0 0.098" rpy="0 0 0"/>
  </joint>
  <link name="gripper_frame"/>
</robot>
