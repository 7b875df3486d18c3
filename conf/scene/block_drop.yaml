# An elastic block (no visual asset) dropped onto a slab: the smallest MPM scene, used by
# the physics tests and handy for trying materials:
#   raf-sim scene=block_drop scene.dynamic.block.material.model=neo_hookean
name: block_drop
description: elastic MPM block dropped on a static slab
duration: 0.5
fps: 20
gravity: [0.0, 0.0, -9.81]
domain_lower: [-0.15, -0.15, -0.05]
domain_upper: [0.15, 0.15, 0.35]
ground_plane_z: 0.0
dynamic:
  block:
    kind: box
    size: [0.08, 0.08, 0.08]
    transform: {position: [0.0, 0.0, 0.15]}
    solver: mpm
    material:
      model: fixed_corotated
      density: 1000.0
      youngs_modulus: 1.0e5
      poisson_ratio: 0.3
static:
  slab:
    kind: box
    size: [0.4, 0.4, 0.05]
    transform: {position: [0.0, 0.0, 0.0025]}   # top at z = 0.0275, between grid nodes
contact:
  restitution: 0.0
  friction: 0.5
  softness_dx: 0.25
