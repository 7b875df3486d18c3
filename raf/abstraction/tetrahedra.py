"""A watertight mesh as tetrahedra for the PBD soft body (docs/solvers/pbd_soft.md).

The points are the points of a lattice of ``spacing`` strictly inside the mesh (farther than a
quarter spacing from its surface) plus the mesh's vertices; scipy's Delaunay tetrahedralisation
(Qhull, BSD licence) of them, keeping the tetrahedra whose centroid lies inside the mesh and whose
volume is not degenerate. The render mesh is then skinned to the tetrahedra by barycentric
coordinates: each vertex to the kept tetrahedron that contains it (or, where none does, the one
whose centroid is nearest, extrapolated), which reproduces any affine motion exactly.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import Delaunay, cKDTree

from raf.abstraction.meshes import SkinBinding
from raf.errors import ConfigError


def tetrahedralise(mesh: trimesh.Trimesh, spacing: float, device: str, where: str) -> tuple[np.ndarray, np.ndarray]:
    """(points (N,3), tets (T,4) indices into them) filling the watertight ``mesh``; points that
    no kept tetrahedron uses are dropped."""
    from raf.geometry import StaticWorld

    if not mesh.is_watertight:
        raise ConfigError(f"{where}: the mesh is not watertight; a PBD soft body needs a closed surface")
    lo, hi = mesh.bounds
    g = [np.arange(lo[k] + 0.5 * spacing, hi[k], spacing) for k in range(3)]
    grid = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3)
    world, reach = StaticWorld(mesh, device), float(np.linalg.norm(hi - lo))
    sdf, _, _ = world.query(grid, max_dist=reach)
    inner = grid[sdf < -0.25 * spacing]
    pts = np.concatenate([np.asarray(mesh.vertices, np.float64), inner])
    tets = Delaunay(pts).simplices
    centroid = pts[tets].mean(1)
    c_sdf, _, _ = world.query(centroid, max_dist=reach)
    vol = signed_volume(pts[tets])
    keep = (c_sdf < 0) & (np.abs(vol) > 1e-6 * spacing**3)
    tets = tets[keep]
    tets[vol[keep] < 0] = tets[vol[keep] < 0][:, [0, 2, 1, 3]]  # every tetrahedron positively oriented
    if not len(tets):
        raise ConfigError(f"{where}: no tetrahedra at spacing {spacing:g} m; the mesh is thinner than that")
    used = np.unique(tets)
    remap = np.full(len(pts), -1, np.int64)
    remap[used] = np.arange(len(used))
    return pts[used], remap[tets].astype(np.int32)


def signed_volume(corners: np.ndarray) -> np.ndarray:
    """(1/6)(x1 - x0) x (x2 - x0) . (x3 - x0) of (T,4,3) corners: the paper's C_vol + V0."""
    a, b, c = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0], corners[:, 3] - corners[:, 0]
    return np.einsum("ij,ij->i", np.cross(a, b), c) / 6.0


def bind_to_tets(mesh: trimesh.Trimesh, points: np.ndarray, tets: np.ndarray) -> SkinBinding:
    """Each render vertex as barycentric weights of the four corners of its tetrahedron."""
    verts = np.asarray(mesh.vertices, np.float64)
    corners = points[tets]  # (T,4,3)
    centroid = corners.mean(1)
    # the candidates nearest by centroid; the first that contains the vertex, else the nearest
    k = min(16, len(tets))
    _, cand = cKDTree(centroid).query(verts, k=k)
    cand = cand.reshape(len(verts), k)
    chosen = cand[:, 0].copy()
    bary = _barycentric(corners[chosen], verts)
    for j in range(k - 1, -1, -1):  # the nearest containing candidate wins
        b = _barycentric(corners[cand[:, j]], verts)
        inside = (b >= -1e-9).all(1)
        chosen[inside] = cand[inside, j]
        bary[inside] = b[inside]
    return SkinBinding(np.asarray(mesh.faces, np.int32), verts, tets[chosen].astype(np.int32), bary)


def _barycentric(corners: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(V,4) weights w with sum w = 1 and sum w_k x_k = p, for (V,4,3) corners."""
    m = np.swapaxes(corners[:, 1:] - corners[:, :1], 1, 2)  # (V,3,3), columns x_k - x_0
    w = np.linalg.solve(m, (p - corners[:, 0])[..., None])[..., 0]
    return np.concatenate([1.0 - w.sum(1, keepdims=True), w], axis=1)
