"""raf-sim end to end: the default scene, the three ablations as a multirun, raf-score."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from raf.assets.gaussians import read_gaussian_ply

ROOT = Path(__file__).resolve().parent.parent
RUN_FILES = ["recording.rrd", "trajectory.npz", "metrics.json", "static_mesh.ply"]
METRIC_KEYS = {"scene", "ablation", "accuracy", "device", "solvers", "couplings", "penetration", "momentum",
               "covariance", "timing"}


def raf(args, cwd):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    bindir = Path(sys.executable).parent
    r = subprocess.run([str(bindir / args[0]), *args[1:]], cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, f"{args} failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


def check_run_dir(d: Path, n_frames: int):
    for f in RUN_FILES:
        assert (d / f).is_file(), f"{d} lacks {f}"
    m = json.loads((d / "metrics.json").read_text())
    assert METRIC_KEYS <= set(m)
    assert set(m["penetration"]) >= {"max_m", "mean_m", "fraction", "max_spacing"}
    assert set(m["momentum"]) >= {"relative_error", "coupling_net"}
    assert set(m["covariance"]) >= {"relative_error_mean", "relative_error_p95", "spd_fraction"}
    assert set(m["timing"]) >= {"wall_s", "sim_time_s", "steps", "substeps"}
    frames = sorted((d / "frames").glob("donut_*.ply"))
    assert len(frames) == n_frames
    g = read_gaussian_ply(frames[-1])  # a standard INRIA file our reader (and viewers) accept
    assert np.isfinite(g.means).all()
    return m, g


@pytest.mark.slow
def test_default_scene(tmp_path):
    r = raf(["raf-sim", f"hydra.run.dir={tmp_path}/run"], cwd=ROOT)
    d = tmp_path / "run"
    assert str(d) in r.stdout + r.stderr  # it prints where its outputs are
    m, g = check_run_dir(d, 31)
    assert m["scene"] == "gs_drop" and m["solvers"] == ["mpm"] and m["device"] == "cpu"
    # every Gaussian of the asset is exported, deformed by the physics
    g0 = read_gaussian_ply(d / "frames" / "donut_00000.ply")
    assert len(g) == len(g0) == m["gaussians"]["donut"]
    assert np.all(np.linalg.norm(g.means - g0.means, axis=1) > 1e-3)  # none frozen: all fell
    # the donut ends on the plate (top at z = 0.3115 m): above it, not inside, and at rest
    assert m["penetration"]["max_spacing"] < 0.25
    assert 0.30 < g.means[:, 2].min() < 0.36
    assert m["momentum"]["relative_error"] < 1e-4
    # the recording opens with Rerun's own reader and holds the entities the README lists
    r = raf(["rerun", "rrd", "print", str(d / "recording.rrd")], cwd=ROOT)
    for entity in ("world/static_mesh", "world/assets/donut/splats", "world/particles/donut", "metrics/momentum_error",
                   "timing/mpm", "timing/recoupling"):
        assert entity in r.stdout + r.stderr, entity
    assert f'"gs_drop | none | default | {d.name}"' in r.stdout + r.stderr  # the recording names its run
    # raf-score recomputes the same metrics.json from the trajectory alone
    before = (d / "metrics.json").read_text()
    raf(["raf-score", str(d)], cwd=ROOT)
    assert json.loads((d / "metrics.json").read_text()) == json.loads(before)


@pytest.mark.slow
def test_ablation_multirun(tmp_path):
    raf(["raf-sim", "-m", "ablation=none,no_static_mesh,no_recoupling", "accuracy=draft", "scene.duration=0.6",
         f"hydra.sweep.dir={tmp_path}/sweep"], cwd=ROOT)
    runs = {p.name.split("_", 1)[1].rsplit("_", 1)[0]: p for p in (tmp_path / "sweep").iterdir() if p.is_dir()}
    assert set(runs) == {"none", "no_static_mesh", "no_recoupling"}
    ms = {k: check_run_dir(v, 19)[0] for k, v in runs.items()}
    # without M_static the donut falls through table and plate onto the ideal floor: deep
    # penetration of the real static mesh; with it, none
    assert ms["no_static_mesh"]["penetration"]["max_m"] > 0.1
    assert ms["none"]["penetration"]["max_spacing"] < 0.25
    # without recoupling the displayed splats are isotropic particles: the covariance of what
    # is shown where the Gaussians should be is far from F Sigma_rest F^T
    assert ms["no_recoupling"]["covariance"]["relative_error_mean"] > 5 * ms["none"]["covariance"]["relative_error_mean"]
    for k, m in ms.items():
        assert m["ablation"] == k
        assert m["momentum"]["relative_error"] < 1e-4
    for k, d in runs.items():
        before = json.loads((d / "metrics.json").read_text())
        raf(["raf-score", str(d)], cwd=ROOT)
        assert json.loads((d / "metrics.json").read_text()) == before


@pytest.mark.slow
def test_real_donut_through_the_same_path(tmp_path, real_donut):
    raf(["raf-sim", f"scene.dynamic.donut.source={real_donut}", "accuracy=draft", "scene.duration=0.2",
         f"hydra.run.dir={tmp_path}/run"], cwd=ROOT)
    m, g = check_run_dir(tmp_path / "run", 7)
    assert m["gaussians"]["donut"] == 45624 == len(g)


@pytest.mark.slow
def test_multirun_writes_one_summary_table_and_shows_progress(tmp_path):
    """A two-job sweep: the MultirunTable callback leaves summary.csv / summary.md with one row per
    job by number (read back with pandas), a column for the swept key, every scalar metric (the
    inter-body penetration among them) and the sweep's progress; the log shows the progress lines."""
    import pandas as pd

    sweep = tmp_path / "sweep"
    r = subprocess.run([str(Path(sys.executable).parent / "raf-sim"), "-m", "scene=block_drop", "accuracy=draft",
                        "scene.duration=0.1", "ablation=none,no_recoupling", "output.rerun=false", "output.usd=false",
                        f"hydra.sweep.dir={sweep}"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    t = pd.read_csv(sweep / "summary.csv")
    assert list(t["job"]) == [0, 1] and list(t["ablation"]) == ["none", "no_recoupling"]
    assert (t["timing.substeps"] > 0).all() and (t["status"] == "complete").all()
    assert {"inter_body_max", "penetration.max_m", "covariance.relative_error_mean"} <= set(t.columns)
    md = (sweep / "summary.md").read_text()
    assert "2 of 2 jobs finished; 2 complete, 0 stopped, 0 interrupted" in md and "Swept: `ablation`" in md
    assert "deepest particle in M_static (mm)" in md
    log = (sweep / "0_none_draft" / "app.log").read_text()
    assert "1 of 2 jobs finished" in log  # the sweep's progress after the first job
    assert "step 2/2" in log and "ETA" in log


def test_help_names_rafs_config_groups():
    r = raf(["raf-sim", "--help"], cwd=ROOT)
    assert r.stdout.startswith("raf-sim: run one RAF scene") and "powered by Hydra" not in r.stdout
    assert "scene       what is simulated" in r.stdout and "jelly_on_donut" in r.stdout


@pytest.mark.slow
def test_a_scene_of_ones_own_from_a_config_dir_with_a_static_source_added(tmp_path):
    """README's "A scene of your own": a scene file in a --config-dir, and a static mesh added from
    the command line, which the static world then holds."""
    conf = tmp_path / "my_conf" / "scene"
    conf.mkdir(parents=True)
    conf.joinpath("my_scene.yaml").write_text((ROOT / "conf" / "scene" / "gs_drop.yaml").read_text()
                                              .replace("name: gs_drop", "name: my_scene"))
    run = tmp_path / "run"
    raf(["raf-sim", "--config-dir", str(tmp_path / "my_conf"), "scene=my_scene", "accuracy=draft", "scene.duration=0.1",
         "output.rerun=false", "output.usd=false",
         "+scene.static.bowl={kind: mesh, path: assets/meshes/bowl.obj, transform: {position: [0.12, 0, 0.3]}}",
         f"hydra.run.dir={run}"], cwd=tmp_path)
    m = json.loads((run / "metrics.json").read_text())
    assert m["scene"] == "my_scene"
    import trimesh

    static = trimesh.load(run / "static_mesh.ply")
    assert static.bounds[1][2] > 0.37  # the bowl's rim, 8 cm over the table top at 0.3 m
