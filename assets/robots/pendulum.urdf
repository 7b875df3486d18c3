<?xml version="1.0"?>
<!-- A physical pendulum for tests and demos (MIT, part of RAF): a 0.3 m massless-looking rod
     (a light thin box) with a 4 cm steel bob, hinged about y at the base link's origin. -->
<robot name="pendulum">
  <link name="base">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="bob">
    <inertial>
      <origin xyz="0 0 -0.3"/>
      <mass value="0.2681"/>
      <inertia ixx="4.29e-5" iyy="4.29e-5" izz="4.29e-5" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision><origin xyz="0 0 -0.3"/><geometry><sphere radius="0.02"/></geometry></collision>
    <visual><origin xyz="0 0 -0.3"/><geometry><sphere radius="0.02"/></geometry></visual>
  </link>
  <joint name="hinge" type="revolute">
    <parent link="base"/>
    <child link="bob"/>
    <origin xyz="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14" upper="3.14" effort="0" velocity="100"/>
  </joint>
</robot>
