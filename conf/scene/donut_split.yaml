# The capture-splitting pipeline on the real 3DGS donut (../shared/assets/donut/donut.ply, MIT)
# treated as a tiny scene: the donut capture placed on a captured table (one capture made of
# both, "a+b"), the donut split off the table as the opacity-field component around a point in
# its ring, the table closed where the donut stood and kept static, and a sauce poured on it.
#   raf-sim scene=donut_split
name: donut_split
description: real 3DGS donut split off the captured table under it, sauce poured on it
duration: 0.6
fps: 30
gravity: [0.0, 0.0, -9.81]
domain_lower: [-0.2, -0.2, -0.06]
domain_upper: [0.2, 0.2, 0.3]
ground_plane_z: 0.0
dynamic:
  donut:
    kind: gaussians
    source: capture:table
    solver: mpm
    material:
      model: fixed_corotated
      density: 400.0
      youngs_modulus: 3.0e4
      poisson_ratio: 0.3
      viscosity: 20.0
    opacity_threshold: 0.3
  sauce:
    kind: fluid
    shape: sphere
    radius: 0.03
    transform:
      position: [0.07, 0.0, 0.16]
    velocity: [0.0, 0.0, -0.5]
    solver: sph
    material:
      model: newtonian
      density: 1100.0
      viscosity: 5.0
      speed_of_sound: 15.0
static:
  table:
    kind: gaussians
    path: ../shared/assets/donut/donut.ply+synthetic:tabletop   # the donut resting on a captured slab, top at z = 0
    extraction_dx: 0.01
    opacity_threshold: 0.15
    split:
      donut:
        kind: component
        seed: [0.07, 0.0, 0.04]     # inside the ring's tube
        # bounded above the slab's top (z = 0) instead of eroded off it: an erosion of one cell
        # also cut 1606 Gaussians of the icing off the ring, which stayed static as a shell the
        # donut started inside; at the capture's own threshold the whole donut is one component
        threshold: 0.15
        dx: 0.005
        erode_cells: 0
        within: [[-0.15, -0.15, 0.0005], [0.15, 0.15, 0.15]]
    render: true
# the closed support's iso-surface lies up to a cell above the slab's Gaussians: the donut
# starts that far inside it, and is lifted onto it (11 mm at draft; logged)
resolve_overlap: true
contact:
  restitution: 0.0
  friction: 0.5
  softness_dx: 0.25
