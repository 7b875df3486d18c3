# A fluid poured into an imported mesh bowl standing on a table captured as 3DGS: the table's
# collision mesh is extracted from the capture's opacity field, the bowl is a static mesh file,
# and both merge into one M_static.
name: fluid_in_bowl
description: SPH fluid poured by a nozzle into a static mesh bowl on a 3DGS-captured table
duration: 1.0
fps: 30
gravity: [0.0, 0.0, -9.81]
domain_lower: [-0.15, -0.15, -0.03]
domain_upper: [0.15, 0.15, 0.3]
ground_plane_z: 0.0
dynamic:
  water:
    kind: fluid
    shape: nozzle            # pours 0.27 l in 0.5 s from 3.5 cm above the rim
    rate: 5.4e-4             # m^3/s; the nozzle's disc area is rate / |velocity| (radius 18.5 mm)
    start: 0.0
    pour_duration: 0.5
    transform: {position: [0.0, 0.0, 0.125]}
    velocity: [0.0, 0.0, -0.5]
    solver: sph
    material:
      model: newtonian
      density: 1000.0
      viscosity: 0.5         # Pa s: a light syrup; it settles within the second
static:
  table:
    kind: gaussians
    path: synthetic:tabletop   # a captured slab, 0.6 x 0.6 x 0.04 m, its top at z = 0
    extraction_dx: 0.01
    opacity_threshold: 0.15
  bowl:
    kind: mesh
    path: assets/meshes/bowl.obj   # rim radius 0.10 m, height 0.08 m, 12 mm walls
    transform: {position: [0.0, 0.0, 0.01]}   # the extracted table top lies at about +0.014 m
contact:
  restitution: 0.0
  friction: 0.3
  softness_dx: 0.25
