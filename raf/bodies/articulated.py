"""Kinematically driven robots: a URDF (e.g. the Franka Emika Panda that pybullet ships) whose
joints follow keyframes, each link a kinematic body (a one-way collider for rigid bodies,
particles and cloth).

Newton imports the URDF and evaluates the forward kinematics (``newton.eval_fk``) of the joint
state q(t), interpolated linearly between joint-space keyframes, with q'(t) the segment's slope,
so every link gets its pose and its exact rigid velocity. A link collides as the convex hull of
its URDF collision meshes (watertight, as the SDF queries of the particle contacts need; the
Panda's collision meshes are near-convex already).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import trimesh
import warp as wp

from raf.assets.gaussians import euler_xyz_deg_to_matrix, matrix_to_quat_wxyz, quat_wxyz_to_matrix
from raf.bodies.forward_only import forward_only_modules
from raf.bodies.kinematic import KinematicBody
from raf.errors import ConfigError, MissingExtraError

# forward-kinematics results kept per robot: the pose and velocity times of a step's substeps (2 per
# substep), so that the links after the first find them; beyond 4096 substeps a step the links
# recompute them (slower, same result). About 1.3 kB an entry for the Panda
FK_CACHE = 8192

COLLIDE_FLAG = 2  # Newton's ShapeFlags.COLLIDE_SHAPES


def resolve_urdf(path: str, key: str) -> Path:
    """A robot description (URDF, or MJCF .xml for articulated bodies): ``pybullet:<relative path>``
    (in pybullet_data), ``newton:<file>`` (Newton's example assets) or a file path."""
    from raf.config import resolve_path

    if path.startswith("newton:"):
        with forward_only_modules():
            import newton.examples

        p = Path(newton.examples.get_asset(path.split(":", 1)[1]))
    elif path.startswith("pybullet:"):
        try:
            import pybullet_data
        except ImportError as exc:
            raise MissingExtraError(f"{key}: '{path}' needs pybullet_data, which the 'robots' extra installs "
                                    "(pip install -e '.[robots]')") from exc
        p = Path(pybullet_data.getDataPath()) / path.split(":", 1)[1]
    else:
        p = resolve_path(path)
    if not p.is_file():
        raise ConfigError(f"{key}: robot description '{path}' not found (resolved to {p})")
    return p


def patched_urdf(p: Path) -> str:
    # "package://<dir>/..." relative to the URDF's own folder, which Newton cannot resolve alone
    text = p.read_text()
    for pkg in {seg.split("/", 1)[0] for seg in text.split("package://")[1:]}:
        text = text.replace(f"package://{pkg}/", f"{p.parent / pkg}/")
    fd, name = tempfile.mkstemp(suffix=".urdf", prefix="raf_")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    return name


def link_hulls(b, body_indices) -> list:
    """(Newton body index, link name, convex hull of its collision shapes in the link frame) for the
    bodies of a Newton ModelBuilder that have collision shapes (meshes, or Newton's primitives)."""
    from newton import GeoType as GEO

    shape_body = np.asarray(b.shape_body)
    flags = np.asarray(b.shape_flags)
    out = []
    for bi in body_indices:
        pts = []
        for si in np.flatnonzero((shape_body == bi) & ((flags & COLLIDE_FLAG) != 0)):
            src = b.shape_source[si]
            scale = np.asarray(b.shape_scale[si], np.float64)
            if src is not None:
                v = np.asarray(src.vertices, np.float64) * scale
            elif int(b.shape_type[si]) == int(GEO.SPHERE):  # radius in scale[0]
                v = np.asarray(trimesh.creation.icosphere(subdivisions=2, radius=scale[0]).vertices)
            elif int(b.shape_type[si]) == int(GEO.BOX):  # half extents in scale
                v = np.asarray(trimesh.creation.box(extents=2 * scale).vertices)
            elif int(b.shape_type[si]) == int(GEO.CAPSULE):  # radius, half height; along the shape's z
                v = np.asarray(trimesh.creation.capsule(height=2 * scale[1], radius=scale[0], count=[12, 12]).vertices)
            elif int(b.shape_type[si]) == int(GEO.CYLINDER):
                v = np.asarray(trimesh.creation.cylinder(radius=scale[0], height=2 * scale[1], sections=16).vertices)
            elif int(b.shape_type[si]) == int(GEO.ELLIPSOID):
                v = np.asarray(trimesh.creation.icosphere(subdivisions=2, radius=1.0).vertices) * scale
            else:
                continue
            tf = b.shape_transform[si]
            r = quat_wxyz_to_matrix(np.array([tf.q[3], tf.q[0], tf.q[1], tf.q[2]]))
            pts.append(v @ r.T + np.array([tf.p[0], tf.p[1], tf.p[2]]))
        if pts:
            out.append((bi, str(b.body_label[bi]).split("/")[-1], trimesh.convex.convex_hull(np.concatenate(pts))))
    return out


class KinematicArm:
    @forward_only_modules()
    def __init__(self, name: str, key: str, cfg):
        import newton

        self.newton = newton
        self.name = name
        urdf = resolve_urdf(cfg.path, f"{key}.path")
        patched = patched_urdf(urdf)
        try:
            b = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, 0.0))
            rot = euler_xyz_deg_to_matrix(cfg.transform.rotation_deg)
            w, x, y, z = matrix_to_quat_wxyz(rot)
            base = wp.transform(wp.vec3(*map(float, cfg.transform.position)), wp.quat(float(x), float(y), float(z), float(w)))
            b.add_urdf(patched, xform=base, floating=False, enable_self_collisions=False)
        finally:
            os.unlink(patched)
        self.model = b.finalize(device="cpu")  # FK of a dozen links: the host is fastest
        self.state = self.model.state()
        self.n_dof = self.model.joint_dof_count
        frames = cfg.joint_keyframes
        if not frames:
            raise ConfigError(f"{key}.joint_keyframes: a robot needs at least one keyframe (t, q)")
        self.times = np.array([float(k.t) for k in frames])
        if np.any(np.diff(self.times) <= 0):
            raise ConfigError(f"{key}.joint_keyframes: times {self.times.tolist()} must increase strictly")
        q = [list(k.q) for k in frames]
        bad = [i for i, qi in enumerate(q) if len(qi) != self.n_dof]
        if bad:
            raise ConfigError(f"{key}.joint_keyframes[{bad[0]}].q: {len(q[bad[0]])} values; {urdf.name} has "
                              f"{self.n_dof} joint coordinates")
        self.q = np.array(q, np.float64)
        lo, hi = self.model.joint_limit_lower.numpy(), self.model.joint_limit_upper.numpy()
        out = np.argwhere((self.q < lo - 1e-6) | (self.q > hi + 1e-6))
        if len(out):
            k, j = out[0]
            raise ConfigError(f"{key}.joint_keyframes[{k}].q[{j}] = {self.q[k, j]:.4g} is outside the joint's limits "
                              f"[{lo[j]:.4g}, {hi[j]:.4g}]")
        self.labels = list(b.body_label)
        self.com = self.model.body_com.numpy().astype(np.float64)
        self.links = link_hulls(b, range(b.body_count))  # (Newton body index, link name, hull in its frame)
        self._cache: dict = {}

    def _fk(self, t: float):
        # every link asks for the pose at t_next and the velocity at t, of every substep of a step
        # when its frames are scheduled (BodyColliders.schedule_step): keep a step's worth
        if t in self._cache:
            return self._cache[t]
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 1))
        if k >= len(self.times) - 1 or t < self.times[0]:
            q, qd = self.q[k], np.zeros(self.n_dof)
        else:
            s = (t - self.times[k]) / (self.times[k + 1] - self.times[k])
            q = (1 - s) * self.q[k] + s * self.q[k + 1]
            qd = (self.q[k + 1] - self.q[k]) / (self.times[k + 1] - self.times[k])
        self.model.joint_q.assign(q.astype(np.float32))
        self.model.joint_qd.assign(qd.astype(np.float32))
        self.newton.eval_fk(self.model, self.model.joint_q, self.model.joint_qd, self.state)
        if len(self._cache) > FK_CACHE:
            self._cache.clear()
        self._cache[t] = (self.state.body_q.numpy().astype(np.float64), self.state.body_qd.numpy().astype(np.float64))
        return self._cache[t]

    def link_pose(self, bi: int, t: float):
        q = self._fk(t)[0][bi]
        return quat_wxyz_to_matrix(q[[6, 3, 4, 5]]), q[:3]

    def link_velocity(self, bi: int, t: float):
        body_q, body_qd = self._fk(t)
        r = quat_wxyz_to_matrix(body_q[bi][[6, 3, 4, 5]])
        w = body_qd[bi][3:]
        return body_qd[bi][:3] - np.cross(w, r @ self.com[bi]), w  # Newton's linear velocity is the COM's

    def bodies(self) -> list:
        return [RobotLink(f"{self.name}/{label}", hull, self.times, np.zeros((len(self.times), 3)),
                          np.tile(np.eye(3), (len(self.times), 1, 1)), self, bi) for bi, label, hull in self.links]


