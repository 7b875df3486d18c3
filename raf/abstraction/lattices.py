"""Regular lattices of Stage 1: fluid blocks, the dummy boundary particles of M_static and of the
domain box (for SPH, docs/solvers/sph.md), and cloth sheets (for XPBD, docs/solvers/pbd.md).
Fluid and boundary particles share one lattice, the domain's, so that they form one regular
lattice at rest.
"""

from __future__ import annotations

import numpy as np
import trimesh


def lattice(lo, hi, spacing: float, origin) -> np.ndarray:
    """Points origin + (i + 1/2) spacing that lie in the box [lo, hi]."""
    lo, hi, origin = (np.asarray(a, float) for a in (lo, hi, origin))
    i0 = np.ceil((lo - origin) / spacing - 0.5 - 1e-9).astype(int)
    i1 = np.floor((hi - origin) / spacing - 0.5 + 1e-9).astype(int)
    if np.any(i1 < i0):
        return np.zeros((0, 3))
    idx = np.stack(np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(i0, i1)], indexing="ij"), -1).reshape(-1, 3)
    return origin + (idx + 0.5) * spacing


def boundary_particles(collider, lo, hi, spacing: float, depth: float) -> np.ndarray:
    """Dummy boundary particles: the points of the fluid's lattice (origin ``lo``) that lie inside
    the collider (StaticWorld or GroundPlane) no deeper than ``depth`` (the kernel support)."""
    if collider is None:
        return np.zeros((0, 3))
    pts = lattice(lo, hi, spacing, lo)
    sdf, _, _ = collider.query(pts, max_dist=depth + spacing)
    return pts[(sdf < 0) & (sdf >= -depth)]


def domain_wall_particles(collider, lo, hi, spacing: float, depth: float) -> np.ndarray:
    """Dummy boundary particles behind the domain box's floor and four side walls (its top stays
    open): the points of the fluid's lattice (origin ``lo``) within ``depth`` outside the box.
    Points deeper than ``depth`` inside the collider are left out: no fluid gets near them.

    Why: the box's walls hold the fluid by clamping (SPHSolver's integration), and a clamp alone
    gives a particle at a wall no neighbours beyond it. WCSPH tolerates that; DFSPH does not. A
    DFSPH block thrown into a corner of the box blew up within 60 substeps (the particles piled
    on the clamped planes have large alpha, and the density solve's kappa drove them to 100 m/s),
    and in bear_in_garden at high the splash that ran off the captured lawn did the same in the
    box's bottom corner. With these particles the wall is a boundary like M_static's."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    ext_lo, ext_hi = lo - depth, hi + depth
    ext_hi[2] = hi[2]  # no ceiling
    pts = lattice(ext_lo, ext_hi, spacing, lo)
    pts = pts[np.any((pts < lo) | (pts > hi), axis=1)]
    if collider is not None and len(pts):
        sdf, _, _ = collider.query(pts, max_dist=10.0)  # far enough that a deep point's sign is known
        pts = pts[sdf >= -depth]
    return pts


def fluid_block(lo, hi, spacing: float, origin) -> np.ndarray:
    """Fluid particles filling the box [lo, hi] on the lattice of the domain (``origin`` = its
    lower corner), so that fluid and boundary particles form one regular lattice at rest."""
    return lattice(lo, hi, spacing, origin)


def cloth_grid(size, spacing: float) -> trimesh.Trimesh:
    """A rectangular cloth in the xy plane, centred on the origin, triangulated with alternating diagonals."""
    nx, ny = (max(2, int(round(s / spacing)) + 1) for s in size)
    xs, ys = np.linspace(-size[0] / 2, size[0] / 2, nx), np.linspace(-size[1] / 2, size[1] / 2, ny)
    v = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    v = np.column_stack([v, np.zeros(len(v))])
    f = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            a, b, c, d = i * ny + j, (i + 1) * ny + j, (i + 1) * ny + j + 1, i * ny + j + 1
            f += [[a, b, c], [a, c, d]] if (i + j) % 2 == 0 else [[a, b, d], [b, c, d]]
    return trimesh.Trimesh(v, np.array(f), process=False)
