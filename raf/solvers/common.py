"""Warp helpers shared by the solvers: the impulse-ledger fold and the Coulomb friction rule."""

import warp as wp


@wp.kernel
def fold_ledger(step: wp.array(dtype=wp.vec3), total: wp.array(dtype=wp.vec3d)):
    # per-substep impulses are small sums in float32; the run total is kept in float64 so the
    # momentum balance does not drown in the rounding of millions of accumulated additions
    i = wp.tid()
    s = step[i]
    total[i] = total[i] + wp.vec3d(wp.float64(s[0]), wp.float64(s[1]), wp.float64(s[2]))
    step[i] = wp.vec3(0.0)


@wp.func
def coulomb_tangent(v: wp.vec3, n: wp.vec3, vn: float, friction: float) -> wp.vec3:
    """Tangential velocity after Coulomb friction: v_t max(0, 1 - mu |v_n| / |v_t|)."""
    vt = v - vn * n
    vt_len = wp.length(vt)
    out = wp.vec3(0.0)
    if vt_len > 1.0e-12:
        out = vt * wp.max(0.0, 1.0 - friction * wp.abs(vn) / vt_len)
    return out
