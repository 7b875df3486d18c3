#!/usr/bin/env python3
"""Benchmark one MLS-MPM substep (P2G + grid + G2P, fixed-corotated, static collider on).

    python scripts/bench_mpm.py --device cpu --counts 4096 32768
    python scripts/bench_mpm.py --device cuda:0 --counts 65536 1048576 8388608 --phases

A cube of material (8 particles per cell, jittered lattice) rests on a ground plane
collider inside a grid with 8 cells of margin. ``--order shuffled`` stores the particles in
random memory order, as Poisson-disk sampling leaves them; ``lattice`` keeps the lattice's
order (already spatially coherent; the World sorts the arrays by cell on CUDA). ``--transfer`` picks the P2G: atomic (one global atomic
per node and particle; the default), tiled (per spatial block in shared memory) or gather
(particles binned by cell, every node sums the 27 cells around it, no atomics); several can be
listed.

Prints a markdown table: device, transfer, order, particles, grid, ms per substep,
particle-substeps per second, GPU memory per particle (measured: the device's free memory
before and after building the solver, grid included), the bytes a substep must move through
DRAM at least (see ``DRAM_BYTES_*``), and that traffic as a fraction of the card's peak
bandwidth. ``--phases`` adds a second table with binning, P2G, grid update and G2P timed apart.
"""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import numpy as np
import warp as wp

from raf.abstraction.particles import Material
from raf.benchmark import bandwidth_fraction, device_label, device_memory_used, ms_per_call
from raf.solvers.mpm import GPU_TRANSFER, P2G_BLOCK_DIM, TRANSFERS, Collider, MPMSolver

# Least DRAM traffic of one substep (float32/int32), counted from the kernels' loads and stores:
#   P2G reads x, v, C, F, mass, vol, mu, lam, model         12+12+36+36+4*5 = 116
#   G2P reads x, F, mass, writes x, v, C, F                  12+36+4 + 12+12+36+36 = 148
#   binning (tiled only): x, key, rank, order, plus order in P2G and G2P    12+4*4 + 4*2 = 36
#   per grid node: clear + P2G flush (m v, m: 16 + 16), grid update reads it and the
#   collider's sdf and normal, writes m and v (16+4+12+4+12), G2P reads v (12)        92
DRAM_BYTES_PARTICLE = 116 + 148
DRAM_BYTES_BINNING = 36
DRAM_BYTES_NODE = 32 + 48 + 12
#   gather only: the sources pass writes x, (m v, m), the affine matrix and the node pass reads them  2 * (12+16+36)
DRAM_BYTES_SOURCES = 128


def setup(n_target: int, device: str, ppc: int = 8, transfer: str | None = None, shuffle: bool = False):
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
    s = MPMSolver(x, np.zeros_like(x), vol * 1000.0, vol, [mat], np.zeros(n, np.int32), lo, hi, dx,
                  [0, 0, -9.81], contact, col, device, transfer=transfer)
    return s


def phases(s: MPMSolver, dt: float, device: str, seconds: float) -> dict:
    """Milliseconds of each part of a substep, each launched on its own (same arguments as
    ``MPMSolver.substep``)."""
    o = wp.vec3(*s.origin.astype(np.float32))
    c = s.contact
    parts = [s.x, s.v, s.C, s.F, s.mass, s.vol, s.mu, s.lam, s.model, s.visc, o, s.inv_dx, dt, s.grid]
    out = {}
    b = s.bins
    if b is not None:
        out["binning"] = ms_per_call(lambda: b.update(s.x, o, s.inv_dx), device, seconds)
    if s.transfer == "gather":
        def p2g():
            wp.launch(s.p2g_sources, dim=s.n, inputs=[b.order] + parts[:-1] + [wp.vec3i(*s.shape), s.src_x, s.src_mv,
                                                                                   s.src_affine], device=device)
            wp.launch(s.p2g_gather, dim=s.shape, inputs=[b.start, b.count, s.src_x, s.src_mv, s.src_affine, o,
                                                         s.inv_dx, s.grid], device=device)
        out["p2g"] = ms_per_call(p2g, device, seconds)
    elif s.transfer == "tiled":
        out["p2g"] = ms_per_call(lambda: wp.launch_tiled(s.p2g_tiled, dim=[b.n_blocks], inputs=[b.order, b.start, b.count, b.nb[1], b.nb[2]] + parts,
                                                         block_dim=P2G_BLOCK_DIM, device=device), device, seconds)
    else:
        out["p2g"] = ms_per_call(lambda: wp.launch(s.p2g, dim=s.n, inputs=parts, device=device), device, seconds)
    out["grid"] = ms_per_call(lambda: wp.launch(s.grid_update, dim=s.shape, inputs=[
        s.grid, s.grid_m, s.grid_v, wp.vec3(0.0, 0.0, -9.81), dt, s.node_sdf, s.node_n, float(c.restitution),
        float(c.friction), 0.25 * s.dx, 0.5 * s.dx, s.ledger], device=device), device, seconds)
    out["g2p"] = ms_per_call(lambda: wp.launch(s.g2p, dim=s.n, inputs=[
        s.x, s.v, s.C, s.F, s.F_total, s.mu, s.yield_stress, s.model, s.mass, o, s.inv_dx, 0.0, s.grid_v,
        s.node_sdf, s.node_n, float(c.friction), wp.vec3(*s.lo_clamp.astype(np.float32)),
        wp.vec3(*s.hi_clamp.astype(np.float32)), s.escaped, s.ledger], device=device), device, seconds)
    return out


