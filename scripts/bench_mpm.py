#!/usr/bin/env python3
"""Benchmark one MLS-MPM substep (P2G + grid + G2P, fixed-corotated, static collider on).

    python scripts/bench_mpm.py --device cpu --counts 4096 32768
    python scripts/bench_mpm.py --device cuda:0 --counts 65536 1048576 8388608 --phases

A cube of material (8 particles per cell, jittered lattice) rests on a ground plane
collider inside a grid with 8 cells of margin. ``--order shuffled`` stores the particles in
random memory order, as Poisson-disk sampling leaves them; ``lattice`` keeps the lattice's
order (spatially coherent, but consecutive particles alternate between cells); ``sorted``
shuffles, then sorts the arrays by base cell (MPMSolver.reorder, what the World does on CUDA once
a step). ``--transfer`` picks the P2G: atomic (one global atomic per node and particle) or runs
(runs of same-cell particles summed in registers, one atomic per node and run; ``--run``
particles per thread); both can be listed.

Prints a markdown table: device, transfer, order, particles, grid, ms per substep,
particle-substeps per second, GPU memory per particle (measured: the device's free memory
before and after building the solver, grid included), the bytes a substep must move through
DRAM at least (see ``DRAM_BYTES_*``), and that traffic as a fraction of the card's peak
bandwidth. ``--phases`` adds a second table with P2G, grid update and G2P timed apart.
"""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import numpy as np
import warp as wp

from raf.abstraction.particles import Material
from raf.benchmark import bandwidth_fraction, device_label, device_memory_used, ms_per_call
from raf.solvers.mpm import GPU_TRANSFER, RUN, TRANSFERS, VECTOR_ATOMICS, Collider, MPMConfig, MPMSolver
from raf.solvers.options import Domain

# Least DRAM traffic of one substep (float32/int32), counted from the kernels' loads and stores:
#   P2G reads x, v, C, F, mass, vol, mu, lam, model         12+12+36+36+4*5 = 116
#   G2P reads x, F, mass, writes x, v, C, F                  12+36+4 + 12+12+36+36 = 148
#   per grid node: clear + P2G flush (m v, m: 16 + 16), grid update reads it and the
#   collider's sdf and normal, writes m and v (16+4+12+4+12), G2P reads v (12)        92
DRAM_BYTES_PARTICLE = 116 + 148
DRAM_BYTES_NODE = 32 + 48 + 12
#   runs: the sources pass writes x, (m v, m), the affine matrix, the scatter reads them  2 * (12+16+36)
DRAM_BYTES_SOURCES = 128


