# @package _global_
# Where stability ends: block_drop's elastic block over its stiffness and the substep as a
# multiple of the CFL rule's (accuracy.dt_scale; 1 is what RAF takes). Then
#   raf-report multirun/stability_map/<time> --stability scene.dynamic.block.material.youngs_modulus accuracy.dt_scale \
#       --name stability_map --out results/stability_map
defaults:
  - override /scene: block_drop
  - override /accuracy: draft
hydra:
  sweeper:
    params:
      scene.dynamic.block.material.youngs_modulus: 1e4,1e5,1e6
      accuracy.dt_scale: 0.5,1.0,2.0,4.0
  sweep:
    dir: multirun/stability_map/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
scene:
  duration: 0.4
output:
  rerun: false
  usd: false
  export_ply: false
  export_splat: false
