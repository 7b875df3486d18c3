"""raf-report and the trajectory error against a reference run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from raf.metrics.reference import chamfer

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def test_chamfer_distance():
    a = np.random.default_rng(0).uniform(size=(500, 3))
    assert chamfer(a, a) == 0.0
    # a rigid shift by s moves every nearest neighbour by at most s: 0 < d <= s
    d = chamfer(a, a + [0.01, 0, 0])
    assert 0 < d <= 0.01 + 1e-12


@pytest.mark.slow
def test_accuracy_experiment_and_report(tmp_path):
    sweep, out = tmp_path / "sweep", tmp_path / "results"
    r = subprocess.run([str(BIN / "raf-sim"), "-m", "+experiment=accuracy_vs_time", "scene=block_drop",
                        "scene.duration=0.2", "accuracy=draft,default", f"hydra.sweep.dir={sweep}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    r = subprocess.run([str(BIN / "raf-report"), str(sweep), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    t = pd.read_csv(out / "report.csv").set_index("accuracy")
    # no accuracy=reference run in this sweep: the finest dx (default) is the reference
    assert "reference 1_none_default" in r.stdout
    assert t.loc["default", "chamfer_mean_m"] == 0.0
    assert 0 < t.loc["draft", "chamfer_mean_m"] < 0.02 and np.isfinite(t.loc["draft", "com_max_m"])
    assert t.loc["draft", "timing.wall_s_per_sim_s"] < t.loc["default", "timing.wall_s_per_sim_s"]  # coarser is cheaper
    assert t.loc["default", "mpm_s"] > 0 and "abstraction_s" in t.columns  # the per-stage breakdown
    for f in ("report.md", "report.html", "pareto.png", "pareto.svg", "convergence_dx.png", "convergence_substeps.svg"):
        assert (out / f).stat().st_size > 0
    assert "| draft" in (out / "report.md").read_text() and "layout accuracy" in r.stdout
    # a preset that stopped early (failure.json, no metrics.json) is listed, not left out
    stopped = sweep / "2_none_high"
    stopped.mkdir()
    (stopped / "failure.json").write_text(json.dumps({"solver": "sph", "step": 8, "time_s": 0.2667,
                                                       "detail": "CFL needs 25874 substeps (max 5000)"}))
    r = subprocess.run([str(BIN / "raf-report"), str(sweep), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0 and "(1 more stopped early)" in r.stdout
    rep = (out / "report.md").read_text()
    assert "## Jobs that did not complete" in rep
    assert "| 2 | 2_none_high | stopped | sph at step 8 (t = 0.2667 s): CFL needs 25874" in rep
    # a reference of another scene is an error naming both
    other = tmp_path / "other"
    subprocess.run([str(BIN / "raf-sim"), "accuracy=draft", "scene.duration=0.05", "output.rerun=false",
                    "output.usd=false", f"hydra.run.dir={other}"], cwd=ROOT, check=True, capture_output=True, timeout=600)
    r = subprocess.run([str(BIN / "raf-report"), str(sweep), "--reference", str(other), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "is scene 'block_drop', its reference" in r.stderr


@pytest.mark.slow
def test_stability_map_sweep(tmp_path):
    """A sweep past the CFL limit: at 4x the rule's substep the elastic block blows up, and that is
    detected, reported (failure.json) and mapped as 'stopped' instead of crashing the sweep (it
    used to read outside the grid and segfault); at the rule's own substep it is stable."""
    sweep, out = tmp_path / "sweep", tmp_path / "map"
    r = subprocess.run([str(BIN / "raf-sim"), "-m", "+experiment=stability_map",
                        "scene.dynamic.block.material.youngs_modulus=1e5", "accuracy.dt_scale=1.0,4.0",
                        f"hydra.sweep.dir={sweep}"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    r = subprocess.run([str(BIN / "raf-report"), str(sweep), "--stability", "scene.dynamic.block.material.youngs_modulus",
                        "accuracy.dt_scale", "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    t = pd.read_csv(out / "stability.csv").set_index("accuracy.dt_scale")
    assert t.loc[1.0, "outcome"] == "stable" and t.loc[4.0, "outcome"] == "stopped"
    assert t.loc[4.0, "detail"].startswith("mpm at step")
    assert (out / "stability_map.png").stat().st_size > 0
