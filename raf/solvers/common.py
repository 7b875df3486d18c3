"""Warp helpers shared by the solvers: the impulse-ledger folds, a schedule's substep counter, the
Coulomb friction rule, the contact softness blend, the collider a solver was given and the signed
distance to it."""

import warp as wp

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile


@wp.kernel
def fold_ledger(step: wp.array(dtype=wp.vec3), total: wp.array(dtype=wp.vec3d)):
    # per-substep impulses are small sums in float32; the run total is kept in float64 so the
    # momentum balance does not drown in the rounding of millions of accumulated additions
    i = wp.tid()
    s = step[i]
    total[i] = total[i] + wp.vec3d(wp.float64(s[0]), wp.float64(s[1]), wp.float64(s[2]))
    step[i] = wp.vec3(0.0)


@wp.kernel
def fold_scalar_ledger(step: wp.array(dtype=float), total: wp.array(dtype=wp.float64)):
    # fold_ledger for a scalar (the work bodies do on particles, J)
    i = wp.tid()
    total[i] = total[i] + wp.float64(step[i])
    step[i] = 0.0


@wp.kernel
def next_substep(k: wp.array(dtype=int)):
    # a per-step schedule's row counter, advanced on the device so that a captured substep
    # replays with the next row
    k[0] = k[0] + 1


@wp.func
def coulomb_tangent(v: wp.vec3, n: wp.vec3, vn: float, friction: float) -> wp.vec3:
    """Tangential velocity after Coulomb friction: v_t max(0, 1 - mu |v_n| / |v_t|)."""
    vt = v - vn * n
    vt_len = wp.length(vt)
    out = wp.vec3(0.0)
    if vt_len > 1.0e-12:
        out = vt * wp.max(0.0, 1.0 - friction * wp.abs(vn) / vt_len)
    return out


@wp.func
def contact_blend(v_star: wp.vec3, v: wp.vec3, d: float, softness: float) -> wp.vec3:
    """Supplement S6.1's soft contact: w(d) v* + (1 - w(d)) v with w = min(exp(-d / eps), 1);
    eps <= 0 applies v* in full."""
    w = float(1.0)
    if softness > 0.0:
        w = wp.min(wp.exp(-d / softness), 1.0)
    return w * v_star + (1.0 - w) * v


@wp.func
def mesh_distance(mesh: wp.uint64, x: wp.vec3, max_dist: float):
    """Signed distance (negative inside), outward normal and closest point of x against a closed
    wp.Mesh; (1e6, +z, x) when nothing lies within max_dist."""
    d = float(1.0e6)
    n = wp.vec3(0.0, 0.0, 1.0)
    cp = x
    q = wp.mesh_query_point_sign_normal(mesh, x, max_dist)
    if q.result and q.sign < 0.0:
        # the normal test calls a point inside when it lies as near two faces whose normals
        # cancel (the mid-plane between two walls, where Warp's normal-based sign fails):
        # inside is rare, so the ray-parity test confirms it
        q = wp.mesh_query_point_sign_parity(mesh, x, max_dist)
    if q.result:
        cp = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
        dist = wp.length(x - cp)
        d = dist * wp.sign(q.sign)
        if dist > 1.0e-9:
            n = wp.normalize(x - cp) * wp.sign(q.sign)
        else:
            n = wp.mesh_eval_face_normal(mesh, q.face)
    return d, n, cp


def collider_args(mesh_id: int | None, plane_z: float | None) -> tuple[int, wp.uint64, float]:
    """(kind, mesh, plane_z) of ``collider_distance`` for a solver given M_static's wp.Mesh id or
    the ablation's plane height (geometry.collider_kwargs): kind 1 M_static, 2 the plane, 0 none."""
    kind = 1 if mesh_id is not None else (2 if plane_z is not None else 0)
    return kind, wp.uint64(mesh_id or 0), float(plane_z or 0.0)


@wp.func
def collider_distance(kind: int, mesh: wp.uint64, plane_z: float, x: wp.vec3, reach: float):
    """Against the collider of kind 1 (M_static as a wp.Mesh, searched within ``reach``: farther
    away, in or out, it reports 1e6) or 2 (the ablation's plane z = plane_z). The reach bounds the
    BVH search: a point far from every triangle is rejected near the BVH's root instead of
    being walked to its closest triangle. A point with no surface within reach may also lie deep
    inside M_static (a particle that got through the wall layer): one ray cast upwards tells, as
    the first surface it meets from inside faces the ray (M_static is closed, outward wound), and
    such a point is searched without bound, so that it is still pushed out. (This was written for
    bear_in_garden's blow-up at high, whose cause later proved to be fluid piled in a corner of
    the domain box, see raf.abstraction.lattices.domain_wall_particles; the rule stays as a guard, tested on its own.)"""
    d = float(1.0e6)
    n = wp.vec3(0.0, 0.0, 1.0)
    cp = x
    if kind == 1:
        d, n, cp = mesh_distance(mesh, x, reach)
        if d >= 1.0e6:
            up = wp.vec3(0.0, 0.0, 1.0)
            ray = wp.mesh_query_ray(mesh, x, up, 1.0e6)
            if ray.result and wp.dot(ray.normal, up) > 0.0:
                d, n, cp = mesh_distance(mesh, x, 1.0e6)
    elif kind == 2:
        d = x[2] - plane_z
        cp = wp.vec3(x[0], x[1], plane_z)
    return d, n, cp
