# The paper's headline example: a captured garden (synthetic:garden, a 3DGS capture of a sloped
# lawn, a bed of rocks and a bear) is split into the bear, which becomes an MPM soft body, and
# the static world, closed where the bear stood. An SPH splash hits the bear from the side while
# it slides down the 12 degree lawn towards the rocks.
#   raf-sim scene=bear_in_garden
#   raf-sim -m scene=bear_in_garden ablation=none,no_coupling,no_static_mesh
name: bear_in_garden
description: captured 3DGS bear split out of a captured garden, hit by an SPH splash, sliding down a slope
duration: 0.8
fps: 30
gravity: [0.0, 0.0, -9.81]
domain_lower: [-0.62, -0.32, -0.16]
domain_upper: [0.62, 0.32, 0.34]
ground_plane_z: 0.0
dynamic:
  bear:
    kind: gaussians
    source: capture:garden     # the Gaussians that scene.static.garden.split.bear selects
    solver: mpm
    material:
      model: fixed_corotated
      density: 600.0           # kg/m^3: a plush bear
      youngs_modulus: 5.0e4    # Pa: soft, visibly dented by the splash
      poisson_ratio: 0.3
      viscosity: 5.0           # Pa s of internal damping
    opacity_threshold: 0.3
  splash:
    kind: fluid
    shape: sphere
    radius: 0.04
    transform:
      position: [-0.30, -0.16, 0.17]   # beside the bear's flank, at its shoulder height
    velocity: [0.0, 2.0, -0.3]
    solver: sph
    material:
      model: newtonian
      density: 1000.0
      viscosity: 0.05
      speed_of_sound: 20.0     # m/s: 10x the splash speed
static:
  garden:
    kind: gaussians
    path: synthetic:garden
    extraction_dx: 0.01
    opacity_threshold: 0.15
    split:
      bear:
        kind: component        # the opacity-field component around a point inside the bear
        seed: [-0.30, 0.0, 0.12]
        threshold: 0.3
        dx: 0.01
        erode_cells: 1
    close_removed: true        # the lawn under the bear was never seen: close it
    keep_footprint: false
    render: true
# the closed lawn's iso-surface lies up to a cell above its Gaussians, so the bear starts up to
# 18 mm inside it; it is lifted onto the surface instead (23 mm at draft; logged)
resolve_overlap: true
contact:
  restitution: 0.0
  friction: 0.1                # below tan(12 deg) = 0.21: the bear slides
  softness_dx: 0.25
