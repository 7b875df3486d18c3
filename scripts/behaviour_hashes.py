"""Fingerprints of what every shipped scene writes, to show that a change of structure left the
physics alone: each scene runs at ``accuracy=draft`` on the CPU (the same binary floats on any
run of the same code there), and its frames, trajectory and metrics are hashed.

    python scripts/behaviour_hashes.py --out results/behaviour/draft_cpu.json
    python scripts/behaviour_hashes.py --compare results/behaviour/draft_cpu.json

Hashed per scene: every frame file's bytes (frames/), each array of trajectory.npz, and each
key of metrics.json but those that depend on the clock or the machine (timing, provenance). The
Rerun recording and the USD stage carry wall times and are left out. ``--compare`` reruns and
prints each scene whose fingerprint differs (exit status 1 if any does).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CLOCK_KEYS = ("timing", "provenance")


def scenes() -> list[str]:
    return sorted(p.stem for p in (ROOT / "conf" / "scene").glob("*.yaml"))


def _h(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:16]


def digest(run_dir: Path) -> dict:
    """Per scene: one hash of all frame files, one per trajectory array and one per top-level
    key of metrics.json, so that a comparison names what changed."""
    out = {}
    h = hashlib.sha256()
    for f in sorted((run_dir / "frames").glob("*")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    out["frames"] = h.hexdigest()[:16]
    with np.load(run_dir / "trajectory.npz", allow_pickle=False) as z:
        for k in sorted(z.files):
            if k == "meta":  # the run's config and provenance (paths, clock); its physics is in the arrays
                continue
            out[f"trajectory.{k}"] = _h(np.ascontiguousarray(z[k]).tobytes())
    m = json.loads((run_dir / "metrics.json").read_text())
    for k in sorted(m):
        if k not in CLOCK_KEYS:
            out[f"metrics.{k}"] = _h(json.dumps(m[k], sort_keys=True).encode())
    return out


def run(scene: str, tmp: Path, tree: Path = ROOT, overrides: tuple = ()) -> tuple[dict, float]:
    d = tmp / scene
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "raf.app", f"scene={scene}", "accuracy=draft", "device=cpu",
                    "output.rerun=false", "output.usd=false", *overrides, f"hydra.run.dir={d}"],
                   check=True, cwd=tree, stdout=subprocess.DEVNULL,
                   env={**__import__("os").environ, "PYTHONPATH": str(tree)})
    return digest(d), time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="", help="comma-separated scene names (default: every conf/scene/*.yaml)")
    ap.add_argument("--out", type=Path, help="write the fingerprints here (JSON)")
    ap.add_argument("--compare", type=Path, help="compare with fingerprints written earlier")
    ap.add_argument("--tree", type=Path, default=ROOT, help="the source tree to run (default: this one)")
    ap.add_argument("--overrides", default="", help="extra config overrides for every scene, space-separated "
                    "(say accuracy.sph_variant=dfsph)")
    args = ap.parse_args(argv)
    names = [s for s in args.scenes.split(",") if s] or scenes()
    ref = json.loads(args.compare.read_text())["scenes"] if args.compare else {}
    result, differ = {}, []
    with tempfile.TemporaryDirectory() as tmp:
        for s in names:
            fp, wall = run(s, Path(tmp), args.tree.resolve(), tuple(args.overrides.split()))
            result[s] = fp
            same = "" if s not in ref else (" same" if ref[s] == fp else " DIFFERS: " + ", ".join(
                sorted(k for k in set(fp) | set(ref[s]) if ref[s].get(k) != fp.get(k))))
            if s in ref and ref[s] != fp:
                differ.append(s)
            print(f"{s}: {wall:.1f} s{same}", flush=True)
    if args.out:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True).stdout.strip()
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"commit": commit, "accuracy": "draft", "device": "cpu",
                                        "overrides": args.overrides,
                                        "command": "python scripts/behaviour_hashes.py --out " + str(args.out),
                                        "scenes": result}, indent=1) + "\n")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
