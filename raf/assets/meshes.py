"""Mesh files: .obj, .ply, .stl, .off (trimesh), .glb/.gltf (trimesh), .usd/.usda/.usdc (usd-core).

Every mesh comes back as one ``trimesh.Trimesh`` in RAF's frame: metres, z up. glTF is y-up
by specification and USD says its up axis and metres-per-unit in the stage metadata; both are
converted (y-up -> z-up is a quarter turn about +x). OBJ, PLY, STL and OFF carry no convention
and are taken as they are. USD meshes are gathered from every ``UsdGeom.Mesh`` prim of the
stage at the default time, with their world transforms, polygons fan-triangulated.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from raf.errors import AssetError

Y_UP_TO_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # (x, y, z) -> (x, -z, y)
USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")


def _usd_mesh(path: Path) -> trimesh.Trimesh:
    try:
        from pxr import Usd, UsdGeom
    except ImportError as exc:  # usd-core is a dependency; this guards broken installs
        raise AssetError(f"{path}: reading USD needs usd-core (pip install usd-core)") from exc
    stage = Usd.Stage.Open(str(path))
    if stage is None:
        raise AssetError(f"{path}: USD cannot open this file")
    cache = UsdGeom.XformCache(Usd.TimeCode.Default())
    verts, faces, base = [], [], 0
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh):
            continue
        m = UsdGeom.Mesh(prim)
        pts = np.asarray(m.GetPointsAttr().Get() or [], np.float64).reshape(-1, 3)
        counts = np.asarray(m.GetFaceVertexCountsAttr().Get() or [], np.int64)
        idx = np.asarray(m.GetFaceVertexIndicesAttr().Get() or [], np.int64)
        if len(pts) == 0 or len(counts) == 0:
            continue
        xf = np.asarray(cache.GetLocalToWorldTransform(prim), np.float64)  # row-vector convention
        pts = np.c_[pts, np.ones(len(pts))] @ xf
        tris, start = [], 0
        for c in counts:  # fan triangulation of each polygon
            poly = idx[start:start + c]
            tris.extend((poly[0], poly[i], poly[i + 1]) for i in range(1, c - 1))
            start += c
        if m.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded:
            tris = [(a, c, b) for a, b, c in tris]
        verts.append(pts[:, :3])
        faces.append(np.asarray(tris, np.int64) + base)
        base += len(pts)
    if not verts:
        raise AssetError(f"{path}: the USD stage holds no UsdGeom.Mesh with points and faces")
    v = np.concatenate(verts) * UsdGeom.GetStageMetersPerUnit(stage)
    if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y:
        v = v @ Y_UP_TO_Z_UP.T
    return trimesh.Trimesh(v, np.concatenate(faces), process=True)


def read_mesh(path: str | os.PathLike) -> trimesh.Trimesh:
    """One triangle mesh in metres, z up, from any supported mesh file."""
    path = Path(path)
    if not path.is_file():
        raise AssetError(f"{path}: mesh file not found")
    suffix = path.suffix.lower()
    if suffix in USD_SUFFIXES:
        return _usd_mesh(path)
    try:
        loaded = trimesh.load(str(path), force="mesh")
    except Exception as exc:
        raise AssetError(f"{path}: cannot read mesh ({type(exc).__name__}: {exc})") from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise AssetError(f"{path}: holds no triangles")
    if suffix in (".glb", ".gltf"):  # glTF is y-up by specification
        loaded.apply_transform(np.block([[Y_UP_TO_Z_UP, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]))
    return loaded
