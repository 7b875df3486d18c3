"""Stability maps: how every job of a sweep ended, placed on two of its config keys.

A job is ``stopped`` when it left failure.json (a detected blow-up, with solver and step),
``unstable`` when it finished but its particle energy (kinetic + potential) grew by more than
10 % of its start, or a particle ended more than two spacings inside M_static, and ``stable``
otherwise. The map draws them over the two swept keys (a numeric part of a key indexes a list),
with the CFL rule's own choice (accuracy.dt_scale = 1) as a line when dt_scale is one of them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from raf.io.trajectory import Trajectory

COLOURS = {"stable": "tab:green", "unstable": "tab:orange", "stopped": "tab:red"}
G = 9.81


def _get(cfg: dict, key: str):
    """A dotted config key; a numeric part indexes a list (scene.dynamic.block.velocity.2)."""
    for part in key.split("."):
        cfg = cfg[int(part)] if isinstance(cfg, list) else cfg[part]
    return cfg


def classify(run_dir: Path) -> dict:
    run_dir = Path(run_dir)
    traj = Trajectory.load(run_dir)
    out = {"run": run_dir.name, "outcome": "stable", "detail": ""}
    if (run_dir / "failure.json").is_file():
        f = json.loads((run_dir / "failure.json").read_text())
        out.update(outcome="stopped", detail=f"{f['solver']} at step {f['step']}: {f['detail']}")
        return out | {"cfg": traj.meta["config"]}
    m = traj.mass.astype(np.float64)

    def energy(k):
        v, x = traj.v[k].astype(np.float64), traj.x[k].astype(np.float64)
        return float((0.5 * m * (v**2).sum(1)).sum() + (m * G * x[:, 2]).sum())

    e0 = energy(0)
    growth = max(energy(k) for k in range(len(traj.times))) - e0
    metrics = json.loads((run_dir / "metrics.json").read_text())
    if growth > 0.1 * abs(e0) or metrics["penetration"]["max_spacing"] > 2.0:
        out.update(outcome="unstable", detail=f"energy +{growth:.3g} J, penetration {metrics['penetration']['max_spacing']:.2f} spacings")
    return out | {"cfg": traj.meta["config"]}


def draw_outcomes(ax, xs, ys, outcomes: list[str], x_key: str, y_key: str) -> None:
    """How each job ended, on the plane of two swept keys: a marker per job in its outcome's colour
    (COLOURS; "unfinished" and "not judged" for jobs without a verdict), the CFL rule's own
    substep as a line where a key is accuracy.dt_scale, log axes over a decade or more."""
    from raf.experiments import plots

    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    for outcome, colour in list(COLOURS.items()) + [("unfinished", "lightgrey"), ("not judged", "white")]:
        sel = np.array([o == outcome for o in outcomes], bool)
        if sel.any() or outcome in COLOURS:
            ax.scatter(xs[sel], ys[sel], c=colour, s=60, label=outcome, edgecolors="k")
    for k, key, vals in (("x", x_key, xs), ("y", y_key, ys)):
        if key.endswith("dt_scale"):
            (ax.axhline if k == "y" else ax.axvline)(1.0, color="tab:blue", ls="--", label="CFL rule's dt")
        if len(vals) and (vals > 0).all() and vals.max() / vals.min() >= 10:
            plots.log_axis(ax, k, vals)
    ax.set_xlabel(plots.key_label(x_key))
    ax.set_ylabel(plots.key_label(y_key))


def stability_map(runs: list[Path], x_key: str, y_key: str, out: Path, name: str):
    import pandas as pd

    from raf.experiments import plots

    rows = []
    for r in runs:
        c = classify(r)
        rows.append({x_key: float(_get(c["cfg"], x_key)), y_key: float(_get(c["cfg"], y_key)), "outcome": c["outcome"],
                     "detail": c["detail"], "run": c["run"], "scene": c["cfg"]["scene"]["name"]})
    table = pd.DataFrame(rows).sort_values([x_key, y_key])
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "stability.csv", index=False)
    fig, ax = plots.figure(5.5, 4.0)
    draw_outcomes(ax, table[x_key].to_numpy(float), table[y_key].to_numpy(float), list(table["outcome"]), x_key, y_key)
    ax.set_title(f"{name}: {', '.join(sorted(set(table['scene'])))}")
    plots.legend_outside(ax)
    plots.save(fig, out / "stability_map.png")
    text = [f"# {name}", "", f"Each job of the sweep over `{x_key}` and `{y_key}` (raf/experiments/stability.py): stopped = a "
            "blow-up was detected and reported (failure.json), unstable = finished with particle energy up by more "
            "than 10 % or particles over two spacings inside M_static, stable = neither.", "",
            table.to_markdown(index=False), "", "![stability map](stability_map.png)", ""]
    (out / "stability.md").write_text("\n".join(text))
    return table
