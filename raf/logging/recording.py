"""The Rerun recording of a run (``recording.rrd``) and its default blueprint.

Entity layout:
  /world/static_mesh            Mesh3D (static)
  /world/static/<name>          GaussianSplats3D of a static capture with render: true (static)
  /world/assets/<name>/splats   GaussianSplats3D per output frame (what recoupling shows)
  /world/particles/<name>       Points3D per output frame (physics particles; toggle in the viewer)
  /world/fluids/<name>          Points3D per output frame (fluid particles are the fluid's visual form)
  /world/bodies/<name>          Mesh3D in the body frame (static) moved by a Transform3D per output frame
  /world/meshes/<name>          Mesh3D per output frame: a cloth (its vertices are its particles) or a
                                skinned mesh soft body
  /metrics/<name>               Scalars per kernel step
  /timing/<stage>               cumulative wall seconds per stage, per kernel step
Timelines: ``step`` (kernel step index) and ``sim_time`` (simulated seconds).
Quaternions are converted from RAF's wxyz to Rerun's xyzw here and nowhere else.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from raf.assets.gaussians import SH_C0, GaussianData

ASSET_COLORS = np.array([[230, 120, 60], [70, 150, 230], [120, 200, 90], [200, 90, 200], [240, 200, 60]], np.uint8)


def _blueprint(metric_names: list[str]):
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            # physics particles start hidden (they cover the splats); tick them on in the tree
            rrb.Spatial3DView(origin="/world", name="scene",
                              overrides={"/world/particles": rrb.EntityBehavior(visible=False)}),
            rrb.Vertical(*[rrb.TimeSeriesView(origin=f"/metrics/{m}", name=m) for m in metric_names],
                         rrb.TimeSeriesView(origin="/timing", name="wall seconds by stage")),
            column_shares=[3, 1],
        ),
        collapse_panels=True,
    )


def rerun_cli() -> str:
    """The ``rerun`` command that rerun-sdk installs (on PATH, or beside this Python)."""
    import shutil
    import sys

    return shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")


def merge_recordings(parts: list[Path], out: Path) -> None:
    """``rerun rrd merge`` of ``parts`` (one recording id) into ``out``, atomically."""
    import subprocess

    from raf.io.atomic import atomic_path

    exe = rerun_cli()
    with atomic_path(out) as tmp:
        tmp_rrd = tmp.with_name(tmp.name + ".rrd")  # rerun picks the format from the extension
        try:
            r = subprocess.run([exe, "rrd", "merge", "--continue-on-error", "-o", str(tmp_rrd), *map(str, parts)],
                               capture_output=True, text=True, timeout=600)
            if r.returncode or not tmp_rrd.is_file():
                raise RuntimeError(f"rerun rrd merge of {[str(p) for p in parts]} failed: {r.stderr.strip()[-2000:]}")
            tmp_rrd.replace(tmp)
        finally:
            tmp_rrd.unlink(missing_ok=True)


class Recorder:
    def __init__(self, path: Path, run_name: str, metric_names: list[str], resume_from: Path | None = None):
        self.path = Path(path)
        import rerun as rr
        import shutil

        # a resumed run's earlier frames: copied out of the checkpoint, which a later one replaces
        self.earlier = None
        if resume_from is not None:
            self.earlier = self.path.with_name(f".{self.path.name}.earlier")
            shutil.copyfile(resume_from, self.earlier)

        self.rr = rr
        self.tmp = self.path.with_name(f".{self.path.name}.partial")
        self.rec = rr.RecordingStream("raf", recording_id=run_name)
        self.rec.save(str(self.tmp), default_blueprint=_blueprint(metric_names))

    def static_mesh(self, mesh) -> None:
        if mesh is None:
            return
        self.rec.log("world/static_mesh", self.rr.Mesh3D(
            vertex_positions=np.asarray(mesh.vertices, np.float32), triangle_indices=np.asarray(mesh.faces, np.uint32),
            vertex_normals=np.asarray(mesh.vertex_normals, np.float32), albedo_factor=[170, 170, 180, 255]), static=True)

    def body_mesh(self, name: str, mesh) -> None:
        """A body's mesh in its own frame, once; :meth:`body_pose` moves it."""
        self.rec.log(f"world/bodies/{name}", self.rr.Mesh3D(
            vertex_positions=np.asarray(mesh.vertices, np.float32), triangle_indices=np.asarray(mesh.faces, np.uint32),
            vertex_normals=np.asarray(mesh.vertex_normals, np.float32), albedo_factor=[200, 160, 90, 255]), static=True)

    def deforming_mesh(self, name: str, vertices: np.ndarray, faces: np.ndarray) -> None:
        """A cloth's or a skinned soft body's mesh, per output frame."""
        import trimesh

        mesh = trimesh.Trimesh(vertices, faces, process=False)
        self.rec.log(f"world/meshes/{name}", self.rr.Mesh3D(
            vertex_positions=np.asarray(vertices, np.float32), triangle_indices=np.asarray(faces, np.uint32),
            vertex_normals=np.asarray(mesh.vertex_normals, np.float32), albedo_factor=[90, 120, 200, 255]))

    def body_pose(self, name: str, rot: np.ndarray, pos: np.ndarray) -> None:
        self.rec.log(f"world/bodies/{name}", self.rr.Transform3D(translation=np.asarray(pos, np.float32),
                                                                  mat3x3=np.asarray(rot, np.float32)))

    def set_step(self, step: int, t: float) -> None:
        self.rec.set_time("step", sequence=step)
        self.rec.set_time("sim_time", duration=t)

    def _splats(self, g: GaussianData):
        # the SH padded straight into the float16 Rerun stores them as (its own conversion would
        # cost another copy)
        scales, q, alpha = g.activated_f32()
        rgba = np.concatenate([np.clip(0.5 + SH_C0 * g.sh_dc, 0.0, 1.0), alpha[:, None]], 1)
        sh = {}
        if g.sh_degree > 0:  # Rerun takes the 15 coefficients of degrees 1-3; pad lower degrees
            coeffs = np.zeros((len(g), 15, 3), np.float16)
            coeffs[:, : g.sh_rest.shape[1]] = g.sh_rest
            sh = {"sh_coefficients": coeffs, "spherical_harmonics_degree": g.sh_degree}
        return self.rr.GaussianSplats3D(centers=g.means, scales=scales, quaternions=q[:, [1, 2, 3, 0]],
                                        colors=(rgba * 255).astype(np.uint8), **sh)

    def splats(self, asset: str, g: GaussianData) -> None:
        self.rec.log(f"world/assets/{asset}/splats", self._splats(g))

    def static_splats(self, name: str, g: GaussianData) -> None:
        """A static capture's Gaussians (what is left after its objects were split out)."""
        self.rec.log(f"world/static/{name}", self._splats(g), static=True)

    def particles(self, asset: str, x: np.ndarray, radius: float, asset_index: int) -> None:
        self.rec.log(f"world/particles/{asset}", self.rr.Points3D(
            x, radii=np.float32(radius), colors=ASSET_COLORS[asset_index % len(ASSET_COLORS)]))

    def fluid(self, asset: str, x: np.ndarray, radius: float) -> None:
        self.rec.log(f"world/fluids/{asset}", self.rr.Points3D(x, radii=np.float32(radius), colors=[90, 150, 235]))

    def scalars(self, values: dict) -> None:
        for k, v in values.items():
            self.rec.log(f"metrics/{k}", self.rr.Scalars(float(v)))

    def timing(self, stages: dict) -> None:
        """Cumulative wall seconds per stage (abstraction, each solver, recoupling, export, logging)."""
        for k, v in stages.items():
            self.rec.log(f"timing/{k}", self.rr.Scalars(float(v)))

    def properties(self, name: str, values: dict) -> None:
        """Recording properties (the run's provenance), shown in the viewer's recording panel; a
        nested dict becomes dotted keys (``raf.commit``), as properties are one level deep."""
        flat, todo = {}, [("", values)]
        while todo:
            prefix, d = todo.pop()
            for k, v in d.items():
                if isinstance(v, dict):
                    todo.append((f"{prefix}{k}.", v))
                else:
                    flat[f"{prefix}{k}"] = str(v)
        self.rec.send_property(name, self.rr.AnyValues(**flat))

    def snapshot(self, folder: Path) -> None:
        """A copy of the recording so far in ``folder`` (a checkpoint's): what a resumed run starts from."""
        import shutil

        self.rec.flush()
        if self.earlier is not None:
            merge_recordings([self.earlier, self.tmp], Path(folder) / self.path.name)
        else:
            shutil.copyfile(self.tmp, Path(folder) / self.path.name)

    def close(self) -> None:
        """Flush and move the recording into place (a failed run keeps its partial file aside). A
        resumed run's recording is the checkpoint's copy followed by what this one logged, merged
        into one file."""
        self.rec.flush()
        self.rec.disconnect()
        if self.earlier is not None:
            merge_recordings([self.earlier, self.tmp], self.path)
            self.tmp.unlink(missing_ok=True)
            self.earlier.unlink(missing_ok=True)
        else:
            self.tmp.replace(self.path)

    def salvage(self) -> None:
        """The run's process died: close the stream so the partial file is a readable recording."""
        self.rec.flush()
        self.rec.disconnect()

    def discard(self) -> None:
        """Drop the recording of a run that never started (its build failed): no file is left."""
        self.rec.disconnect()
        self.tmp.unlink(missing_ok=True)
        if self.earlier is not None:
            self.earlier.unlink(missing_ok=True)
