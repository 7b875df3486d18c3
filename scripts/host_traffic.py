"""Kernel launches and host-device copies per frame of the kernel's stepping, per shipped scene.

    python scripts/host_traffic.py --out results/performance/host_traffic.md
    python scripts/host_traffic.py --tree /tmp/before --scenes gs_drop      # another checkout

Each scene is built at ``accuracy=draft`` on the CPU in a fresh process and stepped for
``--frames`` frames after a first one (which compiles and runs eagerly); counted while stepping
(World.step only: no outputs, recoupling or scoring) are:
  launches      wp.launch / wp.launch_tiled calls, plus graph replays (wp.capture_launch),
                each replay counted once
  to host       wp.array.numpy() calls (on a GPU each is a device-to-host copy and a sync),
                and the bytes they read
  to device     wp.array.assign() calls and arrays made from host data (wp.array(ndarray))
All per frame. On the CPU a ``numpy()`` is a view, not a copy, but the count is what a CUDA
device would copy: the code paths are the same.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHILD = r"""
import json, sys
from pathlib import Path
root, scene, frames = sys.argv[1], sys.argv[2], int(sys.argv[3])
sys.path.insert(0, root)
import numpy as np
import warp as wp
import raf
assert Path(raf.__file__).resolve().parent == (Path(root) / "raf").resolve(), raf.__file__
from raf.config import compose
try:
    from raf.engine.build import build_world
except ImportError:  # trees from before the engine package
    from raf.kernel.world import World
    build_world = World.build
wp.config.quiet = True
cfg = compose([f"scene={scene}", "accuracy=draft", "device=cpu"])
w = build_world(cfg, log=lambda *a: None)
w.step()  # compiles, runs eagerly
counts = {"launches": 0, "graph_replays": 0, "to_host": 0, "bytes_to_host": 0, "to_device": 0}
real = {"launch": wp.launch, "launch_tiled": wp.launch_tiled, "capture_launch": wp.capture_launch,
        "numpy": wp.array.numpy, "assign": wp.array.assign, "init": wp.array.__init__}
def launch(*a, **k):
    counts["launches"] += 1
    return real["launch"](*a, **k)
def launch_tiled(*a, **k):
    counts["launches"] += 1
    return real["launch_tiled"](*a, **k)
def capture_launch(*a, **k):
    counts["graph_replays"] += 1
    return real["capture_launch"](*a, **k)
def numpy_(self, *a, **k):
    counts["to_host"] += 1
    counts["bytes_to_host"] += self.size * wp.types.type_size_in_bytes(self.dtype)
    return real["numpy"](self, *a, **k)
def assign(self, *a, **k):
    counts["to_device"] += 1
    return real["assign"](self, *a, **k)
def init(self, data=None, *a, **k):
    if isinstance(data, (np.ndarray, list, tuple)):
        counts["to_device"] += 1
    return real["init"](self, data, *a, **k)
wp.launch, wp.launch_tiled, wp.capture_launch = launch, launch_tiled, capture_launch
wp.array.numpy, wp.array.assign, wp.array.__init__ = numpy_, assign, init
n = min(frames, w.n_steps - 1)
sub0 = w.substeps
for _ in range(n):
    w.step()
counts["substeps"] = w.substeps - sub0
print(json.dumps({k: v / max(n, 1) for k, v in counts.items()}))
"""


def measure(tree: Path, scene: str, frames: int) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(tree), scene, str(frames)], check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tree", type=Path, default=ROOT, help="source tree to measure (default: this one)")
    ap.add_argument("--scenes", default="", help="comma-separated (default: every conf/scene/*.yaml)")
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--out", type=Path, help="also write the table here")
    args = ap.parse_args(argv)
    names = [s for s in args.scenes.split(",") if s] or sorted(p.stem for p in (ROOT / "conf" / "scene").glob("*.yaml"))
    rows = ["| scene | substeps | launches | graph replays | to host | bytes to host | to device |",
            "|---|---|---|---|---|---|---|"]
    for s in names:
        c = measure(args.tree.resolve(), s, args.frames)
        rows.append(f"| {s} | {c['substeps']:.1f} | {c['launches']:.0f} | {c['graph_replays']:.0f} | "
                    f"{c['to_host']:.0f} | {c['bytes_to_host']:.0f} | {c['to_device']:.0f} |")
        print(rows[-1], flush=True)
    if args.out:
        args.out.write_text("\n".join(rows) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
