"""A run's outputs fed frame by frame: the frame files, the USD stage and the Rerun recording.

Each sink has a writer thread (raf/io/background.py) that hands its work, in frame order, to the
sink (a child process with ``output.background_writes``), so the three are written side by side
while the next step runs. ``SinkFanout`` writes the static layers once, submits every frame to the
sinks that are open, syncs them for a checkpoint, closes them at the end and adds up what each
stage cost (the writers' own time, the sink processes' and the stepping thread's wait).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from raf.assets.gaussians import matrix_to_quat_wxyz, write_gaussian_ply
from raf.io.background import BackgroundWriter
from raf.io.frame_files import save_mesh
from raf.io.sink_process import SinkProcess, mesh_arrays
from raf.io.trajectory import BODIES_DIR, MESH_FILE
from raf.kinds import AssetKind
from raf.run.frame import Frame

STATIC_DIR = "static"


class SinkFanout:
    def __init__(self, world, cfg, run_dir: Path, sinks: dict, sink_seconds: dict, prov: dict):
        self.world, self.cfg, self.run_dir = world, cfg, Path(run_dir)
        self.sinks, self.sink_seconds, self.prov = sinks, sink_seconds, prov
        self.files, self.rec, self.usd = sinks["export"], sinks["logging"], sinks["usd"]
        self.writer = BackgroundWriter(enabled=cfg.output.background_writes)
        self.close_wait = 0.0  # this thread's wait for the sink processes to finish
        ps = world.particles
        self.bodies = world.bodies.bodies if world.bodies is not None else []
        self.digits = max(5, len(str(world.n_steps)))
        self.particle_radius = np.array([0.5 * a.spacing for a in ps.assets], np.float32)[ps.asset_id]
        self.body_meshes = []

    def write_static(self) -> None:
        """M_static, the body meshes, the static captures' Gaussians and the provenance. The static
        layers go through the writers like every frame: a sink process may still be importing, and
        this thread does not wait for it."""
        w, rec, usd = self.world, self.rec, self.usd
        if w.static_mesh is not None:
            save_mesh(w.static_mesh, self.run_dir / MESH_FILE)
        for b in self.bodies:
            save_mesh(b.mesh, self.run_dir / BODIES_DIR / f"{b.name}.ply")
        static_splats = w.static_renderings()  # static captures shown as Gaussians
        if rec is not None or usd is not None:  # the meshes as the sinks read them, made once for both
            static_mesh, self.body_meshes = mesh_arrays(w.static_mesh), [mesh_arrays(b.mesh) for b in self.bodies]
        if rec is not None:

            def log_static():
                rec.static_mesh(static_mesh)
                for name, g in static_splats.items():
                    rec.static_splats(name, g)
                for b, m in zip(self.bodies, self.body_meshes):
                    rec.body_mesh(b.name, m)

            self.writer.submit("logging", log_static)
        if usd is not None:
            self.writer.submit("usd", lambda: usd.static_mesh(static_mesh))
        with w.timer("export"):
            for name, g in static_splats.items():
                write_gaussian_ply(self.run_dir / STATIC_DIR / f"{name}.ply", g)
        if rec is not None:
            self.writer.submit("logging", lambda: rec.properties("provenance", self.prov))

    def stage_totals(self) -> dict:
        """Seconds per stage, the writers' export, usd and logging included (their threads' time,
        and the sink processes' own time as they last reported it); ``output_wait`` is the time
        the stepping thread waited for the outputs. With background writes the outputs overlap
        with stepping (the stages can sum to more than the wall time); what they cost the run is
        ``output_wait``."""
        tot = dict(self.world.timer.totals)
        for k, val in self.writer.busy.items():
            tot[k] = tot.get(k, 0.0) + val
        for k, val in self.sink_seconds.items():
            tot[k] = tot.get(k, 0.0) + val
        for k, sink in (("export", self.files), ("logging", self.rec), ("usd", self.usd)):
            if isinstance(sink, SinkProcess):
                tot[k] = tot.get(k, 0.0) + sink.busy
        tot["output_wait"] = self.writer.waited + self.close_wait
        return tot

    def submit(self, f: Frame, scalars: dict) -> None:
        """Frame ``f``'s files, USD samples and recording, one writer per sink."""
        stages = self.stage_totals()
        if self.files is not None:
            self.writer.submit("export", lambda: self._export(f))
        if self.usd is not None:
            self.writer.submit("usd", lambda: self._usd(f))
        if self.rec is not None:
            self.writer.submit("logging", lambda: self._log(f, scalars, stages))

    def _export(self, f: Frame) -> None:
        act, ps = f.shown, self.world.particles
        shown = ((f.x[act], f.v[act], ps.asset_id[act], self.particle_radius[act])
                 if self.cfg.output.export_particles else None)
        self.files.frame(f"{f.step:0{self.digits}d}", f.displays, shown, f.meshes)

    def _usd(self, f: Frame) -> None:
        usd, step = self.usd, f.step
        for name, g in f.displays.items():
            usd.gaussians(name, step, g)
        for name, (verts, faces) in f.meshes.items():
            usd.mesh(name, step, verts, faces)
        for a in self.world.particles.assets:
            if a.kind in (AssetKind.CLOTH, AssetKind.MESH):
                continue
            elif a.kind == AssetKind.FLUID:
                usd.fluid(a.name, step, f.x[a.slice][f.shown[a.slice]], a.spacing)
            else:
                usd.particles(a.name, step, f.x[a.real], a.spacing)
        if f.poses is not None:
            for bi, b in enumerate(self.bodies):
                usd.body(b.name, step, f.poses[1][bi], matrix_to_quat_wxyz(f.poses[0][bi]),
                         mesh=self.body_meshes[bi] if step == 0 else None)  # the mesh is read once

    def _log(self, f: Frame, scalars: dict, stages: dict) -> None:
        rec, x = self.rec, f.x
        rec.set_step(f.step, f.time)
        for bi, b in enumerate(self.bodies):
            rec.body_pose(b.name, f.poses[0][bi], f.poses[1][bi])
        for name, g in f.displays.items():
            rec.splats(name, g)
        for ai, a in enumerate(self.world.particles.assets):
            if a.kind == AssetKind.FLUID:  # a fluid's particles are its visual form
                rec.fluid(a.name, x[a.slice][f.shown[a.slice]], 0.5 * a.spacing)
            elif self.cfg.output.log_particles:
                rec.particles(a.name, x[a.real], 0.5 * a.spacing, ai)
        for name, (verts, faces) in f.meshes.items():
            rec.deforming_mesh(name, verts, faces)
        rec.scalars(scalars)
        rec.timing(stages)

    def sync(self) -> None:
        """Every frame so far handed to the sinks and written by them (before a checkpoint)."""
        self.writer.close()  # the writer threads have handed every frame to the sinks
        for sink in (self.files, self.rec, self.usd):
            if isinstance(sink, SinkProcess):
                sink.sync()

    def snapshot(self, folder: Path) -> None:
        """The recording's and USD stage's copies up to now, into a checkpoint folder."""
        for sink in (self.rec, self.usd):
            if sink is not None:
                sink.snapshot(folder)
        for sink in (self.rec, self.usd):
            if isinstance(sink, SinkProcess):
                sink.sync()

    def close(self) -> None:
        """Finish every sink: the recording and the USD stage write what they buffered (scene.usdc
        is written whole here), which is part of a run; a sink process does that on its own time
        and is waited for here."""
        for sink in self.sinks.values():
            if isinstance(sink, SinkProcess):
                sink.finish()  # every sink process writes its end at once; each is waited for below
        for stage in ("export", "logging", "usd"):
            sink = self.sinks.pop(stage)
            if sink is None:
                continue
            t0 = time.perf_counter()
            sink.close()
            if isinstance(sink, SinkProcess):
                self.close_wait += time.perf_counter() - t0
            else:
                self.sink_seconds[stage] = self.sink_seconds.get(stage, 0.0) + time.perf_counter() - t0
