# A 3DGS donut (MPM soft body) falls onto a plate on a table and comes to rest.
# Real capture instead of the shipped synthetic donut:
#   raf-sim scene.dynamic.donut.source=../shared/assets/donut/donut.ply
name: gs_drop
description: 3DGS donut soft body dropped on a plate on a table
duration: 1.0
fps: 30
gravity: [0.0, 0.0, -9.81]
domain_lower: [-0.2, -0.2, -0.04]
domain_upper: [0.2, 0.2, 0.56]
ground_plane_z: 0.0           # the floor: where the donut lands when M_static is ablated
dynamic:
  donut:
    kind: gaussians
    source: synthetic:donut   # lowest point at z = 0, centred on the z axis
    transform:
      position: [0.0, 0.0, 0.40]
      rotation_deg: [0.0, 0.0, 0.0]
      scale: 1.0
    velocity: [0.0, 0.0, 0.0]
    solver: mpm
    material:
      model: fixed_corotated
      density: 400.0          # kg/m^3, a leavened dough
      youngs_modulus: 3.0e4   # Pa, soft: visibly deforms on impact
      poisson_ratio: 0.3
      viscosity: 20.0         # Pa s, internal damping: the soft donut settles within the second
    opacity_threshold: 0.3
static:
  table:
    kind: box
    size: [0.6, 0.6, 0.3]
    transform: {position: [0.0, 0.0, 0.15]}
  plate:
    kind: cylinder
    radius: 0.13
    height: 0.012
    transform: {position: [0.0, 0.0, 0.3055]}   # sinks 0.5 mm into the table top (one solid after the union)
contact:
  restitution: 0.0
  friction: 0.5
  softness_dx: 0.25
