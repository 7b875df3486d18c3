"""Step time of shipped scenes with substep graphs off and on, and how far the two runs' bodies
end apart (on CUDA atomics make two runs differ a little; on the CPU they must agree).

    python scripts/bench_graphs.py --device cuda:0 fruits_in_basket jelly_on_donut

Each scene is built at ``accuracy=draft``, stepped once (compiles, runs eagerly), then
``--steps`` steps are timed with ``World.substep_graphs`` off and then on (a solver or coupling
that is not graph-safe on this device keeps its substeps eager either way)."""

from __future__ import annotations

import argparse
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenes", nargs="+")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args(argv)
    import warp as wp

    from raf.config import compose
    from raf.engine.build import build_world

    wp.config.quiet = True
    print("device:", wp.get_device(args.device).name, flush=True)
    for scene in args.scenes:
        out = {}
        for graphs in (False, True):
            w = build_world(compose([f"scene={scene}", "accuracy=draft", f"device={args.device}"]), log=lambda *a: None)
            w.substep_graphs = graphs
            w.step()
            n = min(args.steps, w.n_steps - 1)
            t0 = time.perf_counter()
            for _ in range(n):
                w.step()
            wp.synchronize_device(args.device)
            pos = w.bodies.poses()[1] if w.bodies is not None else np.zeros((0, 3))
            out[graphs] = ((time.perf_counter() - t0) / n, len(w._graphs), pos)
        (t_e, _, p0), (t_g, ng, p1) = out[False], out[True]
        apart = float(np.abs(p0 - p1).max()) if len(p0) else 0.0
        print(f"{scene}: eager {t_e * 1e3:.1f} ms/step, graphs {t_g * 1e3:.1f} ms/step ({ng} graphs), "
              f"bodies apart by {apart:.3g} m", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
