"""The per-frame files of a run, as one output sink (in its own process with background writes,
like the Rerun recording and the USD stage: raf/io/sink_process.py).

  frames/<asset>_<NNNNN>.ply     3DGS frame (INRIA layout) of each 3DGS asset
  frames/<asset>_<NNNNN>.splat   the same Gaussians in the antimatter15 layout
  frames/particles_<NNNNN>.ply   the physics particles shown this frame (position, velocity, asset, radius)
  frames/<mesh>_<NNNNN>.ply      a deforming mesh (a cloth, a skinned soft body)
Every file is written atomically (raf.io.atomic).
"""

from __future__ import annotations

from pathlib import Path

from raf.assets.gaussians import write_gaussian_ply
from raf.assets.splat_formats import write_splat
from raf.io.atomic import atomic_path
from raf.io.particles_ply import write_particles_ply


def save_mesh(mesh, path: Path) -> None:
    """A trimesh as .ply, atomically."""
    with atomic_path(path) as tmp:
        mesh.export(str(tmp), file_type="ply")


class FrameFiles:
    def __init__(self, frames_dir: Path, ply: bool, splat: bool, particles: bool):
        self.dir = Path(frames_dir)
        self.ply, self.splat, self.particles = ply, splat, particles

    def frame(self, tag: str, displays: dict, particles: tuple | None, meshes: dict) -> None:
        """Frame ``tag`` (its zero-padded step): ``displays`` maps a 3DGS asset to its
        GaussianData, ``particles`` is (x, v, asset_id, radius) of the particles shown, ``meshes``
        maps a deforming mesh to (vertices, faces)."""
        for name, g in displays.items():
            if self.ply:
                write_gaussian_ply(self.dir / f"{name}_{tag}.ply", g)
            if self.splat:
                write_splat(self.dir / f"{name}_{tag}.splat", g)
        if self.particles and particles is not None and len(particles[0]):
            write_particles_ply(self.dir / f"particles_{tag}.ply", *particles)
        if self.ply and meshes:
            import trimesh  # only runs with a cloth or a soft body import it

            for name, (verts, faces) in meshes.items():
                save_mesh(trimesh.Trimesh(verts, faces, process=False), self.dir / f"{name}_{tag}.ply")

    def snapshot(self, folder: Path) -> None:
        """A checkpoint needs nothing of this sink: its frames are on disk once ``frame`` returns."""

    def close(self) -> None:
        """Every file is complete when its ``frame`` returns: nothing is left to write."""

    def discard(self) -> None:
        """Nothing is written before the first frame: nothing to remove."""
