"""Stage 3 for 3DGS assets: drive every Gaussian from the simulated particles.

For Gaussian j bound to particles k (weights w_jk, see raf.abstraction.particles):
    F_j  = sum_k w_jk F_k,                 x'_j = sum_k w_jk (x_k + F_k (X_j - X_k))
    Sigma'_j = F_j Sigma_rest,j F_j^T,      opacity kept,
    SH of degree 1-3 rotated by R_j = polar(F_j) (the rotation of F_j = R_j S_j).
Everything runs on the Warp device, the file representation included. Scales and rotation come
from the SVD of M_j = F_j R0_j S0_j (rest rotation and scales), since Sigma'_j = M_j M_j^T =
U diag(s)^2 U^T. This avoids an eigen-decomposition of Sigma', whose eigenvalues are the squared
scales and lose half the float32 digits of a thin Gaussian. M is scaled to entries of order 1 for
the SVD and its singular values scaled back: svd3's tolerances are absolute, and on the raw M of a
needle (scales 1e-2, 1e-6, 1e-6 m) it returned thin scales 100 % wrong; scaled, every scale of
needles and discs of aspect 1e4 under rotation, shear and stretch is within 4e-6 of float64's
(tests/test_recoupling.py). The SH rotation is the least-squares
rule of raf.recoupling.sh (D_l = pinv(Y_l(s)) Y_l(R^T s) on its fixed sample directions), one
Gaussian a thread; tests/test_recoupling.py compares it with the float64 host version.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from raf.abstraction.particles import GaussianCache
from raf.assets.gaussians import GaussianData, covariance_factor
from raf.recoupling import sh

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile


@wp.func
def _max_abs(a: wp.mat33):
    """The largest entry of ``a`` in magnitude."""
    m = float(0.0)
    for r in range(3):
        for c in range(3):
            m = wp.max(m, wp.abs(a[r, c]))
    return m


@wp.kernel
def _recouple(
    x_rest: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3), f: wp.array(dtype=wp.mat33),
    slot: wp.array(dtype=int), g_rest: wp.array(dtype=wp.vec3),
    bind_idx: wp.array2d(dtype=int), bind_w: wp.array2d(dtype=float),
    a_rest: wp.array(dtype=wp.mat33),
    out_x: wp.array(dtype=wp.vec3), out_cov: wp.array(dtype=wp.mat33), out_r: wp.array(dtype=wp.mat33),
    out_log_scale: wp.array(dtype=wp.vec3), out_quat: wp.array(dtype=wp.vec4),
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
    # Sigma' = F Sigma_rest F^T = M M^T with M = F M0, M0 = R0 S0 the rest factor
    mj = fj * a_rest[j]
    out_cov[j] = mj * wp.transpose(mj)
    u = wp.mat33()
    sig = wp.vec3()
    v = wp.mat33()
    wp.svd3(fj, u, sig, v)
    r = u * wp.transpose(v)
    if wp.determinant(r) < 0.0:  # keep a proper rotation for SH (reflections are not rotations)
        u = wp.mat33(u[0, 0], u[0, 1], -u[0, 2], u[1, 0], u[1, 1], -u[1, 2], u[2, 0], u[2, 1], -u[2, 2])
        r = u * wp.transpose(v)
    out_r[j] = r
    # the file representation: the axes and scales of Sigma' = M M^T are M's left singular
    # vectors and singular values
    um = wp.mat33()
    sm = wp.vec3()
    vm = wp.mat33()
    km = wp.max(_max_abs(mj), 1.0e-30)  # svd3's tolerances are absolute: work at entries of order 1
    wp.svd3(mj / km, um, sm, vm)
    sm = km * sm
    if wp.determinant(um) < 0.0:  # a column's sign is free: keep a proper rotation
        um = wp.mat33(um[0, 0], um[0, 1], -um[0, 2], um[1, 0], um[1, 1], -um[1, 2], um[2, 0], um[2, 1], -um[2, 2])
    tiny = 1.0e-9
    out_log_scale[j] = wp.vec3(wp.log(wp.max(sm[0], tiny)), wp.log(wp.max(sm[1], tiny)), wp.log(wp.max(sm[2], tiny)))
    qu = wp.quat_from_matrix(um)  # (x, y, z, w)
    sgn = wp.where(qu[3] < 0.0, -1.0, 1.0)  # w >= 0, as the host convention
    out_quat[j] = sgn * wp.vec4(qu[3], qu[0], qu[1], qu[2])


@wp.func
def _sh_y(d: wp.vec3, idx: int) -> float:
    """Real SH basis value number idx (1-15, degree 1-3) at unit direction d: raf.recoupling.sh.sh_basis
    (the 3DGS renderers' eval_sh), its order and its constants."""
    x = d[0]
    y = d[1]
    z = d[2]
    xx = x * x
    yy = y * y
    zz = z * z
    v = float(0.0)
    if idx == 1:
        v = -wp.static(sh.C1) * y
    elif idx == 2:
        v = wp.static(sh.C1) * z
    elif idx == 3:
        v = -wp.static(sh.C1) * x
    elif idx == 4:
        v = wp.static(sh.C2[0]) * x * y
    elif idx == 5:
        v = wp.static(sh.C2[1]) * y * z
    elif idx == 6:
        v = wp.static(sh.C2[2]) * (2.0 * zz - xx - yy)
    elif idx == 7:
        v = wp.static(sh.C2[3]) * x * z
    elif idx == 8:
        v = wp.static(sh.C2[4]) * (xx - yy)
    elif idx == 9:
        v = wp.static(sh.C3[0]) * y * (3.0 * xx - yy)
    elif idx == 10:
        v = wp.static(sh.C3[1]) * x * y * z
    elif idx == 11:
        v = wp.static(sh.C3[2]) * y * (4.0 * zz - xx - yy)
    elif idx == 12:
        v = wp.static(sh.C3[3]) * z * (2.0 * zz - 3.0 * xx - 3.0 * yy)
    elif idx == 13:
        v = wp.static(sh.C3[4]) * x * (4.0 * zz - xx - yy)
    elif idx == 14:
        v = wp.static(sh.C3[5]) * z * (xx - yy)
    elif idx == 15:
        v = wp.static(sh.C3[6]) * x * (xx - 3.0 * yy)
    return v


_Band = wp.types.matrix(shape=(7, 7), dtype=wp.float32)  # D_l of one degree (the top-left 2l+1 block)


@wp.kernel
def _rotate_sh(rot: wp.array(dtype=wp.mat33), sh_in: wp.array2d(dtype=wp.vec3), dirs: wp.array(dtype=wp.vec3),
               pinv: wp.array2d(dtype=float), degree: int, sh_out: wp.array2d(dtype=wp.vec3)):
    """sh_out_l = D_l(R) sh_in_l per degree l, D_l = pinv(Y_l(s)) Y_l(R^T s) (raf.recoupling.sh)."""
    j = wp.tid()
    rt = wp.transpose(rot[j])
    for l in range(1, degree + 1):
        first = l * l  # basis index of the degree's first function; its coefficient is first - 1
        n = 2 * l + 1
        dl = _Band()
        for m in range(dirs.shape[0]):
            d = rt * dirs[m]
            for i in range(n):
                yi = _sh_y(d, first + i)
                for k in range(n):
                    dl[k, i] = dl[k, i] + pinv[first - 1 + k, m] * yi
        for k in range(n):
            c = wp.vec3(0.0)
            for i in range(n):
                c += dl[k, i] * sh_in[j, first - 1 + i]
            sh_out[j, first - 1 + k] = c


@dataclass
class DeformedGaussians:
    """One asset's recoupled Gaussians as host arrays: what the metrics read (centres, covariances)
    and what is written and logged (log scales, wxyz quaternions, rotated SH)."""

    centres: np.ndarray
    cov: np.ndarray
    rotations: np.ndarray  # R_j = polar(F_j), what the SH were rotated by
    log_scales: np.ndarray
    quats_wxyz: np.ndarray
    sh_rest: np.ndarray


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
        self.bind_idx = wp.array(cache.bind_idx, dtype=int, device=device)
        self.bind_w = wp.array(f32(cache.bind_w), dtype=float, device=device)
        self.out_x = wp.zeros(self.n, dtype=wp.vec3, device=device)
        self.out_cov = wp.zeros(self.n, dtype=wp.mat33, device=device)
        self.out_r = wp.zeros(self.n, dtype=wp.mat33, device=device)
        # M0 = R0 S0 of every rest Gaussian: Sigma_rest = M0 M0^T (cache.cov_rest, from the same values)
        self.a_rest = wp.array(f32(covariance_factor(g.scales, g.rotations_wxyz)), dtype=wp.mat33, device=device)
        self.out_log_scale = wp.zeros(self.n, dtype=wp.vec3, device=device)
        self.out_quat = wp.zeros(self.n, dtype=wp.vec4, device=device)
        self.degree = {0: 0, 3: 1, 8: 2, 15: 3}[g.sh_rest.shape[1]]
        if self.degree:
            self.sh_in = wp.array(f32(g.sh_rest), dtype=wp.vec3, device=device)
            self.sh_out = wp.zeros_like(self.sh_in)
            self.sh_dirs = wp.array(f32(sh.SAMPLE_DIRS), dtype=wp.vec3, device=device)
            self.sh_pinv = wp.array(f32(np.concatenate([sh.PINV[l] for l in (1, 2, 3)])), dtype=float, device=device)

    def deform(self, x: wp.array, f: wp.array, slot: wp.array) -> DeformedGaussians:
        """The asset's Gaussians from the solver's positions ``x`` and deformation gradients
        ``f``; ``slot[k]``: where particle k is in them."""
        dev = self.device
        wp.launch(_recouple, dim=self.n, inputs=[self.x_rest, x, f, slot, self.g_rest, self.bind_idx,
                                                 self.bind_w, self.a_rest, self.out_x, self.out_cov, self.out_r,
                                                 self.out_log_scale, self.out_quat], device=dev)
        sh_rest = self.cache.gaussians.sh_rest
        if self.degree:
            wp.launch(_rotate_sh, dim=self.n, inputs=[self.out_r, self.sh_in, self.sh_dirs, self.sh_pinv, self.degree,
                                                      self.sh_out], device=dev)
            sh_rest = self.sh_out.numpy().copy()
        return DeformedGaussians(self.out_x.numpy().copy(), self.out_cov.numpy().copy(), self.out_r.numpy().copy(),
                                 self.out_log_scale.numpy().copy(), self.out_quat.numpy().copy(), sh_rest)

    def gaussians(self, d: DeformedGaussians) -> GaussianData:
        """The deformed asset as GaussianData (what is exported and logged): the input's normals
        turned by R = polar(F), as its orientations and SH are, and its extra properties as they are."""
        g = self.cache.gaussians
        normals = None if g.normals is None else np.einsum("gij,gj->gi", d.rotations.astype(np.float64),
                                                             g.normals.astype(np.float64))
        return GaussianData(d.centres, d.log_scales, d.quats_wxyz, g.opacity_logit, g.sh_dc, d.sh_rest, normals, g.extra)


def particle_splats(x: np.ndarray, radius: float, colors_rgb: np.ndarray) -> GaussianData:
    """Simulation particles as small isotropic, opaque splats (the no_recoupling ablation)."""
    from raf.assets.gaussians import SH_C0

    n = len(x)
    return GaussianData(x, np.full((n, 3), np.log(radius)), np.tile([1.0, 0, 0, 0], (n, 1)),
                        np.full(n, 5.0), (np.asarray(colors_rgb) - 0.5) / SH_C0)
