"""``raf-report``: any sweep (or several run directories) -> a report page in ``results/<experiment>/``.

    raf-report multirun/gs_drop/<time> --out results/ablations/gs_drop

It reads which keys the jobs swept (their .hydra/overrides.yaml, raf/experiments/sweep.py) and
lays the report out for them:

  accuracy    accuracy presets or a refinement ladder (accuracy.dx, accuracy.dt_scale, ...): the
              trajectory error against the reference run as convergence plots (dx, substeps) with
              the observed order and a slope guide, and against wall time per simulated second
  ablation    ablations side by side: every metric as bars, and a table with the change
              against ``none``
  parameter   one numeric key: every metric against it
  map         two keys: the outcome of every job on the plane of the two (stable, unstable or
              stopped: raf/experiments/stability.py), and the wall time and penetration there
  categories  anything else: each combination of the swept values as a category

``--layout`` picks one by hand. Each writes ``report.md`` and a self-contained ``report.html``
(the figures inside it), ``report.csv`` (SI units, the metrics.json keys) and every figure as
PNG and SVG. Jobs that stopped early (failure.json: solver, step and cause), were interrupted
(interrupted.json) or have not finished are listed with their cause and kept out of the
figures. The report warns when its rows come from more than one commit or device.
"""

from __future__ import annotations

import argparse
import base64
import re
import sys
from pathlib import Path

import numpy as np

from raf.experiments import plots
from raf.io.trajectory import Trajectory
from raf.experiments.sweep import METRICS, Job, job_row, label, load_jobs, numeric, readable, scaled, swept_keys

LAYOUTS = ("accuracy", "ablation", "parameter", "map", "categories")
DEFAULT_NAMES = {"accuracy": "accuracy_vs_time", "ablation": "ablations", "parameter": "parameter_sweep", "map": "map",
                 "categories": "sweep"}
# the metrics an ablation or parameter report draws, in this order (those no job has are skipped)
FIGURE_METRICS = ["penetration.max_m", "inter_body_max", "penetration.visible_gaussians.max_m", "momentum.relative_error",
                  "covariance.relative_error_mean", "energy.max_rise_fraction", "timing.wall_s_per_sim_s"]
ACCURACY_KEY = re.compile(r"^accuracy(\.|$)")


def mixed_provenance_warning(table) -> list[str]:
    """Report lines that warn when the rows of the table come from several commits or devices."""
    lines = []
    for col, what in (("commit", "RAF commits"), ("device", "devices")):
        vals = sorted(set(table[col]))
        if len(vals) > 1:
            lines.append(f"**Warning: the rows come from {len(vals)} {what} ({', '.join(vals)}); "
                         "they are not one measurement.**")
    return lines + [""] if lines else []


def choose_layout(swept: list[str], jobs: list[Job]) -> str:
    if not swept or all(ACCURACY_KEY.match(k) for k in swept):
        return "accuracy"
    if swept == ["ablation"]:
        return "ablation"
    if len(swept) == 1 and numeric(j.overrides.get(swept[0]) for j in jobs):
        return "parameter"
    if len(swept) == 2:
        return "map"
    return "categories"


# ---- the table ---------------------------------------------------------------------------
def job_table(jobs: list[Job], swept: list[str]):
    """One row per finished job: its name, swept values, scene, ablation, accuracy, dx, device,
    commit and every scalar metric in SI units, plus the per-stage wall times."""
    import pandas as pd

    return pd.DataFrame([{"run": j.dir.name, "job": j.number, **job_row(j, swept), "dx_m": float(Trajectory.read_meta(j.dir)["dx"]),
                          **{f"{k}_s": round(v, 3) for k, v in j.metrics["timing"].get("stages_s", {}).items()}}
                         for j in jobs])


# ---- the layouts -------------------------------------------------------------------------
def _present(table, keys):
    return [k for k in keys if k in table and table[k].notna().any()]


def _panels(n: int):
    """A figure with n small panels, three to a row; returns it and its axes."""
    cols = min(3, n) or 1
    rows = int(np.ceil(n / cols)) or 1
    fig, _ = plots.figure(3.0 * cols, 2.4 * rows)
    fig.clf()
    return fig, [fig.add_subplot(rows, cols, i + 1) for i in range(n)]


