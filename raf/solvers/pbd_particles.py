"""What the position-based solvers (XPBD cloth, PBF) share, in Warp: the prediction step, the
projection out of the static collider with position-based Coulomb friction, and bodies as
position constraints inside the iterations (``BodyCorrection``).

Static collider (after the iterations): a particle closer than the collision radius r to M_static
(or the ablation's plane) is put at r along the normal, and Coulomb friction in position form takes
back the tangential part of its motion this substep up to mu times the normal correction (Macklin
et al. 2014, eq. 24-25); the projection gives it no outward speed (v_n = max(0, v_n before it):
inelastic contact); then v = (p - x)/dt, x = p, and each velocity change is added to the ledger.

Bodies (kinematic and rigid), inside the iterations: a particle closer than r to a body is pushed
out by w_i / (w_i + w_b) of the penetration and the body moves back by w_b / (w_i + w_b) of it
(summed over the particles touching it, normalised by the sum of those fractions where it exceeds
one). What the particles were pushed by, sum m_i dx_i / dt, is the impulse the body gave them
(kinematic bodies included), and a dynamic body takes its reaction (Newton's third law) in the
next rigid step.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from raf.solvers.common import collider_distance, mesh_distance

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile


@wp.kernel
def predict(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), w: wp.array(dtype=float), g: wp.vec3, dt: float,
             p: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    vi = v[i]
    if w[i] > 0.0:
        vi = vi + dt * g
    else:
        vi = wp.vec3(0.0)
    v[i] = vi
    p[i] = x[i] + dt * vi


@wp.kernel
def _body_contacts(p: wp.array(dtype=wp.vec3), w: wp.array(dtype=float), meshes: wp.array(dtype=wp.uint64),
                   rot: wp.array(dtype=wp.mat33), pos: wp.array(dtype=wp.vec3), centre: wp.array(dtype=wp.vec3),
                   radius_b: wp.array(dtype=float), inv_mass: wp.array(dtype=float), n_bodies: int, radius: float,
                   offset_in: wp.array(dtype=wp.vec3), offset_out: wp.array(dtype=wp.vec3),
                   share: wp.array(dtype=float), pushed: wp.array(dtype=wp.vec3), moment: wp.array(dtype=wp.vec3),
                   vlin: wp.array(dtype=wp.vec3), wang: wp.array(dtype=wp.vec3), work: wp.array(dtype=float)):
    # vertex-body penetration as a position constraint inside the XPBD iterations, split by inverse
    # mass (vertex w, body 1/m_b; 0 for kinematic bodies): the body's share accumulates as a
    # translation of it for this substep (offset), which the next pass sees; what the particles were
    # pushed by, m_i dx_i = lambda n, summed per body (with its moment), is the impulse x dt the body
    # gave them, kinematic or not
    i = wp.tid()
    wi = w[i]
    if wi == 0.0:
        return
    for b in range(n_bodies):
        pb = pos[b] + offset_in[b]
        c = rot[b] * centre[b] + pb
        pi = p[i]
        if wp.length(pi - c) > radius_b[b] + radius:
            continue
        d, nl, cl = mesh_distance(meshes[b], wp.transpose(rot[b]) * (pi - pb), radius_b[b] * 2.0 + radius)
        if d < radius:
            n = rot[b] * nl
            lam = (radius - d) / (wi + inv_mass[b])
            p[i] = pi + wi * lam * n
            wb = inv_mass[b]
            wp.atomic_add(pushed, b, lam * n)
            wp.atomic_add(moment, b, wp.cross(pi - pb, lam * n))  # angular impulse x dt, about p_b
            # work x dt: the body's velocity where it pushed, dotted with the push
            wp.atomic_add(work, b, wp.dot(vlin[b] + wp.cross(wang[b], pi - pb), lam * n))
            if wb > 0.0:
                wp.atomic_add(offset_out, b, -wb * lam * n)
                wp.atomic_add(share, b, wb / (wi + wb))


@wp.kernel
def _apply_offsets(offset_out: wp.array(dtype=wp.vec3), share: wp.array(dtype=float), offset: wp.array(dtype=wp.vec3)):
    # Jacobi over the vertices touching one body: their corrections add up, normalised by the sum of
    # the body's shares w_b / (w_i + w_b) once that exceeds one (many contacts that each would move
    # it the whole way must not move it many times over; light vertices on a heavy body add up)
    b = wp.tid()
    offset[b] = offset[b] + offset_out[b] / wp.max(share[b], 1.0)
    offset_out[b] = wp.vec3(0.0)
    share[b] = 0.0


@wp.kernel
def _pushes_to_impulse(pushed: wp.array(dtype=wp.vec3), moment_acc: wp.array(dtype=wp.vec3), work_acc: wp.array(dtype=float),
                       inv_dt: float, offset: wp.array(dtype=wp.vec3), impulse: wp.array(dtype=wp.vec3),
                       moment: wp.array(dtype=wp.vec3), work: wp.array(dtype=float)):
    # the impulse each body gave the particles this substep, sum m_i dx_i / dt: the particles'
    # momentum change, so the body's reaction (its negative) balances it exactly, even where the
    # offsets were normalised; the offsets start again from zero
    b = wp.tid()
    impulse[b] = impulse[b] + pushed[b] * inv_dt
    moment[b] = moment[b] + moment_acc[b] * inv_dt
    work[b] = work[b] + work_acc[b] * inv_dt
    pushed[b] = wp.vec3(0.0)
    moment_acc[b] = wp.vec3(0.0)
    work_acc[b] = 0.0
    offset[b] = wp.vec3(0.0)


def _make_collide(collider: int):
    """collider: 0 none, 1 M_static (wp.Mesh), 2 the ideal plane z = plane_z."""

    @wp.kernel(module="unique", module_options={"enable_backward": False})
    def collide(x: wp.array(dtype=wp.vec3), p: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                w: wp.array(dtype=float), m: wp.array(dtype=float), mesh: wp.uint64, plane_z: float, radius: float,
                friction: float, dt: float, lo: wp.vec3, hi: wp.vec3, reach: float, ledger: wp.array(dtype=wp.vec3)):
        i = wp.tid()
        if w[i] == 0.0:
            v[i] = wp.vec3(0.0)
            p[i] = x[i]
            return
        pi = p[i]
        v_pred = (pi - x[i]) / dt  # what the constraints left it
        contact_n = wp.vec3(0.0)
        if wp.static(collider > 0):
            d, n, cp = collider_distance(wp.static(collider), mesh, plane_z, pi, reach)
            if d < radius:
                pen = radius - d
                pi = pi + pen * n
                # position-based Coulomb friction on this substep's tangential motion: all of it
                # taken back (static) while it is shorter than mu x the penetration, else that much
                dx = pi - x[i]
                dt_ = dx - wp.dot(dx, n) * n
                lt = wp.length(dt_)
                if lt > 1.0e-12:
                    pi = pi - dt_ * wp.min(friction * pen / lt, 1.0)
                contact_n = n
        pi = wp.min(wp.max(pi, lo), hi)
        vi = (pi - x[i]) / dt
        if wp.length_sq(contact_n) > 0.0:
            # the projection puts it back on the surface but gives it no outward speed (a vertex that
            # a constraint pulled deep into a thin feature would otherwise be shot off): inelastic
            vn = wp.dot(vi, contact_n)
            vi = vi - (vn - wp.max(wp.dot(v_pred, contact_n), 0.0)) * contact_n
        if wp.length_sq(vi - v_pred) > 0.0:  # one shared address: add only what a contact changed
            wp.atomic_add(ledger, 0, m[i] * (vi - v_pred))
        v[i] = vi
        x[i] = pi
        p[i] = pi

    return collide


@wp.func
def project_distance(p: wp.array(dtype=wp.vec3), w: wp.array(dtype=float), e: wp.vec2i, rest: float,
                     lam: wp.array(dtype=float), k: int, alpha: float):
    """One XPBD step of the distance constraint k, C = |p_i - p_j| - rest, with alpha~ = alpha
    (compliance over dt^2): dlambda = (-C - alpha~ lambda) / (w_i + w_j + alpha~)."""
    i = e[0]
    j = e[1]
    d = p[i] - p[j]
    l = wp.length(d)
    wsum = w[i] + w[j]
    if l < 1.0e-12 or wsum == 0.0:
        return
    n = d / l
    c = l - rest
    dl = (-c - alpha * lam[k]) / (wsum + alpha)
    lam[k] = lam[k] + dl
    p[i] = p[i] + w[i] * dl * n
    p[j] = p[j] - w[j] * dl * n


def _make_push_out(collider: int):
    @wp.kernel(module="unique", module_options={"enable_backward": False})
    def push_out(p: wp.array(dtype=wp.vec3), w: wp.array(dtype=float), mesh: wp.uint64, plane_z: float, radius: float,
                 reach: float, moved: wp.array(dtype=wp.vec3)):
        """Inside the iterations: a predicted position closer than the radius to the collider goes
        out to it (positions only; the projection after the iterations sets the velocity and
        friction); ``moved`` sums each particle's pushes of the substep for the ledger."""
        i = wp.tid()
        if w[i] == 0.0:
            return
        pi = p[i]
        d, n, cp = collider_distance(wp.static(collider), mesh, plane_z, pi, reach)
        if d < radius:
            p[i] = pi + (radius - d) * n
            moved[i] = moved[i] + (radius - d) * n

    return push_out


