"""Contact of PBF fluid particles and PBD soft-body particles with cloth, both ways, after every
solver's substep.

The cloths' triangles are a wp.Mesh over their vertices, refitted each substep. Each particle i
(radius r_i: half a PBF fluid's spacing, or the soft body's collision radius) finds the closest
point q = b_0 x_a + b_1 x_b + b_2 x_c of the cloth within reach, with the face's unit normal n.
A particle remembers which side of the cloth it is on (sigma = +-1) from the last substep it was
out of contact, so that one pushed deep into a sheet is pushed back out of the side it came from,
never through it. With the constraint
    C = sigma (x_i - q) . n - (r_i + r_c) >= 0          (r_c the cloth's collision radius)
and gradients sigma n for the particle and -b_k sigma n for the triangle's vertices, each contact
is solved once (Jacobi) with mass splitting (Tonge et al. 2012): the effective inverse mass is
    W = c_i w_i + sum_k b_k^2 c_k w_k,
c the number of contacts a particle or vertex takes part in and w the inverse masses (0: pinned):
  separation  lambda = -C / W;  x_i += w_i lambda sigma n;  x_k -= b_k w_k lambda sigma n
              (no velocity: the centre of mass stays where it was)
  impulse     with u = v_i - sum_k b_k v_k and u_n = u . sigma n, if u_n < 0:
              j_n = -u_n / W, j_t = min(mu j_n, |u_t| / W),  P = j_n sigma n - j_t u_t / |u_t|,
              v_i += w_i P;  v_k -= b_k w_k P       (inelastic and Coulomb: it only takes energy)
Linear momentum is exchanged exactly: m_i dv_i + sum_k m_k dv_k = P (1 - sum_k b_k) = 0. What a
pinned vertex takes, b_k P, is an external impulse on the particles and is in the ledger
("pinned_vertices"). Cloth does not meet cloth here, and PBF does not meet soft bodies (docs).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from raf.coupling.base import Coupling
from raf.kinds import AssetKind
from raf.solvers.common import fold_ledger

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile

REACH = 2.0  # a particle looks for the cloth within this many contact distances (r_i + r_c)


@wp.kernel
def _gather(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), idx: wp.array(dtype=int),
            cx: wp.array(dtype=wp.vec3), cv: wp.array(dtype=wp.vec3)):
    k = wp.tid()
    cx[k] = x[idx[k]]
    cv[k] = v[idx[k]]


@wp.kernel
def _find(cloth: wp.uint64, tri: wp.array(dtype=wp.vec3i), x: wp.array(dtype=wp.vec3), idx: wp.array(dtype=int),
          w: wp.array(dtype=float), radius: float, side: wp.array(dtype=int), face: wp.array(dtype=int),
          bary: wp.array(dtype=wp.vec3), vertex_count: wp.array(dtype=int)):
    """Particle idx[k]'s closest cloth face within reach, its side of the sheet, and whether it
    touches it (face[k] >= 0, counted on the face's vertices)."""
    k = wp.tid()
    xi = x[idx[k]]
    face[k] = -1
    if w[idx[k]] == 0.0:
        return
    q = wp.mesh_query_point_no_sign(cloth, xi, REACH * radius)
    if not q.result:
        side[k] = 0
        return
    cp = wp.mesh_eval_position(cloth, q.face, q.u, q.v)
    d = wp.dot(xi - cp, wp.mesh_eval_face_normal(cloth, q.face))
    if wp.length(xi - cp) >= radius:  # out of contact: it is on the side it is on
        side[k] = wp.where(d < 0.0, -1, 1)
        return
    if side[k] == 0:  # first seen already touching
        side[k] = wp.where(d < 0.0, -1, 1)
    face[k] = q.face
    bary[k] = wp.vec3(q.u, q.v, 1.0 - q.u - q.v)
    t = tri[q.face]
    wp.atomic_add(vertex_count, t[0], 1)
    wp.atomic_add(vertex_count, t[1], 1)
    wp.atomic_add(vertex_count, t[2], 1)


@wp.kernel
def _resolve(cloth: wp.uint64, tri: wp.array(dtype=wp.vec3i), cx: wp.array(dtype=wp.vec3),
             cv: wp.array(dtype=wp.vec3), cw: wp.array(dtype=float), vertex_count: wp.array(dtype=int),
             x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), w: wp.array(dtype=float),
             idx: wp.array(dtype=int), radius: float, friction: float, side: wp.array(dtype=int),
             face: wp.array(dtype=int), bary: wp.array(dtype=wp.vec3),
             cdv: wp.array(dtype=wp.vec3), impulse: wp.array(dtype=wp.vec3)):
    """One contact: the particle's share applied to it, the vertices' shares accumulated (cdv);
    impulse[0] sums what the particles got, impulse[1] what pinned vertices gave them."""
    k = wp.tid()
    f = face[k]
    if f < 0:
        return
    i = idx[k]
    t = tri[f]
    b = bary[k]
    n = float(side[k]) * wp.mesh_eval_face_normal(cloth, f)
    q = b[0] * cx[t[0]] + b[1] * cx[t[1]] + b[2] * cx[t[2]]
    wi = w[i]
    wsum = wi  # the particle takes part in one contact (c_i = 1)
    pinned = float(0.0)
    for a in range(3):
        wsum += b[a] * b[a] * float(vertex_count[t[a]]) * cw[t[a]]
        if cw[t[a]] == 0.0:
            pinned += b[a]
    # the separation: the particle alone is put back out to its side, positions only (the sheet's
    # own constraints would undo a vertex's share at its next substep and let the particle through)
    x[i] = x[i] - wp.min(wp.dot(x[i] - q, n) - radius, 0.0) * n
    # the inelastic impulse along n and Coulomb friction up to mu times it, shared by mass
    # splitting: velocities only, so it can only take energy
    u = v[i] - (b[0] * cv[t[0]] + b[1] * cv[t[1]] + b[2] * cv[t[2]])
    un = wp.dot(u, n)
    if un >= 0.0:
        return
    jn = -un / wsum
    ut = u - un * n
    lt = wp.length(ut)
    p = jn * n
    if lt > 1.0e-12:
        p = p - (wp.min(friction * jn, lt / wsum) / lt) * ut
    v[i] = v[i] + wi * p
    for a in range(3):
        wp.atomic_add(cdv, t[a], (-b[a] * cw[t[a]]) * p)
    wp.atomic_add(impulse, 0, p)
    wp.atomic_add(impulse, 1, pinned * p)