def setup(n_target: int, device: str, ppc: int = 8, transfer: str | None = None, shuffle: bool = False,
          run: int | None = None, vector_atomics: bool | None = None):
    """``shuffle``: particles in random memory order (as Poisson-disk sampling leaves them)
    rather than lattice order."""
    cells = max(2, int(round((n_target / ppc) ** (1 / 3))))
    dx = 1.0 / 128
    side = cells * dx
    rng = np.random.default_rng(0)
    sub = int(round(ppc ** (1 / 3)))
    idx = np.stack(np.meshgrid(*[np.arange(cells * sub)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (idx + 0.5 + rng.uniform(-0.25, 0.25, idx.shape)) * (dx / sub)
    margin = 8 * dx
    x += margin
    if shuffle:
        x = x[rng.permutation(len(x))]
    lo = np.zeros(3)
    hi = np.full(3, side + 2 * margin)
    hi[2] += 4 * dx
    mat = Material("fixed_corotated", 1000.0, 1e5, 0.3)
    n = len(x)
    vol = np.full(n, (dx / sub) ** 3)
    nodes = MPMSolver.node_positions(lo, hi, dx)
    col = Collider("ground_plane", nodes[..., 2] - (margin - 0.5 * dx), np.broadcast_to([0.0, 0.0, 1.0], nodes.shape).copy())
    contact = SimpleNamespace(restitution=0.0, friction=0.5, softness_dx=0.25)
    config = MPMConfig(dx=dx, transfer=transfer, run=run or RUN,
                       vector_atomics=VECTOR_ATOMICS if vector_atomics is None else vector_atomics)
    s = MPMSolver(x, np.zeros_like(x), vol * 1000.0, vol, [mat], np.zeros(n, np.int32), config=config,
                  domain=Domain(lower=lo, upper=hi), gravity=[0, 0, -9.81], device=device, contact=contact, collider=col)
    return s


def phases(s: MPMSolver, dt: float, device: str, seconds: float) -> dict:
    """Milliseconds of each part of a substep, each launched on its own (MPMSolver's phases)."""
    out = {"p2g": ms_per_call(lambda: s.transfer_to_grid(dt), device, seconds)}
    out["grid"] = ms_per_call(lambda: s.update_grid(dt), device, seconds)
    # dt = 0 keeps the state fixed while G2P repeats
    out["g2p"] = ms_per_call(lambda: s.transfer_to_particles(0.0), device, seconds)
    return out


def bench(n_target: int, device: str, seconds: float, transfer: str | None, order: str, with_phases: bool,
          run: int | None = None, vector_atomics: bool | None = None):
    before = device_memory_used(device)
    s = setup(n_target, device, transfer=transfer, shuffle=order != "lattice", run=run,
              vector_atomics=vector_atomics)
    mem = device_memory_used(device) - before if before is not None else None
    if order == "sorted":
        s.reorder()  # as the World does on CUDA once a step
    dt = s.stable_dt(0.4, 1.0)
    ms = ms_per_call(lambda: s.substep(dt), device, seconds)
    nodes = int(np.prod(s.shape))
    dram = s.n * (DRAM_BYTES_PARTICLE + (DRAM_BYTES_SOURCES if s.transfer == "runs" else 0)) + nodes * DRAM_BYTES_NODE
    row = dict(n=s.n, shape=s.shape, ms=ms, thr=s.n / (ms * 1e-3), nodes=nodes, mem=mem, dram=dram)
    if with_phases:
        row["phases"] = phases(s, dt, device, seconds)
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--counts", type=int, nargs="+", default=[4096, 32768])
    ap.add_argument("--seconds", type=float, default=2.0, help="minimum timed wall time per count")
    ap.add_argument("--transfer", nargs="+", choices=list(TRANSFERS) + ["default"], default=["default"])
    ap.add_argument("--order", nargs="+", choices=["shuffled", "lattice", "sorted"], default=["shuffled"])
    ap.add_argument("--run", type=int, nargs="+", default=[None], help="particles per thread of the runs P2G")
    ap.add_argument("--vector-atomics", type=int, nargs="+", default=[None], choices=[0, 1],
                    help="P2G node adds as one red.global.add.v4.f32 (1; sm_90 cards only, else the "
                         "fallback runs) or four float atomics (0)")
    ap.add_argument("--phases", action="store_true", help="also time P2G, grid update and G2P apart")
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    name = device_label(args.device)
    print("| device | transfer | order | particles | grid | ms / substep | particle-substeps / s | "
          "memory B / particle | DRAM MB / substep | of peak bandwidth |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    runs_opts = lambda t, opt: opt if t in ("runs", "default") else [None]
    configs = [(t, o, r, v) for t in args.transfer for o in args.order for r in runs_opts(t, args.run)
               for v in args.vector_atomics]
    dev = wp.get_device(args.device)
    has_red_v4 = dev.is_cuda and dev.arch >= 90  # where the vector reduction exists (else the fallback runs)
    for n in args.counts:
        for transfer, order, run, va in configs:
            chosen = None if transfer == "default" else transfer
            va = None if va is None else bool(va)
            r = bench(n, args.device, args.seconds, chosen, order, args.phases, run, va)
            label = chosen or (GPU_TRANSFER if dev.is_cuda else "atomic")
            if label == "runs":
                label += f" ({run or RUN}, 3 planes)"
            if label.split()[0] in ("atomic", "runs") and has_red_v4 and (VECTOR_ATOMICS if va is None else va):
                label += " v4"
            mem = f"{r['mem'] / r['n']:.0f}" if r["mem"] else "n/a"
            print(f"| {name} | {label} | {order} | {r['n']} | {'x'.join(map(str, r['shape']))} | {r['ms']:.3f} | "
                  f"{r['thr']:.3g} | {mem} | {r['dram'] / 1e6:.1f} | "
                  f"{bandwidth_fraction(args.device, r['dram'], r['ms'])} |", flush=True)
            rows.append((label, order, r))
    if args.phases:
        print("\n| device | transfer | order | particles | P2G ms | grid ms | G2P ms |")
        print("|---|---|---|---|---|---|---|")
        for label, order, r in rows:
            ph = r["phases"]
            print(f"| {name} | {label} | {order} | {r['n']} | {ph['p2g']:.3f} | {ph['grid']:.3f} | {ph['g2p']:.3f} |")


if __name__ == "__main__":
    main()
