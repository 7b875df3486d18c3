"""Real spherical harmonics in the 3DGS convention, and their rotation.

The basis is the one 3DGS renderers evaluate (degree 0-3, the signs and constants of the
INRIA ``eval_sh``). A Gaussian whose material frame rotated by R must look, in world
direction d, as it looked before in direction R^T d:  c' . Y(d) = c . Y(R^T d).
Rotations keep each degree l apart, so every degree gets its own (2l+1)x(2l+1) matrix
D_l(R); we obtain it by least squares on fixed sample directions s_m,
D_l = pinv(Y_l(s)) Y_l(R^T s), which is exact (the system is consistent) and needs no
Wigner-D recursion whose sign conventions would have to match the renderer's.
"""

from __future__ import annotations

import numpy as np

C0 = 0.28209479177387814
C1 = 0.4886025119029199
C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)
C3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
      -0.4570457994644658, 1.445305721320277, -0.5900435899266435)


def sh_basis(dirs: np.ndarray, degree: int) -> np.ndarray:
    """Basis values (..., (degree+1)^2) at unit directions (..., 3)."""
    d = np.asarray(dirs, np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    out = [np.full_like(x, C0)]
    if degree >= 1:
        out += [-C1 * y, C1 * z, -C1 * x]
    if degree >= 2:
        xx, yy, zz, xy, yz, xz = x * x, y * y, z * z, x * y, y * z, x * z
        out += [C2[0] * xy, C2[1] * yz, C2[2] * (2 * zz - xx - yy), C2[3] * xz, C2[4] * (xx - yy)]
    if degree >= 3:
        out += [C3[0] * y * (3 * xx - yy), C3[1] * xy * z, C3[2] * y * (4 * zz - xx - yy),
                C3[3] * z * (2 * zz - 3 * xx - 3 * yy), C3[4] * x * (4 * zz - xx - yy),
                C3[5] * z * (xx - yy), C3[6] * x * (xx - 3 * yy)]
    return np.stack(out, axis=-1)


def eval_sh(sh_dc: np.ndarray, sh_rest: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Colour (N,3) before the +0.5 offset, for coefficients (N,3) and (N,K,3) at dirs (N,3)."""
    k = sh_rest.shape[1]
    degree = {0: 0, 3: 1, 8: 2, 15: 3}[k]
    b = sh_basis(dirs, degree)
    coeffs = np.concatenate([np.asarray(sh_dc, np.float64)[:, None, :], np.asarray(sh_rest, np.float64)], axis=1)
    return np.einsum("nk,nkc->nc", b, coeffs)


def _sample_dirs(m: int = 32) -> np.ndarray:
    rng = np.random.default_rng(12345)
    v = rng.normal(size=(m, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


SAMPLE_DIRS = _sample_dirs()
_BASIS = sh_basis(SAMPLE_DIRS, 3)  # (M, 16)
_BLOCKS = {1: slice(1, 4), 2: slice(4, 9), 3: slice(9, 16)}
PINV = {l: np.linalg.pinv(_BASIS[:, s]) for l, s in _BLOCKS.items()}  # per degree l: (2l+1, M)


def rotate_sh(sh_rest: np.ndarray, rotations: np.ndarray, chunk: int = 8192) -> np.ndarray:
    """Rotate higher-order SH coefficients (N,K,3) by rotation matrices (N,3,3)."""
    sh_rest = np.asarray(sh_rest)
    k = sh_rest.shape[1]
    if k == 0:
        return sh_rest.copy()
    degree = {3: 1, 8: 2, 15: 3}[k]
    out = np.empty(sh_rest.shape, np.float64)
    for start in range(0, len(sh_rest), chunk):
        r = np.asarray(rotations[start:start + chunk], np.float64)
        # rows of SAMPLE_DIRS @ R are (R^T s)^T: the old direction each sample direction came from
        rotated = np.einsum("mi,nij->nmj", SAMPLE_DIRS, r)
        basis = sh_basis(rotated, degree)  # (n, M, (deg+1)^2)
        c = sh_rest[start:start + chunk].astype(np.float64)
        for l in range(1, degree + 1):
            s = _BLOCKS[l]
            d = np.einsum("km,nmj->nkj", PINV[l], basis[:, :, s])  # (n, 2l+1, 2l+1)
            out[start:start + chunk, s.start - 1:s.stop - 1] = np.einsum("nkj,njc->nkc", d, c[:, s.start - 1:s.stop - 1])
    return out.astype(sh_rest.dtype)
