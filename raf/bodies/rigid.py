"""Rigid bodies stepped by Newton (newton on PyPI), against M_static and each other.

RAF does not write rigid contact dynamics: every body of a scene goes into one Newton model —
M_static (or the ablation's plane) as a static mesh shape, rigid bodies as dynamic bodies with
their mesh (or box / sphere primitive) shapes, kinematic bodies as Newton kinematic bodies whose
pose RAF sets every substep — and Newton's XPBD solver with restitution steps them, with its
collision pipeline for rigid-rigid and rigid-mesh contact. Choices: XPBD because it handles
restitution and Coulomb friction in contact, and mesh-mesh contact, on CPU and CUDA alike (the
bounce and friction tests in tests/test_rigid_bodies.py measure it). Featherstone and MuJoCo-Warp
would suit torque-driven articulations; RAF's robots follow joint keyframes (articulated.py).

What the particles do to a body (body_contact.py sums the impulse J_b the body gave them and its
moment L_b about the body origin p) comes back as the impulse -J_b and angular impulse
-(L_b + (p - c) x J_b) about the centre of mass c, applied as a constant wrench over the next
substep's rigid step (the paper steps rigid bodies first): Newton's third law, exact in impulse,
with a lag of one substep.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
import warp as wp

from raf.assets.gaussians import euler_xyz_deg_to_matrix, matrix_to_quat_wxyz, quat_wxyz_to_matrix
from raf.bodies.forward_only import forward_only_modules
from raf.bodies.kinematic import ArticulatedLink, KinematicBody, RigidBody  # noqa: F401 (specs)
from raf.errors import ConfigError, SimulationBlowUp
from raf.kinds import SolverName
from raf.solvers.base import Solver
from raf.solvers.common import next_substep

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile


def _wp_transform(rot: np.ndarray, pos: np.ndarray):
    w, x, y, z = matrix_to_quat_wxyz(np.asarray(rot, np.float64))
    return wp.transform(wp.vec3(*map(float, pos)), wp.quat(float(x), float(y), float(z), float(w)))  # Warp: xyzw


@wp.kernel
def _reaction(impulse: wp.array(dtype=wp.vec3), moment: wp.array(dtype=wp.vec3), pos: wp.array(dtype=wp.vec3),
              newton_index: wp.array(dtype=int), body_q: wp.array(dtype=wp.transform),
              body_com: wp.array(dtype=wp.vec3), pending: wp.array(dtype=wp.spatial_vector)):
    # the impulse and angular impulse (about the centre of mass) the particles gave back to the body
    b = wp.tid()
    k = newton_index[b]
    if k < 0:
        return  # kinematic: one-way
    c = wp.transform_point(body_q[k], body_com[k])
    j = impulse[b]
    tau = moment[b] + wp.cross(pos[b] - c, j)
    pending[k] = pending[k] + wp.spatial_vector(-j, -tau)


@wp.kernel
def _as_force(pending: wp.array(dtype=wp.spatial_vector), inv_dt: float, body_f: wp.array(dtype=wp.spatial_vector),
              applied: wp.array(dtype=wp.spatial_vector)):
    # applied over the substep it is taken in, whatever that substep's length: the impulse is exact
    k = wp.tid()
    body_f[k] = pending[k] * inv_dt
    applied[k] = pending[k]
    pending[k] = wp.spatial_vector()


@wp.kernel
def _infer_contacts(qd_after: wp.array(dtype=wp.spatial_vector), qd_before: wp.array(dtype=wp.spatial_vector),
                    applied: wp.array(dtype=wp.spatial_vector), mass: wp.array(dtype=float), gravity: wp.vec3, dt: float,
                    total: wp.array(dtype=wp.vec3d)):
    # Newton's XPBD reports no contact impulses: what contacts and joints gave a body this substep is
    # its momentum change less gravity and the particles' reaction (inferred, not measured)
    k = wp.tid()
    m = mass[k]
    dv = wp.spatial_top(qd_after[k]) - wp.spatial_top(qd_before[k])
    j = m * dv - m * dt * gravity - wp.spatial_top(applied[k])
    total[k] = total[k] + wp.vec3d(wp.float64(j[0]), wp.float64(j[1]), wp.float64(j[2]))


@wp.kernel
def _kinematic_into_newton(k: wp.array(dtype=int), q_s: wp.array(dtype=wp.transform),
                           qd_s: wp.array(dtype=wp.spatial_vector), newton_body: wp.array(dtype=int), n: int,
                           body_q: wp.array(dtype=wp.transform), body_qd: wp.array(dtype=wp.spatial_vector)):
    # kinematic body j's Newton frame for substep k[0] of the step (schedule row-major: substep, body)
    j = wp.tid()
    i = k[0] * n + j
    body_q[newton_body[j]] = q_s[i]
    body_qd[newton_body[j]] = qd_s[i]


@wp.kernel
def _frames_from_newton(body_q: wp.array(dtype=wp.transform), body_qd: wp.array(dtype=wp.spatial_vector),
                        com: wp.array(dtype=wp.vec3d), newton_body: wp.array(dtype=int),
                        raf_body: wp.array(dtype=int), rot: wp.array(dtype=wp.mat33), pos: wp.array(dtype=wp.vec3),
                        vlin: wp.array(dtype=wp.vec3), wang: wp.array(dtype=wp.vec3)):
    # a dynamic body's frame for the colliders: R from Newton's unit quaternion, the velocity of the
    # frame origin v_com - w x (R c) (Newton's linear velocity is the centre of mass's). In float64,
    # term by term as the host computed it before (RigidBodies.frames), so the colliders get the
    # same float32 values
    j = wp.tid()
    k = newton_body[j]
    b = raf_body[j]
    tf = body_q[k]
    qd = body_qd[k]
    x = wp.float64(tf[3])
    y = wp.float64(tf[4])
    z = wp.float64(tf[5])
    w = wp.float64(tf[6])
    norm = wp.sqrt(((w * w + x * x) + y * y) + z * z)
    w = w / norm
    x = x / norm
    y = y / norm
    z = z / norm
    one = wp.float64(1.0)
    two = wp.float64(2.0)
    r00 = one - two * (y * y + z * z)
    r01 = two * (x * y - w * z)
    r02 = two * (x * z + w * y)
    r10 = two * (x * y + w * z)
    r11 = one - two * (x * x + z * z)
    r12 = two * (y * z - w * x)
    r20 = two * (x * z - w * y)
    r21 = two * (y * z + w * x)
    r22 = one - two * (x * x + y * y)
    c = com[k]
    cx = (r00 * c[0] + r01 * c[1]) + r02 * c[2]
    cy = (r10 * c[0] + r11 * c[1]) + r12 * c[2]
    cz = (r20 * c[0] + r21 * c[1]) + r22 * c[2]
    wx = wp.float64(qd[3])
    wy = wp.float64(qd[4])
    wz = wp.float64(qd[5])
    rot[b] = wp.mat33(float(r00), float(r01), float(r02), float(r10), float(r11), float(r12), float(r20), float(r21),
                      float(r22))
    pos[b] = wp.vec3(tf[0], tf[1], tf[2])
    vlin[b] = wp.vec3(float(wp.float64(qd[0]) - (wy * cz - wz * cy)), float(wp.float64(qd[1]) - (wz * cx - wx * cz)),
                      float(wp.float64(qd[2]) - (wx * cy - wy * cx)))
    wang[b] = wp.vec3(qd[3], qd[4], qd[5])


@wp.kernel
def _count_nonfinite_bodies(body_q: wp.array(dtype=wp.transform), body_qd: wp.array(dtype=wp.spatial_vector),
                            out: wp.array(dtype=int)):
    k = wp.tid()
    ok = True
    for i in range(7):
        ok = ok and wp.isfinite(body_q[k][i])
    for i in range(6):
        ok = ok and wp.isfinite(body_qd[k][i])
    if not ok:
        wp.atomic_add(out, 0, 1)


@dataclass(frozen=True, kw_only=True)
class RigidConfig:
    """Newton's XPBD solver as RAF steps it."""

    iterations: int = 10  # XPBD iterations a substep (accuracy.rigid_iterations)
    # accuracy.cfl x accuracy.dt_scale: what a body may move in one substep in its half-sizes
    # (``stable_dt``), for the contact gap when ``contact.gap`` is null
    cfl_scale: float = 1.0
    max_dt: float = 2.0e-3  # s, the largest substep of Newton's contact solver (accuracy.rigid_max_dt)
    schedule_capacity: int = 1  # the most substeps a step may take (accuracy.max_substeps_per_step)

    def __post_init__(self):
        if self.iterations < 1 or self.max_dt <= 0 or self.cfl_scale <= 0:
            raise ValueError(f"RigidConfig: iterations >= 1, max_dt > 0 and cfl_scale > 0 ({self})")


