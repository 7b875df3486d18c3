# A kinematically driven Franka Emika Panda (the URDF and meshes that pybullet ships in
# pybullet_data) pushes a rigid cube (Newton) across a 3DGS-captured table. The joint keyframes
# come from scripts/robot_keyframes.py (inverse kinematics of Cartesian tool targets): above the
# cube's near side, down, push 14.5 cm along +x, lift. The arm's links are one-way colliders.
#   pip install -e ".[robots]"   (pybullet, for its Panda)
#   raf-sim scene=robot_arm_cube
name: robot_arm_cube
description: a keyframed Panda arm pushes a rigid cube across a captured table
duration: 3.4
fps: 30
gravity: [0.0, 0.0, -9.81]
domain_lower: [-0.5, -0.4, -0.06]
domain_upper: [0.4, 0.4, 1.2]
ground_plane_z: 0.0
static:
  table:
    kind: gaussians
    path: synthetic:tabletop     # 0.6 x 0.6 x 0.04 m captured slab, its top at about z = 0.014
    extraction_dx: 0.01
bodies:
  cube:
    kind: rigid
    shape: box
    size: [0.05, 0.05, 0.05]
    density: 500.0               # 62 g
    transform: {position: [0.105, 0.0, 0.04]}
  panda:
    kind: robot
    path: pybullet:franka_panda/panda.urdf
    transform: {position: [-0.35, 0.0, 0.014]}   # its base on the table top
    joint_keyframes:
      - {t: 0.0, q: [0.0000, -0.7850, 0.0000, -2.3560, 0.0000, 1.5710, 0.7850, 0.0000, 0.0000]}
      - {t: 1.0, q: [0.0141, -0.0449, -0.0144, -2.7110, -0.0000, 2.6643, 0.7851, 0.0000, 0.0000]}
      - {t: 1.6, q: [0.0001, 0.2900, -0.0002, -2.6776, -0.0000, 2.9671, 0.7854, 0.0000, 0.0000]}
      - {t: 1.8, q: [-0.0008, 0.3261, 0.0007, -2.6027, -0.0000, 2.9289, 0.7852, 0.0000, 0.0000]}
      - {t: 2.0, q: [-0.0004, 0.3628, 0.0003, -2.5259, -0.0000, 2.8889, 0.7853, 0.0000, 0.0000]}
      - {t: 2.2, q: [-0.0019, 0.4009, 0.0016, -2.4473, -0.0000, 2.8486, 0.7850, 0.0000, 0.0000]}
      - {t: 2.4, q: [0.0016, 0.4408, -0.0014, -2.3660, -0.0000, 2.8070, 0.7857, 0.0000, 0.0000]}
      - {t: 2.6, q: [0.0032, 0.4827, -0.0028, -2.2819, -0.0000, 2.7646, 0.7861, 0.0000, 0.0000]}
      - {t: 2.8, q: [0.0001, 0.5257, -0.0001, -2.1957, -0.0000, 2.7215, 0.7854, 0.0000, 0.0000]}
      - {t: 3.2, q: [0.0007, 0.2952, -0.0005, -2.2225, -0.0000, 2.5178, 0.7857, 0.0000, 0.0000]}
contact:
  restitution: 0.0
  friction: 0.4
  softness_dx: 0.25
