"""Frames per second of raf-render's rasteriser at 1080p: the 3DGS donut (../shared) and the
synthetic donut of the shipped scenes, seen whole from an orbit camera; with ``--scenes``, each
named shipped scene run at draft for ``--duration`` s and its last frame drawn as raf-render
draws it (Gaussians, particle and surface splats, the static world; raf/render/cli.py's
RunFrames), from raf-render's fixed camera at its default angles.

    python scripts/bench_render.py --device cpu [--frames 5]
    python scripts/bench_render.py --device cpu --scenes gs_drop,dam_break,cloth_on_statue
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
    ap.add_argument("--scenes", default="", help="comma-separated shipped scenes to run and draw")
    ap.add_argument("--duration", type=float, default=0.2, help="--scenes: simulated seconds at draft")
    args = ap.parse_args()
    sets = {"synthetic donut (synthetic:donut)": load_gaussian_source("synthetic:donut", seed=0)}
    real = ROOT.parent / "shared" / "assets" / "donut" / "donut.ply"
    if real.is_file():
        sets["3DGS donut (../shared/assets/donut/donut.ply)"] = read_gaussian_ply(real)
    dev = wp.get_device(args.device)
    name = dev.name if dev.is_cuda else "CPU (single-threaded Warp)"
    print("| device | splats | set | resolution | ms / frame | frames / s |\n|---|---|---|---|---|---|")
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
    for scene in filter(None, args.scenes.split(",")):
        ms, count = scene_frame(scene, args)
        print(f"| {name} | {count} | {scene} (draft, frame at {args.duration:g} s) | {args.width}x{args.height} | "
              f"{ms:.1f} | {1e3 / ms:.2f} |", flush=True)


def scene_frame(scene: str, args) -> tuple[float, int]:
    """ms per frame and splat count of ``scene``'s last frame, drawn as raf-render draws it."""
    import subprocess
    import sys
    import tempfile
    from raf.render.cli import cameras_for, parser
    from raf.render.frames import RunFrames

    with tempfile.TemporaryDirectory(prefix=f"raf-bench-render-{scene}-") as tmp:
        run = Path(tmp) / "run"
        subprocess.run([sys.executable, "-m", "raf.app", f"scene={scene}", "accuracy=draft",
                        f"scene.duration={args.duration}", "output.rerun=false", "output.usd=false",
                        f"hydra.run.dir={run}"], cwd=ROOT, check=True, capture_output=True)
        frames = RunFrames(run)
        n = frames.numbers[-1]
        opts = parser().parse_args([str(run), "--camera", "fixed", "--width", str(args.width), "--height",
                                    str(args.height)])  # raf-render's own defaults for the rest
        cam = cameras_for(opts, frames.span([frames.numbers[0], n]), 1)[0]
        g = frames.frame(n, cam)
        render(g, cam, (1, 1, 1), args.device)  # compile and warm up
        wp.synchronize_device(args.device)
        t = time.perf_counter()
        for _ in range(args.frames):
            render(frames.frame(n, cam), cam, (1, 1, 1), args.device)
        wp.synchronize_device(args.device)
        return (time.perf_counter() - t) / args.frames * 1e3, len(g)


if __name__ == "__main__":
    main()