@wp.kernel
def _apply(v: wp.array(dtype=wp.vec3), idx: wp.array(dtype=int),
           cdv: wp.array(dtype=wp.vec3), vertex_count: wp.array(dtype=int)):
    k = wp.tid()
    v[idx[k]] = v[idx[k]] + cdv[k]
    cdv[k] = wp.vec3(0.0)
    vertex_count[k] = 0


class _Toucher:
    """The particles of one solver that meet the cloth: slots ``idx`` of its arrays, their radius,
    and each one's remembered side of the sheet and contact of this substep."""

    def __init__(self, solver, slots: np.ndarray, kind: str, device: str):
        self.solver, self.kind = solver, kind
        self.idx = wp.array(slots.astype(np.int32), dtype=int, device=device)
        self.side = wp.zeros(len(slots), dtype=int, device=device)
        self.face = wp.zeros(len(slots), dtype=int, device=device)
        self.bary = wp.zeros(len(slots), dtype=wp.vec3, device=device)
        self.impulse = wp.zeros(2, dtype=wp.vec3, device=device)
        self.total = wp.zeros(2, dtype=wp.vec3d, device=device)

    def count(self) -> int:
        """How many of its particles are simulated now (a nozzle's wait at the tail)."""
        return min(len(self.idx), self.solver.n_active)


def _cloth_and_touchers(solvers: dict, scene):
    """(cloth slots of the PBD solver, their faces over those slots, [(solver, slots, kind)] of
    the particles that meet the cloth) for the scene; empty cloth slots when it has no cloth."""
    ps, pbd = scene.particles, solvers.get("pbd")
    if pbd is None:
        return np.zeros(0, np.int64), None, []
    asset_of_slot = ps.asset_id[pbd.scene_index]  # each asset's particles are a run of the solver's slots
    cloth_slots, faces, soft_slots = [], [], []
    for a in sorted(set(asset_of_slot.tolist())):
        slots = np.flatnonzero(asset_of_slot == a)
        asset = ps.assets[a]
        if asset.kind == AssetKind.CLOTH:
            faces.append(scene.cloth_faces[asset.name] + sum(len(c) for c in cloth_slots))
            cloth_slots.append(slots)
        else:
            soft_slots.append(slots)
    if not cloth_slots:
        return np.zeros(0, np.int64), None, []
    touchers = [(pbd, np.concatenate(soft_slots), "soft")] if soft_slots else []
    if "pbf" in solvers:
        touchers.append((solvers["pbf"], np.arange(solvers["pbf"].n), "pbf"))
    return np.concatenate(cloth_slots), np.concatenate(faces), touchers


