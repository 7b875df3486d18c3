"""The opacity field d(x) = sum_g sigma_g exp(-1/2 (x-k_g)^T Sigma_g^-1 (x-k_g)) on a grid.

Each Gaussian is splatted (atomic adds, on the Warp device) into the cells whose centres
lie within 3 standard deviations along its largest axis; beyond that its contribution is
below exp(-4.5) = 1.1 % of its opacity. The support is capped at ``MAX_RADIUS_CELLS`` so a
few huge background Gaussians of a capture cannot make the pass quadratic; the cap is far
beyond every asset Gaussian at the grid spacings RAF uses.

Anti-aliasing (our choice): trained 3DGS surfaces are made of flat Gaussians far thinner
than a cell, so point samples at cell centres would miss them and leave holes in the
shell. Like the low-pass dilation a 3DGS rasteriser adds in screen space, each covariance
is dilated by (``DILATION_DX`` * dx)^2 I with its opacity kept. The occupied volume then
converges to the asset's volume as dx shrinks (tests/test_abstraction.py shows the trend).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile

MAX_RADIUS_CELLS = 16
DILATION_DX = 0.25


@dataclass
class GridSpec:
    """Cell-centred grid: cell (i,j,k) has centre origin + (i+0.5, j+0.5, k+0.5) * dx."""

    origin: np.ndarray
    dx: float
    shape: tuple[int, int, int]

    @classmethod
    def around(cls, lo, hi, dx: float, pad_cells: int = 2) -> "GridSpec":
        lo = np.asarray(lo, np.float64) - pad_cells * dx
        hi = np.asarray(hi, np.float64) + pad_cells * dx
        shape = tuple(int(s) for s in np.maximum(np.ceil((hi - lo) / dx), 1).astype(int))
        return cls(lo, float(dx), shape)

    def centres(self) -> np.ndarray:
        idx = np.stack(np.meshgrid(*[np.arange(n) for n in self.shape], indexing="ij"), -1)
        return self.origin + (idx + 0.5) * self.dx


@wp.kernel
def _splat_opacity(
    means: wp.array(dtype=wp.vec3),
    inv_cov: wp.array(dtype=wp.mat33),
    opacity: wp.array(dtype=float),
    radius: wp.array(dtype=float),
    origin: wp.vec3,
    dx: float,
    max_r: int,
    field: wp.array3d(dtype=float),
):
    g = wp.tid()
    m = means[g]
    a = inv_cov[g]
    op = opacity[g]
    r = wp.min(int(wp.ceil(radius[g] / dx)), max_r)
    c = (m - origin) / dx
    ci = int(wp.floor(c[0]))
    cj = int(wp.floor(c[1]))
    ck = int(wp.floor(c[2]))
    nx = field.shape[0]
    ny = field.shape[1]
    nz = field.shape[2]
    for i in range(wp.max(ci - r, 0), wp.min(ci + r + 1, nx)):
        for j in range(wp.max(cj - r, 0), wp.min(cj + r + 1, ny)):
            for k in range(wp.max(ck - r, 0), wp.min(ck + r + 1, nz)):
                p = origin + wp.vec3(float(i) + 0.5, float(j) + 0.5, float(k) + 0.5) * dx
                d = p - m
                e = 0.5 * wp.dot(d, a * d)
                if e < 4.5:
                    wp.atomic_add(field, i, j, k, op * wp.exp(-e))


def opacity_field(means, covariances, opacities, grid: GridSpec, device: str = "cpu") -> np.ndarray:
    """Evaluate d(x) at the cell centres of ``grid``; returns an array of ``grid.shape``."""
    cov = np.asarray(covariances, np.float64)
    cov = cov + np.eye(3) * (DILATION_DX * grid.dx) ** 2
    inv = np.linalg.inv(cov).astype(np.float32)
    radius = 3.0 * np.sqrt(np.linalg.eigvalsh(cov)[:, -1])
    field = wp.zeros(grid.shape, dtype=float, device=device)
    wp.launch(
        _splat_opacity,
        dim=len(means),
        inputs=[
            wp.array(np.asarray(means, np.float32), dtype=wp.vec3, device=device),
            wp.array(inv, dtype=wp.mat33, device=device),
            wp.array(np.asarray(opacities, np.float32), dtype=float, device=device),
            wp.array(radius.astype(np.float32), dtype=float, device=device),
            wp.vec3(*grid.origin.astype(np.float32)),
            float(grid.dx),
            MAX_RADIUS_CELLS,
            field,
        ],
        device=device,
    )
    return field.numpy()


def solid_cells(occupied: np.ndarray) -> np.ndarray:
    """Occupied cells plus the cells they enclose, by the six-ray test of PhysGaussian's
    interior filling: an empty cell is inside if rays along +-x, +-y and +-z from it all hit
    an occupied cell. Unlike a flood fill, a pinhole in a captured shell only spoils the rays
    through it, not the whole interior."""
    inside = np.ones(occupied.shape, bool)
    for axis in range(3):
        fwd = np.maximum.accumulate(occupied, axis=axis)
        bwd = np.flip(np.maximum.accumulate(np.flip(occupied, axis), axis=axis), axis)
        inside &= fwd & bwd
    return occupied | inside
