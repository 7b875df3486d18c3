"""Particles and MPM grid nodes against moving bodies: the SDF impulse of supplement S6.1.

Each body b is a wp.Mesh in its own frame with pose (R_b, p_b) and velocity (v_b, w_b) for the
substep. A point x (a particle or an MPM node) is taken into the body frame, x_l = R^T (x - p),
queried for its signed distance d and normal there, and compared with the body's velocity at
that point, u = v_b + w_b x (x - p). Within the contact band and approaching (r_n < 0 for the
relative velocity r = v - u), the relative velocity gets the paper's rule
    r_n* = -e r_n,   r_t* = r_t max(0, 1 - mu |r_n| / |r_t|),
and v = u + r*, blended in with w(d) = min(exp(-d/eps), 1) as against M_static; a
particle that ends too deep is put back (SPH: the fluid's wall rule, SPHSolver.wall_reset; MPM:
on the surface, the safety net behind the grid rule). Every change m dv is summed
per body, as the impulse J_b the body gave the particles and its moment L_b about p_b, so that a
dynamic body can take -J_b, -L_b (Newton's third law) and the ledger stays closed.
"""

from __future__ import annotations

import functools

import numpy as np
import warp as wp

from raf.bodies.kinematic import KinematicBody
from raf.coupling.base import Coupling
from raf.solvers.common import contact_blend, coulomb_tangent, fold_ledger, fold_scalar_ledger, mesh_distance, next_substep

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile


@wp.func
def _body_hit(mesh: wp.uint64, rot: wp.mat33, pos: wp.vec3, xw: wp.vec3, reach: float):
    """Signed distance, world normal and world closest point of xw against one body."""
    d, nl, cl = mesh_distance(mesh, wp.transpose(rot) * (xw - pos), reach)
    return d, rot * nl, rot * cl + pos


@wp.func
def _approach(mesh: wp.uint64, rot: wp.mat33, pos: wp.vec3, centre: wp.vec3, radius: float, vlin: wp.vec3,
              wang: wp.vec3, xw: wp.vec3, vw: wp.vec3, band: float):
    """Against one body: signed distance (1e6 beyond its bounding sphere plus the band), normal,
    closest point, lever arm r = x - p, the body's velocity u there and the relative normal speed."""
    d = float(1.0e6)
    n = wp.vec3(0.0, 0.0, 1.0)
    cp = xw
    r = xw - pos
    u = vlin + wp.cross(wang, r)
    if wp.length(xw - (rot * centre + pos)) <= radius + band:  # else far from this body
        d, n, cp = _body_hit(mesh, rot, pos, xw, radius * 2.0 + band)
    return d, n, cp, r, u, wp.dot(vw - u, n)


@wp.kernel
def particle_body_contact(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), mass: wp.array(dtype=float),
                          meshes: wp.array(dtype=wp.uint64), rot: wp.array(dtype=wp.mat33), pos: wp.array(dtype=wp.vec3),
                          centre: wp.array(dtype=wp.vec3), radius: wp.array(dtype=float),
                          vlin: wp.array(dtype=wp.vec3), wang: wp.array(dtype=wp.vec3), n_bodies: int,
                          band: float, reset_below: float, reset_to: float, restitution: float, friction: float,
                          softness: float, impulse: wp.array(dtype=wp.vec3), moment: wp.array(dtype=wp.vec3),
                          work: wp.array(dtype=float)):
    i = wp.tid()
    xi = x[i]
    vi = v[i]
    for b in range(n_bodies):
        d, n, cp, r, u, rn = _approach(meshes[b], rot[b], pos[b], centre[b], radius[b], vlin[b], wang[b], xi, vi, band)
        if d < band:
            before = vi
            if rn < 0.0:
                vi = contact_blend(u + coulomb_tangent(vi - u, n, rn, friction) - restitution * rn * n, vi, d, softness)
            if d < reset_below:
                xi = cp + reset_to * n
            dp = mass[i] * (vi - before)
            wp.atomic_add(impulse, b, dp)
            wp.atomic_add(moment, b, wp.cross(r, dp))
            wp.atomic_add(work, b, wp.dot(u, dp))
    x[i] = xi
    v[i] = vi


