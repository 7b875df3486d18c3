# Local parallel jobs (hydra-joblib-launcher, in .[cluster] and .[dev]):
#   raf-sim -m hydra/launcher=local_parallel hydra.launcher.n_jobs=4 accuracy=draft,default,high
defaults:
  - joblib
n_jobs: 2
prefer: processes
