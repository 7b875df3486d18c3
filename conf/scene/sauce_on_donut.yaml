# A viscous sauce falls on the 3DGS donut soft body (MPM) on a plate: two-way MPM-SPH coupling.
#   raf-sim scene=sauce_on_donut                       (synthetic donut)
#   raf-sim scene=sauce_on_donut scene.dynamic.donut.source=../shared/assets/donut/donut.ply
#   raf-sim -m scene=sauce_on_donut ablation=none,no_coupling
defaults:
  - gs_drop          # the donut on its plate and table, the domain, the contact parameters
  - _self_
name: sauce_on_donut
description: viscous SPH sauce poured onto an MPM 3DGS donut on a plate
duration: 0.8
dynamic:
  donut:
    transform:
      position: [0.0, 0.0, 0.3125]   # resting on the plate (top at z = 0.3115)
  sauce:
    kind: fluid
    shape: sphere
    radius: 0.035
    transform:
      position: [0.07, 0.0, 0.43]    # above the donut's ring
    velocity: [0.0, 0.0, -0.5]
    solver: sph
    material:
      model: newtonian
      density: 1100.0        # kg/m^3, a syrupy sauce
      viscosity: 5.0         # Pa s (honey is ~10)
      speed_of_sound: 15.0   # m/s: 10x the impact speed, ~1 % compression
