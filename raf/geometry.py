"""Signed-distance queries of a watertight mesh on the device, and the ideal ground plane with the
same interface: the bottom layer that Stage 1 (M_static, synthetic assets), the solvers and the
metrics share."""

from __future__ import annotations

import numpy as np
import trimesh
import warp as wp

wp.set_module_options({"enable_backward": False})

FAR = 1.0e6  # signed distance reported where no surface lies within the query radius


@wp.kernel
def _query_mesh(mesh: wp.uint64, points: wp.array(dtype=wp.vec3), max_dist: float,
                sdf: wp.array(dtype=float), normal: wp.array(dtype=wp.vec3), closest: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    p = points[i]
    # the generalised winding number decides the sign: the pseudo-normal test misreads points whose
    # closest point is a sliver edge of a marching-cubes surface (measured on a split capture)
    q = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist)
    if q.result:
        c = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
        d = wp.length(p - c)
        n = wp.mesh_eval_face_normal(mesh, q.face)
        if d > 1.0e-9:
            n = wp.normalize(p - c) * wp.sign(q.sign)  # outward direction at this point
        sdf[i] = d * wp.sign(q.sign)
        normal[i] = n
        closest[i] = c
    else:
        sdf[i] = FAR
        normal[i] = wp.vec3(0.0, 0.0, 1.0)
        closest[i] = p


class StaticWorld:
    """M_static on the device, with signed distance / normal / closest-point queries."""

    def __init__(self, mesh: trimesh.Trimesh, device: str):
        self.mesh = mesh
        self.device = device
        self.points = wp.array(np.asarray(mesh.vertices, np.float32), dtype=wp.vec3, device=device)
        self.indices = wp.array(np.asarray(mesh.faces, np.int32).reshape(-1), dtype=int, device=device)
        self.wp_mesh = wp.Mesh(points=self.points, indices=self.indices)

    def query(self, points, max_dist: float = 10.0):
        """Signed distance (inside < 0), outward unit normal, closest point; numpy in, numpy out."""
        pts = wp.array(np.asarray(points, np.float32).reshape(-1, 3), dtype=wp.vec3, device=self.device)
        n = pts.shape[0]
        sdf = wp.zeros(n, dtype=float, device=self.device)
        nrm = wp.zeros(n, dtype=wp.vec3, device=self.device)
        cp = wp.zeros(n, dtype=wp.vec3, device=self.device)
        if n:
            wp.launch(_query_mesh, dim=n, inputs=[self.wp_mesh.id, pts, float(max_dist), sdf, nrm, cp], device=self.device)
        return sdf.numpy(), nrm.numpy(), cp.numpy()


class GroundPlane:
    """The ideal plane z = z0 of the no_static_mesh ablation, with StaticWorld's query interface,
    so that every solver sees either collider the same way."""

    def __init__(self, z0: float):
        self.z0 = float(z0)

    def query(self, points, max_dist: float = 10.0):
        p = np.asarray(points, np.float32).reshape(-1, 3)
        closest = p.copy()
        closest[:, 2] = self.z0
        return p[:, 2] - self.z0, np.tile(np.float32([0.0, 0.0, 1.0]), (len(p), 1)), closest


def collider_kwargs(collider) -> dict:
    """How a particle solver's SDF impulse takes the scene's collider: ``mesh_id`` of M_static's
    wp.Mesh, ``plane_z`` of the ablation's ground plane, or nothing without a collider."""
    if isinstance(collider, StaticWorld):
        return {"mesh_id": collider.wp_mesh.id}
    if isinstance(collider, GroundPlane):
        return {"plane_z": collider.z0}
    return {}
