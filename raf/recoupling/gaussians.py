"""Stage 3 for 3DGS assets: drive every Gaussian from the simulated particles.

For Gaussian j bound to particles k (weights w_jk, see raf.abstraction.particles):
    F_j  = sum_k w_jk F_k,                 x'_j = sum_k w_jk (x_k + F_k (X_j - X_k))
    Sigma'_j = F_j Sigma_rest,j F_j^T,      opacity kept,
    SH of degree 1-3 rotated by R_j = polar(F_j) (the rotation of F_j = R_j S_j).
The weighted sums run on the Warp device; SH rotation runs on the host (raf.recoupling.sh).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from raf.abstraction.particles import GaussianCache
from raf.assets.gaussians import GaussianData, scale_rotation_from_covariance
from raf.recoupling.sh import rotate_sh


@wp.kernel
def _recouple(
    x_rest: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3), f: wp.array(dtype=wp.mat33),
    slot: wp.array(dtype=int), g_rest: wp.array(dtype=wp.vec3), cov_rest: wp.array(dtype=wp.mat33),
    bind_idx: wp.array2d(dtype=int), bind_w: wp.array2d(dtype=float),
    out_x: wp.array(dtype=wp.vec3), out_cov: wp.array(dtype=wp.mat33), out_r: wp.array(dtype=wp.mat33),
):
    j = wp.tid()
    xj = wp.vec3(0.0)
    fj = wp.mat33(0.0)
    gr = g_rest[j]
    for s in range(bind_idx.shape[1]):
        k = bind_idx[j, s]
        w = bind_w[j, s]
        q = slot[k]  # where the solver keeps particle k now
        fk = f[q]
        xj += w * (x[q] + fk * (gr - x_rest[k]))
        fj += w * fk
    out_x[j] = xj
    out_cov[j] = fj * cov_rest[j] * wp.transpose(fj)
    u = wp.mat33()
    sig = wp.vec3()
    v = wp.mat33()
    wp.svd3(fj, u, sig, v)
    r = u * wp.transpose(v)
    if wp.determinant(r) < 0.0:  # keep a proper rotation for SH (reflections are not rotations)
        u = wp.mat33(u[0, 0], u[0, 1], -u[0, 2], u[1, 0], u[1, 1], -u[1, 2], u[2, 0], u[2, 1], -u[2, 2])
        r = u * wp.transpose(v)
    out_r[j] = r


class GaussianRecoupler:
    """Holds one asset's cache on the device and produces its deformed Gaussians."""

    def __init__(self, cache: GaussianCache, x_rest_all: np.ndarray, device: str):
        self.cache = cache
        self.device = device
        g = cache.gaussians
        self.n = len(g)
        f32 = lambda a: np.ascontiguousarray(a, np.float32)
        self.x_rest = wp.array(f32(x_rest_all), dtype=wp.vec3, device=device)
        self.g_rest = wp.array(f32(g.means), dtype=wp.vec3, device=device)
        self.cov_rest = wp.array(f32(cache.cov_rest), dtype=wp.mat33, device=device)
        self.bind_idx = wp.array(cache.bind_idx, dtype=int, device=device)
        self.bind_w = wp.array(f32(cache.bind_w), dtype=float, device=device)
        self.out_x = wp.zeros(self.n, dtype=wp.vec3, device=device)
        self.out_cov = wp.zeros(self.n, dtype=wp.mat33, device=device)
        self.out_r = wp.zeros(self.n, dtype=wp.mat33, device=device)

    def deform(self, x: wp.array, f: wp.array, slot: wp.array):
        """Centres (G,3), covariances (G,3,3), rotations (G,3,3) as numpy, from the solver's
        positions ``x`` and deformation gradients ``f``; ``slot[k]``: where particle k is in them."""
        wp.launch(_recouple, dim=self.n, inputs=[self.x_rest, x, f, slot, self.g_rest, self.cov_rest, self.bind_idx,
                                                 self.bind_w, self.out_x, self.out_cov, self.out_r], device=self.device)
        return self.out_x.numpy().copy(), self.out_cov.numpy().copy(), self.out_r.numpy().copy()

    def gaussians(self, centres, cov, rot) -> GaussianData:
        """The deformed asset as GaussianData (what is exported and logged)."""
        g = self.cache.gaussians
        scales, quats = scale_rotation_from_covariance(cov)
        sh_rest = rotate_sh(g.sh_rest, rot) if g.sh_rest.shape[1] else g.sh_rest
        return GaussianData(centres, np.log(scales), quats, g.opacity_logit, g.sh_dc, sh_rest, None)


def particle_splats(x: np.ndarray, radius: float, colors_rgb: np.ndarray) -> GaussianData:
    """Simulation particles as small isotropic, opaque splats (the no_recoupling ablation)."""
    from raf.assets.gaussians import SH_C0

    n = len(x)
    return GaussianData(x, np.full((n, 3), np.log(radius)), np.tile([1.0, 0, 0, 0], (n, 1)),
                        np.full(n, 5.0), (np.asarray(colors_rgb) - 0.5) / SH_C0)
