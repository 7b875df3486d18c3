"""Bodies that follow a prescribed trajectory and act as one-way colliders.

A kinematic body is a watertight mesh in its own frame plus keyframes (t_k, p_k, R_k) of that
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

    def _segment(self, t: float):
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 1))
        if k >= len(self.times) - 1 or t < self.times[0]:
            return k, None
        return k, (t - self.times[k]) / (self.times[k + 1] - self.times[k])

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of the body frame at time t."""
        k, s = self._segment(t)
        if s is None:
            return self.rotations[k], self.positions[k]
        rel = Rotation.from_matrix(self.rotations[k + 1] @ self.rotations[k].T).as_rotvec()
        r = Rotation.from_rotvec(s * rel).as_matrix() @ self.rotations[k]
        return r, (1 - s) * self.positions[k] + s * self.positions[k + 1]

    def velocity(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(v of the frame origin, w) on the segment that holds t (the one starting at t at a keyframe)."""
        k, s = self._segment(t)
        if s is None:
            return np.zeros(3), np.zeros(3)
        dt = self.times[k + 1] - self.times[k]
        rel = Rotation.from_matrix(self.rotations[k + 1] @ self.rotations[k].T).as_rotvec()
        return (self.positions[k + 1] - self.positions[k]) / dt, rel / dt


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
    from raf.bodies.rigid import RigidBody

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
