# Slurm through submitit (hydra-submitit-launcher, in .[cluster]): one GPU job per run.
#   raf-sim -m hydra/launcher=slurm hydra.launcher.partition=gpu device=cuda:0 accuracy=draft,default,high
defaults:
  - submitit_slurm
timeout_min: 120
nodes: 1
tasks_per_node: 1
cpus_per_task: 8
gpus_per_node: 1
mem_gb: 32
partition: null
array_parallelism: 64
