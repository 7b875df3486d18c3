# RAF top-level config: the defaults list is the table of contents.
#   raf-sim scene=gs_drop ablation=no_static_mesh accuracy=draft device=cuda:0
defaults:
  - raf_schema          # structured schema (raf/config.py): typos and wrong types fail here
  - scene: gs_drop
  - ablation: none
  - accuracy: default
  - _self_

device: cpu
seed: 0

hydra:
  run:
    dir: outputs/${scene.name}/${now:%Y-%m-%d_%H-%M-%S}_${ablation.name}_${accuracy.name}
  sweep:
    dir: multirun/${scene.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${ablation.name}_${accuracy.name}
  job:
    chdir: false
  callbacks:
    multirun_table:   # <sweep dir>/summary.csv and summary.md, rewritten as each job ends
      _target_: raf.experiments.callbacks.MultirunTable
