"""The quadratic B-spline stencil of MLS-MPM (Hu et al. 2018), shared by the MPM transfers and by
every coupling that splats particles onto the MPM grid (raf/coupling/grid_exchange.py)."""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def bspline_stencil(xp: wp.vec3):
    """Quadratic B-spline stencil of a particle at grid coordinates xp: base node, offset from
    it, and the per-axis weights of the three nodes."""
    base = wp.vec3i(int(xp[0] - 0.5), int(xp[1] - 0.5), int(xp[2] - 0.5))
    fx = xp - wp.vec3(float(base[0]), float(base[1]), float(base[2]))
    w0 = 0.5 * wp.cw_mul(wp.vec3(1.5) - fx, wp.vec3(1.5) - fx)
    w1 = wp.vec3(0.75) - wp.cw_mul(fx - wp.vec3(1.0), fx - wp.vec3(1.0))
    w2 = 0.5 * wp.cw_mul(fx - wp.vec3(0.5), fx - wp.vec3(0.5))
    return base, fx, w0, w1, w2


@wp.func
def stencil_weight(w0: wp.vec3, w1: wp.vec3, w2: wp.vec3, i: int, j: int, k: int) -> float:
    wi = w0[0]
    if i == 1:
        wi = w1[0]
    elif i == 2:
        wi = w2[0]
    wj = w0[1]
    if j == 1:
        wj = w1[1]
    elif j == 2:
        wj = w2[1]
    wk = w0[2]
    if k == 1:
        wk = w1[2]
    elif k == 2:
        wk = w2[2]
    return wi * wj * wk
