"""Frames per second of raf-render's rasteriser at 1080p: the 3DGS donut (../shared) and the
synthetic donut of the shipped scenes, seen whole from an orbit camera.

    python scripts/bench_render.py --device cpu [--frames 5]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import warp as wp

from raf.assets.gaussians import read_gaussian_ply
from raf.assets.synthetic import load_gaussian_source
from raf.render.cameras import orbit
from raf.render.rasterize import render

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    args = ap.parse_args()
    sets = {"synthetic donut (synthetic:donut)": load_gaussian_source("synthetic:donut", seed=0)}
    real = ROOT.parent / "shared" / "assets" / "donut" / "donut.ply"
    if real.is_file():
        sets["3DGS donut (../shared/assets/donut/donut.ply)"] = read_gaussian_ply(real)
    dev = wp.get_device(args.device)
    name = dev.name if dev.is_cuda else "CPU (single-threaded Warp)"
    print(f"| device | Gaussians | set | resolution | ms / frame | frames / s |\n|---|---|---|---|---|---|")
    for label, g in sets.items():
        lo, hi = np.percentile(g.means, 1, axis=0), np.percentile(g.means, 99, axis=0)
        cams = orbit(0.5 * (lo + hi), 1.5 * float(np.linalg.norm(hi - lo)), 25.0, args.frames + 1, 45.0, args.width,
                     args.height)
        render(g, cams[0], (1, 1, 1), args.device)  # compile and warm up
        wp.synchronize_device(args.device)
        t = time.perf_counter()
        for c in cams[1:]:
            render(g, c, (1, 1, 1), args.device)
        wp.synchronize_device(args.device)
        ms = (time.perf_counter() - t) / args.frames * 1e3
        print(f"| {name} | {len(g)} | {label} | {args.width}x{args.height} | {ms:.1f} | {1e3 / ms:.2f} |")


if __name__ == "__main__":
    main()
