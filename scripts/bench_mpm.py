#!/usr/bin/env python3
"""Benchmark one MLS-MPM substep (P2G + grid + G2P, fixed-corotated, static collider on).

    python scripts/bench_mpm.py --device cpu --counts 4096 32768
    python scripts/bench_mpm.py --device cuda:0 --counts 65536 1048576 8388608

A cube of material (8 particles per cell, jittered lattice) rests on a ground plane
collider inside a grid with 8 cells of margin. Prints a markdown table: device name,
particles, grid, ms per substep, particle-substeps per second, bytes per particle of
solver state (particle arrays only; the grid is listed separately).
"""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import numpy as np
import warp as wp

from raf.abstraction.particles import Material
from raf.benchmark import device_label, ms_per_call
from raf.solvers.mpm import Collider, MPMSolver

PARTICLE_BYTES = 12 + 12 + 36 + 36 + 4 * 6  # x, v, C, F, mass, vol, mu, lam, model, yield (float32/int32)


def setup(n_target: int, device: str, ppc: int = 8):
    cells = max(2, int(round((n_target / ppc) ** (1 / 3))))
    dx = 1.0 / 128
    side = cells * dx
    rng = np.random.default_rng(0)
    sub = int(round(ppc ** (1 / 3)))
    idx = np.stack(np.meshgrid(*[np.arange(cells * sub)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (idx + 0.5 + rng.uniform(-0.25, 0.25, idx.shape)) * (dx / sub)
    margin = 8 * dx
    x += margin
    lo = np.zeros(3)
    hi = np.full(3, side + 2 * margin)
    hi[2] += 4 * dx
    mat = Material("fixed_corotated", 1000.0, 1e5, 0.3)
    n = len(x)
    vol = np.full(n, (dx / sub) ** 3)
    nodes = MPMSolver.node_positions(lo, hi, dx)
    col = Collider("ground_plane", nodes[..., 2] - (margin - 0.5 * dx), np.broadcast_to([0.0, 0.0, 1.0], nodes.shape).copy())
    contact = SimpleNamespace(restitution=0.0, friction=0.5, softness_dx=0.25)
    s = MPMSolver(x, np.zeros_like(x), vol * 1000.0, vol, [mat], np.zeros(n, np.int32), lo, hi, dx,
                  [0, 0, -9.81], contact, col, device)
    return s


def bench(n_target: int, device: str, seconds: float):
    s = setup(n_target, device)
    dt = s.stable_dt(0.4, 1.0)
    ms = ms_per_call(lambda: s.substep(dt), device, seconds)
    return s.n, s.shape, ms, s.n / (ms * 1e-3), int(np.prod(s.shape))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--counts", type=int, nargs="+", default=[4096, 32768])
    ap.add_argument("--seconds", type=float, default=2.0, help="minimum timed wall time per count")
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    name = device_label(args.device)
    print("| device | particles | grid | ms / substep | particle-substeps / s | bytes / particle | grid nodes |")
    print("|---|---|---|---|---|---|---|")
    for n in args.counts:
        np_, shape, ms, thr, nodes = bench(n, args.device, args.seconds)
        print(f"| {name} | {np_} | {'x'.join(map(str, shape))} | {ms:.3f} | {thr:.3g} | {PARTICLE_BYTES} | {nodes} |", flush=True)


if __name__ == "__main__":
    main()
