#!/usr/bin/env python3
"""Abstraction of a large captured scene: split, static-mesh extraction, object particles.

    python scripts/bench_capture.py --device cpu --density 11      # about 1M Gaussians
    python scripts/bench_capture.py --device cuda:0 --density 11

The synthetic garden capture (raf/assets/synthetic.py, ``density`` x 92k Gaussians) goes
through what ``raf-sim scene=bear_in_garden`` does before the first step: the component
selection of the bear, the closed static mesh of the rest (opacity field, closure,
marching cubes, watertight repair) and the bear's particles with the Gaussian binding.
Prints a markdown table of wall seconds per stage (the capture's generation is not timed).
"""

from __future__ import annotations

import argparse
import time

import warp as wp

from raf.abstraction.particles import bind_gaussians, particles_from_gaussians
from raf.abstraction.segmentation import split_capture
from raf.abstraction.static_world import extract_mesh_from_gaussians
from raf.assets.synthetic import garden_capture
from raf.benchmark import device_label
from raf.config import compose


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--density", type=float, default=11.0)
    ap.add_argument("--dx", type=float, default=0.01, help="simulation grid spacing (accuracy.dx) for the bear's particles")
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    cfg = compose(["scene=bear_in_garden"])
    s = cfg.scene.static.garden
    g, _ = garden_capture(0, args.density)
    dev = args.device
    # compile every kernel once on a small capture, so the timings are of the work alone
    small, _ = garden_capture(0, 0.2)
    warm = split_capture(small, s.split, s.path, s.footprint_radius, dev, "warm-up")
    extract_mesh_from_gaussians(warm.rest, s.extraction_dx, s.opacity_threshold, dev, "warm-up", warm.removed)
    particles_from_gaussians(warm.objects["bear"], args.dx, 0.5 * args.dx, 0.3, True, 0, dev, "warm-up")
    t = {}
    t0 = time.perf_counter()
    sp = split_capture(g, s.split, s.path, s.footprint_radius, dev, "scene.static.garden")
    t["split (component selection)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    mesh = extract_mesh_from_gaussians(sp.rest, s.extraction_dx, s.opacity_threshold, dev, "scene.static.garden", sp.removed,
                                       s.close_margin_cells)
    t["static mesh (closed, watertight)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    bear = sp.objects["bear"]
    x, vtot, _ = particles_from_gaussians(bear, args.dx, 0.5 * args.dx, 0.3, True, 0, dev, "scene.dynamic.bear")
    t["bear particles"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    bind_gaussians(bear, x, 0, 8, args.dx, "nearest", (vtot / len(x)) ** (1 / 3))
    t["bear binding (recoupling cache)"] = time.perf_counter() - t0
    print(f"{device_label(dev)}: {len(g)} Gaussians (bear {len(bear)}, static {len(sp.rest)}), static mesh "
          f"{len(mesh.faces)} triangles (watertight {mesh.is_watertight}), bear {len(x)} particles at dx = {args.dx} m\n")
    print("| stage | wall s |")
    print("|---|---|")
    for k, v in t.items():
        print(f"| {k} | {v:.2f} |")
    print(f"| total | {sum(t.values()):.2f} |")


if __name__ == "__main__":
    main()