def _bars(table, categories: list[str], colours: list[str], keys: list[str], path: Path, title: str) -> list[Path]:
    """One panel of bars per metric, a bar per category, in the category's colour."""
    keys = _present(table, keys)
    fig, axes = _panels(len(keys))
    for ax, k in zip(axes, keys):
        vals = [scaled(k, v) if v is not None and np.isfinite(v) else np.nan for v in table[k]]
        ax.bar(range(len(vals)), np.nan_to_num(vals), color=colours)
        ax.set_xticks(range(len(vals)), categories, rotation=30, ha="right", fontsize=7)
        ax.set_title(label(k), fontsize=8)
        ax.grid(True, axis="y", alpha=0.3)
        finite = [v for v in vals if np.isfinite(v)]
        top = max(finite, default=0.0)
        ax.set_ylim(min(0.0, min(finite, default=0.0)), top * 1.2 if top > 0 else 1.0)  # room for the labels
        for x, v in enumerate(vals):  # the value over its bar, so a zero is seen as one
            ax.annotate(f"{v:.3g}" if np.isfinite(v) else "n/a", (x, np.nan_to_num(v)), textcoords="offset points",
                        xytext=(0, 2), ha="center", fontsize=6)
    fig.suptitle(title, fontsize=9)
    return plots.save(fig, path)


def ablation_layout(table, out: Path, title: str):
    order = ["none", "no_coupling", "no_static_mesh", "no_recoupling"]
    table = table.sort_values("ablation", key=lambda s: [order.index(a) if a in order else 99 for a in s])
    cats = list(table["ablation"])
    figs = _bars(table, cats, [plots.colour_for(a, i) for i, a in enumerate(cats)], FIGURE_METRICS,
                 out / "ablations.png", f"{title}: ablations side by side")
    keys = _present(table, [k for k in METRICS if k in table])
    lines = ["| metric | " + " | ".join(cats) + " |", "|---|" + "---|" * len(cats)]
    base = table[table["ablation"] == "none"]
    for k in keys:
        cells = []
        for _, r in table.iterrows():
            v = scaled(k, r[k])
            cell = "n/a" if v is None or not np.isfinite(v) else f"{v:.4g}"
            if len(base) and r["ablation"] != "none" and v is not None and np.isfinite(v):
                b = scaled(k, base[k].iloc[0])
                if b is not None and np.isfinite(b):
                    cell += f" ({v - b:+.3g}" + (f", {v / b - 1:+.0%})" if b != 0 else ")")
            cells.append(cell)
        lines.append(f"| {label(k)} | " + " | ".join(cells) + " |")
    text = ["Each column is one ablation of the same scene (`conf/ablation/`); in brackets, the change against "
            "`none` (absolute, and relative where `none` is not zero).", "", *lines, ""]
    return text, figs, table


def parameter_layout(table, key: str, out: Path, title: str):
    table = table.assign(_x=[float(v) for v in table[key]]).sort_values("_x")
    keys = _present(table, FIGURE_METRICS)
    fig, axes = _panels(len(keys))
    x = table["_x"].to_numpy()
    logx = bool((x > 0).all() and x.max() / x.min() >= 10)
    for ax, k in zip(axes, keys):
        y = np.array([scaled(k, v) if v is not None else np.nan for v in table[k]], float)
        ax.plot(x, y, "o-", color=plots.CYCLE[0], ms=4)
        if logx:
            plots.log_axis(ax, "x", x)
        ax.set_xlabel(plots.key_label(key), fontsize=7)
        ax.set_title(label(k), fontsize=8)
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{title}: against {key}", fontsize=9)
    figs = plots.save(fig, out / "parameter.png")
    return [f"Every metric against `{key}`, one job per value.", ""], figs, table.drop(columns="_x")