class RobotLink(KinematicBody):
    """One link of a kinematic robot: a kinematic body whose pose comes from the robot's FK."""

    def __init__(self, name, mesh, times, positions, rotations, arm: KinematicArm, index: int):
        super().__init__(name, mesh, times, positions, rotations)
        self.arm, self.index = arm, index

    def pose(self, t: float):
        return self.arm.link_pose(self.index, t)

    def velocity(self, t: float):
        return self.arm.link_velocity(self.index, t)

    def poses(self, t):
        rp = [self.pose(ti) for ti in np.atleast_1d(np.asarray(t, np.float64))]
        return np.stack([r for r, _ in rp]), np.stack([p for _, p in rp])

    def velocities(self, t):
        vw = [self.velocity(ti) for ti in np.atleast_1d(np.asarray(t, np.float64))]
        return np.stack([v for v, _ in vw]), np.stack([w for _, w in vw])


def tool_keyframes(arm: KinematicArm, tool_link: str, targets, q_start) -> list[tuple[float, list[float]]]:
    """Joint keyframes that put ``tool_link`` at each (t, position) target pointing straight down
    (its z axis along -z, its x axis in the xz plane), by least squares on the arm's forward
    kinematics, each solve starting from, and kept near, the previous keyframe (the Panda is
    redundant). The finger coordinates keep the values of ``q_start``."""
    from scipy.optimize import least_squares

    tool = arm.labels.index(tool_link)
    n = 7 if arm.n_dof > 7 else arm.n_dof
    lo, hi = arm.model.joint_limit_lower.numpy()[:n], arm.model.joint_limit_upper.numpy()[:n]
    rest = list(q_start[n:])
    saved = arm.q, arm.times

    def pose(qa):
        arm.q, arm.times = np.array([list(qa) + rest]), np.array([0.0])
        arm._cache.clear()
        return arm.link_pose(tool, 0.0)

    frames, q = [], np.array(q_start[:n], np.float64)
    try:
        for t, target in targets:
            def residual(qa, q_prev=q.copy(), target=np.asarray(target, float)):
                r, p = pose(qa)
                return np.concatenate([p - target, 0.3 * (r[:, 2] - [0, 0, -1]), 0.3 * r[1, 0:1], 0.01 * (qa - q_prev)])

            q = least_squares(residual, q, bounds=(lo, hi), diff_step=1e-4).x  # the FK runs in float32
            frames.append((round(float(t), 3), list(map(float, q)) + rest))
    finally:
        arm.q, arm.times = saved
        arm._cache.clear()
    return frames
