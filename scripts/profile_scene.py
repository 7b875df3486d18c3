#!/usr/bin/env python3
"""Where a scene's step time goes: host (Python) functions and, on CUDA, each kernel's GPU time.

    python scripts/profile_scene.py scene=gs_drop device=cuda:0 --steps 10
    python scripts/profile_scene.py scene=sauce_on_donut accuracy=draft --steps 5

Builds the scene's World (Hydra overrides as for raf-sim), runs one step to compile and warm up,
then ``--steps`` more steps under cProfile and, on a CUDA device, Warp's CUDA activity timing.
Prints the wall time per substep, the stage totals of the World's timer, the host functions with
the most own time, and the kernels and copies with the most GPU time. A substep whose wall time is
far above its GPU time is bound by the host (launch overhead, host copies), not by the kernels.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import time
from collections import defaultdict

import warp as wp

from raf.benchmark import device_label
from raf.config import compose
from raf.engine.build import build_world
from raf.engine.world import World


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. scene=gs_drop device=cuda:0")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--top", type=int, default=15)
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    cfg = compose(args.overrides)
    world = build_world(cfg, log=lambda *a: None)
    world.step()  # compiles the kernels
    cuda = wp.get_device(world.device).is_cuda
    before = dict(world.timer.totals)
    sub0 = world.substeps
    if cuda:
        wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    for _ in range(args.steps):
        world.step()
    prof.disable()
    wall = time.perf_counter() - t0
    gpu = wp.timing_end() if cuda else []
    n_sub = world.substeps - sub0
    print(f"device {device_label(world.device)}, scene {cfg.scene.name}, accuracy {cfg.accuracy.name}, "
          f"{len(world.particles.x)} particles, {args.steps} steps, {n_sub} substeps")
    print(f"wall {wall:.3f} s = {wall / max(n_sub, 1) * 1e3:.3f} ms a substep")
    stages = {k: v - before.get(k, 0.0) for k, v in world.timer.totals.items() if v - before.get(k, 0.0) > 0}
    print("stages (World timer, s): " + ", ".join(f"{k} {v:.3f}" for k, v in stages.items()))
    if cuda:
        per = defaultdict(lambda: [0.0, 0])
        for r in gpu:
            per[r.name][0] += r.elapsed * 1e-3
            per[r.name][1] += 1
        total = sum(v[0] for v in per.values())
        print(f"GPU activity {total:.3f} s ({total / max(n_sub, 1) * 1e3:.3f} ms a substep, "
              f"{100 * total / wall:.0f} % of wall)")
        for name, (sec, calls) in sorted(per.items(), key=lambda kv: -kv[1][0])[:args.top]:
            print(f"  {sec * 1e3:9.2f} ms  {calls:7d} calls  {name}")
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(args.top)
    print(out.getvalue())


if __name__ == "__main__":
    main()
