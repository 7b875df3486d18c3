#!/usr/bin/env python3
"""A scene costs what it uses: the MPM-only scene timed in three builds, in fresh processes.

    python scripts/bench_only_what_is_used.py --device cpu --scene block_drop --accuracy draft

- ``bare``: the scene's MPMSolver stepped on its own, with the substep sizes the World chose
  (no World, no couplings, no checks): the floor.
- ``scene``: ``World.step`` on the scene in a process that has loaded nothing else.
- ``all_registered``: the same, in a process that first built and stepped one scene of every
  other solver and coupling (SPH with a nozzle and a kinematic stirrer, MPM-SPH grid exchange,
  XPBD cloth on a static mesh, Newton rigid bodies in a captured basket), so their kernels
  are compiled and loaded on the device and Newton is initialised.

Each mode runs ``--repeats`` times, the modes interleaved, and reports the median wall
milliseconds per substep with the spread (min-max). It also lists what each build made.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

OTHER_SCENES = ["stir_in_bowl", "sauce_on_donut", "cloth_on_statue", "fruits_in_basket"]


def child(mode: str, scene: str, accuracy: str, device: str, steps: int) -> dict:
    import warp as wp

    from raf.config import compose
    from raf.engine.build import build_world
    from raf.engine.world import World

    wp.config.quiet = True
    wp.init()
    quiet = lambda *_: None  # noqa: E731
    preloaded = []
    if mode == "all_registered":
        for other in OTHER_SCENES:
            w = build_world(compose([f"scene={other}", "accuracy=draft", f"device={device}"]), log=quiet)
            w.step()
            preloaded += [f"{other}: {'+'.join(w.solver_names)}"]
            del w
    cfg = compose([f"scene={scene}", f"accuracy={accuracy}", f"device={device}"])
    w = build_world(cfg, log=quiet)
    w.step()  # compile and warm up
    wp.synchronize_device(device)
    if mode == "bare":
        probe = build_world(cfg, log=quiet)  # the substep sizes the World picks over the same steps
        probe.step()
        subs = []
        for _ in range(steps):
            probe.step()
            subs.append(probe.last_substeps)
        dts = [w.frame_dt / n for n in subs for _ in range(n)]
        mpm = w.solvers["mpm"]
        t0 = time.perf_counter()
        for dt in dts:
            mpm.substep(dt)
        wp.synchronize_device(device)
        sec, n_sub = time.perf_counter() - t0, len(dts)
    else:
        s0 = w.substeps
        t0 = time.perf_counter()
        for _ in range(steps):
            w.step()
        wp.synchronize_device(device)
        sec, n_sub = time.perf_counter() - t0, w.substeps - s0
    return {"mode": mode, "ms_per_substep": 1e3 * sec / n_sub, "substeps": n_sub, "solvers": w.solver_names,
            "couplings": w.couplings, "effects": w.effects, "preloaded": preloaded}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--scene", default="block_drop", help="an MPM-only scene")
    ap.add_argument("--accuracy", default="draft")
    ap.add_argument("--steps", type=int, default=6, help="kernel steps timed per run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child, args.scene, args.accuracy, args.device, args.steps)))
        return
    modes = ["bare", "scene", "all_registered"]
    runs = {m: [] for m in modes}
    for _ in range(args.repeats):
        for m in modes:
            out = subprocess.run([sys.executable, __file__, "--child", m, "--scene", args.scene, "--accuracy",
                                  args.accuracy, "--device", args.device, "--steps", str(args.steps)],
                                 check=True, capture_output=True, text=True).stdout
            runs[m].append(json.loads(out.strip().splitlines()[-1]))
    base = statistics.median(r["ms_per_substep"] for r in runs["scene"])
    print(f"scene={args.scene} accuracy={args.accuracy} device={args.device}, {args.steps} steps per run, "
          f"{args.repeats} runs per mode (interleaved)\n")
    print("| build | ms / substep (median) | min - max | vs scene | solvers built | couplings | effects |")
    print("|---|---|---|---|---|---|---|")
    for m in modes:
        ms = [r["ms_per_substep"] for r in runs[m]]
        r = runs[m][0]
        print(f"| {m} | {statistics.median(ms):.3f} | {min(ms):.3f} - {max(ms):.3f} | "
              f"{statistics.median(ms) / base:.3f} | {', '.join(r['solvers'])} | {', '.join(r['couplings']) or '-'} | "
              f"{', '.join(r['effects'])} |")
    print("\nall_registered first built and stepped: " + "; ".join(runs["all_registered"][0]["preloaded"]))


if __name__ == "__main__":
    main()