def map_layout(table, jobs: list[Job], keys: list[str], out: Path, title: str):
    from raf.errors import RafError
    from raf.experiments.stability import classify, draw_outcomes

    xk, yk = keys
    placed = []  # (run, x, y, outcome) of every job with both keys
    for j in jobs:
        try:
            x, y = float(j.overrides[xk]), float(j.overrides[yk])
        except (KeyError, ValueError):
            continue
        if j.failure is not None:
            outcome = "stopped"
        elif j.status != "complete":
            outcome = "unfinished"
        else:
            try:
                outcome = classify(j.dir)["outcome"]
            except (RafError, OSError, KeyError, ValueError):  # no full trajectory to judge it by
                outcome = "not judged"
        placed.append((j.dir.name, x, y, outcome))
    fig, ax = plots.figure(5.5, 4.0)
    draw_outcomes(ax, [p[1] for p in placed], [p[2] for p in placed], [p[3] for p in placed], xk, yk)
    for n, x, y, _ in placed:
        row = table[table["run"] == n]
        if len(row) and row["timing.wall_s_per_sim_s"].notna().all():
            ax.annotate(f"{row['timing.wall_s_per_sim_s'].iloc[0]:.3g}", (x, y), textcoords="offset points", xytext=(6, 4),
                        fontsize=7)
    ax.set_title(f"{title}: how each job ended (beside it: {label('timing.wall_s_per_sim_s')})")
    plots.legend_outside(ax)
    figs = plots.save(fig, out / "map.png")
    outcome = {p[0]: p[3] for p in placed}
    table = table.assign(outcome=[outcome.get(n, "?") for n in table["run"]])
    return [f"Each job on `{xk}` and `{yk}`: stable, unstable (finished with energy up by over 10 % or particles "
            "over two spacings inside M_static) or stopped (a blow-up detected and reported).", ""], figs, table


def categories_layout(table, keys: list[str], out: Path, title: str):
    cats = [", ".join(f"{k.split('.')[-1]}={r[k]}" for k in keys) for _, r in table.iterrows()]
    figs = _bars(table, cats, [plots.colour_for(c, i) for i, c in enumerate(cats)], FIGURE_METRICS, out / "categories.png",
                 title)
    return [f"Each combination of {', '.join(f'`{k}`' for k in keys)} as one category.", ""], figs, table


