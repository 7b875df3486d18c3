# @package _global_
# A refinement ladder: five grid spacings and a sixth, finer one as the reference, on the default
# preset's rules (the CFL substep follows dx; particle, fluid and cloth spacings are multiples of
# it). Then raf-report finds the ladder (accuracy.dx swept) and writes its convergence plots:
#   raf-sim -m +experiment=convergence scene=block_drop scene.duration=0.2
#   raf-report multirun/convergence/block_drop/<time> --out results/convergence/block_drop
# A scene's own ladder: accuracy.dx=0.02,0.016,... on the command line replaces this one.
defaults:
  - override /accuracy: default
hydra:
  sweeper:
    params:
      accuracy.dx: 0.03,0.025,0.021,0.0175,0.0145,0.01
  sweep:
    dir: multirun/convergence/${scene.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
output:
  rerun: false
  usd: false
  export_splat: false
  export_ply: false
