#!/usr/bin/env python3
"""The density error of a run's fluid, measured the same way whatever solver moved it.

    python scripts/fluid_density.py RUN_DIR [RUN_DIR ...] [--frames last|all]

For each run directory (a raf-sim output with trajectory.npz): the fluid particles' density in
float64 from the cubic spline at h = 2 s (s the fluid spacing, m = rho_0 s^3 so rho_0 = m / s^3),
normalised so that the rest lattice reads rho_0 exactly, over the particles with a full
neighbourhood (at least the 26 lattice neighbours within h: particles at a wall or the free
surface, whose neighbourhood is cut, are left out). Prints the mean of rho/rho_0 - 1 and of its
absolute value, per run. SPH and PBF estimate their own densities with different kernels; this one
is neither's, so their fluids can be compared.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree


def cubic(q: np.ndarray) -> np.ndarray:
    """The cubic spline of support 1 (Monaghan 1992), times h^3: 8/pi {6q^3 - 6q^2 + 1; 2(1-q)^3}."""
    w = np.where(q <= 0.5, 6 * q**3 - 6 * q**2 + 1, 2 * (1 - q) ** 3)
    return np.where(q <= 1.0, 8.0 / np.pi * w, 0.0)


def lattice_sum(s: float, h: float) -> float:
    g = np.arange(-3, 4) * s
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return float((s**3 / h**3 * cubic(np.linalg.norm(pts, axis=1) / h)).sum())


def density_error(x: np.ndarray, m: float, s: float) -> tuple[float, float, int]:
    """(mean rho/rho_0 - 1, mean |rho/rho_0 - 1|, particles counted) of one frame's fluid."""
    h = 2.0 * s
    tree = cKDTree(x)
    pairs = tree.query_pairs(h, output_type="ndarray")
    r = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    w = cubic(r / h) / h**3
    rho = np.full(len(x), cubic(np.zeros(1))[0] / h**3) * m
    np.add.at(rho, pairs[:, 0], m * w)
    np.add.at(rho, pairs[:, 1], m * w)
    count = np.bincount(pairs.ravel(), minlength=len(x))
    full = count >= 26
    rel = rho[full] / (m / s**3) / lattice_sum(s, h) - 1.0
    return (float(rel.mean()), float(np.abs(rel).mean()), int(full.sum())) if full.any() else (np.nan, np.nan, 0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--frames", choices=["last", "all"], default="last")
    args = ap.parse_args()
    print("| run | solvers | frames | particles counted | mean rho/rho_0 - 1 | mean abs |")
    print("|---|---|---|---|---|---|")
    for run in args.runs:
        t = np.load(run / "trajectory.npz", allow_pickle=True)
        meta = json.loads(str(t["meta"]))
        kinds = [a["kind"] for a in meta["assets"]]
        mass, spacing, aid = t["mass"], t["spacing"], t["asset_id"]
        fluid = np.zeros(len(mass), bool)
        for a in np.unique(aid):  # a fluid asset: m = rho_0 s^3 on its lattice
            sel = aid == a
            if kinds[int(a)] != "fluid":
                continue
            fluid |= sel
        frames = [len(t["x"]) - 1] if args.frames == "last" else range(1, len(t["x"]))
        s = float(np.median(spacing[aid[fluid]]))  # per asset
        m = float(np.median(mass[fluid]))
        out = [density_error(t["x"][k][fluid].astype(np.float64), m, s) for k in frames]
        mean = np.nanmean([o[0] for o in out])
        mabs = np.nanmean([o[1] for o in out])
        print(f"| {run.name} | {','.join(meta['solvers'])} | {len(out)} | {out[-1][2]} | {mean:+.4f} | {mabs:.4f} |")


if __name__ == "__main__":
    main()