@wp.kernel
def grid_body_contact(grid_m: wp.array3d(dtype=float), grid_v: wp.array3d(dtype=wp.vec3), origin: wp.vec3, dx: float,
                      meshes: wp.array(dtype=wp.uint64), rot: wp.array(dtype=wp.mat33), pos: wp.array(dtype=wp.vec3),
                      centre: wp.array(dtype=wp.vec3), radius: wp.array(dtype=float),
                      vlin: wp.array(dtype=wp.vec3), wang: wp.array(dtype=wp.vec3), n_bodies: int,
                      softness: float, band: float, restitution: float, friction: float,
                      impulse: wp.array(dtype=wp.vec3), moment: wp.array(dtype=wp.vec3), work: wp.array(dtype=float)):
    i, j, k = wp.tid()
    m = grid_m[i, j, k]
    if m <= 0.0:
        return
    xw = origin + dx * wp.vec3(float(i), float(j), float(k))
    vel = grid_v[i, j, k]
    for b in range(n_bodies):
        d, n, cp, r, u, rn = _approach(meshes[b], rot[b], pos[b], centre[b], radius[b], vlin[b], wang[b], xw, vel, band)
        if d < band and rn < 0.0:
            v_new = contact_blend(u + coulomb_tangent(vel - u, n, rn, friction) - restitution * rn * n, vel, d, softness)
            dp = m * (v_new - vel)
            vel = v_new
            wp.atomic_add(impulse, b, dp)
            wp.atomic_add(moment, b, wp.cross(r, dp))
            wp.atomic_add(work, b, wp.dot(u, dp))
    grid_v[i, j, k] = vel


@wp.kernel
def _pose_from_schedule(k: wp.array(dtype=int), rot_s: wp.array(dtype=wp.mat33), pos_s: wp.array(dtype=wp.vec3),
                        vlin_s: wp.array(dtype=wp.vec3), wang_s: wp.array(dtype=wp.vec3), keyframed: wp.array(dtype=int),
                        n: int, rot: wp.array(dtype=wp.mat33), pos: wp.array(dtype=wp.vec3),
                        vlin: wp.array(dtype=wp.vec3), wang: wp.array(dtype=wp.vec3)):
    """Keyframed body j's frame for substep k[0] of the step, from the step's schedule (row-major:
    substep, keyframed body); it is body keyframed[j] of the colliders."""
    j = wp.tid()
    i = k[0] * n + j
    b = keyframed[j]
    rot[b] = rot_s[i]
    pos[b] = pos_s[i]
    vlin[b] = vlin_s[i]
    wang[b] = wang_s[i]


@wp.kernel
def _inward_depth(mesh: wp.uint64, start: wp.array(dtype=wp.vec3), inward: wp.array(dtype=wp.vec3), max_t: float,
                  depth: wp.array(dtype=float)):
    i = wp.tid()
    q = wp.mesh_query_ray(mesh, start[i], inward[i], max_t)
    depth[i] = max_t
    if q.result:
        depth[i] = q.t


def half_thickness(mesh, wp_mesh: wp.Mesh, device: str, n_max: int = 4096) -> float:
    """Half the thinnest wall of a closed mesh (m): a ray from each face's centre along its inward
    normal to the next surface it meets (faces drawn by area, n_max of them, on larger meshes).
    A box gives half its smallest edge; a hollow tank half its wall, where its extents would
    not. A particle that a body's move puts less deep inside it than this is still nearest the
    face it came through."""
    area = mesh.area_faces
    faces = np.flatnonzero(area > 0.0)
    if len(faces) > n_max:
        faces = np.random.default_rng(0).choice(faces, n_max, replace=False, p=area[faces] / area[faces].sum())
    inward = -mesh.face_normals[faces]
    start = mesh.triangles_center[faces] + 1e-6 * mesh.scale * inward  # off its own face
    depth = wp.empty(len(faces), dtype=float, device=device)
    wp.launch(_inward_depth, dim=len(faces), inputs=[wp_mesh.id, wp.array(start.astype(np.float32), dtype=wp.vec3, device=device),
                                                     wp.array(inward.astype(np.float32), dtype=wp.vec3, device=device),
                                                     float(2.0 * mesh.scale), depth], device=device)
    return 0.5 * float(depth.numpy().min())