class RigidBodies(Solver):
    """The scene's bodies in one Newton model. Body order is RAF's (``bodies``): kinematic and
    rigid bodies as the scene lists them, then the links of dynamic articulations. As a solver
    of the unified kernel (``rigid``) it has no particles: its substep moves the bodies, sets
    the colliders the particle solvers see, and takes their reaction (raf/coupling/body_contact.py)."""

    name = SolverName.RIGID
    colliders = None

    @classmethod
    def from_scene(cls, scene) -> "RigidBodies | None":
        """Newton's model of the scene's bodies when any is dynamic (rigid or articulated), against
        M_static, or the ablation's ground plane."""
        cfg = scene.cfg
        sc, acc = cfg.scene, cfg.accuracy
        if not scene.articulations and all(isinstance(b, KinematicBody) for b in scene.bodies):
            return None
        static = scene.static_mesh if cfg.ablation.static_mesh else None
        plane = None if cfg.ablation.static_mesh else sc.ground_plane_z
        config = RigidConfig(iterations=acc.rigid_iterations, cfl_scale=acc.cfl * acc.dt_scale,
                             max_dt=acc.rigid_max_dt, schedule_capacity=acc.max_substeps_per_step)
        rigid = cls(scene.bodies, config=config, gravity=scene.gravity, device=scene.device, contact=sc.contact,
                    static_mesh=static, plane_z=plane, articulations=scene.articulations)
        against = "M_static" if static is not None else ("the ground plane" if plane is not None else "nothing")
        scene.log(f"[kernel] rigid (Newton XPBD): {sum(rigid.dynamic)} dynamic, "
                  f"{len(rigid.bodies) - sum(rigid.dynamic)} kinematic bodies against {against}, "
                  f"contact gap {rigid.gap * 1e3:.2f} mm")
        return rigid

    @forward_only_modules()  # its imports, model and collision pipeline
    def __init__(self, bodies: list, *, config: RigidConfig, gravity, device: str, contact,
                 static_mesh: trimesh.Trimesh | None = None, plane_z: float | None = None, articulations=()):
        """``bodies``: kinematic and rigid bodies (raf/bodies/kinematic.py); ``contact``: the static
        world's restitution, friction and contact gap (``scene.contact``); ``static_mesh`` (M_static)
        or ``plane_z`` (the ablation's ground) what they land on; ``articulations``: (name, key, cfg)
        of ``kind: articulated`` bodies (URDF, base transform, initial joint_q, floating)."""
        import newton

        iterations, cfl_scale = config.iterations, config.cfl_scale
        self.config = config
        self.max_dt = float(config.max_dt)
        self.schedule_capacity = int(config.schedule_capacity)
        self.newton = newton
        self.device = device
        self.bodies = list(bodies)
        b = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=tuple(map(float, gravity)))
        static_cfg = newton.ModelBuilder.ShapeConfig(mu=float(contact.friction), restitution=float(contact.restitution))
        if static_mesh is not None:
            b.add_shape_mesh(-1, mesh=newton.Mesh(np.asarray(static_mesh.vertices, np.float32),
                                                  np.asarray(static_mesh.faces, np.int32).ravel()), cfg=static_cfg)
        elif plane_z is not None:
            b.add_ground_plane(height=float(plane_z), cfg=static_cfg)
        self.index = []  # RAF body -> Newton body
        self.dynamic = []
        self._add_bodies(b, bodies, contact)
        joint_q0 = self._add_articulations(b, list(articulations), contact)
        self._half_sizes = [0.5 * float(np.min(b.mesh.extents)) for b, d in zip(self.bodies, self.dynamic) if d]
        # one detection distance for every pair (Newton sums the two shapes' gaps)
        self.gap = float(contact.gap) if contact.gap is not None else self._closable_gap(cfl_scale)
        b.shape_gap = [0.5 * self.gap] * len(b.shape_gap)
        self.model = b.finalize(device=device)
        self.solver = newton.solvers.SolverXPBD(self.model, iterations=iterations, enable_restitution=True)
        self.state0, self.state1 = self.model.state(), self.model.state()
        self.control = self.model.control()
        # a kinematic link on the static table cannot move either; Newton keeps such pairs by default, and
        # their triangle tests took more than half of robot_arm_cube's CPU step (measured)
        self.pipeline = newton.CollisionPipeline(self.model, include_static_kinematic_pairs=False)
        self.contacts = self.pipeline.contacts()
        qd = self.state0.body_qd.numpy()
        for body, k in zip(bodies, self.index):
            if isinstance(body, RigidBody):
                qd[k, :3] = body.velocity
                qd[k, 3:] = body.angular_velocity
        self.state0.body_qd.assign(qd)
        if any(q for _, q in joint_q0):  # articulations start at their joint_q
            jq = self.model.joint_q.numpy()
            for c0, q in joint_q0:
                jq[c0:c0 + len(q)] = q
            self.model.joint_q.assign(jq)
            newton.eval_fk(self.model, self.model.joint_q, self.model.joint_qd, self.state0)
        self.newton_index = wp.array(np.array([k if d else -1 for k, d in zip(self.index, self.dynamic)], np.int32),
                                     dtype=int, device=device)
        ints = lambda a: wp.array(np.asarray(a, np.int32), dtype=int, device=device)
        self._kinematic = [i for i, d in enumerate(self.dynamic) if not d]  # RAF indices
        self._kinematic_newton = ints([self.index[i] for i in self._kinematic])
        self._dynamic_raf = ints([i for i, d in enumerate(self.dynamic) if d])
        self._dynamic_newton = ints([k for k, d in zip(self.index, self.dynamic) if d])
        self._schedule = None  # the kinematic bodies' Newton frames for a step's substeps (begin_step)
        self._substep = wp.zeros(1, dtype=int, device=device)  # which of them the next substep takes
        self.pending = wp.zeros(self.model.body_count, dtype=wp.spatial_vector, device=device)  # impulses, N s
        self.com = self.model.body_com.numpy().astype(np.float64)
        self._com64 = wp.array(self.com, dtype=wp.vec3d, device=device)
        # a dynamic body's lever arm for its surface speed: its farthest vertex from the centre of
        # mass, which Newton's linear velocity is of (a URDF link's inertial origin may lie outside
        # its collision hull, where the hull's extents would not bound it); a kinematic body's
        # speed comes from its keyframes and its own lever arm (KinematicBody.lever_arm)
        self._lever_arm = [float(np.max(np.linalg.norm(np.asarray(body.mesh.vertices) - self.com[k], axis=1))) if d else 0.0
                           for body, k, d in zip(self.bodies, self.index, self.dynamic)]
        self.mass = self.model.body_mass.numpy().astype(np.float64)
        self.gravity = np.asarray(gravity, np.float64)
        self.applied = wp.zeros_like(self.pending)  # the pending impulses the last step took
        self.qd_before = wp.zeros_like(self.state0.body_qd)
        self.contact_impulse = wp.zeros(self.model.body_count, dtype=wp.vec3d, device=device)  # N s, inferred

    def _add_bodies(self, b, bodies: list, contact) -> None:
        """Each rigid body (its primitive, convex hull or triangle mesh, its own material) and each
        kinematic body (with the static world's material) into the builder."""
        newton = self.newton
        for body in bodies:
            rigid = isinstance(body, RigidBody)
            if rigid:
                rot, pos = body.rotation, body.position
                cfg = newton.ModelBuilder.ShapeConfig(density=float(body.density), mu=float(body.friction),
                                                      restitution=float(body.restitution))
            else:  # kinematic
                rot, pos = body.pose(0.0)
                cfg = newton.ModelBuilder.ShapeConfig(density=1000.0, mu=float(contact.friction),
                                                      restitution=float(contact.restitution))
            k = b.add_body(xform=_wp_transform(rot, pos), is_kinematic=not rigid, label=body.name)
            prim = body.primitive if rigid else None
            if prim is not None and prim[0] == "box":
                b.add_shape_box(k, hx=prim[1][0], hy=prim[1][1], hz=prim[1][2], cfg=cfg)
            elif prim is not None and prim[0] == "sphere":
                b.add_shape_sphere(k, radius=prim[1], cfg=cfg)
            else:
                nm = newton.Mesh(np.asarray(body.mesh.vertices, np.float32), np.asarray(body.mesh.faces, np.int32).ravel())
                if body.mesh.is_convex:  # convex-vs-mesh contact: ~30x cheaper on CPU than mesh-vs-mesh (measured)
                    b.add_shape_convex_hull(k, mesh=nm, cfg=cfg)
                else:
                    b.add_shape_mesh(k, mesh=nm, cfg=cfg)
            self.index.append(k)
            self.dynamic.append(rigid)

    def _add_articulations(self, b, articulations: list, contact) -> list:
        """Each articulation's URDF or MJCF into the builder, its links as RAF bodies (their hulls);
        returns (first joint coordinate, initial values) per articulation."""
        newton = self.newton
        joint_q0 = []
        for name, key, cfg in articulations:
            from raf.bodies.articulated import patched_urdf, link_hulls, resolve_urdf

            n0, c0 = b.body_count, b.joint_coord_count
            source = resolve_urdf(cfg.path, f"{key}.path")
            rot = euler_xyz_deg_to_matrix(cfg.transform.rotation_deg)
            xform = _wp_transform(rot, np.asarray(cfg.transform.position, float))
            b.default_shape_cfg = newton.ModelBuilder.ShapeConfig(mu=float(contact.friction),
                                                                  restitution=float(contact.restitution))
            if source.suffix.lower() == ".xml":  # MJCF: its own free or fixed root joint decides floating
                b.add_mjcf(str(source), xform=xform, parse_mujoco_options=False, enable_self_collisions=False)
            else:
                patched = patched_urdf(source)
                try:
                    b.add_urdf(patched, xform=xform, floating=bool(cfg.floating), enable_self_collisions=False)
                finally:
                    import os

                    os.unlink(patched)
            n_coords = b.joint_coord_count - c0
            if cfg.joint_q and len(cfg.joint_q) != n_coords:
                raise ConfigError(f"{key}.joint_q: {len(cfg.joint_q)} values; the URDF has {n_coords} joint coordinates")
            joint_q0.append((c0, list(cfg.joint_q)))
            for k, label, hull in link_hulls(b, range(n0, b.body_count)):
                self.bodies.append(ArticulatedLink(f"{name}/{label}", hull))
                self.index.append(k)
                self.dynamic.append(True)
        return joint_q0

    def _closable_gap(self, cfl_scale: float) -> float:
        """Twice what two bodies can close in one substep. The substep lets every body, dynamic or
        kinematic, move at most cfl x dt_scale x the smallest dynamic half-size (``stable_dt`` with
        ``surface_speeds`` and the kinematic bodies' ``surface_speed``), so two close at most twice that. Twice again: in the
        hard case of a cube squeezed between the Panda's tool and the table (tests/test_robot.py,
        which gets 50 mm), gaps of 10-13.9 mm let it jump at 0.5-1.0 m/s and 25 mm let it sink 14.2 mm
        where 16, 28, 35, 40, 50 mm and Newton's 200 mm kept it at 0.18-0.29 m/s and 11-12 mm (measured)."""
        return 2.0 * 2.0 * cfl_scale * min(self._half_sizes, default=0.0)

    def stable_dt(self, cfl: float, vmax: float) -> float:
        """CFL on the smallest body half-size, and at most ``max_dt`` (the contact solver's step)."""
        return min([self.max_dt] + [cfl * s / (vmax + 1e-3) for s in self._half_sizes])

    # ---- the solver contract ---------------------------------------------------------------
    @property
    def effects(self) -> list[str]:
        return ["rigid_bodies"]

    def scene_bodies(self, bodies: list) -> list:
        return self.bodies  # with the articulations' links

    def dynamic_body_masses(self) -> np.ndarray:
        return np.array([self.mass[k] if d else 0.0 for k, d in zip(self.index, self.dynamic)])

    def attach_bodies(self, bodies, masses: np.ndarray) -> None:
        """The colliders the particle solvers see, set to every body's pose now."""
        self.colliders = bodies
        if bodies.keyframed != self._kinematic:  # begin_step reads the colliders' frames in this order
            raise RuntimeError("the colliders' keyframed bodies are not the rigid solver's kinematic ones")
        bodies.set_frames(*self.body_frames(0.0, 0.0))

    def body_frames(self, t: float, t_next: float):
        """Every body's (R, p, v, w): kinematic ones from their keyframes (pose at t_next, velocity of
        the segment from t), dynamic ones from Newton's current state."""
        rot, pos, vel, ang = self.frames()
        for i, b in enumerate(self.bodies):
            if isinstance(b, KinematicBody):
                rot[i], pos[i], vel[i], ang[i] = b.substep_state(t, t_next)
        return rot, pos, vel, ang

    def max_speed(self, t: float, t_next: float) -> float:
        return float(self.colliders.surface_speeds(t, t_next).max())

    def begin_step(self, t: float, dt: float, n_sub: int) -> None:
        """The kinematic bodies' Newton frames for every substep of the step from t, uploaded at
        once: substep k holds a body at its pose at t + (k+1) dt with the velocity of its segment
        from t + k dt (the colliders' ``step_frames``, which their own schedule uploads too),
        Newton's linear velocity being its centre of mass's. The substeps then read them on the
        device, so they can be replayed as a graph."""
        if not self._kinematic:
            return
        n = len(self._kinematic)
        q = np.zeros((n_sub, n, 7), np.float32)
        qd = np.zeros((n_sub, n, 6), np.float32)
        rs, ps, vs, ws = self.colliders.step_frames(t, dt, n_sub)  # in colliders.keyframed order = _kinematic
        for k in range(n_sub):
            for j, i in enumerate(self._kinematic):
                rot, pos, v, w = rs[k, j], ps[k, j], vs[k, j], ws[k, j]
                tr = _wp_transform(rot, pos)
                q[k, j] = [tr.p[0], tr.p[1], tr.p[2], tr.q[0], tr.q[1], tr.q[2], tr.q[3]]
                qd[k, j, :3] = v + np.cross(w, rot @ self.com[self.index[i]])
                qd[k, j, 3:] = w
        if self._schedule is None:  # allocated once: a captured graph holds their addresses
            size = max(self.schedule_capacity, n_sub) * n
            self._schedule = (wp.zeros(size, dtype=wp.transform, device=self.device),
                              wp.zeros(size, dtype=wp.spatial_vector, device=self.device))
        for table, rows, dtype in zip(self._schedule, (q, qd), (wp.transform, wp.spatial_vector)):
            wp.copy(table, wp.array(rows.reshape(n_sub * n, -1), dtype=dtype, device=self.device), count=n_sub * n)
        self._substep.zero_()

    def stage(self, dt: float, t0: float, phases) -> None:
        self.step(dt)
        if len(self._dynamic_raf):  # the colliders' kinematic frames come from their own schedule
            c = self.colliders
            wp.launch(_frames_from_newton, dim=len(self._dynamic_raf),
                      inputs=[self.state0.body_q, self.state0.body_qd, self._com64, self._dynamic_newton,
                              self._dynamic_raf, c.rot, c.pos, c.vlin, c.wang], device=self.device)
        phases.after_solver(self, dt, t0)

    def check_state(self, step: int, time: float) -> None:
        n = self.model.body_count
        bad = self._count(_count_nonfinite_bodies, [self.state0.body_q, self.state0.body_qd], n)[0]
        if bad:
            raise SimulationBlowUp(self.name, step, time, f"{bad} of {n} bodies have non-finite state")

    def report(self) -> dict:
        # inferred from each body's momentum change: Newton's XPBD reports none
        return {"rigid_contact_impulse_N_s": {k: v.tolist() for k, v in self.contact_impulses().items()}}

    def surface_speeds(self) -> np.ndarray:
        """Per body (RAF's order): a bound on a dynamic one's fastest surface point now, |v| + |w| r
        with v its centre of mass's velocity and r its farthest vertex from it (m/s); 0 for a
        kinematic one (its keyframes say, ``KinematicBody.surface_speed``)."""
        qd = self.state0.body_qd.numpy()
        out = np.zeros(len(self.bodies))
        for i, (k, d) in enumerate(zip(self.index, self.dynamic)):
            if d:
                out[i] = np.linalg.norm(qd[k, :3]) + np.linalg.norm(qd[k, 3:]) * self._lever_arm[i]
        return out

    def step(self, dt: float) -> None:
        """One substep: kinematic bodies to their frame of this substep from the step's schedule
        (``begin_step``; Newton holds them there through its solve, so it resolves contacts against
        the pose the colliders show), the wrench of the last substep's particle contacts on the
        dynamic ones, Newton's contacts and step. Device launches only."""
        self.before_solve(dt)
        self.pipeline.collide(self.state0, self.contacts)
        self.solver.step(self.state0, self.state1, self.control, self.contacts, dt)
        self.after_solve(dt)

    def before_solve(self, dt: float) -> None:
        """The kinematic bodies' frames and the particles' pending impulses into Newton's state."""
        if self._kinematic:
            wp.launch(_kinematic_into_newton, dim=len(self._kinematic),
                      inputs=[self._substep, *self._schedule, self._kinematic_newton, len(self._kinematic),
                              self.state0.body_q, self.state0.body_qd], device=self.device)
            wp.launch(next_substep, dim=1, inputs=[self._substep], device=self.device)
        self.state0.clear_forces()
        wp.copy(self.qd_before, self.state0.body_qd)
        wp.launch(_as_force, dim=len(self.pending), inputs=[self.pending, 1.0 / dt, self.state0.body_f, self.applied],
                  device=self.device)

    def after_solve(self, dt: float) -> None:
        """Newton's result back into the state every substep reads, and the contact impulses it implies."""
        # copied back rather than swapped, so that every substep reads and writes the same arrays
        # (a captured graph holds their addresses)
        wp.copy(self.state0.body_q, self.state1.body_q)
        wp.copy(self.state0.body_qd, self.state1.body_qd)
        wp.launch(_infer_contacts, dim=len(self.pending),
                  inputs=[self.state0.body_qd, self.qd_before, self.applied, self.model.body_mass,
                          wp.vec3(*self.gravity.astype(np.float32)), dt, self.contact_impulse], device=self.device)

    def reaction(self, colliders) -> None:
        """The particles' impulses of this substep (in ``colliders``, before its fold), pending for the
        next rigid step."""
        wp.launch(_reaction, dim=len(self.bodies),
                  inputs=[colliders.impulse, colliders.moment, colliders.pos, self.newton_index, self.state0.body_q,
                          self.model.body_com, self.pending], device=self.device)

    def frames(self):
        """(R, p, v of the frame origin, w) of every body, RAF order, host float64."""
        q = self.state0.body_q.numpy().astype(np.float64)[self.index]
        qd = self.state0.body_qd.numpy().astype(np.float64)[self.index]
        rot = quat_wxyz_to_matrix(q[:, [6, 3, 4, 5]])
        pos = q[:, :3]
        w = qd[:, 3:]
        com_world = np.einsum("bij,bj->bi", rot, self.com[self.index])
        v_origin = qd[:, :3] - np.cross(w, com_world)
        return rot, pos, v_origin, w

    def contact_impulses(self) -> dict:
        """Per dynamic body (RAF name): the impulse of its contacts (M_static, other bodies) and joints
        so far, inferred from its momentum change (Newton's XPBD reports no contact forces)."""
        total = self.contact_impulse.numpy().astype(np.float64)
        return {b.name: total[k] for b, k, d in zip(self.bodies, self.index, self.dynamic) if d}

    def momentum(self) -> np.ndarray:
        """Linear momentum of the dynamic bodies, N s."""
        qd = self.state0.body_qd.numpy().astype(np.float64)
        idx = [k for k, d in zip(self.index, self.dynamic) if d]
        return (self.mass[idx, None] * qd[idx, :3]).sum(0) if idx else np.zeros(3)
