# @package _global_
# What accuracy costs in time: the four presets of a scene in one multirun, then raf-report.
#   raf-sim -m +experiment=accuracy_vs_time scene=block_drop
#   raf-report multirun/block_drop/<time> --out results/accuracy_vs_time/block_drop
hydra:
  sweeper:
    params:
      accuracy: draft,default,high,reference
  sweep:
    dir: multirun/accuracy_vs_time/${scene.name}/${now:%Y-%m-%d_%H-%M-%S}
output:
  rerun: false        # a sweep's numbers, not its recordings
  usd: false
  export_splat: false