class BodyColliders:
    """The bodies of a scene as the particle solvers see them: meshes, poses and velocities on the
    device, updated by the kernel each substep, and the impulses the particles took from each.
    ``driver``: the solver that moves the dynamic ones (Newton's), None when every body is keyframed."""

    def __init__(self, bodies, device: str, driver=None):
        self.bodies = list(bodies)
        self.device = device
        self.driver = driver
        dev = device
        self.n = len(self.bodies)
        self.meshes = [wp.Mesh(points=wp.array(np.asarray(b.mesh.vertices, np.float32), dtype=wp.vec3, device=dev),
                               indices=wp.array(np.asarray(b.mesh.faces, np.int32).ravel(), dtype=int, device=dev))
                       for b in self.bodies]
        self.mesh_ids = wp.array(np.array([m.id for m in self.meshes], np.uint64), dtype=wp.uint64, device=dev)
        ctr = np.array([b.mesh.bounding_sphere.primitive.center for b in self.bodies], np.float32)
        rad = np.array([b.mesh.bounding_sphere.primitive.radius for b in self.bodies], np.float32)
        self.centre = wp.array(ctr, dtype=wp.vec3, device=dev)
        self.radius = wp.array(rad, dtype=float, device=dev)
        self.rot = wp.zeros(self.n, dtype=wp.mat33, device=dev)
        self.pos = wp.zeros(self.n, dtype=wp.vec3, device=dev)
        self.vlin = wp.zeros(self.n, dtype=wp.vec3, device=dev)
        self.wang = wp.zeros(self.n, dtype=wp.vec3, device=dev)
        self.impulse = wp.zeros(self.n, dtype=wp.vec3, device=dev)
        self.moment = wp.zeros(self.n, dtype=wp.vec3, device=dev)
        self.impulse_total = wp.zeros(self.n, dtype=wp.vec3d, device=dev)
        self.moment_total = wp.zeros(self.n, dtype=wp.vec3d, device=dev)
        # the work each body did on the particles, sum u . dp with u the body's velocity where it
        # gave the impulse dp (J; this substep's, and the run's in float64)
        self.work = wp.zeros(self.n, dtype=float, device=dev)
        self.work_total = wp.zeros(self.n, dtype=wp.float64, device=dev)
        # the bodies that follow keyframes (the others are the driver's): their frames are known ahead
        self.keyframed = [i for i, b in enumerate(self.bodies) if isinstance(b, KinematicBody)]
        self._keyframed = wp.array(np.array(self.keyframed, np.int32), dtype=int, device=dev)
        self._schedule = None  # a step's frames (schedule_step), allocated on first use
        self._substep = None  # which of them next_frame() sets
        self._step_frames = None  # (step key, its host frames): step_frames()
        self._speeds = None  # ((t, t_next), surface speeds): read once a step (surface_speeds)
        if len(self.keyframed) == self.n:  # kinematic only
            self.set_time(0.0, 0.0)

    @functools.cached_property
    def half_thickness(self) -> np.ndarray:
        """m, per body: how deep a move may put a particle inside before its far side is nearer
        (measured on first use: only scenes with a particle solver ask)."""
        return np.array([half_thickness(b.mesh, m, self.device) for b, m in zip(self.bodies, self.meshes)])

    def set_time(self, t: float, t_next: float) -> None:
        """Kinematic bodies only: their ``substep_state`` (the pose at t_next, the end of the
        substep, and the velocity of the segment from t)."""
        self.set_frames(*zip(*(b.substep_state(t, t_next) for b in self.bodies)))

    def schedule_step(self, t: float, dt: float, n_sub: int, capacity: int) -> None:
        """The keyframed bodies' frames for all ``n_sub`` substeps of the step from t, as
        ``set_time`` gives them (substep k: pose at t + (k+1) dt, velocity from t + k dt), uploaded
        at once; ``next_frame()`` then sets them one substep at a time on the device. Nothing the
        host does between substeps then changes, so the substeps can be replayed as a graph.
        ``capacity``: the most substeps a step may take (the tables are allocated once, since a
        captured graph holds their addresses)."""
        self._speeds = None  # the step's substeps will move the bodies
        if not self.keyframed:
            return
        f32 = lambda a: np.asarray(a, np.float32)
        m = len(self.keyframed)
        # row-major (substep, keyframed body)
        rs, ps, vs, ws = (a.reshape((n_sub * m,) + a.shape[2:]) for a in self.step_frames(t, dt, n_sub))
        dev = self.device
        if self._schedule is None:
            size = max(int(capacity), n_sub) * m
            self._schedule = (wp.zeros(size, dtype=wp.mat33, device=dev), wp.zeros(size, dtype=wp.vec3, device=dev),
                              wp.zeros(size, dtype=wp.vec3, device=dev), wp.zeros(size, dtype=wp.vec3, device=dev))
            self._substep = wp.zeros(1, dtype=int, device=dev)
        for table, rows, dtype in zip(self._schedule, (rs, ps, vs, ws), (wp.mat33, wp.vec3, wp.vec3, wp.vec3)):
            wp.copy(table, wp.array(f32(rows), dtype=dtype, device=dev), count=len(rows))
        self._substep.zero_()

    def step_frames(self, t: float, dt: float, n_sub: int) -> tuple:
        """(R, p, v, w) of the keyframed bodies (``keyframed`` order) for every substep of the step
        from t, host float64, each (n_sub, bodies, ...): substep k's pose at t + (k+1) dt and the
        velocity of its segment from t + k dt (``KinematicBody.substep_state``, batched). Kept for
        the step, so that the colliders' schedule and Newton's (RigidBodies.begin_step) pose the
        bodies once."""
        key = (t, dt, n_sub)
        if self._step_frames is None or self._step_frames[0] != key:
            t0 = np.array([t + k * dt for k in range(n_sub)])  # the step loop's own expression, to the bit
            frames = [self.bodies[i].poses(t0 + dt) + self.bodies[i].velocities(t0) for i in self.keyframed]
            self._step_frames = (key, tuple(np.stack([f[i] for f in frames], axis=1) for i in range(4)))
        return self._step_frames[1]

    def next_frame(self) -> None:
        """The keyframed bodies' frames of the next substep from the schedule (device launches only)."""
        if not self.keyframed:
            return
        rot_s, pos_s, vlin_s, wang_s = self._schedule
        m = len(self.keyframed)
        wp.launch(_pose_from_schedule, dim=m, inputs=[self._substep, rot_s, pos_s, vlin_s, wang_s, self._keyframed, m,
                                                      self.rot, self.pos, self.vlin, self.wang], device=self.device)
        wp.launch(next_substep, dim=1, inputs=[self._substep], device=self.device)

    def set_frames(self, rs, ps, vs, ws) -> None:
        """Every body's rotation, origin, origin velocity and angular velocity (RAF body order)."""
        f32 = lambda a: np.asarray(a, np.float32)
        self.rot.assign(wp.array(f32(rs), dtype=wp.mat33, device=self.device))
        self.pos.assign(wp.array(f32(ps), dtype=wp.vec3, device=self.device))
        self.vlin.assign(wp.array(f32(vs), dtype=wp.vec3, device=self.device))
        self.wang.assign(wp.array(f32(ws), dtype=wp.vec3, device=self.device))

    def _args(self):
        return [self.mesh_ids, self.rot, self.pos, self.centre, self.radius, self.vlin, self.wang, self.n]

    def particles(self, x, v, mass, n: int, band: float, reset_below: float, reset_to: float, contact,
                  softness: float = 0.0) -> None:
        wp.launch(particle_body_contact, dim=n,
                  inputs=[x, v, mass] + self._args() + [band, reset_below, reset_to, float(contact.restitution),
                                                        float(contact.friction), softness, self.impulse, self.moment,
                                                        self.work],
                  device=self.device)

    def grid(self, mpm, contact) -> None:
        soft = contact.softness_dx * mpm.dx
        wp.launch(grid_body_contact, dim=mpm.shape,
                  inputs=[mpm.grid_m, mpm.grid_v, wp.vec3(*mpm.origin.astype(np.float32)), float(mpm.dx)] + self._args()
                  + [soft, 2.0 * soft, float(contact.restitution), float(contact.friction), self.impulse, self.moment,
                     self.work],
                  device=self.device)

    def fold(self) -> None:
        wp.launch(fold_ledger, dim=self.n, inputs=[self.impulse, self.impulse_total], device=self.device)
        wp.launch(fold_ledger, dim=self.n, inputs=[self.moment, self.moment_total], device=self.device)
        wp.launch(fold_scalar_ledger, dim=self.n, inputs=[self.work, self.work_total], device=self.device)

    def impulses(self) -> dict:
        """Per body: the impulse it gave the particles (N s) and its moment about the body origin."""
        j = self.impulse_total.numpy().astype(np.float64)
        l = self.moment_total.numpy().astype(np.float64)
        return {b.name: {"impulse": j[i], "moment": l[i]} for i, b in enumerate(self.bodies)}

    def work_done(self) -> float:
        """The work all bodies did on the particles so far (J)."""
        return float(self.work_total.numpy().sum())

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        return self.rot.numpy().astype(np.float64), self.pos.numpy().astype(np.float64)

    def surface_speeds(self, t: float, t_next: float) -> np.ndarray:
        """Per body, its fastest surface point (m/s): a keyframed one's over [t, t_next], from its
        keyframes, a dynamic one's now, from the driver (the solver that moves it)."""
        # read once a step: the World's CFL rule asks, then the driver's max_speed; the step's
        # schedule (schedule_step) forgets them, since its substeps move the bodies
        if self._speeds is None or self._speeds[0] != (t, t_next):
            speeds = self.driver.surface_speeds() if self.driver is not None else np.zeros(self.n)
            for i in self.keyframed:
                speeds[i] = self.bodies[i].surface_speed(t, t_next)
            self._speeds = ((t, t_next), speeds)
        return self._speeds[1].copy()


