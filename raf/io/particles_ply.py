"""Per-frame physics particles as a .ply point set: x y z vx vy vz (float32), asset_id (int32)
and radius (float32, half the particle spacing). Any point-cloud tool reads it (Blender,
CloudCompare, Houdini, trimesh, Rerun)."""

from __future__ import annotations

import os

import numpy as np

from raf.io.atomic import atomic_path

FIELDS = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("vx", "<f4"), ("vy", "<f4"), ("vz", "<f4"),
          ("asset_id", "<i4"), ("radius", "<f4")]


def write_particles_ply(path: str | os.PathLike, x, v, asset_id, radius) -> None:
    from plyfile import PlyData, PlyElement

    n = len(x)
    rec = np.empty(n, dtype=FIELDS)
    rec["x"], rec["y"], rec["z"] = np.asarray(x, np.float32).T
    rec["vx"], rec["vy"], rec["vz"] = np.asarray(v, np.float32).T
    rec["asset_id"] = asset_id
    rec["radius"] = radius
    with atomic_path(path) as tmp:
        PlyData([PlyElement.describe(rec, "vertex")], text=False, byte_order="<").write(str(tmp))


def read_particles_ply(path: str | os.PathLike):
    from plyfile import PlyData

    d = PlyData.read(str(path))["vertex"].data
    return (np.stack([d["x"], d["y"], d["z"]], 1), np.stack([d["vx"], d["vy"], d["vz"]], 1),
            np.asarray(d["asset_id"]), np.asarray(d["radius"]))
