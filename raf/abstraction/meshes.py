"""Stage 1 for virtual mesh assets: particles inside a watertight mesh and the skinning weights
that bring the simulated particles back onto the template mesh (paper supplement S3).

Particles: Poisson-disk samples (r_min) in the grid cells of spacing dx that overlap the mesh,
kept where the mesh's signed distance is negative, with V_total = the mesh's exact volume.

Skinning (our choice where the paper leaves room): every template vertex v_i is bound to its K
nearest particles x_k with the weights that reproduce it exactly at rest, sum_k w_ik = 1 and
sum_k w_ik x_k = v_i, and among those the ones of least weighted norm sum_k w_ik^2 d_ik^2
(d_ik the rest distance), so near particles dominate. Then v'_i = sum_k w_ik x'_k is the rest
mesh at rest and moves exactly with any affine motion of the particles, rigid motion included.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from raf.abstraction.sampling import poisson_disk_in_cells
from raf.errors import AssetError


@dataclass
class SkinBinding:
    faces: np.ndarray  # (F,3) template mesh faces
    rest_vertices: np.ndarray  # (V,3)
    index: np.ndarray  # (V,K) indices into the asset's particles
    weight: np.ndarray  # (V,K)

    def skin(self, x_asset: np.ndarray) -> np.ndarray:
        """Deformed vertices v'_i = sum_k w_ik x'_k from the asset's current particle positions."""
        return np.einsum("vk,vki->vi", self.weight, np.asarray(x_asset, np.float64)[self.index])


def particles_in_mesh(mesh: trimesh.Trimesh, dx: float, r_min: float, seed: int, device: str, where: str):
    """(x, V_total) for a watertight mesh."""
    from raf.geometry import StaticWorld

    if not mesh.is_watertight:
        raise AssetError(f"{where}: the mesh is not watertight ({len(mesh.faces)} faces); a soft body needs an inside")
    lo, hi = mesh.bounds
    shape = tuple(int(s) for s in np.ceil((hi - lo) / dx) + 1)
    origin = lo - 0.5 * dx * (np.asarray(shape) - (hi - lo) / dx)
    mask = np.ones(shape, bool)
    x = poisson_disk_in_cells(mask, origin, dx, r_min, seed=seed)
    sdf, _, _ = StaticWorld(mesh, device).query(x, max_dist=float(np.ptp(mesh.bounds, 0).max()))
    x = x[sdf < 0]
    if len(x) < 4:
        raise AssetError(f"{where}: the mesh holds {len(x)} particles at dx = {dx} m; it needs at least 4 (lower dx)")
    return x, float(mesh.volume)


def bind_skin(mesh: trimesh.Trimesh, particles: np.ndarray, k: int = 8) -> SkinBinding:
    verts = np.asarray(mesh.vertices, np.float64)
    k = min(k, len(particles))
    d, idx = cKDTree(particles).query(verts, k=k)
    xk = particles[idx]  # (V,K,3)
    # min 1/2 w^T D w subject to A w = b, A = [1; x_k^T] (4 x K), b = [1; v]: w = D^-1 A^T (A D^-1 A^T)^-1 b
    dinv = 1.0 / (d**2 + 1e-12)
    a = np.concatenate([np.ones((len(verts), 1, k)), np.swapaxes(xk - verts[:, None], 1, 2)], axis=1)  # centred at v
    b = np.zeros((len(verts), 4))
    b[:, 0] = 1.0
    m = np.einsum("vik,vk,vjk->vij", a, dinv, a)
    lam = np.linalg.solve(m + 1e-18 * np.eye(4), b[..., None])[..., 0]
    w = dinv * np.einsum("vik,vi->vk", a, lam)
    return SkinBinding(np.asarray(mesh.faces, np.int32), verts, idx.astype(np.int32), w)
