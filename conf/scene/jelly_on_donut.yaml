# A PBD soft body meets a 3DGS MPM asset and a rigid body on a captured static world: an XPBD
# jelly (the lemon mesh as tetrahedra, skinned back) falls onto the 3DGS donut (MPM) resting on a
# plate on a table captured as 3DGS, while a rigid ball (Newton) rolls into the donut.
#   raf-sim scene=jelly_on_donut
#   raf-sim -m scene=jelly_on_donut ablation=none,no_coupling,no_static_mesh,no_recoupling
name: jelly_on_donut
description: XPBD soft jelly and a rigid ball meet the MPM 3DGS donut on a plate on a captured table
duration: 0.6
fps: 30
gravity: [0.0, 0.0, -9.81]
domain_lower: [-0.2, -0.2, -0.03]
domain_upper: [0.2, 0.2, 0.3]
ground_plane_z: 0.0           # where everything lands when M_static is ablated
dynamic:
  donut:
    kind: gaussians
    source: synthetic:donut   # lowest point at z = 0, centred on the z axis
    transform: {position: [0.0, 0.0, 0.027]}   # on the plate (top at about z = 0.026)
    solver: mpm
    material:
      model: fixed_corotated
      density: 400.0          # kg/m^3, a leavened dough
      youngs_modulus: 3.0e4   # Pa
      poisson_ratio: 0.3
      viscosity: 20.0         # Pa s, internal damping
    opacity_threshold: 0.3
  jelly:
    kind: mesh
    solver: pbd
    source: assets/meshes/lemon.obj   # 0.056 x 0.04 x 0.04 m
    transform: {position: [0.045, 0.0, 0.16]}   # above the donut's ring
    velocity: [0.0, 0.0, -0.5]
    material:
      model: xpbd_soft
      density: 1050.0         # kg/m^3, a gelatin jelly
      youngs_modulus: 2.0e4   # Pa
      poisson_ratio: 0.45     # nearly incompressible: the volume constraints carry it
static:
  table:
    kind: gaussians
    path: synthetic:tabletop  # a captured slab, 0.6 x 0.6 x 0.04 m, its top at z = 0
    extraction_dx: 0.01
    opacity_threshold: 0.15
  plate:
    kind: cylinder
    radius: 0.13
    height: 0.012
    transform: {position: [0.0, 0.0, 0.0195]}  # on the extracted table top (about z = +0.014)
bodies:
  ball:
    kind: rigid
    shape: sphere
    radius: 0.022
    density: 700.0
    transform: {position: [-0.11, 0.0, 0.0485]}   # on the plate, beside the donut
    velocity: [0.6, 0.0, 0.0]                       # rolling into it
contact:
  restitution: 0.0
  friction: 0.5
  softness_dx: 0.25
