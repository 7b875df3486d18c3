# @package _global_
# Where stability ends under impact: block_drop's block thrown down at the slab at 1-30 m/s, at
# 0.5-2x the CFL rule's substep (the rule includes the speed). Then
#   raf-report multirun/stability_impact/<time> --stability scene.dynamic.block.velocity.2 accuracy.dt_scale \
#       --name stability_impact --out results/stability_impact/block_drop
defaults:
  - override /scene: block_drop
  - override /accuracy: draft
hydra:
  sweeper:
    params:
      scene.dynamic.block.velocity: "[0,0,-1],[0,0,-3],[0,0,-10],[0,0,-30]"
      accuracy.dt_scale: 0.5,1.0,2.0
  sweep:
    dir: multirun/stability_impact/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
scene:
  duration: 0.2
output:
  rerun: false
  usd: false
  export_ply: false
  export_splat: false
