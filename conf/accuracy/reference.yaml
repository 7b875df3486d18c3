# Reference solution for accuracy studies (GPU recommended).
name: reference
dx: 0.0025
r_min_dx: 0.5
cfl: 0.2
max_substeps_per_step: 20000
coupling_iterations: 4
pbd_iterations: 20
pbd_max_dt: 0.00025
