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

# run directories (raf/io/run_dir.py): UTC time to the millisecond plus a random suffix, so launches
# in the same second never share one; the accuracy part lists every accuracy.* override; resume=DIR
# continues in DIR. RAF claims the directory before writing .hydra/ itself (output_subdir: null).
hydra:
  run:
    dir: ${raf_run_dir:${resume},outputs/${scene.name}/${raf_stamp:run}_${ablation.name}_${raf_accuracy_tag:${accuracy.name},${hydra.overrides.task}}}
  sweep:
    dir: multirun/${scene.name}/${raf_stamp:sweep}
    subdir: ${hydra.job.num}_${ablation.name}_${raf_accuracy_tag:${accuracy.name},${hydra.overrides.task}}
  output_subdir: null
  job:
    chdir: false
  callbacks:
    multirun_table:   # <sweep dir>/summary.csv and summary.md, rewritten as each job ends
      _target_: raf.experiments.callbacks.MultirunTable
