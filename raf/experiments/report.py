"""``raf-report``: a multirun (or several run directories) -> ``results/<experiment>/``.

    raf-report multirun/gs_drop/<time> --out results/accuracy_vs_time/gs_drop

Writes ``report.md`` (a table: preset, dx, substeps, device, wall seconds per simulated second and
per stage, penetration, momentum and covariance errors and the trajectory error against the
reference run, and the RAF commit that made each row),
``report.csv``, and plots: ``pareto.png`` (trajectory error against wall time per simulated
second), ``convergence_dx.png`` and ``convergence_substeps.png``. The reference is ``--reference``,
else the run with accuracy=reference, else the finest dx (the report says which). Runs that
stopped early (a ``failure.json``, no metrics) are listed with their solver, step and cause;
runs interrupted by a signal (``interrupted.json``, metrics of the frames they wrote) are listed
apart and kept out of the table, whose errors compare whole runs. The report warns when its rows
come from more than one commit or device.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def _runs(paths) -> list[Path]:
    runs = []
    for p in map(Path, paths):
        if (p / "metrics.json").is_file():
            runs.append(p)
        else:
            runs += sorted(q.parent for q in p.glob("*/metrics.json"))
    return runs


def _complete(run: Path) -> bool:
    return bool(json.loads((run / "metrics.json").read_text()).get("complete", True))


def commit_of(m: dict) -> str:
    """A run's RAF commit (short), ``+dirty`` when its checkout had changes; ``?`` if unknown."""
    raf = (m.get("provenance") or {}).get("raf") or {}
    c = raf.get("commit")
    return "?" if not c else c[:10] + ("+dirty" if raf.get("dirty") else "")


def device_of(m: dict) -> str:
    """The device a run used, with the GPU's name where it had one."""
    gpu = (m.get("provenance") or {}).get("gpu")
    return f"{m['device']} ({gpu['name']})" if gpu else str(m["device"])


def _stopped(paths) -> list[tuple[Path, dict]]:
    """Runs of the sweep that stopped early (a ``failure.json`` and no metrics.json)."""
    found = []
    for p in map(Path, paths):
        cands = [p] if (p / "failure.json").is_file() else sorted(q.parent for q in p.glob("*/failure.json"))
        found += [(c, json.loads((c / "failure.json").read_text())) for c in cands if not (c / "metrics.json").exists()]
    return found


def _accuracy_of(run: Path) -> str:
    """The accuracy preset of a run that has no metrics.json, from the config Hydra saved."""
    cfg = run / ".hydra" / "config.yaml"
    if cfg.is_file():
        from omegaconf import OmegaConf

        return str(OmegaConf.load(cfg).accuracy.name)
    return "?"


def build_table(runs: list[Path], reference: Path | None):
    import pandas as pd

    from raf.metrics.reference import trajectory_error

    metrics = {r: json.loads((r / "metrics.json").read_text()) for r in runs}
    dx = {r: float(_meta(r)["dx"]) for r in runs}
    if reference is None:
        refs = [r for r in runs if metrics[r]["accuracy"] == "reference"]
        reference = refs[0] if refs else min(runs, key=lambda r: dx[r])
    rows = []
    for r in runs:
        m = metrics[r]
        err = {"chamfer_mean_m": 0.0, "com_max_m": 0.0} if r.resolve() == Path(reference).resolve() \
            else trajectory_error(r, reference)
        rows.append({"run": r.name, "scene": m["scene"], "ablation": m["ablation"], "accuracy": m["accuracy"],
                     "dx_m": dx[r], "substeps": m["timing"]["substeps"], "device": device_of(m), "commit": commit_of(m),
                     "wall_s": round(m["timing"]["wall_s"], 2), "wall_s_per_sim_s": round(m["timing"]["wall_s_per_sim_s"], 2),
                     "penetration_max_m": m["penetration"]["max_m"], "momentum_error": m["momentum"]["relative_error"],
                     "covariance_error_mean": m["covariance"]["relative_error_mean"],
                     "chamfer_mean_m": err["chamfer_mean_m"], "com_max_m": err["com_max_m"],
                     # the per-stage breakdown of the wall time (abstraction, each solver, recoupling, ...)
                     **{f"{k}_s": round(v, 2) for k, v in m["timing"].get("stages_s", {}).items()}})
    return pd.DataFrame(rows).sort_values("dx_m", ascending=False), Path(reference)


def _meta(run: Path) -> dict:
    with np.load(run / "trajectory.npz", allow_pickle=False) as d:
        return json.loads(str(d["meta"]))


