# Coarse and fast: CI end-to-end tests and quick looks.
name: draft
dx: 0.015
r_min_dx: 0.5
cfl: 0.5
max_substeps_per_step: 2000
coupling_iterations: 1
pbd_iterations: 8
pbd_max_dt: 0.002
