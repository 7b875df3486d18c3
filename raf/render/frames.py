"""What raf-render draws of a run, frame by frame: its files read back and turned into one set of
Gaussians per frame (raf/render/splats.py for what has no Gaussians of its own)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from raf.errors import RafError
from raf.render.splats import PALETTE, STATIC_COLOUR, SurfaceSamples, facing, ghost_occluders, particle_splats

_FRAME = re.compile(r"^(.+)_(\d{5,})\.ply$")


class RenderError(RafError):
    pass


class RunFrames:
    """What one run shows, frame by frame (raf/render/splats.py for the splats):

    - the Gaussian frames of its 3DGS assets (``frames/<asset>_NNNNN.ply``);
    - its cloth and soft-body mesh frames, as surface splats;
    - the particles of its other assets (fluids, blocks), from ``frames/particles_NNNNN.ply``;
    - the static captures it renders (``static/<name>.ply``), and its static collision mesh
      (``static_mesh.ply``) as one-sided surface splats where ``static_mesh`` is ``on``, or
      ``auto`` and no static capture is rendered."""

    def __init__(self, run: Path, static_mesh: str = "auto"):
        from raf.assets.gaussians import read_gaussian_ply
        from raf.io.trajectory import MESH_FILE, Trajectory

        self.run = run
        try:
            meta = Trajectory.read_meta(run)
        except (RafError, OSError, KeyError, ValueError):  # no trajectory: every frame file is Gaussians
            meta = {}
        assets = meta.get("assets") or []
        self.fps = float(meta.get("fps") or 30.0)  # the run's output frame rate
        kinds = {a["name"]: a["kind"] for a in assets}
        self.colour = {a["name"]: PALETTE[i % len(PALETTE)] for i, a in enumerate(assets)}  # one per asset
        scene = (meta.get("config") or {}).get("scene") or {}
        self.domain = (np.asarray(scene["domain_lower"], np.float64), np.asarray(scene["domain_upper"], np.float64)) \
            if "domain_lower" in scene and "domain_upper" in scene else None
        self.gaussians: dict[int, list[Path]] = {}
        self.meshes: dict[int, dict[str, Path]] = {}
        self.particles: dict[int, Path] = {}
        for f in sorted((run / "frames").glob("*.ply")):
            m = _FRAME.match(f.name)
            if not m:
                continue
            name, n = m.group(1), int(m.group(2))
            if name == "particles":
                self.particles[n] = f
            elif kinds.get(name) in ("cloth", "mesh"):
                self.meshes.setdefault(n, {})[name] = f
            else:
                self.gaussians.setdefault(n, []).append(f)
        # assets drawn from their particles: those with neither Gaussian nor mesh frames
        self.particle_assets = {i: self.colour[a["name"]] for i, a in enumerate(assets)
                                if a["kind"] not in ("gaussians", "cloth", "mesh")}
        self.spacing = min([a["spacing_m"] for a in assets if a.get("spacing_m")] or [0.005])
        self.static = [read_gaussian_ply(p) for p in sorted((run / "static").glob("*.ply"))]
        self.static_mesh = None  # its splats, both sides: each frame draws those facing the camera
        if static_mesh == "on" or (static_mesh == "auto" and not self.static):
            if (run / MESH_FILE).is_file():
                import trimesh

                mesh = trimesh.load(run / MESH_FILE, process=False)
                v, fc = np.asarray(mesh.vertices), np.asarray(mesh.faces)
                if len(fc):
                    spacing = max(self.spacing, float(np.linalg.norm(np.ptp(v, axis=0))) / 400)
                    self.static_mesh = SurfaceSamples.on(v, fc, spacing).splats(v, fc, STATIC_COLOUR)
            elif static_mesh == "on":
                raise RenderError(f"--static-mesh on: {run / MESH_FILE} is missing")
        self._samples: dict[str, SurfaceSamples] = {}
        self.numbers = sorted(set(self.gaussians) | set(self.meshes)
                              | {n for n in self.particles if self.particle_assets})

    def span(self, numbers) -> np.ndarray:
        """Points the camera frames: what is drawn of frames ``numbers`` (the static world only
        inside the scene's domain, where the run names one)."""
        pts = [self.frame(n, static=False).means for n in numbers]
        fixed = [g.means for g in self.static]
        if self.static_mesh is not None:
            fixed.append(self.static_mesh.means)
        for x in fixed:
            if self.domain is not None:
                x = x[np.all((x >= self.domain[0]) & (x <= self.domain[1]), axis=1)]
            pts.append(x)
        return np.concatenate([np.asarray(p, np.float64).reshape(-1, 3) for p in pts])

    def frame(self, n: int, cam=None, static: bool = True, ghost: bool = True):
        """Frame ``n`` as one GaussianData. With ``cam``, the static mesh is drawn: its back faces
        culled and, with ``ghost``, its discs in front of what moves made faint;
        ``static=False`` leaves the static world out."""
        from raf.assets.gaussians import GaussianData, read_gaussian_ply

        parts = [read_gaussian_ply(f) for f in self.gaussians.get(n, [])]
        for name, f in sorted(self.meshes.get(n, {}).items()):
            import trimesh

            mesh = trimesh.load(f, process=False)
            if name not in self._samples:
                self._samples[name] = SurfaceSamples.on(mesh.vertices, mesh.faces, self.spacing)
            parts.append(self._samples[name].splats(mesh.vertices, mesh.faces, self.colour[name]))
        if n in self.particles and self.particle_assets:
            from raf.io.particles_ply import read_particles_ply

            x, _, aid, radius = read_particles_ply(self.particles[n])
            for i, colour in self.particle_assets.items():
                sel = aid == i
                if sel.any():
                    parts.append(particle_splats(x[sel], radius[sel], colour))
        if static:
            moving = [p for p in parts if len(p)]
            parts += self.static
            if self.static_mesh is not None and cam is not None:
                mesh = facing(self.static_mesh, cam.centre)
                if ghost and moving:
                    mesh = ghost_occluders(mesh, GaussianData.concatenate(moving), cam)
                parts.append(mesh)
        parts = [p for p in parts if len(p)]
        if not parts:
            return GaussianData.from_activated(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0),
                                               np.zeros((0, 3)))
        return GaussianData.concatenate(parts) if len(parts) > 1 else parts[0]
