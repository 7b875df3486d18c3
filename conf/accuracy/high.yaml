name: high
dx: 0.005
r_min_dx: 0.5
cfl: 0.3
max_substeps_per_step: 5000
coupling_iterations: 2
pbd_iterations: 15
pbd_max_dt: 0.0005