def accuracy_layout(table, jobs: list[Job], reference: Path | None, out: Path, title: str):
    from raf.metrics.reference import trajectory_error

    by_run = {j.dir.name: j for j in jobs}
    if reference is None:
        refs = [j.dir for j in jobs if j.metrics["accuracy"] == "reference"]
        reference = refs[0] if refs else by_run[table.sort_values("dx_m")["run"].iloc[0]].dir
    reference = Path(reference)
    errs = []
    for n in table["run"]:
        d = by_run[n].dir
        errs.append({"chamfer_mean_m": 0.0, "com_max_m": 0.0} if d.resolve() == reference.resolve()
                    else trajectory_error(d, reference))
    table = table.assign(chamfer_mean_m=[e["chamfer_mean_m"] for e in errs], com_max_m=[e["com_max_m"] for e in errs])
    table = table.sort_values(["dx_m", "timing.substeps"], ascending=[False, True])
    is_ref = [by_run[n].dir.resolve() == reference.resolve() for n in table["run"]]
    others = table[[not r for r in is_ref]]
    ref_row = table[is_ref]
    figs, orders = [], {}
    for x, name, what in (("timing.wall_s_per_sim_s", "pareto", "wall time per simulated second"),
                          ("dx_m", "convergence_dx", "grid spacing dx"), ("timing.substeps", "convergence_substeps",
                                                                             "substeps")):
        fig, ax = plots.figure(5.0, 4.2)
        xlab = {"dx_m": "grid spacing dx (mm)", "timing.substeps": "substeps of the run"}.get(x, label(x))
        xs_all = []
        for k, marker in (("chamfer_mean_m", "o"), ("com_max_m", "s")):
            t = others[others[k] > 0]
            xv = t[x].to_numpy(float) * (1e3 if x == "dx_m" else 1.0)
            yv = t[k].to_numpy(float) * 1e3
            xs_all += list(xv)
            ax.plot(xv, yv, marker + "-", color=plots.CYCLE[0 if k == "chamfer_mean_m" else 1], label=label(k), ms=5)
            # each point named by its preset, or by its dx where the ladder keeps one preset
            # (on the first measure only: the second's points share them)
            names = t["accuracy"] if t["accuracy"].nunique() > 1 else [f"{d * 1e3:.3g} mm" for d in t["dx_m"]]
            for xx, yy, a in zip(xv, yv, names) if k == "chamfer_mean_m" else ():
                ax.annotate(a, (xx, yy), textcoords="offset points", xytext=(4, 4), fontsize=7)
            # an order needs the measure's x to vary: substeps capped by a solver's largest dt
            # (pbd_max_dt, rigid_max_dt) hardly change along a dx ladder
            varies = len(xv) >= 2 and xv.max() / max(xv.min(), 1e-300) >= 1.5
            if x != "timing.wall_s_per_sim_s" and len(t) >= 2 and varies:
                # order in dx: error ~ dx^p; in substeps (~1/dt): error ~ n^-p
                p = plots.observed_order(xv, yv)
                if p is not None:
                    orders[(k, x)] = (p if x == "dx_m" else -p, plots.fit_r2(xv, yv))
                    plots.slope_guide(ax, xv, yv, p, f"order {orders[(k, x)][0]:.2f}",
                                      plots.CYCLE[0 if k == "chamfer_mean_m" else 1], at_start=k == "com_max_m")
        if len(ref_row):  # the reference has no error against itself: where it stands, as a line
            rx = float(ref_row[x].iloc[0]) * (1e3 if x == "dx_m" else 1.0)
            ref_name = ref_row["accuracy"].iloc[0] if table["accuracy"].nunique() > 1 else \
                f"dx {float(ref_row['dx_m'].iloc[0]) * 1e3:.3g} mm"
            ax.axvline(rx, color="grey", ls=":", lw=1.0, label=f"reference ({ref_name})")
            xs_all.append(rx)
        if xs_all:
            plots.log_axis(ax, "x", xs_all)
        ys = [v * 1e3 for k in ("chamfer_mean_m", "com_max_m") for v in others[k] if v > 0]
        if ys:
            plots.log_axis(ax, "y", ys)
        ax.set_xlabel(xlab)
        ax.set_ylabel("error against the reference (mm)")
        ax.set_title(f"error against {what}")
        plots.legend_outside(ax, below=True)
        figs += plots.save(fig, out / f"{name}.png")
    ref_acc = ref_row["accuracy"].iloc[0] if len(ref_row) else "?"
    text = [f"Reference run: `{reference.name}` (accuracy {ref_acc}). Trajectory errors (raf/metrics/reference.py): "
            "the Chamfer error is the mean over frames of the symmetric Chamfer distance of each asset's Gaussian "
            "centres (or particles) to the reference's, the worst asset; the centre-of-mass error the largest "
            "distance of an asset's centre of mass (or body origin) from the reference's.", ""]
    if orders:
        text += ["Observed orders of convergence (least-squares slope of log error against log dx, or against log "
                 "substeps with the sign turned, over the runs other than the reference; r² says how well a power law "
                 "fits them, and an order with a low r² is no order; n/a where the runs' dx or substeps vary by "
                 "less than 1.5x):", "",
                 "| error | in dx | in substeps |", "|---|---|---|"]
        for k in ("chamfer_mean_m", "com_max_m"):
            cells = [("n/a" if (k, x) not in orders else f"{orders[(k, x)][0]:.2f}"
                      + (f" (r² {orders[(k, x)][1]:.2f})" if orders[(k, x)][1] is not None else ""))
                     for x in ("dx_m", "timing.substeps")]
            text.append(f"| {label(k)} | " + " | ".join(cells) + " |")
        text.append("")
    return text, figs, table, reference


# ---- the page ----------------------------------------------------------------------------
def _unfinished(jobs: list[Job]) -> list[str]:
    bad = [j for j in jobs if j.status != "complete"]
    if not bad:
        return []
    lines = ["## Jobs that did not complete (not in the figures)", "", "| job | run | status | cause |",
             "|---|---|---|---|"]
    lines += [f"| {j.number} | {j.dir.name} | {j.status} | {j.cause.replace('|', '/')} |" for j in bad]
    return lines + [""]


def _html(title: str, md_lines: list[str], figs: list[Path], table_html: str) -> str:
    """A self-contained page: the report's text, its table and its figures (PNG, inline)."""
    import html

    body = []
    for line in md_lines:
        if line.startswith("!["):
            continue
        if line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("|"):
            body.append(f"<pre>{html.escape(line)}</pre>")
        elif line:
            body.append(f"<p>{html.escape(line)}</p>")
    imgs = [f'<figure><img alt="{f.stem}" src="data:image/png;base64,{base64.b64encode(f.read_bytes()).decode()}">'
            f"<figcaption>{f.stem} (also {f.with_suffix('.svg').name})</figcaption></figure>"
            for f in figs if f.suffix == ".png"]
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;font-size:14px}"
             "pre{margin:0;font-size:12px}img{max-width:100%}table{border-collapse:collapse;font-size:12px}"
             "td,th{border:1px solid #ccc;padding:2px 6px}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>{''.join(body)}<h2>Figures</h2>{''.join(imgs)}"
            f"<h2>All runs</h2>{table_html}</body></html>")


