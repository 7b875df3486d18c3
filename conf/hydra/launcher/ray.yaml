# A Ray cluster or a local Ray instance (hydra-ray-launcher and ray, in the .[cluster] extra).
# With init.address=auto it joins a running cluster (`ray start --head` on the head node first):
#   raf-sim -m hydra/launcher=ray hydra.launcher.ray.init.address=auto device=cuda:0 accuracy=draft,default
_target_: hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher
ray:
  init:
    address: null        # null: a local Ray instance; "auto" or "ray://head:10001" for a cluster
  remote:
    num_cpus: 8
    num_gpus: 1
