"""XPBD cloth and soft bodies (Macklin et al. 2016; small steps, Macklin et al. 2019) in Warp.

A cloth is a triangle mesh whose vertices are particles (mass m_i, inverse mass w_i, 0 when
pinned). Per substep of size dt:
  v_i += dt g;  p_i = x_i + dt v_i
  for each iteration, for each constraint colour (Gauss-Seidel across colours, Jacobi within one,
  where no two constraints share a vertex):
    dlambda = (-C - alpha~ lambda) / (sum_i w_i |grad_i C|^2 + alpha~),   alpha~ = alpha / dt^2
    p_i += w_i grad_i C dlambda,   lambda += dlambda
  collision with M_static: a vertex closer than the cloth's collision radius r is put at r along the
  normal, and Coulomb friction in position form takes back the tangential part of its motion this
  substep up to mu times the normal correction (Macklin et al. 2014, eq. 24-25); the projection
  gives it no outward speed (v_n = max(0, v_n before the projection): inelastic contact)
  v_i = (p_i - x_i) / dt;  x_i = p_i
Constraints:
  distance   C = |p_i - p_j| - L_ij, compliance alpha_s (m/N)
  isometric bending (Bergou et al. 2006, as a PBD constraint in Bender et al.'s PBD library): for
  each interior edge (x0, x1) with opposite vertices x2, x3, C = 1/2 sum_ij Q_ij p_i . p_j with the
  4x4 cotangent matrix Q = 3/(A0 + A1) K K^T, K = (c03 + c04, c01 + c02, -c01 - c03, -c02 - c04)
  (c0k the cotangents of the angles at x0, c03/c04 at x1, between the edge e0 = x1 - x0 and the
  edges to x2, x3);
  grad_i C = sum_j Q_ij p_j; zero for the flat rest state, compliance alpha_b.
Soft bodies (kind mesh, solver pbd) add their tetrahedra's volume and edge constraints to the
same iterations (raf/solvers/pbd_soft.py). Bodies (kinematic and rigid) are position constraints
inside the iterations, and M_static a projection after them (raf/solvers/pbd_particles.py).
Each velocity change of a collision, m_i (v_i - (p_i - x_i)/dt before it), is added to the ledger
(static collider; the domain box's clamp under domain_walls, together with it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
import warp as wp

from raf.errors import ConfigError
from raf.kinds import AssetKind, SolverName
from raf.solvers.base import BodyRule, Solver
from raf.solvers.common import fold_ledger
from raf.solvers.options import Domain, Walls
from raf.solvers.pbd_particles import (BodyCorrection, collide_kernel, predict, project_distance, push_out_kernel,
                                       pushes_to_ledger)
from raf.solvers.pbd_soft import SoftTets

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile

PBD_LEDGER = {"static_collider": 0}
REACH_RADII = 16  # M_static is searched within this many collision radii of a vertex (PBDSolver.reach)


@wp.kernel
def _distance(p: wp.array(dtype=wp.vec3), w: wp.array(dtype=float), edges: wp.array(dtype=wp.vec2i),
              rest: wp.array(dtype=float), lam: wp.array(dtype=float), alpha: float, idx: wp.array(dtype=int)):
    k = idx[wp.tid()]
    project_distance(p, w, edges[k], rest[k], lam, k, alpha)


@wp.kernel
def _bending(p: wp.array(dtype=wp.vec3), w: wp.array(dtype=float), quads: wp.array(dtype=wp.vec4i),
             q: wp.array(dtype=wp.mat44), lam: wp.array(dtype=float), alpha: float, idx: wp.array(dtype=int)):
    k = idx[wp.tid()]
    v = quads[k]
    qk = q[k]
    c = float(0.0)
    g0 = wp.vec3(0.0)
    g1 = wp.vec3(0.0)
    g2 = wp.vec3(0.0)
    g3 = wp.vec3(0.0)
    # relative to x0 (exact: the rows of Q sum to zero), so float32 does not lose C to cancellation
    o = p[v[0]]
    for a in range(4):
        for b in range(4):
            c += 0.5 * qk[a, b] * wp.dot(p[v[a]] - o, p[v[b]] - o)
    for b in range(4):
        pb = p[v[b]] - o
        g0 += qk[0, b] * pb
        g1 += qk[1, b] * pb
        g2 += qk[2, b] * pb
        g3 += qk[3, b] * pb
    den = w[v[0]] * wp.dot(g0, g0) + w[v[1]] * wp.dot(g1, g1) + w[v[2]] * wp.dot(g2, g2) + w[v[3]] * wp.dot(g3, g3)
    if den < 1.0e-12:
        return
    dl = (-c - alpha * lam[k]) / (den + alpha)
    lam[k] = lam[k] + dl
    p[v[0]] = p[v[0]] + w[v[0]] * dl * g0
    p[v[1]] = p[v[1]] + w[v[1]] * dl * g1
    p[v[2]] = p[v[2]] + w[v[2]] * dl * g2
    p[v[3]] = p[v[3]] + w[v[3]] * dl * g3


def _cot(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.dot(a, b) / max(np.linalg.norm(np.cross(a, b)), 1e-12))


def bending_quads(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """(E,4) vertex stencils (edge x0-x1, opposite x2 and x3) of the interior edges and their
    isometric bending matrices Q (E,4,4) at rest (Bergou et al. 2006)."""
    quads, qs = [], []
    x = np.asarray(mesh.vertices, np.float64)
    faces = np.asarray(mesh.faces)
    for (f0, f1), (a, b) in zip(mesh.face_adjacency, mesh.face_adjacency_edges):
        c = [v for v in faces[f0] if v not in (a, b)][0]
        d = [v for v in faces[f1] if v not in (a, b)][0]
        x0, x1, x2, x3 = x[a], x[b], x[c], x[d]
        e0, e1, e2, e3, e4 = x1 - x0, x2 - x0, x3 - x0, x2 - x1, x3 - x1
        c01, c02, c03, c04 = _cot(e0, e1), _cot(e0, e2), _cot(-e0, e3), _cot(-e0, e4)
        k = np.array([c03 + c04, c01 + c02, -c01 - c03, -c02 - c04])  # sums to 0: K^T X = 0 when flat
        area = 0.5 * (np.linalg.norm(np.cross(e0, e1)) + np.linalg.norm(np.cross(e0, e2)))
        quads.append([a, b, c, d])
        qs.append(3.0 / area * np.outer(k, k))
    return np.array(quads, np.int32).reshape(-1, 4), np.array(qs).reshape(-1, 4, 4)


def colour(constraints: np.ndarray, n_vertices: int) -> list[np.ndarray]:
    """Greedy colouring: constraints of one colour share no vertex (so they can run in parallel)."""
    used = [set() for _ in range(n_vertices)]
    colours: list[list[int]] = []
    for k, verts in enumerate(constraints):
        taken = set().union(*(used[v] for v in verts))
        c = 0
        while c in taken:
            c += 1
        if c == len(colours):
            colours.append([])
        colours[c].append(k)
        for v in verts:
            used[v].add(c)
    return [np.array(c, np.int32) for c in colours]


@dataclass(frozen=True, kw_only=True)
class PBDConfig:
    """A PBDSolver's cloth material and method (SI units)."""

    radius: float  # m, the collision radius of a vertex (half the cloth spacing)
    iterations: int = 10  # XPBD iterations a substep (accuracy.pbd_iterations)
    max_dt: float = 1.0e-3  # s, the largest substep (accuracy.pbd_max_dt)
    stretch_compliance: float = 0.0  # m/N, of the distance constraints
    bend_compliance: float = 0.0  # 1/(N m), of the isometric bending constraints

    def __post_init__(self):
        if self.radius <= 0 or self.iterations < 1 or self.max_dt <= 0:
            raise ValueError(f"PBDConfig: radius and max_dt must be > 0 and iterations >= 1 ({self})")