def bench(n_target: int, device: str, seconds: float, transfer: str | None, shuffle: bool, with_phases: bool):
    before = device_memory_used(device)
    s = setup(n_target, device, transfer=transfer, shuffle=shuffle)
    mem = device_memory_used(device) - before if before is not None else None
    dt = s.stable_dt(0.4, 1.0)
    ms = ms_per_call(lambda: s.substep(dt), device, seconds)
    nodes = int(np.prod(s.shape))
    dram = s.n * (DRAM_BYTES_PARTICLE + (DRAM_BYTES_BINNING if s.bins is not None else 0)
                 + (DRAM_BYTES_SOURCES if s.transfer == "gather" else 0)) + nodes * DRAM_BYTES_NODE
    row = dict(n=s.n, shape=s.shape, ms=ms, thr=s.n / (ms * 1e-3), nodes=nodes, mem=mem, dram=dram)
    if with_phases:
        # dt = 0 in the G2P-alone launch keeps the state fixed while it repeats
        row["phases"] = phases(s, dt, device, seconds)
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--counts", type=int, nargs="+", default=[4096, 32768])
    ap.add_argument("--seconds", type=float, default=2.0, help="minimum timed wall time per count")
    ap.add_argument("--transfer", nargs="+", choices=list(TRANSFERS) + ["default"], default=["default"])
    ap.add_argument("--order", nargs="+", choices=["shuffled", "lattice"], default=["shuffled"])
    ap.add_argument("--phases", action="store_true", help="also time binning, P2G, grid update and G2P apart")
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    name = device_label(args.device)
    print("| device | transfer | order | particles | grid | ms / substep | particle-substeps / s | "
          "memory B / particle | DRAM MB / substep | of peak bandwidth |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for n in args.counts:
        for transfer in args.transfer:
            chosen = None if transfer == "default" else transfer
            for order in args.order:
                r = bench(n, args.device, args.seconds, chosen, order == "shuffled", args.phases)
                label = chosen or (GPU_TRANSFER if wp.get_device(args.device).is_cuda else "atomic")
                mem = f"{r['mem'] / r['n']:.0f}" if r["mem"] else "n/a"
                print(f"| {name} | {label} | {order} | {r['n']} | {'x'.join(map(str, r['shape']))} | {r['ms']:.3f} | "
                      f"{r['thr']:.3g} | {mem} | {r['dram'] / 1e6:.1f} | "
                      f"{bandwidth_fraction(args.device, r['dram'], r['ms'])} |", flush=True)
                rows.append((label, order, r))
    if args.phases:
        print("\n| device | transfer | order | particles | binning ms | P2G ms | grid ms | G2P ms |")
        print("|---|---|---|---|---|---|---|---|")
        for label, order, r in rows:
            ph = r["phases"]
            print(f"| {name} | {label} | {order} | {r['n']} | {ph.get('binning', 0.0):.3f} | {ph['p2g']:.3f} | "
                  f"{ph['grid']:.3f} | {ph['g2p']:.3f} |")


if __name__ == "__main__":
    main()