def _plot(table, x, y, path: Path, title: str, logx=True) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.6), dpi=120)
    t = table[table[y] > 0]
    ax.plot(t[x], t[y], "o-")
    for _, r in t.iterrows():
        ax.annotate(r["accuracy"], (r[x], r[y]), textcoords="offset points", xytext=(4, 4), fontsize=8)
    if logx:
        ax.set_xscale("log")
    if len(t):
        ax.set_yscale("log")
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_report(table, reference: Path, out: Path, name: str, stopped=(), interrupted=()) -> None:
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "report.csv", index=False)
    scene = ", ".join(sorted(set(table["scene"])))
    _plot(table, "wall_s_per_sim_s", "chamfer_mean_m", out / "pareto.png", f"{scene}: error against time")
    _plot(table, "dx_m", "chamfer_mean_m", out / "convergence_dx.png", f"{scene}: error against dx")
    _plot(table, "substeps", "chamfer_mean_m", out / "convergence_substeps.png", f"{scene}: error against substeps")
    devices = ", ".join(sorted(set(table["device"])))
    text = [f"# {name}: what accuracy costs in time ({scene})", "",
            f"Reference run: `{reference.name}` (accuracy {table[table['run'] == reference.name]['accuracy'].iloc[0]}). "
            f"Device: {devices}. Trajectory errors (raf/metrics/reference.py): `chamfer_mean_m` is the mean over "
            "frames of the symmetric Chamfer distance of each asset's Gaussian centres (or particles) to the "
            "reference's, the worst asset; `com_max_m` the largest centre-of-mass (or body origin) distance.", "",
            *mixed_provenance_warning(table),
            table.to_markdown(index=False), "", "![error against time](pareto.png)", "",
            "![error against dx](convergence_dx.png) ![error against substeps](convergence_substeps.png)", ""]
    if stopped:  # a preset that blew up is a result too: say so instead of leaving it out
        text += ["## Runs that stopped early", "", "| run | accuracy | solver | step | time s | detail |",
                 "|---|---|---|---|---|---|"]
        for run, f in stopped:
            acc = _accuracy_of(run)
            text.append(f"| {run.name} | {acc} | {f['solver']} | {f['step']} | {f['time_s']:.4g} | {f['detail']} |")
        text.append("")
    if interrupted:  # incomplete runs: their metrics cover only the frames they wrote
        text += ["## Runs interrupted before the end (not in the table)", "",
                 "| run | accuracy | signal | after frame | simulated s | commit |", "|---|---|---|---|---|---|"]
        for run in interrupted:
            m = json.loads((run / "metrics.json").read_text())
            i = m.get("interrupted") or {}
            text.append(f"| {run.name} | {m['accuracy']} | {i.get('signal', '?')} | {i.get('step', '?')} | "
                        f"{i.get('sim_time_s', float('nan')):.4g} | {commit_of(m)} |")
        text.append("")
    (out / "report.md").write_text("\n".join(text))


def mixed_provenance_warning(table) -> list[str]:
    """Report lines that warn when the rows of the table come from several commits or devices."""
    lines = []
    for col, what in (("commit", "RAF commits"), ("device", "devices")):
        vals = sorted(set(table[col]))
        if len(vals) > 1:
            lines.append(f"**Warning: the rows come from {len(vals)} {what} ({', '.join(vals)}); "
                         "they are not one measurement.**")
    return lines + [""] if lines else []


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="raf-report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="multirun directories or run directories")
    ap.add_argument("--reference", type=Path, help="the reference run directory (default: accuracy=reference, else finest dx)")
    ap.add_argument("--out", type=Path, required=True, help="results folder to write, e.g. results/accuracy_vs_time/gs_drop")
    ap.add_argument("--name", default="accuracy_vs_time", help="the experiment's name in the report's title")
    ap.add_argument("--stability", nargs=2, metavar=("X_KEY", "Y_KEY"),
                    help="a stability map over two swept config keys instead (e.g. "
                         "scene.dynamic.block.material.youngs_modulus accuracy.dt_scale)")
    args = ap.parse_args(argv)
    from raf.errors import RafError

    if args.stability:
        from raf.experiments.stability import stability_map

        runs = [p for d in args.runs for p in ([Path(d)] if (Path(d) / "trajectory.npz").is_file()
                                                 else sorted(q.parent for q in Path(d).glob("*/trajectory.npz")))]
        if not runs:
            print(f"raf-report: error: no run directory with a trajectory.npz under {args.runs}", file=sys.stderr)
            return 1
        t = stability_map(runs, *args.stability, args.out, args.name)
        print(f"raf-report: {len(t)} runs, {dict(t['outcome'].value_counts())} -> {args.out}/stability.md")
        return 0
    found = _runs(args.runs)
    runs = [r for r in found if _complete(r)]
    interrupted = [r for r in found if not _complete(r)]
    if not runs:
        print(f"raf-report: error: no finished run (a metrics.json, not interrupted) under {args.runs}"
              + (f"; {len(interrupted)} interrupted" if interrupted else ""), file=sys.stderr)
        return 1
    try:
        table, ref = build_table(runs, args.reference)
    except RafError as exc:
        print(f"raf-report: error: {exc}", file=sys.stderr)
        return 1
    stopped = _stopped(args.runs)
    write_report(table, ref, args.out, args.name, stopped, interrupted)
    for line in mixed_provenance_warning(table)[:-1]:
        print(f"raf-report: {line.strip('*')}", file=sys.stderr)
    print(f"raf-report: {len(table)} runs" + (f" ({len(stopped)} more stopped early)" if stopped else "")
          + (f" ({len(interrupted)} interrupted, listed apart)" if interrupted else "")
          + f", reference {ref.name} -> {args.out}/report.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
