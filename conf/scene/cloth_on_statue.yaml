# An XPBD cloth dropped on a 3DGS-captured statue (the Stanford bunny, 0.30 m tall, as surface
# Gaussians): the statue's collision mesh is extracted from its Gaussians; the cloth drapes over
# its non-convex shape, folds and slides off. With ablation=no_static_mesh it falls through
# onto the ideal plane, as an object-centric method on a ground plane would show it.
#   raf-sim scene=cloth_on_statue
#   raf-sim -m scene=cloth_on_statue ablation=none,no_static_mesh
name: cloth_on_statue
description: a cloth drapes over a 3DGS-captured statue (static mesh extracted from its Gaussians)
duration: 1.5
fps: 30
gravity: [0.0, 0.0, -9.81]
domain_lower: [-0.4, -0.4, -0.06]
domain_upper: [0.4, 0.4, 0.6]
ground_plane_z: 0.0
dynamic:
  cloth:
    kind: cloth
    solver: pbd
    size: [0.36, 0.36, 0.0]          # a 36 cm square sheet, in its xy plane
    transform: {position: [0.02, 0.0, 0.42], rotation_deg: [0.0, 0.0, 15.0]}
    material:
      model: xpbd_cloth
      areal_density: 0.15            # kg/m^2, a light cotton
      stretch_compliance: 1.0e-7     # m/N: nearly inextensible
      bend_compliance: 1.0e5         # 1/(N m): a bending stiffness of 1e-5 N m, about cotton; it folds
static:
  floor:
    kind: box
    size: [0.8, 0.8, 0.05]
    transform: {position: [0.0, 0.0, -0.025]}   # top at z = 0
  statue:
    kind: gaussians
    path: synthetic:statue           # the bunny as a 3DGS capture, standing at z = 0
    extraction_dx: 0.006
contact:
  restitution: 0.0
  friction: 0.4
  softness_dx: 0.25