class ClothContact(Coupling):
    """PBF fluids and PBD soft bodies against cloth, built when a scene has cloth and one of them
    and the ablation keeps coupling."""

    name = "cloth_contact"
    order = 2  # after the grid exchange and the bodies: the last word on where particles are
    # the cloth's wp.Mesh is refitted every substep, and a refit is not recorded in a captured
    # graph on the CPU (a replay would query the sheet where it was at capture): run eagerly
    graph_safe = False

    @classmethod
    def applies(cls, solvers: dict, scene) -> bool:
        return bool(scene.cfg.ablation.coupling) and bool(_cloth_and_touchers(solvers, scene)[2])

    @classmethod
    def from_solvers(cls, solvers: dict, scene) -> "ClothContact":
        return cls(solvers["pbd"], *_cloth_and_touchers(solvers, scene), scene.cfg.scene.contact.friction)

    def __init__(self, pbd, cloth_slots: np.ndarray, faces: np.ndarray, touchers: list, friction: float):
        self.pbd = pbd
        self.device = dev = pbd.device
        self.friction = float(friction)
        self.cloth_idx = wp.array(cloth_slots.astype(np.int32), dtype=int, device=dev)
        n = len(cloth_slots)
        self.cx, self.cv = wp.zeros(n, dtype=wp.vec3, device=dev), wp.zeros(n, dtype=wp.vec3, device=dev)
        self.cw = wp.array(pbd.w.numpy()[cloth_slots], dtype=float, device=dev)
        self.cdv = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.vertex_count = wp.zeros(n, dtype=int, device=dev)
        self.tri = wp.array(faces.astype(np.int32), dtype=wp.vec3i, device=dev)
        wp.launch(_gather, dim=n, inputs=[pbd.x, pbd.v, self.cloth_idx, self.cx, self.cv], device=dev)
        self.mesh = wp.Mesh(points=self.cx, indices=wp.array(faces.astype(np.int32).ravel(), dtype=int, device=dev))
        self.touchers = [_Toucher(s, slots, kind, dev) for s, slots, kind in touchers]

    @property
    def labels(self) -> list[str]:
        return [f"cloth_{t.kind}_contact" for t in self.touchers]

    def end_substep(self) -> None:
        dev, pbd, n = self.device, self.pbd, len(self.cx)
        wp.launch(_gather, dim=n, inputs=[pbd.x, pbd.v, self.cloth_idx, self.cx, self.cv], device=dev)
        self.mesh.refit()
        r_c = pbd.contact_radius
        for t in self.touchers:
            if t.count():
                wp.launch(_find, dim=t.count(), inputs=[self.mesh.id, self.tri, t.solver.x, t.idx, t.solver.w,
                                                        t.solver.contact_radius + r_c, t.side, t.face, t.bary,
                                                        self.vertex_count], device=dev)
        for t in self.touchers:
            if t.count():
                s = t.solver
                wp.launch(_resolve, dim=t.count(),
                          inputs=[self.mesh.id, self.tri, self.cx, self.cv, self.cw, self.vertex_count, s.x, s.v, s.w,
                                  t.idx, s.contact_radius + r_c, self.friction, t.side, t.face, t.bary, self.cdv,
                                  t.impulse], device=dev)
                wp.launch(fold_ledger, dim=2, inputs=[t.impulse, t.total], device=dev)
        wp.launch(_apply, dim=n, inputs=[pbd.v, self.cloth_idx, self.cdv, self.vertex_count], device=dev)

    def impulses(self) -> dict:
        """Impulse (N s) the cloth gave each kind of particle so far (pbf, soft), and the part of all
        of it that came from pinned vertices (external to the particles)."""
        out = {t.kind: t.total.numpy()[0].astype(np.float64) for t in self.touchers}
        out["pinned_vertices"] = sum((t.total.numpy()[1].astype(np.float64) for t in self.touchers), np.zeros(3))
        return out

    def ledger_numpy(self) -> dict:
        return {"pinned_vertices": self.impulses()["pinned_vertices"]}

    def report(self) -> dict:
        return {"cloth_contact_impulse_N_s": {k: v.tolist() for k, v in self.impulses().items()}}
