#!/usr/bin/env python3
"""What the outputs cost a whole run: the same scene with every output at its default and with
every output off, in fresh processes, alternated.

    python scripts/bench_outputs_onoff.py --scene gs_drop --accuracy default --device cuda:0
    python scripts/bench_outputs_onoff.py --scene gs_drop --accuracy draft --device cpu --rounds 4
    python scripts/bench_outputs_onoff.py --scene gs_drop --device cuda:0 --durations 1,3

Each round runs ``python -m raf.app`` once per variant (``on``: the Rerun recording, the USD
stage, the 3DGS .ply and .splat frames and the particle frames, as a user gets them; ``off``:
``output.rerun=false output.usd=false output.export_ply=false output.export_splat=false
output.export_particles=false``), the order of the variants swapped every round so that a
machine warming up or slowing down does not favour one. One untimed ``off`` run first fills
Warp's kernel cache. ``--old DIR`` adds a third variant, ``old``: the same command with outputs
on, run from another checkout's ``raf`` and ``conf`` (``git archive <commit> raf conf``).

Prints the card or CPU and the host's core count (the sink processes run on other cores), then
per variant the mean and spread of the run's own wall time (``timing.wall_s`` of metrics.json),
the extra over ``off`` and its share of ``off``, the whole process's seconds, and the mean of each
stage; ``--json`` keeps every run's timings.

``--durations 1,3`` runs every variant at each simulated duration (``scene.duration``) and then
splits what the outputs cost into a part per frame and a fixed part: for each variant, a line
through its runs' wall time against their frame count (least squares). Its slope is the run's
seconds per frame once every sink is open, its intercept the fixed seconds (opening and closing
the sinks, building the world); the outputs' share of a frame is the slope's excess over ``off``'s
slope, taken of ``off``'s slope, with its standard error from the scatter of the runs about the
lines. A run long enough to hide the fixed part tends to that share.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from raf.benchmark import device_label

ROOT = Path(__file__).resolve().parents[1]
OFF = ["output.rerun=false", "output.usd=false", "output.export_ply=false", "output.export_splat=false",
       "output.export_particles=false"]


def run(variant: str, args, runs_dir: Path, tag: str, duration: float | None = None) -> dict:
    root = Path(args.old).resolve() if variant == "old" else ROOT
    run_dir = runs_dir / tag
    cmd = [sys.executable, "-m", "raf.app", f"hydra.run.dir={run_dir}", f"scene={args.scene}",
           f"accuracy={args.accuracy}", f"device={args.device}", *args.override, *(OFF if variant == "off" else []),
           *([f"scene.duration={duration}"] if duration is not None else [])]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), *filter(None, [os.environ.get("PYTHONPATH")])]))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True)
    process_s = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"{variant} run failed ({' '.join(cmd)}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    timing = json.loads((run_dir / "metrics.json").read_text())["timing"]
    return {"variant": variant, "tag": tag, "duration": duration, "process_s": process_s, **timing}


def summary(rows: list[dict], variants: list[str]) -> str:
    by = {v: [r for r in rows if r["variant"] == v] for v in variants}
    off = statistics.fmean([r["wall_s"] for r in by["off"]])
    stages = sorted({k for r in rows for k in r["stages_s"]})
    head = ["variant", "runs", "wall s mean", "wall s min-max", "extra s", "extra / off", "process s", *stages]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for v in variants:
        walls = [r["wall_s"] for r in by[v]]
        w = statistics.fmean(walls)
        extra = "" if v == "off" else f"{w - off:+.3f}"
        share = "" if v == "off" else f"{100 * (w - off) / off:.1f} %"
        st = [f"{statistics.fmean([r['stages_s'].get(k, 0.0) for r in by[v]]):.3f}" for k in stages]
        lines.append(f"| {v} | {len(walls)} | {w:.3f} | {min(walls):.3f}-{max(walls):.3f} | {extra} | {share} | "
                     f"{statistics.fmean([r['process_s'] for r in by[v]]):.2f} | " + " | ".join(st) + " |")
    return "\n".join(lines)


def line_fit(steps, walls) -> tuple[float, float, float]:
    """Least-squares ``wall = slope * steps + fixed``: (slope, fixed, the slope's standard error
    from the residuals; nan with only two runs)."""
    x, y = np.asarray(steps, float), np.asarray(walls, float)
    A = np.column_stack([x, np.ones_like(x)])
    (slope, fixed), *_ = np.linalg.lstsq(A, y, rcond=None)
    dof = len(x) - 2
    if dof < 1:
        return float(slope), float(fixed), float("nan")
    s2 = float(((y - A @ (slope, fixed)) ** 2).sum()) / dof
    return float(slope), float(fixed), float(np.sqrt(s2 * np.linalg.inv(A.T @ A)[0, 0]))


def per_frame(rows: list[dict], variants: list[str]) -> str:
    """Each variant's seconds per frame and fixed seconds: the least-squares line of its runs'
    ``wall_s`` against their frame count (``steps``); the outputs' share is the excess of a
    variant's slope over ``off``'s, taken of ``off``'s, with its standard error (the two slopes'
    errors combined), so that a share within noise of zero is not read as a bound."""
    fit = {}
    for v in variants:
        steps = [r["steps"] for r in rows if r["variant"] == v]
        if len(set(steps)) < 2:
            raise ValueError(f"variant {v!r}: a line needs runs of at least two frame counts (got {sorted(set(steps))})")
        fit[v] = line_fit(steps, [r["wall_s"] for r in rows if r["variant"] == v])
    off_slope, _, off_se = fit["off"]
    head = ["variant", "ms per frame", "fixed s", "extra ms per frame", "extra / off per frame"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for v in variants:
        slope, fixed, se = fit[v]
        extra = share = ""
        if v != "off":
            d, d_se = slope - off_slope, float(np.hypot(se, off_se))
            extra = f"{1e3 * d:+.2f} ± {1e3 * d_se:.2f}"
            share = f"{100 * d / off_slope:.1f} ± {100 * d_se / off_slope:.1f} %"
        lines.append(f"| {v} | {1e3 * slope:.2f} ± {1e3 * se:.2f} | {fixed:.3f} | {extra} | {share} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="gs_drop")
    p.add_argument("--accuracy", default="default")
    p.add_argument("--device", default="cpu")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--old", help="another checkout's root (its raf/ and conf/) to run as the variant 'old'")
    p.add_argument("--durations", help="comma-separated simulated seconds (scene.duration) to run every variant "
                   "at, e.g. 1,3; with two or more, also each variant's seconds per frame and fixed seconds")
    p.add_argument("--json", type=Path, help="write every run's timings here")
    p.add_argument("override", nargs="*", help="further Hydra overrides for every run")
    args = p.parse_args()
    if args.rounds < 1:
        p.error(f"--rounds must be at least 1 (got {args.rounds})")
    try:
        durations = [float(d) for d in args.durations.split(",")] if args.durations else [None]
    except ValueError:
        p.error(f"--durations takes comma-separated seconds, e.g. 1,3 (got {args.durations!r})")
    if any(d is not None and d <= 0 for d in durations):
        p.error(f"--durations must be positive (got {args.durations!r})")
    variants = ["on", "off"] + (["old"] if args.old else [])
    print(f"{args.scene}, accuracy={args.accuracy}, on {device_label(args.device)}, {os.cpu_count()} host cores",
          flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="raf-onoff-") as tmp:
        run("off", args, Path(tmp), "warmup", durations[0])  # fills Warp's kernel cache; not counted
        if args.old:
            run("old", args, Path(tmp), "warmup_old", durations[0])
        for d in durations:
            for i in range(args.rounds):
                for v in (variants if i % 2 == 0 else variants[::-1]):
                    rows.append(run(v, args, Path(tmp), f"{v}_{d}_{i}", d))
                    print(f"  {v}{'' if d is None else f' {d:g} s'} round {i}: wall {rows[-1]['wall_s']:.3f} s, "
                          f"{rows[-1]['steps']} frames, process {rows[-1]['process_s']:.2f} s", flush=True)
    for d in durations:
        if d is not None:
            print(f"\nscene.duration={d:g} s")
        print(summary([r for r in rows if r["duration"] == d], variants))
    if len(durations) > 1:
        print("\nper frame and fixed (a line through each variant's runs against their frame count):")
        print(per_frame(rows, variants))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
