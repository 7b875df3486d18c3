"""Bodies that follow a prescribed trajectory and act as one-way colliders.

The dynamic rigid bodies and articulation links that Newton moves are described here too (their
specs: ``RigidBody``, ``ArticulatedLink``), so that every module of the bodies layer reads them from
one place. A kinematic body is a watertight mesh in its own frame plus keyframes (t_k, p_k, R_k) of that
frame's pose in the world. Between keyframes the position is interpolated linearly and the
rotation along the geodesic, R(t) = exp(s log(R_{k+1} R_k^T)) R_k with s = (t - t_k)/(t_{k+1} - t_k),
so within a segment the body moves with the constant linear velocity v = (p_{k+1} - p_k)/dt_k of
its frame origin and the constant angular velocity w = log(R_{k+1} R_k^T)/dt_k; the velocity of a
material point x is v + w x (x - p). Before the first and after the last keyframe it holds still.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from raf.assets.gaussians import euler_xyz_deg_to_matrix
from raf.errors import ConfigError


@dataclass
class KinematicBody:
    name: str
    mesh: trimesh.Trimesh  # in the body frame
    times: np.ndarray  # (K,) increasing
    positions: np.ndarray  # (K,3)
    rotations: np.ndarray  # (K,3,3)

    def __post_init__(self):
        # each segment's rotation R_{k+1} R_k^T as a rotation vector, once (not per query)
        self._rel = np.array([Rotation.from_matrix(self.rotations[k + 1] @ self.rotations[k].T).as_rotvec()
                              for k in range(len(self.times) - 1)]).reshape(-1, 3)
        self.lever_arm = float(np.linalg.norm(self.mesh.vertices, axis=1).max())  # m, the farthest point from the frame origin

    def _segments(self, t: np.ndarray):
        """Per time: the segment k it lies on, whether the body moves there, and the fraction s."""
        n = len(self.times)
        k = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, n - 1)
        moving = (k < n - 1) & (t >= self.times[0])
        kk = np.minimum(k, max(n - 2, 0))
        s = np.zeros(len(t))
        if n > 1:
            s = (t - self.times[kk]) / (self.times[kk + 1] - self.times[kk])
        return k, kk, moving, s

    def poses(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(R (N,3,3), p (N,3)) of the body frame at the times t (N,)."""
        t = np.atleast_1d(np.asarray(t, np.float64))
        k, kk, moving, s = self._segments(t)
        r = self.rotations[k].copy()
        p = self.positions[k].copy()
        if moving.any():
            m, km, sm = moving, kk[moving], s[moving]
            r[m] = Rotation.from_rotvec(sm[:, None] * self._rel[km]).as_matrix() @ self.rotations[km]
            p[m] = (1 - sm)[:, None] * self.positions[km] + sm[:, None] * self.positions[km + 1]
        return r, p

    def velocities(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(v of the frame origin, w), each (N,3), on the segments that hold the times t (the one
        starting at t at a keyframe)."""
        t = np.atleast_1d(np.asarray(t, np.float64))
        k, kk, moving, s = self._segments(t)
        v = np.zeros((len(t), 3))
        w = np.zeros((len(t), 3))
        if moving.any():
            km = kk[moving]
            dt = (self.times[km + 1] - self.times[km])[:, None]
            v[moving] = (self.positions[km + 1] - self.positions[km]) / dt
            w[moving] = self._rel[km] / dt
        return v, w

    def surface_speed(self, t0: float, t1: float) -> float:
        """The fastest material point between t0 and t1, |v| + |w| r with r the mesh's reach from
        the frame origin, at t0, t1 and the keyframes between (velocity is constant on a segment, so
        these cover every segment the interval touches). A solver poses the body once per substep
        and does not sweep it, so its substep must keep this move short."""
        t = np.union1d([t0, t1], self.times[(self.times > t0) & (self.times < t1)])
        v, w = self.velocities(t)
        return float(np.max(np.linalg.norm(v, axis=1) + np.linalg.norm(w, axis=1) * self.lever_arm))

    def substep_state(self, t: float, t_next: float):
        """(R, p, v, w) for a substep from t to t_next, as every solver sets the body: its pose at
        the substep's end and the velocity of the segment from t (what it moves with over it)."""
        r, p = self.pose(t_next)
        v, w = self.velocity(t)
        return r, p, v, w

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of the body frame at time t."""
        r, p = self.poses([t])
        return r[0], p[0]

    def velocity(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(v of the frame origin, w) on the segment that holds t (the one starting at t at a keyframe)."""
        v, w = self.velocities([t])
        return v[0], w[0]


def body_mesh(key: str, cfg) -> trimesh.Trimesh:
    """The body's collision mesh in its own frame (box and sphere centred on the origin)."""
    from raf.assets.meshes import read_mesh
    from raf.config import resolve_path

    if cfg.shape == "box":
        mesh = trimesh.creation.box(extents=list(cfg.size))
    elif cfg.shape == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=cfg.radius)
    elif cfg.shape == "mesh":
        mesh = read_mesh(resolve_path(cfg.path))
        mesh.apply_scale(cfg.scale)
    else:
        raise ConfigError(f"{key}.shape: '{cfg.shape}'; expected box, sphere or mesh")
    if not mesh.is_watertight:
        raise ConfigError(f"{key}: the body mesh is not watertight ({len(mesh.faces)} faces); a collider needs an inside")
    return mesh


@dataclass
class RigidBody:
    name: str
    mesh: trimesh.Trimesh  # in the body frame
    rotation: np.ndarray  # (3,3) initial
    position: np.ndarray  # (3,) initial body-frame origin
    velocity: np.ndarray  # (3,) initial, of the centre of mass
    angular_velocity: np.ndarray  # (3,)
    density: float
    restitution: float
    friction: float
    primitive: tuple | None = None  # ("box", half extents) or ("sphere", radius): exact Newton shapes


@dataclass
class ArticulatedLink:
    """A link of a dynamic articulation (a URDF Newton simulates), as RAF's colliders see it."""

    name: str
    mesh: trimesh.Trimesh  # convex hull of its collision shapes, in the link frame


def kinematic_body(name: str, key: str, cfg) -> KinematicBody:
    if not cfg.keyframes:
        raise ConfigError(f"{key}.keyframes: a kinematic body needs at least one keyframe (t, position, rotation_deg)")
    t = np.array([float(k.t) for k in cfg.keyframes])
    if np.any(np.diff(t) <= 0):
        raise ConfigError(f"{key}.keyframes: times {t.tolist()} must increase strictly")
    pos = np.array([list(k.position) for k in cfg.keyframes], np.float64)
    rot = np.stack([euler_xyz_deg_to_matrix(k.rotation_deg) for k in cfg.keyframes])
    return KinematicBody(name, body_mesh(key, cfg), t, pos, rot)


def rigid_body(name: str, key: str, cfg, contact):
    """A dynamic rigid body from its config (``scene.bodies.<name>`` with kind rigid)."""
    prim = None
    if cfg.shape == "box":
        prim = ("box", [0.5 * float(s) for s in cfg.size])
    elif cfg.shape == "sphere":
        prim = ("sphere", float(cfg.radius))
    return RigidBody(name, body_mesh(key, cfg), euler_xyz_deg_to_matrix(cfg.transform.rotation_deg),
                     np.asarray(cfg.transform.position, np.float64), np.asarray(cfg.velocity, np.float64),
                     np.asarray(cfg.angular_velocity, np.float64), float(cfg.density),
                     float(contact.restitution if cfg.restitution is None else cfg.restitution),
                     float(contact.friction if cfg.friction is None else cfg.friction), prim)
