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
  help:   # raf-sim --help
    app_name: raf-sim
    template: |-
      raf-sim: run one RAF scene (or a sweep with -m) and write its run directory: frames, a Rerun
      recording, trajectory.npz and metrics.json (README.md, docs/architecture.md).

        raf-sim scene=gs_drop accuracy=draft
        raf-sim scene=sauce_on_donut ablation=no_coupling device=cuda:0
        raf-sim -m scene=gs_drop ablation=none,no_coupling,no_static_mesh,no_recoupling
        raf-sim -m +experiment=accuracy_vs_time scene=block_drop   then raf-report <sweep dir> --out DIR
        raf-sim --config-dir my_scenes scene=my_scene              a scene file of your own (README.md)

      == Config groups (GROUP=OPTION) ==
        scene       what is simulated: its dynamic assets, static sources, bodies and contact (conf/scene/)
        ablation    which part of the method is switched off (conf/ablation/)
        accuracy    grid spacing, substep rule and iteration counts: draft, default, high, reference
        experiment  a prepared sweep, with +experiment=NAME (conf/experiment/)
        hydra/launcher  how a sweep runs its jobs: local_parallel, slurm, ray (the 'cluster' extra)

      $APP_CONFIG_GROUPS
      == Keys ==
        Any key below can be overridden (scene.duration=0.5, scene.dynamic.donut.material.youngs_modulus=2e5);
        an entry can be added (+scene.static.bowl={kind: mesh, path: assets/meshes/bowl.obj}) and one
        removed (~scene.static.plate). device=cpu or cuda:N; resume=RUN_DIR continues an interrupted run;
        debug=true keeps tracebacks. Keys and types are checked against raf/config.py before anything runs.

      == The composed config ==
      $CONFIG
