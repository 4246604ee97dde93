<?xml version="1.0"?>
<!-- A door in a frame written as a URDF (robot, links, a revolute joint), for tests/test_handle_point.py: the
     same door as examples/objects/door.xml, collision boxes and cylinders only, no meshes. -->
<robot name="urdf_door">
  <link name="frame">
    <visual><origin xyz="-0.02 0 0.35"/><geometry><box size="0.04 0.5 0.7"/></geometry></visual>
    <collision><origin xyz="-0.05 0 0.35"/><geometry><box size="0.02 0.5 0.7"/></geometry></collision>
    <inertial><mass value="10"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="door">
    <collision><origin xyz="0.009 0.2 0.355"/><geometry><box size="0.018 0.396 0.49"/></geometry></collision>
    <collision><origin xyz="0.063 0.34 0.355"/><geometry><cylinder radius="0.01" length="0.16"/></geometry></collision>
    <collision><origin xyz="0.0405 0.34 0.42" rpy="0 1.5708 0"/><geometry><cylinder radius="0.006" length="0.045"/></geometry></collision>
    <collision><origin xyz="0.0405 0.34 0.29" rpy="0 1.5708 0"/><geometry><cylinder radius="0.006" length="0.045"/></geometry></collision>
    <inertial><origin xyz="0.009 0.2 0.355"/><mass value="2"/><inertia ixx="0.05" iyy="0.05" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="hinge" type="revolute">
    <parent link="frame"/><child link="door"/><origin xyz="0.002 -0.2 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.9" upper="0" effort="10" velocity="1"/><dynamics damping="0.5" friction="0.3"/>
  </joint>
</robot>
