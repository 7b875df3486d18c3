#!/usr/bin/env python3
"""What the outputs cost a whole run: the same scene with every output at its default and with
every output off, in fresh processes, alternated.

    python scripts/bench_outputs_onoff.py --scene gs_drop --accuracy default --device cuda:0
    python scripts/bench_outputs_onoff.py --scene gs_drop --accuracy draft --device cpu --rounds 4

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

from raf.benchmark import device_label

ROOT = Path(__file__).resolve().parents[1]
OFF = ["output.rerun=false", "output.usd=false", "output.export_ply=false", "output.export_splat=false",
       "output.export_particles=false"]


def run(variant: str, args, runs_dir: Path, tag: str) -> dict:
    root = Path(args.old).resolve() if variant == "old" else ROOT
    run_dir = runs_dir / tag
    cmd = [sys.executable, "-m", "raf.app", f"hydra.run.dir={run_dir}", f"scene={args.scene}",
           f"accuracy={args.accuracy}", f"device={args.device}", *args.override, *(OFF if variant == "off" else [])]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), *filter(None, [os.environ.get("PYTHONPATH")])]))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True)
    process_s = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"{variant} run failed ({' '.join(cmd)}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    timing = json.loads((run_dir / "metrics.json").read_text())["timing"]
    return {"variant": variant, "tag": tag, "process_s": process_s, **timing}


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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="gs_drop")
    p.add_argument("--accuracy", default="default")
    p.add_argument("--device", default="cpu")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--old", help="another checkout's root (its raf/ and conf/) to run as the variant 'old'")
    p.add_argument("--json", type=Path, help="write every run's timings here")
    p.add_argument("override", nargs="*", help="further Hydra overrides for every run")
    args = p.parse_args()
    if args.rounds < 1:
        p.error(f"--rounds must be at least 1 (got {args.rounds})")
    variants = ["on", "off"] + (["old"] if args.old else [])
    print(f"{args.scene}, accuracy={args.accuracy}, on {device_label(args.device)}, {os.cpu_count()} host cores",
          flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="raf-onoff-") as tmp:
        run("off", args, Path(tmp), "warmup")  # fills Warp's kernel cache; not counted
        if args.old:
            run("old", args, Path(tmp), "warmup_old")
        for i in range(args.rounds):
            for v in (variants if i % 2 == 0 else variants[::-1]):
                rows.append(run(v, args, Path(tmp), f"{v}_{i}"))
                print(f"  {v} round {i}: wall {rows[-1]['wall_s']:.3f} s, process {rows[-1]['process_s']:.2f} s",
                      flush=True)
    print(summary(rows, variants))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