@wp.kernel
def pushes_to_ledger(moved: wp.array(dtype=wp.vec3), m: wp.array(dtype=float), inv_dt: float,
                     ledger: wp.array(dtype=wp.vec3)):
    """The in-iteration pushes as the collider's impulse on the particles, m dx / dt."""
    i = wp.tid()
    d = moved[i]
    if wp.length_sq(d) > 0.0:  # one shared address: add only what a push changed
        wp.atomic_add(ledger, 0, (m[i] * inv_dt) * d)
        moved[i] = wp.vec3(0.0)


_COLLIDE: dict = {}
_PUSH_OUT: dict = {}


def push_out_kernel(collider: int):
    """The in-iteration contact kernel for collider kind 1 (M_static) or 2 (the plane)."""
    if collider not in _PUSH_OUT:
        _PUSH_OUT[collider] = _make_push_out(collider)
    return _PUSH_OUT[collider]


def collide_kernel(collider: int):
    """The static-collision kernel for collider kind 0 (none), 1 (M_static) or 2 (the plane)."""
    if collider not in _COLLIDE:
        _COLLIDE[collider] = _make_collide(collider)
    return _COLLIDE[collider]


class BodyCorrection:
    """The scene's moving bodies (BodyColliders) as position constraints of a position-based
    solver's iterations, with their masses (0: kinematic, it does not give way)."""

    def __init__(self, bodies, mass: np.ndarray, device: str):
        dev = device
        self.bodies, self.device = bodies, device
        m = np.asarray(mass, np.float64)
        self.inv_mass = wp.array(np.where(m > 0, 1.0 / np.maximum(m, 1e-30), 0.0).astype(np.float32), dtype=float,
                                 device=dev)
        self.offset = wp.zeros(bodies.n, dtype=wp.vec3, device=dev)
        self.offset_new = wp.zeros(bodies.n, dtype=wp.vec3, device=dev)
        self.share = wp.zeros(bodies.n, dtype=float, device=dev)
        self.moment = wp.zeros(bodies.n, dtype=wp.vec3, device=dev)
        self.pushed = wp.zeros(bodies.n, dtype=wp.vec3, device=dev)
        self.work = wp.zeros(bodies.n, dtype=float, device=dev)  # the pushes' work x dt this substep

    def iterate(self, p, w, n: int, radius: float) -> None:
        """One pass over the first ``n`` particles (predicted positions ``p``, inverse masses ``w``)."""
        bc = self.bodies
        wp.launch(_body_contacts, dim=n,
                  inputs=[p, w, bc.mesh_ids, bc.rot, bc.pos, bc.centre, bc.radius, self.inv_mass, bc.n, radius,
                          self.offset, self.offset_new, self.share, self.pushed, self.moment, bc.vlin, bc.wang,
                          self.work], device=self.device)
        wp.launch(_apply_offsets, dim=bc.n, inputs=[self.offset_new, self.share, self.offset], device=self.device)

    def finish(self, dt: float) -> None:
        """The particles' pushes this substep as the impulses the bodies gave them."""
        bc = self.bodies
        wp.launch(_pushes_to_impulse, dim=bc.n, inputs=[self.pushed, self.moment, self.work, 1.0 / dt, self.offset,
                                                         bc.impulse, bc.moment, bc.work], device=self.device)
