"""Step time of two source trees side by side: each scene's World is built and stepped to the end
in a fresh process per tree, the trees alternated round by round, so that a ratio of step times
is measured in one run on one machine (outputs off: build_world, then every World.step timed).

    git worktree add /tmp/before <commit>
    python scripts/step_time.py --trees /tmp/before . --scenes gs_drop,block_drop --rounds 3

Prints one line per run and a table of the mean step time per tree and the ratio against the
first tree (below 1: the second tree is faster).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, sys, time
from pathlib import Path
root, scene, acc, device = sys.argv[1:5]
sys.path.insert(0, root)
import raf
assert Path(raf.__file__).resolve().parent == (Path(root) / "raf").resolve(), raf.__file__
from raf.config import compose
try:
    from raf.engine.build import build_world
except ImportError:  # trees from before the engine package
    from raf.kernel.world import World
    build_world = World.build
cfg = compose([f"scene={scene}", f"accuracy={acc}", f"device={device}"])
w = build_world(cfg, log=lambda *a: None)
t = time.perf_counter()
for _ in range(w.n_steps):
    w.step()
print(json.dumps({"step_s": time.perf_counter() - t, "substeps": w.substeps}))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trees", nargs=2, type=Path, required=True, help="the two source trees (first: the baseline)")
    ap.add_argument("--scenes", default="gs_drop", help="comma-separated scene names")
    ap.add_argument("--accuracy", default="draft")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    trees = [t.resolve() for t in args.trees]
    times: dict = {}
    for scene in [s for s in args.scenes.split(",") if s]:
        for r in range(args.rounds):
            order = trees if r % 2 == 0 else trees[::-1]  # alternate who runs first
            for tree in order:
                out = subprocess.run([sys.executable, "-c", CHILD, str(tree), scene, args.accuracy, args.device],
                                     check=True, capture_output=True, text=True).stdout
                res = json.loads(out.strip().splitlines()[-1])
                times.setdefault((scene, tree), []).append(res)
                print(f"{scene} round {r} {tree}: {res['step_s']:.2f} s, {res['substeps']} substeps", flush=True)
    print(f"\n| scene | substeps | {trees[0]} s | {trees[1]} s | ratio |\n|---|---|---|---|---|")
    for scene in dict.fromkeys(s for s, _ in times):
        a, b = (sum(x["step_s"] for x in times[(scene, t)]) / args.rounds for t in trees)
        subs = "/".join(str(times[(scene, t)][0]["substeps"]) for t in trees)
        print(f"| {scene} | {subs} | {a:.2f} | {b:.2f} | {b / a:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
