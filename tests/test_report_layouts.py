"""raf-report's layouts and the sweep summary on jobs written by hand (no simulation): which
layout a sweep gets from its swept keys, what each page says, and how unfinished jobs show."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from raf.experiments.callbacks import write_summary
from raf.experiments.report import choose_layout, main
from raf.experiments.sweep import load_jobs, swept_keys


def _job(sweep, number, overrides, penetration=0.0, inter=0.0, wall=2.0, stopped=False):
    d = sweep / f"{number}_job"
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in ["scene=block_drop", *overrides,
                                                                                "output.rerun=false"]))
    (d / ".hydra" / "config.yaml").write_text("scene: {name: block_drop}\nablation: {name: none}\naccuracy: {name: draft}\n")
    if stopped:
        (d / "failure.json").write_text(json.dumps({"solver": "mpm", "step": 3, "time_s": 0.1, "detail": "non-finite"}))
        return d
    ablation = next((o.split("=")[1] for o in overrides if o.startswith("ablation=")), "none")
    m = {"scene": "block_drop", "ablation": ablation, "accuracy": "draft", "device": "cpu", "complete": True,
         "timing": {"wall_s": wall, "wall_s_per_sim_s": wall, "substeps": 100, "stages_s": {"mpm": wall / 2}},
         "penetration": {"max_m": penetration, "fraction": 0.0, "inter_body": {"a|b": inter}},
         "momentum": {"relative_error": 1e-6}, "covariance": {"relative_error_mean": 0.01},
         "provenance": {"raf": {"commit": "0123456789abcdef", "dirty": False}}}
    (d / "metrics.json").write_text(json.dumps(m))
    np.savez(d / "trajectory.npz", meta=json.dumps({"dx": 0.01}))
    return d


def test_an_ablation_sweep_gets_categories_with_the_change_against_none(tmp_path):
    sweep = tmp_path / "sweep"
    _job(sweep, 0, ["ablation=none"], penetration=0.001, inter=0.0)
    _job(sweep, 1, ["ablation=no_coupling"], penetration=0.001, inter=0.88)
    _job(sweep, 2, ["ablation=no_static_mesh"], penetration=0.15, inter=0.0)
    _job(sweep, 3, ["ablation=no_recoupling"], stopped=True)
    jobs = load_jobs([sweep])
    assert swept_keys(jobs) == ["ablation"] and choose_layout(["ablation"], jobs) == "ablation"
    out = tmp_path / "rep"
    assert main([str(sweep), "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert md.startswith("# ablations (block_drop)")
    # in words with units, and the change against none: 88 % of a's particles in b without coupling
    assert "| inter-body penetration, largest pair (%) | 0 | 88 (+88) | 0 (+0) |" in md
    assert "| deepest particle in M_static (mm) | 1 | 1 (+0, +0%) | 150 (+149, +14900%) |" in md
    assert "| 3 | 3_job | stopped | mpm at step 3 (t = 0.1 s): non-finite |" in md  # listed with its cause
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "<img" in html  # self-contained
    assert (out / "ablations.svg").stat().st_size > 0 and (out / "ablations.png").stat().st_size > 0


def test_a_numeric_sweep_is_an_axis_sorted_by_value(tmp_path):
    sweep = tmp_path / "sweep"
    for n, e in enumerate(["1e6", "1e4", "1e5"]):
        _job(sweep, n, [f"scene.dynamic.block.material.youngs_modulus={e}"], wall=float(n + 1))
    out = tmp_path / "rep"
    assert main([str(sweep), "--out", str(out)]) == 0
    assert "layout: parameter" in (out / "report.md").read_text().lower()
    t = pd.read_csv(out / "report.csv")
    assert list(t["scene.dynamic.block.material.youngs_modulus"]) == [1e6, 1e4, 1e5]  # by job number
    assert (out / "parameter.svg").is_file()


def test_two_swept_keys_make_a_map(tmp_path):
    sweep = tmp_path / "sweep"
    _job(sweep, 0, ["scene.dynamic.block.material.youngs_modulus=1e4", "accuracy.dt_scale=1.0"])
    _job(sweep, 1, ["scene.dynamic.block.material.youngs_modulus=1e6", "accuracy.dt_scale=4.0"], stopped=True)
    _job(sweep, 2, ["scene.dynamic.block.material.youngs_modulus=1e6", "accuracy.dt_scale=1.0"])
    jobs = load_jobs([sweep])
    assert choose_layout(swept_keys(jobs), jobs) == "map"
    out = tmp_path / "rep"
    assert main([str(sweep), "--out", str(out)]) == 0
    assert (out / "map.svg").is_file() and "| 1 | 1_job | stopped |" in (out / "report.md").read_text()
    # one swept key of the accuracy group alone is a refinement ladder
    assert choose_layout(["accuracy.dt_scale"], jobs) == "accuracy"


@pytest.mark.parametrize("n", [12])
def test_the_summary_sorts_jobs_by_number_and_marks_the_unfinished(tmp_path, n):
    sweep = tmp_path / "sweep"
    for k in range(n):
        _job(sweep, k, [f"accuracy.dt_scale={1 + k}"], stopped=(k == 10))
    (sweep / "multirun.yaml").write_text("hydra:\n  overrides:\n    task:\n    - accuracy.dt_scale="
                                         + ",".join(str(1 + k) for k in range(n + 2)) + "\n")
    table, line = write_summary(sweep)
    assert list(table["job"]) == list(range(n))  # 0, 1, 2, ... 10, 11, not 0, 1, 10, 11, 2
    assert table.loc[10, "status"] == "stopped" and "mpm at step 3" in table.loc[10, "cause"]
    assert "accuracy.dt_scale" in table.columns and "inter_body_max" in table.columns
    # 12 of 14 finished; the two left take the mean finished job's 2 s each
    assert line.startswith("12 of 14 jobs finished; 11 complete, 1 stopped, 0 interrupted; about 0.1 min left")
    md = (sweep / "summary.md").read_text()
    assert line in md and "inter-body penetration, largest pair (%)" in md