class BodyContact(Coupling):
    """Particles and MPM nodes against the scene's moving bodies, both ways: the SDF impulse rule
    at the MPM nodes after the grid update and at every solver's particles after its substep
    (each solver's ``body_rule`` gives the band and the wall rule), the reaction summed per body,
    passed to the solver that moves the bodies (Newton) and folded into the run's ledger. Keyframed
    bodies get their frames from a per-step schedule on the device, dynamic ones from that solver
    after its substep (RigidBodies.stage): every phase is device work."""

    name = "body_contact"
    order = 0

    @classmethod
    def applies(cls, solvers: dict, scene) -> bool:
        return scene.colliders is not None

    @classmethod
    def from_solvers(cls, solvers: dict, scene) -> "BodyContact":
        particle_solvers = [s for s in solvers.values() if len(s.scene_index)]
        return cls(scene.colliders, scene.colliders.driver, scene.cfg.scene.contact, scene.cfg.accuracy.max_substeps_per_step,
                   [s.body_coupling for s in particle_solvers if s.body_coupling])

    def __init__(self, colliders: BodyColliders, driver, contact, capacity: int, labels: list[str]):
        self.colliders, self.driver, self.contact = colliders, driver, contact
        self.capacity = int(capacity)
        self._labels = list(labels)

    @property
    def labels(self) -> list[str]:
        return self._labels

    def begin_step(self, t: float, dt: float, n_sub: int) -> None:
        self.colliders.schedule_step(t, dt, n_sub, self.capacity)

    def begin_substep(self, t0: float, dt: float) -> None:
        self.colliders.next_frame()

    def after_grid(self, solver) -> None:
        self.colliders.grid(solver, self.contact)

    def after_g2p(self, solver) -> None:
        # safety net: a grid solver's particle that ended inside a body goes to its surface
        self.colliders.particles(solver.x, solver.v, solver.mass, solver.n, 0.0, 0.0, 0.0, self.contact)

    def after_solver(self, solver, dt: float, t0: float) -> None:
        rule = solver.body_rule
        if rule is not None:
            self.colliders.particles(solver.x, solver.v, solver.mass, solver.n_active, rule.band, rule.reset_below,
                                     rule.reset_to, self.contact, rule.softness)

    def end_substep(self) -> None:
        if self.driver is not None:
            self.driver.reaction(self.colliders)  # what the particles did to the bodies, for its next step
        self.colliders.fold()

    def report(self) -> dict:
        return {"body_impulse_N_s": {k: {"impulse": v["impulse"].tolist(), "moment": v["moment"].tolist()}
                                     for k, v in self.colliders.impulses().items()}}
