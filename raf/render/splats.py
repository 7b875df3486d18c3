"""What raf-render draws of a frame that has no Gaussians of its own, as Gaussians:

- particles of assets without a Gaussian or mesh frame (fluids, MPM blocks): isotropic
  splats, sigma = 0.8 of the particle radius (half the spacing), opacity 0.9, one flat colour
  per asset;
- surfaces (a cloth's or a skinned soft body's mesh frames, and the run's static collision
  mesh): flat disc splats on points sampled once, area-weighted, on the first frame's
  triangles and carried by their barycentric coordinates, so a deforming sheet keeps its
  samples; each disc lies in its triangle's plane (sigma one sample spacing in the
  plane, 0.05 across) and is shaded by its normal, c = base (0.35 + 0.65 |n . l|) with l
  from above and in front. The static mesh is drawn one-sided (discs facing away from the
  camera are left out, so the inside of a closed tank shows from outside); sheets two-sided.

Colours are view-independent (the SH's DC term only). Where the static mesh stands between the
camera and what moves (a tank's near wall, a bowl's near rim), those discs are ghosted (opacity
0.06 each, about 0.3 where the overlapping discs add up; ``ghost_occluders``): a coarse depth buffer of the moving splats' centres, 8 px cells
widened by one cell, decides which.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raf.assets.gaussians import GaussianData, matrix_to_quat_wxyz
from raf.recoupling.sh import C0

PALETTE = np.array([[0.20, 0.45, 0.85], [0.90, 0.55, 0.15], [0.30, 0.65, 0.35], [0.75, 0.30, 0.55],
                    [0.55, 0.40, 0.25], [0.35, 0.70, 0.75]])
STATIC_COLOUR = np.array([0.78, 0.77, 0.74])
LIGHT = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])


def _from_colours(x, scales, quats, opacity, rgb, normals=None) -> GaussianData:
    return GaussianData.from_activated(np.asarray(x, np.float32), scales, quats, np.full(len(x), opacity),
                                       ((np.asarray(rgb, np.float64) - 0.5) / C0).astype(np.float32), normals=normals)


def facing(g: GaussianData, eye) -> GaussianData:
    """The discs of ``g`` (surface splats, which carry their normals) that face ``eye``."""
    return g.subset(np.einsum("nd,nd->n", g.normals.astype(np.float64), np.asarray(eye, np.float64) - g.means) > 0.0)


def particle_splats(x: np.ndarray, radius: np.ndarray, colour) -> GaussianData:
    n = len(x)
    s = np.repeat(0.8 * np.asarray(radius, np.float64)[:, None], 3, axis=1)
    return _from_colours(x, s, np.tile([1.0, 0, 0, 0], (n, 1)), 0.9, np.tile(colour, (n, 1)))


@dataclass
class SurfaceSamples:
    """Points fixed on a triangle mesh: ``face`` index and barycentric ``bary`` (n, 3) of each,
    and the ``spacing`` they were drawn at (m)."""

    face: np.ndarray
    bary: np.ndarray
    spacing: float

    @classmethod
    def on(cls, vertices, faces, spacing: float, most: int = 150_000, seed: int = 0) -> "SurfaceSamples":
        """About one sample per ``spacing``² of area (fewer, and wider apart, past ``most``)."""
        v = np.asarray(vertices, np.float64)
        tri = v[np.asarray(faces)]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        total = float(area.sum())
        n = int(min(most, max(1, round(total / spacing**2)))) if total > 0 else 0
        spacing = float(np.sqrt(total / n)) if n else spacing
        rng = np.random.default_rng(seed)
        face = rng.choice(len(area), size=n, p=area / total) if n else np.zeros(0, int)
        u, w = rng.random(n), rng.random(n)
        flip = u + w > 1.0  # fold the unit square onto the triangle: uniform over its area
        u[flip], w[flip] = 1.0 - u[flip], 1.0 - w[flip]
        return cls(face, np.stack([1.0 - u - w, u, w], axis=1), spacing)

    def splats(self, vertices, faces, colour, eye=None) -> GaussianData:
        """Disc splats at the samples on the mesh as it is now, each with its triangle's normal;
        with ``eye``, only the discs whose triangle faces it (one-sided, ``facing``)."""
        v = np.asarray(vertices, np.float64)
        tri = v[np.asarray(faces)[self.face]]
        x = np.einsum("nk,nkd->nd", self.bary, tri)
        e1 = tri[:, 1] - tri[:, 0]
        nrm = np.cross(e1, tri[:, 2] - tri[:, 0])
        keep = np.linalg.norm(nrm, axis=1) > 1e-15  # a collapsed triangle has no plane
        x, e1, nrm = x[keep], e1[keep], nrm[keep]
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        t1 = e1 - np.einsum("nd,nd->n", e1, nrm)[:, None] * nrm
        t1 /= np.maximum(np.linalg.norm(t1, axis=1, keepdims=True), 1e-15)
        rot = np.stack([t1, np.cross(nrm, t1), nrm], axis=2)  # columns: the disc's axes
        scales = np.tile([self.spacing, self.spacing, 0.05 * self.spacing], (len(x), 1))
        shade = 0.35 + 0.65 * np.abs(nrm @ LIGHT)
        g = _from_colours(x, scales, matrix_to_quat_wxyz(rot), 0.95, shade[:, None] * np.asarray(colour)[None], nrm)
        return g if eye is None else facing(g, eye)


def ghost_occluders(static: GaussianData, moving: GaussianData, cam, opacity: float = 0.06, cell: int = 8) -> GaussianData:
    """``static`` with the splats that lie in front of ``moving`` as ``cam`` sees it made faint."""
    if not len(static) or not len(moving):
        return static
    nx, ny = -(-int(cam.width) // cell), -(-int(cam.height) // cell)

    def cells(x):
        p = np.asarray(x, np.float64) @ np.asarray(cam.R, np.float64).T + np.asarray(cam.t, np.float64)
        z = np.maximum(p[:, 2], 1e-9)
        i = np.floor((cam.fx * p[:, 0] / z + cam.cx) / cell).astype(int)
        j = np.floor((cam.fy * p[:, 1] / z + cam.cy) / cell).astype(int)
        ok = (p[:, 2] > 0) & (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        return i, j, p[:, 2], ok

    i, j, z, ok = cells(moving.means)
    near = np.full((ny + 2, nx + 2), np.inf)  # padded by one cell for the widening below
    np.minimum.at(near, (j[ok] + 1, i[ok] + 1), z[ok])
    widened = near.copy()
    for dj in (-1, 0, 1):
        for di in (-1, 0, 1):
            widened[1:-1, 1:-1] = np.minimum(widened[1:-1, 1:-1], near[1 + dj: ny + 1 + dj, 1 + di: nx + 1 + di])
    i, j, z, ok = cells(static.means)
    front = np.zeros(len(static), bool)
    front[ok] = z[ok] < widened[j[ok] + 1, i[ok] + 1]
    out = static.subset(np.arange(len(static)))
    out.opacity_logit = out.opacity_logit.copy()
    out.opacity_logit[front] = np.float32(np.log(opacity / (1.0 - opacity)))
    return out
