"""Hydra launchers: the cluster configs compose, and a local parallel sweep runs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def compose_hydra(overrides):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from raf.config import register_configs

    register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides), return_hydra_config=True)


@pytest.mark.parametrize("launcher, target", [
    ("local_parallel", "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"),
    ("slurm", "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"),
    ("ray", "hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher"),
])
def test_launcher_configs_compose(launcher, target):
    cfg = compose_hydra([f"hydra/launcher={launcher}", "accuracy=draft"])
    assert cfg.hydra.launcher._target_ == target
    if launcher == "slurm":
        assert cfg.hydra.launcher.gpus_per_node == 1 and cfg.hydra.launcher.timeout_min == 120
    if launcher == "local_parallel":
        assert cfg.hydra.launcher.n_jobs == 2


@pytest.mark.slow
def test_local_parallel_sweep_runs_two_jobs_at_once(tmp_path):
    import pandas as pd

    sweep = tmp_path / "sweep"
    r = subprocess.run([str(Path(sys.executable).parent / "raf-sim"), "-m", "hydra/launcher=local_parallel",
                        "scene=block_drop", "accuracy=draft", "scene.duration=0.1", "ablation=none,no_recoupling",
                        "output.rerun=false", "output.usd=false", f"hydra.sweep.dir={sweep}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "Joblib.Parallel(n_jobs=2" in r.stdout + r.stderr
    t = pd.read_csv(sweep / "summary.csv")
    assert len(t) == 2 and (t["momentum.relative_error"] < 1e-4).all()


@pytest.mark.slow
def test_local_ray_sweep_runs_its_jobs_as_ray_tasks(tmp_path):
    """hydra/launcher=ray without a cluster address starts a local Ray instance (2 CPUs here)
    and runs each job as a Ray task; the summary table still collects both."""
    import pandas as pd

    sweep = tmp_path / "sweep"
    r = subprocess.run([str(Path(sys.executable).parent / "raf-sim"), "-m", "hydra/launcher=ray",
                        "hydra.launcher.ray.remote.num_cpus=1", "hydra.launcher.ray.remote.num_gpus=0",
                        "+hydra.launcher.ray.init.num_cpus=2", "scene=block_drop", "accuracy=draft", "scene.duration=0.1",
                        "ablation=none,no_recoupling", "output.rerun=false", "output.usd=false", f"hydra.sweep.dir={sweep}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "(_run_job pid=" in r.stdout + r.stderr  # the jobs' logs come back from Ray workers
    t = pd.read_csv(sweep / "summary.csv")
    assert len(t) == 2 and (t["momentum.relative_error"] < 1e-4).all()
