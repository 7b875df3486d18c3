#!/usr/bin/env python3
"""Benchmark one WCSPH step (neighbour grid + density + forces + integration), a DFSPH step and a
PBF step (neighbour lists + the density constraint's iterations + projection + XSPH) against
Warp's own SPH example (warp/examples/core/example_sph.py, shipped in warp-lang) at the same
particle count.

    python scripts/bench_sph.py --device cpu --counts 4096 32768
    python scripts/bench_sph.py --device cuda:0 --counts 65536 262144 1048576
    python scripts/bench_sph.py --device cuda:0 --counts 1048576 --codes wcsph --order lattice shuffled sorted
    python scripts/bench_sph.py --device cuda:0 --counts 1048576 --codes wcsph --lists 0 1
    python scripts/bench_sph.py --device cpu --counts 4096 32768 --codes wcsph pbf

RAF: a resting block of water (spacing s, support h = 2s, ~33 neighbours) on a ground plane with
dummy boundary particles and the SDF impulse on. Warp example: its kernels and step loop, with its
smoothing length chosen so that it has the same number of particles (its particles start one
smoothing length apart, so each has far fewer neighbours: the table reports both counts).
``--lists 0`` runs RAF's WCSPH force pass on the hash grid instead of the density pass's
neighbour lists (the default), to show what the lists buy.
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

import numpy as np
import warp as wp

from raf.benchmark import bandwidth_fraction, device_label, device_memory_used, ms_per_call
from raf.abstraction.lattices import fluid_block, lattice
from raf.solvers.options import Domain, Walls
from raf.solvers.sph import SPHConfig, SPHSolver


# Least DRAM traffic of one WCSPH step per particle (each pass reads and writes the particle arrays
# once; the neighbour reads are assumed to hit the caches): hash-grid build (x, keys, indices)
# 12+16, density (x, rho) 12+4, forces (x, v, rho, acceleration) 12+12+4+12, integration
# (x, v read and written) 48
DRAM_BYTES_PARTICLE = 28 + 16 + 40 + 48


def resting_block(n_target: int):
    """(s, side, fluid x, boundary x, domain lo, hi): a cube of side^3, about n_target, particles at
    s = 10 mm on the ground z = 0, with two layers of dummy boundary particles below it."""
    s = 0.01
    side = max(4, int(round(n_target ** (1 / 3))))
    lo = np.array([-2 * s * 4, -2 * s * 4, -4 * s])
    hi = np.array([side * s + 8 * s, side * s + 8 * s, side * s * 1.5])
    x = fluid_block([0, 0, 0], [side * s] * 3, s, lo)
    pts = lattice(lo, hi, s, lo)
    return s, side, x, pts[(pts[:, 2] < 0) & (pts[:, 2] >= -2 * s)], lo, hi


def bench_raf(n_target: int, device: str, seconds: float, variant: str = "wcsph", order: str = "lattice",
              lists: bool = True):
    s, side, x, xb, lo, hi = resting_block(n_target)
    if order != "lattice":  # a fluid that has mixed: memory order unrelated to space
        x = x[np.random.default_rng(0).permutation(len(x))]
    before = device_memory_used(device)
    config = SPHConfig(spacing=s, density=1000.0, speed_of_sound=10 * np.sqrt(2 * 9.81 * side * s), variant=variant,
                       neighbour_lists=lists)
    sph = SPHSolver(x, np.zeros_like(x), xb, config=config, domain=Domain(lower=lo, upper=hi), gravity=[0, 0, -9.81],
                    device=device, walls=Walls(plane_z=0.0))
    if order == "sorted":
        sph.reorder()  # as the World does on CUDA once a step
    mem = None if before is None else (device_memory_used(device) - before) / sph.n
    # WCSPH at its CFL step; DFSPH at 10x that (its step is set by the flow, not the sound speed)
    dt = sph.stable_dt(0.4, 1.0) if variant == "wcsph" else 10 * 0.4 * sph.h / (sph.c + 1.0)
    ms = ms_per_call(lambda: sph.substep(dt), device, seconds)
    it = sph.iterations
    iters = f" ({it['divergence'] / it['steps']:.1f} + {it['density'] / it['steps']:.1f} iterations)" if it["steps"] else ""
    return sph.n, ms, 33.5, dt, iters, mem


def bench_pbf(n_target: int, device: str, seconds: float, iterations: int = 4):
    """The same resting block and ground as bench_raf, as PBF at its own substep rule."""
    from raf.solvers.pbf import PBFConfig, PBFSolver

    s, _, x, xb, lo, hi = resting_block(n_target)
    before = device_memory_used(device)
    pbf = PBFSolver(x, np.zeros_like(x), xb, config=PBFConfig(spacing=s, density=1000.0, iterations=iterations),
                    domain=Domain(lower=lo, upper=hi), gravity=[0, 0, -9.81], device=device, walls=Walls(plane_z=0.0))
    mem = None if before is None else (device_memory_used(device) - before) / pbf.n
    dt = pbf.stable_dt(0.4, 1.0)
    ms = ms_per_call(lambda: pbf.substep(dt), device, seconds)
    return pbf.n, ms, 33.5, dt, f" ({iterations} iterations)", mem


def bench_warp_example(n_target: int, device: str, seconds: float):
    path = Path(wp.__file__).parent / "examples" / "core" / "example_sph.py"
    spec = importlib.util.spec_from_file_location("warp_example_sph", path)
    ex = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ex)
    width = height = length = 80.0
    h = (height * (width / 4.0) * (height / 4.0) / n_target) ** (1 / 3)
    n = int(height * (width / 4.0) * (height / 4.0) / h**3)
    mass = 0.01 * h**3
    dens_norm = (315.0 * mass) / (64.0 * np.pi * h**9)
    pres_norm = -(45.0 * mass) / (np.pi * h**6)
    visc_norm = (45.0 * 0.025 * mass) / (np.pi * h**6)
    with wp.ScopedDevice(device):
        x = wp.empty(n, dtype=wp.vec3)
        v = wp.zeros(n, dtype=wp.vec3)
        rho = wp.zeros(n, dtype=float)
        a = wp.zeros(n, dtype=wp.vec3)
        wp.launch(ex.initialize_particles, dim=n, inputs=[x, h, width, height, length])
        g = max(1, int(height / (4.0 * h)))
        grid = wp.HashGrid(g, g, g)
        dt = 0.01 * h

        def step():
            grid.build(x, h)
            wp.launch(ex.compute_density, dim=n, inputs=[grid.id, x, rho, dens_norm, h])
            wp.launch(ex.get_acceleration, dim=n, inputs=[grid.id, x, v, rho, a, 20.0, 1.0, -0.1, pres_norm, visc_norm, h])
            wp.launch(ex.apply_bounds, dim=n, inputs=[x, v, -0.95, width, height, length])
            wp.launch(ex.kick, dim=n, inputs=[v, a, dt])
            wp.launch(ex.drift, dim=n, inputs=[x, v, dt])

        ms = ms_per_call(step, device, seconds)
        from scipy.spatial import cKDTree


        xs = x.numpy()
        sample = xs[:: max(1, n // 2000)]
        nb = cKDTree(xs).query_ball_point(sample, h, return_length=True).mean()
    return n, ms, float(nb), dt, "", None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--counts", type=int, nargs="+", default=[4096, 32768])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--codes", nargs="+", default=["wcsph", "dfsph", "pbf", "warp"],
                    choices=["wcsph", "dfsph", "pbf", "warp"])
    ap.add_argument("--order", nargs="+", default=["sorted"], choices=["lattice", "shuffled", "sorted"],
                    help="memory order of RAF's particles: the lattice's, random, or sorted by hash cell "
                         "(SPHSolver.reorder, what the World does on CUDA once a step)")
    ap.add_argument("--lists", type=int, nargs="+", default=[1], choices=[0, 1],
                    help="the passes after the density pass read its neighbour lists (1) or query the hash "
                         "grids again (0)")
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    name = device_label(args.device)
    print("| device | code | particles | neighbours | dt (s) | ms / step | particle-steps / s | memory B / particle | "
          "of peak bandwidth (WCSPH) |")
    print("|---|---|---|---|---|---|---|---|---|")
    codes = [(f"RAF {v.upper()} ({o}{'' if li else ', no lists'})",
              lambda n, d, t, v=v, o=o, li=li: bench_raf(n, d, t, v, o, bool(li)))
             for v in ("wcsph", "dfsph") if v in args.codes for o in args.order for li in args.lists]
    if "pbf" in args.codes:
        codes.append(("RAF PBF", bench_pbf))
    if "warp" in args.codes:
        codes.append(("warp example_sph", bench_warp_example))
    for n in args.counts:
        for label, fn in codes:
            np_, ms, nb, dt, iters, mem = fn(n, args.device, args.seconds)
            bw = bandwidth_fraction(args.device, np_ * DRAM_BYTES_PARTICLE, ms) if label.startswith("RAF WCSPH") else "-"
            print(f"| {name} | {label}{iters} | {np_} | {nb:.0f} | {dt:.2e} | {ms:.3f} | {np_ / (ms * 1e-3):.3g} | "
                  f"{'n/a' if mem is None else f'{mem:.0f}'} | {bw} |", flush=True)


if __name__ == "__main__":
    main()
