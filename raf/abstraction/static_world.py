"""Stage 1 for static sources: one watertight collision mesh M_static, queried on the device.

Sources (primitives, mesh files, 3DGS captures) are each made watertight (trimesh repairs
what it can; otherwise a StaticWorldError names the source), then merged by a boolean union
(manifold3d) so that overlapping sources still give one closed surface with a consistent
inside. Queries (raf/geometry.py) use ``wp.Mesh``: closest point and the sign from the
generalised winding number (inside < 0), on CPU and CUDA alike.
"""

from __future__ import annotations

import numpy as np
import trimesh
import warp as wp

from raf.abstraction.opacity_field import GridSpec, opacity_field, solid_cells
from raf.assets.gaussians import GaussianData, euler_xyz_deg_to_matrix, transform_gaussians
from raf.errors import AssetError, StaticWorldError
from raf.kinds import StaticKind

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile


def make_watertight(mesh: trimesh.Trimesh, where: str) -> trimesh.Trimesh:
    mesh = mesh.copy()
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    if not mesh.is_watertight:
        raise StaticWorldError(
            f"{where}: mesh is not watertight after repair ({len(mesh.faces)} faces, "
            f"{int((trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)).size)} open edges); "
            "a static collision mesh must be closed so inside/outside is defined")
    trimesh.repair.fix_normals(mesh)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def extract_mesh_from_gaussians(g: GaussianData, dx: float, threshold: float, device: str, where: str,
                                removed: GaussianData | None = None, margin_cells: int = 2) -> trimesh.Trimesh:
    """Iso-surface d(x) = threshold of the opacity field of a capture, closed and filled.
    ``removed``: the Gaussians split out of the capture; the region they occupied is closed
    first (segmentation.close_removed_region)."""
    lo, hi = g.means.min(0), g.means.max(0)
    closing = removed is not None and len(removed) > 0
    if closing:
        lo, hi = np.minimum(lo, removed.means.min(0)), np.maximum(hi, removed.means.max(0))
    grid = GridSpec.around(lo, hi, dx, pad_cells=3 + (margin_cells if closing else 0))
    d = opacity_field(g.means, g.covariances(), g.opacities, grid, device)
    occ = d > threshold
    if not occ.any():
        raise AssetError(f"{where}: opacity field never exceeds {threshold} at dx={dx}; no surface to extract")
    if closing:
        from raf.abstraction.segmentation import close_removed_region

        obj = solid_cells(opacity_field(removed.means, removed.covariances(), removed.opacities, grid, device) > threshold)
        closed = close_removed_region(occ, grid, obj, margin_cells)
        d = np.where(closed & ~occ, 2.0 * threshold + d, d).astype(np.float32)
        occ = closed
    # cells enclosed by the captured shell are solid: lift them above the iso-level so the
    # surface has no inner sheet (the grid padding keeps the outer boundary below it)
    filled = solid_cells(occ) & ~occ
    d = np.where(filled, 2.0 * threshold + d, d).astype(np.float32)
    lower = grid.origin + 0.5 * dx
    upper = lower + (np.asarray(grid.shape) - 1) * dx
    from warp.geometry import IsoSurfaceMarchingCubes

    verts, faces = IsoSurfaceMarchingCubes.extract(
        wp.array(d, dtype=float, device=device), float(threshold),
        lower=wp.vec3(*lower.astype(np.float32)), upper=wp.vec3(*upper.astype(np.float32)))
    mesh = trimesh.Trimesh(verts.numpy().astype(np.float64), faces.numpy().reshape(-1, 3), process=True)
    # keep the largest closed pieces only: floaters of a capture become tiny separate shells
    parts = mesh.split(only_watertight=False)
    if len(parts) > 1:
        vols = np.array([abs(p.volume) if p.is_watertight else 0.0 for p in parts])
        keep = [p for p, v in zip(parts, vols) if v >= 0.01 * vols.max()]
        mesh = trimesh.util.concatenate(keep)
    return make_watertight(mesh, where)


def _transform_matrix(tcfg) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = euler_xyz_deg_to_matrix(tcfg.rotation_deg) * float(tcfg.scale)
    m[:3, 3] = tcfg.position
    return m


def source_mesh(name: str, s, device: str, seed: int, split=None) -> trimesh.Trimesh:
    """``split``: the SplitCapture of this source when objects were taken out of it."""
    where = f"scene.static.{name}"
    if s.kind == StaticKind.BOX:
        mesh = trimesh.creation.box(extents=list(s.size))
    elif s.kind == StaticKind.CYLINDER:
        mesh = trimesh.creation.cylinder(radius=s.radius, height=s.height, sections=64)
    elif s.kind == StaticKind.MESH:
        from raf.assets.meshes import read_mesh
        from raf.config import resolve_path

        path = resolve_path(s.path)
        mesh, where = read_mesh(path), f"{where} ({path})"
    elif s.kind == StaticKind.GAUSSIANS:
        if split is not None:  # the capture's rest after its objects were taken out
            removed = split.removed if s.close_removed else None
            return extract_mesh_from_gaussians(split.rest, s.extraction_dx, s.opacity_threshold, device,
                                               f"{where} ({s.path}, objects removed)", removed, s.close_margin_cells)
        g = load_capture(s, seed)
        return extract_mesh_from_gaussians(g, s.extraction_dx, s.opacity_threshold, device, f"{where} ({s.path})")
    else:  # validate() rejects unknown kinds before this point
        raise StaticWorldError(f"{where}.kind: unknown static source kind '{s.kind}'")
    mesh = make_watertight(mesh, where)
    mesh.apply_transform(_transform_matrix(s.transform))
    return mesh


def load_capture(s, seed: int) -> GaussianData:
    """A static gaussians source's capture, placed by its transform."""
    from raf.assets.synthetic import load_gaussian_source

    g = load_gaussian_source(s.path, seed=seed)
    t = s.transform
    return transform_gaussians(g, euler_xyz_deg_to_matrix(t.rotation_deg), t.position, t.scale)


def compose_static_mesh(sources: dict, device: str, seed: int = 0, splits: dict | None = None) -> trimesh.Trimesh | None:
    """All static sources of a scene merged into one watertight mesh (None if there are none).
    ``splits``: SplitCapture per source name that had objects taken out."""
    splits = splits or {}
    meshes = [source_mesh(name, s, device, seed, splits.get(name)) for name, s in sources.items()]
    if not meshes:
        return None
    if len(meshes) == 1:
        return meshes[0]
    merged = trimesh.boolean.union(meshes, engine="manifold")
    return make_watertight(merged, "union of scene.static sources")


