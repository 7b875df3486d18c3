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

import numpy as np
import trimesh
import warp as wp

from raf.assets.gaussians import euler_xyz_deg_to_matrix, matrix_to_quat_wxyz, quat_wxyz_to_matrix
from raf.bodies.forward_only import forward_only_modules
from raf.bodies.kinematic import ArticulatedLink, KinematicBody, RigidBody  # noqa: F401 (specs)
from raf.errors import ConfigError, SimulationBlowUp
from raf.solvers.base import Solver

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


class RigidBodies(Solver):
    """The scene's bodies in one Newton model. Body order is RAF's (``bodies``): kinematic and
    rigid bodies as the scene lists them, then the links of dynamic articulations. As a solver
    of the unified kernel (``rigid``) it has no particles: its substep moves the bodies, sets
    the colliders the particle solvers see, and takes their reaction (raf/coupling/body_contact.py)."""

    name = "rigid"
    graph_safe = False  # the bodies' frames go through the host every substep
    max_dt = 2.0e-3  # s: the largest substep of Newton's contact solver (accuracy.rigid_max_dt)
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
        rigid = cls(scene.bodies, static, plane, scene.gravity, sc.contact, scene.device, acc.rigid_iterations,
                    scene.articulations, acc.cfl * acc.dt_scale)
        rigid.max_dt = float(acc.rigid_max_dt)
        against = "M_static" if static is not None else ("the ground plane" if plane is not None else "nothing")
        scene.log(f"[kernel] rigid (Newton XPBD): {sum(rigid.dynamic)} dynamic, "
                  f"{len(rigid.bodies) - sum(rigid.dynamic)} kinematic bodies against {against}, "
                  f"contact gap {rigid.gap * 1e3:.2f} mm")
        return rigid

    @forward_only_modules()  # its imports, model and collision pipeline
    def __init__(self, bodies: list, static_mesh: trimesh.Trimesh | None, plane_z: float | None, gravity, contact,
                 device: str, iterations: int = 10, articulations: list | None = None,
                 cfl_scale: float = 1.0):
        """``articulations``: (name, key, cfg) of ``kind: articulated`` bodies (URDF, base transform,
        initial joint_q, floating). ``cfl_scale``: accuracy.cfl x accuracy.dt_scale, what a body may move
        in one substep in its half-sizes (``stable_dt``), for the contact gap when ``contact.gap`` is null."""
        import newton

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
        joint_q0 = self._add_articulations(b, articulations or [], contact)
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
        self.pending = wp.zeros(self.model.body_count, dtype=wp.spatial_vector, device=device)  # impulses, N s
        self.com = self.model.body_com.numpy().astype(np.float64)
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

    def prepare(self, t: float, dt: float, first: bool) -> None:
        if not first:  # the particle solvers before it see the bodies where they are; first, its stage sets them
            self.colliders.set_frames(*self.body_frames(t, t + dt))

    def stage(self, dt: float, t0: float, phases) -> None:
        self.step(dt, t0)
        self.colliders.set_frames(*self.body_frames(t0, t0 + dt))
        phases.after_solver(self, dt, t0)

    def check_state(self, step: int, time: float) -> None:
        q = self.state0.body_q.numpy()
        qd = self.state0.body_qd.numpy()
        bad = ~(np.isfinite(q).all(1) & np.isfinite(qd).all(1))
        if bad.any():
            raise SimulationBlowUp(self.name, step, time, f"{int(bad.sum())} of {len(q)} bodies have non-finite state")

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

    def step(self, dt: float, t: float) -> None:
        """One substep from t: kinematic bodies to their pose at t + dt with the velocity of their
        segment from t (``KinematicBody.substep_state``; Newton holds them there through its solve,
        so it resolves contacts against the pose the frames show), the wrench of the last
        substep's particle contacts on the dynamic ones, Newton's contacts and step."""
        if not all(self.dynamic):
            q = self.state0.body_q.numpy()
            qd = self.state0.body_qd.numpy()
            for body, k, d in zip(self.bodies, self.index, self.dynamic):
                if d:
                    continue
                rot, pos, v, w = body.substep_state(t, t + dt)
                tr = _wp_transform(rot, pos)
                q[k] = [tr.p[0], tr.p[1], tr.p[2], tr.q[0], tr.q[1], tr.q[2], tr.q[3]]
                qd[k, :3] = v + np.cross(w, rot @ self.com[k])  # Newton's linear velocity is the centre of mass's
                qd[k, 3:] = w
            self.state0.body_q.assign(q)
            self.state0.body_qd.assign(qd)
        self.state0.clear_forces()
        wp.copy(self.qd_before, self.state0.body_qd)
        wp.launch(_as_force, dim=len(self.pending), inputs=[self.pending, 1.0 / dt, self.state0.body_f, self.applied],
                  device=self.device)
        self.pipeline.collide(self.state0, self.contacts)
        self.solver.step(self.state0, self.state1, self.control, self.contacts, dt)
        self.state0, self.state1 = self.state1, self.state0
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