def write_report(jobs: list[Job], out: Path, name: str, layout: str | None = None, reference: Path | None = None):
    """The report of ``jobs`` into ``out``; returns (layout, table, the reference run of an
    accuracy layout or None)."""
    done = [j for j in jobs if j.status == "complete"]
    swept = swept_keys(jobs)
    layout = layout or choose_layout(swept, done)
    out.mkdir(parents=True, exist_ok=True)
    table = job_table(done, swept)
    scene = ", ".join(sorted(set(table["scene"])))
    title = f"{name} ({scene})"
    keys = [k for k in swept if not ACCURACY_KEY.match(k)] or swept
    if layout == "accuracy":
        text, figs, table, reference = accuracy_layout(table, done, reference, out, name)
    elif layout == "ablation":
        text, figs, table = ablation_layout(table, out, name)
    elif layout == "parameter":
        text, figs, table = parameter_layout(table, keys[0], out, name)
    elif layout == "map":
        if len(swept) != 2:
            from raf.errors import RafError

            raise RafError(f"--layout map needs two swept keys; this sweep has {swept or 'none'}")
        text, figs, table = map_layout(table, jobs, swept, out, name)
    else:
        text, figs, table = categories_layout(table, swept, out, name)
    table = table.sort_values("job") if layout != "accuracy" else table
    table.to_csv(out / "report.csv", index=False)
    shown = readable(table)
    devices = ", ".join(sorted(set(table["device"])))
    md = [f"# {title}", "", f"{len(done)} of {len(jobs)} jobs complete. Swept: "
          f"{', '.join(f'`{k}`' for k in swept) or 'nothing'}. Layout: {layout}. Device: {devices}.", "",
          *mixed_provenance_warning(table), *text,
          *[f"![{f.stem}]({f.name})" for f in figs if f.suffix == ".png"], "", "## All runs", "",
          shown.to_markdown(index=False, floatfmt=".4g"), "", *_unfinished(jobs)]
    (out / "report.md").write_text("\n".join(md))
    (out / "report.html").write_text(_html(title, md, figs, shown.to_html(index=False, float_format="%.4g")))
    return layout, table, reference


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="raf-report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="multirun directories or run directories")
    ap.add_argument("--out", type=Path, required=True, help="results folder to write, e.g. results/ablations/gs_drop")
    ap.add_argument("--name", default=None, help="the experiment's name in the report's title (default: the layout's)")
    ap.add_argument("--layout", choices=LAYOUTS, help="how to lay the report out (default: from the swept keys)")
    ap.add_argument("--reference", type=Path, help="accuracy layout: the reference run directory (default: "
                                                    "accuracy=reference, else the finest dx)")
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
        t = stability_map(runs, *args.stability, args.out, args.name or "stability_map")
        print(f"raf-report: {len(t)} runs, {dict(t['outcome'].value_counts())} -> {args.out}/stability.md")
        return 0
    jobs = load_jobs(args.runs)
    done = [j for j in jobs if j.status == "complete"]
    if not done:
        n_int = sum(j.status.startswith("interrupted") for j in jobs)
        print(f"raf-report: error: no finished run (a metrics.json, not interrupted) under {args.runs}"
              + (f"; {n_int} interrupted" if n_int else ""), file=sys.stderr)
        return 1
    try:
        layout = args.layout or choose_layout(swept_keys(jobs), done)
        layout, table, ref = write_report(jobs, args.out, args.name or DEFAULT_NAMES[layout], layout, args.reference)
    except RafError as exc:
        print(f"raf-report: error: {exc}", file=sys.stderr)
        return 1
    for line in mixed_provenance_warning(table)[:-1]:
        print(f"raf-report: {line.strip('*')}", file=sys.stderr)
    n_stop = sum(j.failure is not None for j in jobs)
    n_int = sum(j.status.startswith("interrupted") for j in jobs)
    ref_text = f", reference {ref.name}" if ref is not None else ""
    print(f"raf-report: {len(table)} runs, layout {layout}" + (f" ({n_stop} more stopped early)" if n_stop else "")
          + (f" ({n_int} interrupted, listed apart)" if n_int else "") + f"{ref_text} -> {args.out}/report.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