class PBDSolver(Solver):
    """The cloths (one material) and soft bodies of a scene as one XPBD particle system on one device."""

    name = SolverName.PBD
    body_coupling = "body_position_correction_pbd"
    exchanges_on_grid = True

    @classmethod
    def from_scene(cls, scene) -> "PBDSolver | None":
        """Every cloth of the scene: their sheets' edges and bending pairs, pinned vertices, and
        the static collider; one material for all."""
        cfg, ps = scene.cfg, scene.particles
        sc = cfg.scene
        idx = ps.by_solver(cls.name)
        if not len(idx):
            return None
        mine = [a for a in ps.assets if a.solver == cls.name]
        cloths = [a for a in mine if a.kind == AssetKind.CLOTH]
        if len({(a.material.density, sc.dynamic[a.name].material.stretch_compliance,
                 sc.dynamic[a.name].material.bend_compliance) for a in cloths}) > 1:
            raise ConfigError("scene.dynamic: all cloth assets of a scene share one cloth material for now")
        faces, tets, youngs, poisson = [np.zeros((0, 3), np.int32)], [np.zeros((0, 4), np.int32)], [], []
        pinned, start = np.zeros(len(idx), bool), 0
        for a in mine:
            ac = sc.dynamic[a.name]
            if a.kind == AssetKind.CLOTH:
                faces.append(scene.cloth_faces[a.name] + start)
                xa = ps.x[a.slice]
                for pt in ac.pin_points:
                    pinned[start:start + a.count] |= np.linalg.norm(xa - np.asarray(pt, float), axis=1) <= ac.pin_radius
            else:  # a soft body's tetrahedra
                t = scene.soft_tets[a.name]
                tets.append(t + start)
                youngs.append(np.full(len(t), ac.material.youngs_modulus))
                poisson.append(np.full(len(t), ac.material.poisson_ratio))
            start += a.count
        m = sc.dynamic[cloths[0].name].material if cloths else None
        sp = cfg.accuracy.cloth_spacing_dx * scene.dx
        soft = (np.concatenate(tets), np.concatenate(youngs), np.concatenate(poisson)) if youngs else None
        config = PBDConfig(radius=0.5 * sp, iterations=cfg.accuracy.pbd_iterations, max_dt=cfg.accuracy.pbd_max_dt,
                           stretch_compliance=m.stretch_compliance if m else 0.0,
                           bend_compliance=m.bend_compliance if m else 0.0)
        pbd = cls(ps.x[idx], ps.v[idx], ps.mass[idx], np.concatenate(faces), pinned, config=config,
                  domain=Domain(lower=sc.domain_lower, upper=sc.domain_upper), gravity=scene.gravity,
                  device=scene.device, walls=Walls.of(scene.collider_world, sc.contact), soft=soft)
        pbd.scene_index = idx
        scene.log(f"[kernel] pbd (XPBD): {pbd.n} particles ({int(pinned.sum())} pinned), {len(pbd.edges_np)} "
                  f"distance and {pbd.n_bend} bending constraints of cloth"
                  + (f", {len(pbd.soft.tets_np)} tetrahedra and {len(pbd.soft.edges_np)} edges of soft bodies"
                     if pbd.soft else "")
                  + f", {cfg.accuracy.pbd_iterations} iterations, collision radius {pbd.radius * 1e3:.1f} mm")
        return pbd

    def __init__(self, x, v, mass, faces, pinned, *, config: PBDConfig, domain: Domain, gravity, device: str,
                 walls: Walls = Walls(), soft=None):
        """``faces``: the cloth sheets' triangles into x; ``pinned``: vertices held in place;
        ``walls``: the static collider and its friction; ``soft``: (tets (T,4) into x, Young's
        modulus and Poisson ratio per tetrahedron) of the soft bodies, or None."""
        self.config = config
        dev = device
        self.device = dev
        self.n = len(x)
        f32 = lambda a: np.ascontiguousarray(a, np.float32)
        self.x = wp.array(f32(x), dtype=wp.vec3, device=dev)
        self.v = wp.array(f32(v), dtype=wp.vec3, device=dev)
        self.p = wp.zeros(self.n, dtype=wp.vec3, device=dev)
        inv = np.where(pinned, 0.0, 1.0 / np.asarray(mass, np.float64))
        self.w = wp.array(f32(inv), dtype=float, device=dev)
        self.mass = wp.array(f32(mass), dtype=float, device=dev)
        self.total_mass = float(np.asarray(mass)[~np.asarray(pinned, bool)].sum())
        mesh = trimesh.Trimesh(np.asarray(x), np.asarray(faces), process=False)
        edges = np.asarray(mesh.edges_unique, np.int32)
        self.edges = wp.array(edges, dtype=wp.vec2i, device=dev)
        self.rest = wp.array(f32(np.linalg.norm(x[edges[:, 0]] - x[edges[:, 1]], axis=1)), dtype=float, device=dev)
        self.lam_d = wp.zeros(len(edges), dtype=float, device=dev)
        self.d_colours = [wp.array(c, dtype=int, device=dev) for c in colour(edges, self.n)]
        quads, q = bending_quads(mesh)
        self.n_bend = len(quads)
        self.quads = wp.array(quads if len(quads) else np.zeros((1, 4), np.int32), dtype=wp.vec4i, device=dev)
        self.q = wp.array(f32(q if len(q) else np.zeros((1, 4, 4))), dtype=wp.mat44, device=dev)
        self.lam_b = wp.zeros(max(len(quads), 1), dtype=float, device=dev)
        self.b_colours = [wp.array(c, dtype=int, device=dev) for c in colour(quads, self.n)] if len(quads) else []
        self.alpha_s, self.alpha_b = float(config.stretch_compliance), float(config.bend_compliance)
        self.radius = float(config.radius)
        self.contact_radius = self.radius  # against other assets' particles (cloth_contact)
        # moving bodies after the substep: position correction within the collision radius
        self.body_rule = BodyRule(self.radius, self.radius, self.radius)
        # how far from M_static a vertex is still looked at: a vertex moves at most cfl x radius a
        # substep (stable_dt), so one deeper inside than this has no way in; the bound keeps the
        # query of a vertex in the air from walking the whole BVH (cloth_on_statue default, its
        # first 8 steps on the CPU: 1.46x faster a step)
        self.reach = max(REACH_RADII * self.radius, 0.01)
        self.iterations = int(config.iterations)
        self.max_dt = float(config.max_dt)
        self.gravity = np.asarray(gravity, np.float64)
        self.friction = walls.friction
        self.lo = np.asarray(domain.lower, np.float64)
        self.hi = np.asarray(domain.upper, np.float64)
        self.collider, self.mesh_id, self.plane_z = walls.args()
        self.k_collide = collide_kernel(self.collider)
        self.k_push_out = push_out_kernel(self.collider) if self.collider else None
        self.pushed = wp.zeros(self.n, dtype=wp.vec3, device=dev)  # the in-iteration pushes of a substep
        self.ledger = wp.zeros(len(PBD_LEDGER), dtype=wp.vec3, device=dev)
        self.ledger_total = wp.zeros(len(PBD_LEDGER), dtype=wp.vec3d, device=dev)
        self.edges_np, self.rest_np = edges, np.linalg.norm(x[edges[:, 0]] - x[edges[:, 1]], axis=1)
        self.soft = SoftTets(x, *soft, dev, colour) if soft is not None else None
        self.bodies = None

    def attach_bodies(self, bodies, mass: np.ndarray) -> None:
        """Bodies (BodyColliders) that the cloth meets inside its iterations, with their masses
        (0: kinematic, it does not give way)."""
        self.bodies = BodyCorrection(bodies, mass, self.device)

    @property
    def n_active(self) -> int:
        return self.n

    @property
    def effects(self) -> list[str]:
        cloth = ["cloth_stretch", "cloth_bending"] + (["cloth_collision"] if self.collider else []) \
            if len(self.edges_np) else []
        soft = ["soft_volume", "soft_distance"] + (["soft_body_collision"] if self.collider else []) \
            if self.soft is not None else []
        return cloth + soft

    def body_reach(self, half_thickness: np.ndarray) -> np.ndarray:
        """How far each moving body may go in one substep, over cfl: the collision radius plus half
        its thinnest wall (a vertex it overruns by less is still nearest the face it came through)."""
        return self.radius + half_thickness

    def stable_dt(self, cfl: float, vmax: float) -> float:
        # small steps: a vertex moves at most cfl x its collision radius a substep (no tunnelling),
        # and at most max_dt (the stretch left by a fixed number of iterations grows with dt^2)
        return min(cfl * self.radius / (vmax + 1e-3), self.max_dt)

    def substep(self, dt: float) -> None:
        dev = self.device
        wp.launch(predict, dim=self.n, inputs=[self.x, self.v, self.w, wp.vec3(*self.gravity.astype(np.float32)), dt,
                                                self.p], device=dev)
        self.lam_d.zero_()
        self.lam_b.zero_()
        if self.soft is not None:
            self.soft.begin()
        a_s, a_b = self.alpha_s / (dt * dt), self.alpha_b / (dt * dt)
        bc = self.bodies
        for _ in range(self.iterations):
            for c in self.d_colours:
                wp.launch(_distance, dim=len(c), inputs=[self.p, self.w, self.edges, self.rest, self.lam_d, a_s, c], device=dev)
            for c in self.b_colours:
                wp.launch(_bending, dim=len(c), inputs=[self.p, self.w, self.quads, self.q, self.lam_b, a_b, c], device=dev)
            if self.soft is not None:
                self.soft.project(self.p, self.w, dt)
                if self.collider:  # the floor among the soft body's constraints, not after them
                    wp.launch(self.k_push_out, dim=self.n, inputs=[self.p, self.w, self.mesh_id, self.plane_z,
                                                                  self.radius, self.reach, self.pushed], device=dev)
            if bc is not None:
                bc.iterate(self.p, self.w, self.n, self.radius)
        if bc is not None:
            bc.finish(dt)
        if self.soft is not None and self.collider:
            wp.launch(pushes_to_ledger, dim=self.n, inputs=[self.pushed, self.mass, 1.0 / dt, self.ledger], device=dev)
        wp.launch(self.k_collide, dim=self.n,
                  inputs=[self.x, self.p, self.v, self.w, self.mass, self.mesh_id, self.plane_z, self.radius, self.friction,
                          dt, wp.vec3(*self.lo.astype(np.float32)), wp.vec3(*self.hi.astype(np.float32)), self.reach,
                          self.ledger],
                  device=dev)
        wp.launch(fold_ledger, dim=len(PBD_LEDGER), inputs=[self.ledger, self.ledger_total], device=dev)

    def strain(self) -> np.ndarray:
        """Per edge: current length / rest length - 1."""
        x = self.x.numpy().astype(np.float64)
        e = self.edges_np
        return np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1) / self.rest_np - 1.0

    def ledger_numpy(self) -> dict:
        led = self.ledger_total.numpy().astype(np.float64)
        return {k: led[i] for k, i in PBD_LEDGER.items()}
