"""One run: compose -> build -> step -> recouple -> log/export -> score, into one run directory.

Files of a run directory (all written atomically; a failed run keeps what finished and adds
``failure.json``, never a half file or a NaN frame):
  recording.rrd          Rerun recording with a default blueprint
  frames/<asset>_<NNNNN>.ply   3DGS frames (INRIA layout) per 3DGS asset per output frame
  static/<capture>.ply   the Gaussians of each static capture with render: true (after splitting)
  trajectory.npz, static_mesh.ply   what raf-score reads
  metrics.json           the scorer's output plus timings and provenance
  provenance.json        what made the run (raf/provenance.py), written when it starts
  interrupted.json       only if a signal stopped it: the signal, the last frame, simulated and wall time
  checkpoint/            with output.checkpoint_every: the state to resume from (raf/io/checkpoint.py)
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import warp as wp
from omegaconf import OmegaConf
from scipy.spatial import cKDTree

from raf import provenance
from raf.assets.gaussians import covariance_from_scale_rotation, write_gaussian_ply
from raf.config import check_device, validate
from raf.errors import OutputError, RunInterrupted, SimulationBlowUp
from raf.interrupts import StopRequest
from raf.io import checkpoint
from raf.io.atomic import write_json
from raf.io.background import BackgroundWriter
from raf.io.frame_files import save_mesh
from raf.io.sink_process import SinkError, SinkProcess, mesh_arrays
from raf.io.sinks import drop_sinks, open_sinks
from raf.io.trajectory import BODIES_DIR, MESH_FILE, Trajectory
from raf.engine.build import build_world
from raf.engine.world import World
from raf.metrics.score import score
from raf.recoupling.gaussians import particle_splats

STATIC_DIR = "static"


def run_scene(cfg, run_dir: Path, log=print, sinks: dict | None = None, sink_seconds: dict | None = None,
              stop: StopRequest | None = None, resume: bool = False, prov: dict | None = None) -> dict:
    """Run ``cfg`` into ``run_dir``; returns the metrics. ``sinks`` (with ``sink_seconds``, the
    time spent opening them) are what :func:`raf.io.sinks.open_sinks` returned for this run when
    the caller opened them already, after :func:`raf.config.check_config` (raf.app does, before
    importing this module); from here the run owns them. Without, they are opened here once the
    config is checked. ``stop`` (a :class:`StopRequest`) ends the run at the next frame boundary
    once a signal arrived (RunInterrupted, after every output of the frames so far is written);
    ``resume`` continues from ``run_dir/checkpoint``; ``prov`` is the run's provenance, collected
    when it was launched (:func:`raf.provenance.collect`)."""
    run_dir = Path(run_dir)
    sink_seconds = {} if sink_seconds is None else sink_seconds  # this thread's time opening and closing the sinks
    stop = StopRequest() if stop is None else stop
    prov = provenance.collect(cfg) if prov is None else prov
    try:
        if sinks is None:
            validate(cfg)
        else:
            check_device(cfg)  # the rest was checked before the sinks were opened
        # timing.wall_s counts from here: the checks (Warp's CUDA start-up among them) are not the run's
        t_start = time.perf_counter()
        if sinks is None:  # _run takes out each sink it closes
            sinks = open_sinks(cfg, run_dir, sink_seconds, resume_from=run_dir / checkpoint.DIR if resume else None)
        wp.config.quiet = True
        wp.init()
        prov["gpu"] = provenance.device_info(cfg.device)
        world = build_world(cfg, log=log)
        baseline = checkpoint.Baseline(world) if (cfg.output.checkpoint_every or resume) else None
        restored = None
        if resume:
            arrays, scalars, created, restored = checkpoint.load(run_dir)
            checkpoint.restore(world, arrays, scalars, created)
            world.eager_until = world.step_index  # the first resumed step loads every kernel
            log(f"resumed from the checkpoint after frame {world.step_index} (t = {world.time:.4f} s)")
        write_json(run_dir / "provenance.json", prov)
    except BaseException:  # bad input found while building: the run leaves nothing behind
        if sinks is not None:
            drop_sinks(sinks, discard=True)
        raise
    try:
        return _run(cfg, run_dir, log, t_start, world, sinks, sink_seconds, stop, prov, baseline, restored)
    except SinkError as exc:
        raise output_error(exc, run_dir) from exc
    except OSError as exc:  # this process's own writes: the trajectory, metrics, meshes
        raise output_error(exc, run_dir) from exc
    finally:
        drop_sinks(sinks, discard=False)


def output_error(exc: BaseException, run_dir: Path) -> OutputError:
    """An OutputError for a failed write (here or in a sink process), naming the path and the free space."""
    import re
    import shutil

    lines = [x for x in str(exc).strip().splitlines() if x.strip()]
    cause = lines[-1].strip() if lines else type(exc).__name__
    if not isinstance(exc, SinkError):
        cause = f"{type(exc).__name__}: {exc}"
    try:
        space = f"; {shutil.disk_usage(run_dir).free / 2**20:.1f} MiB free on the file system of {run_dir}"
    except OSError:
        space = ""
    sink = re.search(r"output sink (\w+)", str(exc)) if isinstance(exc, SinkError) else None
    what = f"the output process for {sink.group(1)} failed" if sink else "writing an output failed"
    return OutputError(f"{what}: {cause}{space}")


def _run(cfg, run_dir: Path, log, t_start: float, world: World, sinks: dict, sink_seconds: dict,
         stop: StopRequest, prov: dict, baseline, restored: dict | None) -> dict:
    files, rec, usd = sinks["export"], sinks["logging"], sinks["usd"]
    close_wait = 0.0  # this thread's wait for the sink processes to finish (read by stage_totals)
    timer = world.timer
    ps = world.particles
    rng = np.random.default_rng(cfg.seed)
    out = cfg.output

    # covariance-scoring subset and the no_recoupling display colours, per 3DGS asset
    eval_sel, splat_rgb, eval_splat = {}, {}, {}
    for ai, a in enumerate(ps.assets):
        if a.cache is None:
            continue
        n = len(a.cache.gaussians)
        eval_sel[a.name] = np.sort(rng.choice(n, size=min(n, out.eval_gaussians), replace=False))
        _, gi = cKDTree(a.cache.gaussians.means).query(ps.x[a.real], k=1)
        splat_rgb[a.name] = a.cache.gaussians.colors[gi]
        # no_recoupling: the particle splat that stands where each evaluated Gaussian was
        eval_splat[a.name] = cKDTree(ps.x[a.real]).query(a.cache.gaussians.means[eval_sel[a.name]], k=1)[1]
    eval_asset = np.concatenate([np.full(len(eval_sel[a.name]), ai, np.int32) for ai, a in enumerate(ps.assets) if a.name in eval_sel] or [np.zeros(0, np.int32)])
    eval_centre = np.concatenate([ps.assets[ai].cache.gaussians.means[eval_sel[ps.assets[ai].name]] for ai in np.unique(eval_asset)] or [np.zeros((0, 3))])
    eval_cov = np.concatenate([ps.assets[ai].cache.cov_rest[eval_sel[ps.assets[ai].name]] for ai in np.unique(eval_asset)] or [np.zeros((0, 3, 3))])
    # the evaluated Gaussians a viewer draws (opacity above the asset's threshold): their centres' penetration counts
    eval_visible = np.concatenate([ps.assets[ai].cache.gaussians.opacities[eval_sel[ps.assets[ai].name]]
                                   > cfg.scene.dynamic[ps.assets[ai].name].opacity_threshold
                                   for ai in np.unique(eval_asset)] or [np.zeros(0, bool)])

    sources = list(world.ledger().keys())
    meta = {
        "scene": cfg.scene.name, "ablation": cfg.ablation.name, "accuracy": cfg.accuracy.name, "device": world.device,
        "solvers": world.solver_names, "couplings": world.couplings, "effects": world.effects,
        "gravity": list(map(float, cfg.scene.gravity)), "dx": world.dx, "fps": float(cfg.scene.fps),
        "impulse_sources": sources, "coupling_net": 0.0,
        "bodies": [b.name for b in (world.bodies.bodies if world.bodies is not None else [])],
        "assets": [{"name": a.name, "kind": a.kind, "solver": a.solver, "particles": a.count, "spacing_m": a.spacing,
                    "model": a.material.model} for a in ps.assets],
        "gaussians": {a.name: len(a.cache.gaussians) for a in ps.assets if a.cache is not None},
        "config": OmegaConf.to_container(cfg, resolve=True),
        "provenance": prov,
    }
    traj = Trajectory(meta, ps.x.astype(np.float32), ps.mass, ps.asset_id, np.array([a.spacing for a in ps.assets]),
                      eval_asset=eval_asset, eval_rest_centre=eval_centre, eval_rest_cov=eval_cov,
                      eval_visible=eval_visible)
    if restored is not None:  # the frames before the checkpoint, as the interrupted run recorded them
        traj.resume_from(Trajectory.load(run_dir / checkpoint.DIR))

    if world.static_mesh is not None:
        save_mesh(world.static_mesh, run_dir / MESH_FILE)
    bodies = world.bodies.bodies if world.bodies is not None else []
    for b in bodies:
        save_mesh(b.mesh, run_dir / BODIES_DIR / f"{b.name}.ply")
    static_splats = world.static_renderings()  # static captures shown as Gaussians
    writer = BackgroundWriter(enabled=out.background_writes)
    # the static layers go through the writer like every frame: a sink process may still be
    # importing, and this thread does not wait for it
    if rec is not None or usd is not None:  # the meshes as the sinks read them, made once for both
        static_mesh, body_meshes = mesh_arrays(world.static_mesh), [mesh_arrays(b.mesh) for b in bodies]
    if rec is not None:

        def log_static():
            rec.static_mesh(static_mesh)
            for name, g in static_splats.items():
                rec.static_splats(name, g)
            for b, m in zip(bodies, body_meshes):
                rec.body_mesh(b.name, m)

        writer.submit("logging", log_static)
    if usd is not None:
        writer.submit("usd", lambda: usd.static_mesh(static_mesh))
    with timer("export"):
        for name, g in static_splats.items():
            write_gaussian_ply(run_dir / STATIC_DIR / f"{name}.ply", g)
    digits = max(5, len(str(world.n_steps)))
    particle_radius = np.array([0.5 * a.spacing for a in ps.assets], np.float32)[ps.asset_id]
    p0 = None  # momentum and external impulses at step 0, for the per-step momentum error
    traj_j0 = [sum(world.ledger().values())]
    pe0 = [None]  # the potential energy at frame 0: the recording's mechanical energy is measured from it
    if restored is not None:
        p0, traj_j0, pe0 = np.array(restored["p0"]), [np.array(restored["j0"])], [restored.get("pe0")]
    if rec is not None:
        writer.submit("logging", lambda: rec.properties("provenance", prov))

    def stage_totals() -> dict:
        """Seconds per stage, the writers' export, usd and logging included (their threads' time,
        and the sink processes' own time as they last reported it); ``output_wait`` is the time
        the stepping thread waited for the outputs. With background writes the outputs overlap
        with stepping (the stages can sum to more than the wall time); what they cost the run is
        ``output_wait``."""
        tot = dict(timer.totals)
        for k, val in writer.busy.items():
            tot[k] = tot.get(k, 0.0) + val
        for k, val in sink_seconds.items():
            tot[k] = tot.get(k, 0.0) + val
        for k, sink in (("export", files), ("logging", rec), ("usd", usd)):
            if isinstance(sink, SinkProcess):
                tot[k] = tot.get(k, 0.0) + sink.busy
        tot["output_wait"] = writer.waited + close_wait
        return tot

    def emit(step: int):
        """Frame ``step``: particle state, recoupling and what the metrics need on this thread,
        then its files and log on the writer."""
        nonlocal p0
        x, v = world.particle_state()
        act = world.shown()  # not shown or exported: what a nozzle has not emitted yet, and ghost particles
        shown_cov, shown_x = [], []  # of the evaluated Gaussians, as displayed
        displays = {}  # per 3DGS asset: its recoupled Gaussians, or the particle splats
        with timer("recoupling"):
            for a in ps.assets:
                rc = world.recouplers.get(a.name)
                if rc is None:
                    continue
                sel = eval_sel[a.name]
                if cfg.ablation.recoupling:
                    owner = world.solvers[a.solver]  # the solver the asset's particles are bound in
                    d = rc.deform(owner.x, owner.visual_F(), owner.slot)
                    g = displays[a.name] = rc.gaussians(d)
                    # what a viewer gets is the exported float32 scales and rotation: the covariance
                    # they make, in float64 (a float32 Sigma' of a needle is not SPD to round-off)
                    shown_cov.append(covariance_from_scale_rotation(np.exp(g.log_scales[sel].astype(np.float64)),
                                                                    g.quats_wxyz[sel]))
                    shown_x.append(g.means[sel])
                else:
                    r = out.particle_splat_scale * a.spacing
                    displays[a.name] = particle_splats(x[a.real], r, splat_rgb[a.name])
                    # what is displayed where each evaluated Gaussian should be is the splat
                    # nearest to it; all splats share the isotropic covariance r^2 I
                    shown_cov.append(np.tile(np.eye(3) * r * r, (len(sel), 1, 1)))
                    shown_x.append(x[a.real][eval_splat[a.name]])
        meshes = {}  # deforming meshes: a cloth's vertices are its particles; a soft body's are skinned
        with timer("recoupling"):
            for a in ps.assets:
                if a.kind == "cloth":
                    meshes[a.name] = (x[a.slice], world.cloth_faces[a.name])
                elif a.name in world.skins:
                    sk = world.skins[a.name]
                    meshes[a.name] = (sk.skin(x[a.slice]).astype(np.float32), sk.faces)
        poses = world.bodies.poses() if world.bodies is not None else None
        imp = world.ledger()
        traj.record(world.time, x, v, imp, np.concatenate(shown_cov) if shown_cov else None, poses,
                    np.concatenate(shown_x) if shown_x else None)
        m = ps.mass.astype(np.float64)
        pm = (m[:, None] * v).sum(0)
        p0 = pm if p0 is None else p0
        jsum = sum(imp.values())
        mg = m.sum() * np.linalg.norm(world.gravity) * max(world.time, 1e-12)
        pen = 0.0
        if world.static_world is not None and len(x):
            sdf, _, _ = world.static_world.query(x, max_dist=10.0)
            pen = float(max(0.0, -sdf.min()))
        ke = 0.5 * float((m * (v.astype(np.float64) ** 2).sum(1)).sum())
        pe = -float((m * (x.astype(np.float64) @ world.gravity)).sum())
        pe0[0] = pe if pe0[0] is None else pe0[0]
        scalars = {"kinetic_energy_J": ke, "mechanical_energy_J": ke + pe - pe0[0],
                   "momentum_error": float(np.linalg.norm(pm - p0 - (jsum - traj_j0[0]))) / mg if step and mg > 0 else 0.0,
                   "max_penetration_m": pen, "substeps": getattr(world, "last_substeps", 0)}
        stages = stage_totals()
        t_frame = world.time

        def export():  # this frame's files
            shown = (x[act], v[act], ps.asset_id[act], particle_radius[act]) if out.export_particles else None
            files.frame(f"{step:0{digits}d}", displays, shown, meshes)

        def usd_samples():  # this frame's time samples on the USD stage
            for name, g in displays.items():
                usd.gaussians(name, step, g)
            for name, (verts, faces) in meshes.items():
                usd.mesh(name, step, verts, faces)
            for a in ps.assets:
                if a.kind in ("cloth", "mesh"):
                    continue
                elif a.kind == "fluid":
                    usd.fluid(a.name, step, x[a.slice][act[a.slice]], a.spacing)
                else:
                    usd.particles(a.name, step, x[a.real], a.spacing)
            if poses is not None:
                from raf.assets.gaussians import matrix_to_quat_wxyz

                for bi, b in enumerate(bodies):
                    usd.body(b.name, step, poses[1][bi], matrix_to_quat_wxyz(poses[0][bi]),
                             mesh=body_meshes[bi] if step == 0 else None)  # the mesh is read once

        def log():
            rec.set_step(step, t_frame)
            for bi, b in enumerate(bodies):
                rec.body_pose(b.name, poses[0][bi], poses[1][bi])
            for name, g in displays.items():
                rec.splats(name, g)
            for ai, a in enumerate(ps.assets):
                if a.kind == "fluid":  # a fluid's particles are its visual form
                    rec.fluid(a.name, x[a.slice][act[a.slice]], 0.5 * a.spacing)
                elif out.log_particles:
                    rec.particles(a.name, x[a.real], 0.5 * a.spacing, ai)
            for name, (verts, faces) in meshes.items():
                rec.deforming_mesh(name, verts, faces)
            rec.scalars(scalars)
            rec.timing(stages)

        # one worker per sink: the files, the USD stage and the Rerun stream are written side by side
        if files is not None:
            writer.submit("export", export)
        if usd is not None:
            writer.submit("usd", usd_samples)
        if rec is not None:
            writer.submit("logging", log)

    def save_checkpoint():
        """The state after this frame, once every output of it is on disk (so a resumed run's
        frames before it are all there)."""
        writer.close()  # the writer threads have handed every frame to the sinks
        for sink in (files, rec, usd):
            if isinstance(sink, SinkProcess):
                sink.sync()

        def extras(folder):
            traj.save(folder)
            for sink in (rec, usd):
                if sink is not None:
                    sink.snapshot(folder)
            for sink in (rec, usd):
                if isinstance(sink, SinkProcess):
                    sink.sync()

        with timer("checkpoint"):
            checkpoint.save(run_dir, world, baseline, {"step": world.step_index, "p0": p0.tolist(),
                                                        "j0": np.asarray(traj_j0[0]).tolist(), "pe0": pe0[0]}, extras)

    failure = None
    first = world.step_index  # 0, or the frame a resumed run's checkpoint was written after
    every_ckpt = int(out.checkpoint_every)
    try:
        if restored is None:
            emit(0)
        log(f"[kernel] {world.n_steps} steps of {world.frame_dt:.4g} s ..." if not first
            else f"[kernel] steps {first + 1}-{world.n_steps} of {world.frame_dt:.4g} s ...")
        every = max(1, world.n_steps // 10)
        t_loop = time.perf_counter()
        for s in range(first + 1, world.n_steps + 1):
            if stop:  # a signal arrived: the frames so far are complete, stop here
                break
            world.step()
            emit(s)
            if every_ckpt and s % every_ckpt == 0 and s < world.n_steps:
                save_checkpoint()
            if s % every == 0 or s == world.n_steps:  # progress: a tenth of the run at a time
                el = time.perf_counter() - t_loop
                log(f"[kernel] step {s}/{world.n_steps}, t = {world.time:.3f} s, {el:.1f} s elapsed, "
                    f"ETA {el / (s - first) * (world.n_steps - s):.1f} s")
    except SimulationBlowUp as exc:
        failure = exc
    finally:
        writer.close()  # every frame submitted so far is written (or its error raised) before anything else
    interrupted = stop.signal_name if stop and world.step_index < world.n_steps and failure is None else None
    # the recording and the USD stage are finished before the wall time is read: closing them
    # writes what they buffered (scene.usdc is written whole here), and that is part of a run.
    # A sink process has done that work on its own time (its busy seconds); here it is waited for.
    for sink in sinks.values():
        if isinstance(sink, SinkProcess):
            sink.finish()  # every sink process writes its end at once; each is waited for below
    for stage in ("export", "logging", "usd"):
        sink = sinks.pop(stage)
        if sink is None:
            continue
        t0 = time.perf_counter()
        sink.close()
        if isinstance(sink, SinkProcess):
            close_wait += time.perf_counter() - t0
        else:
            sink_seconds[stage] = sink_seconds.get(stage, 0.0) + time.perf_counter() - t0
    wall = time.perf_counter() - t_start
    meta.update(world.report())  # per-body impulses, Newton's inferred contacts, the exchange's net impulse
    meta["timing"] = {"wall_s": wall, "sim_time_s": world.time, "steps": world.step_index, "substeps": world.substeps,
                      "wall_s_per_sim_s": wall / max(world.time, 1e-12),
                      "background_writes": bool(out.background_writes),
                      "stages_s": {k: round(v, 4) for k, v in stage_totals().items()}}
    prov["end_utc"] = provenance.utc_now()
    if interrupted:
        meta["complete"] = False
        meta["interrupted"] = {"signal": interrupted, "step": world.step_index, "sim_time_s": world.time,
                               "wall_s": wall, "frames_written": world.step_index + 1}
    traj.save(run_dir)
    write_json(run_dir / "provenance.json", prov)
    if failure is not None:
        write_json(run_dir / "failure.json", {"solver": failure.solver, "step": failure.step, "time_s": failure.time_s,
                                              "detail": failure.detail, "frames_written": world.step_index})
        raise failure
    t_score = time.perf_counter()
    metrics = score(run_dir)
    # not in metrics.json, which raf-score must reproduce from the trajectory alone
    log(f"scored in {time.perf_counter() - t_score:.1f} s (after the wall time)")
    write_json(run_dir / "metrics.json", metrics)
    if interrupted:
        write_json(run_dir / "interrupted.json", meta["interrupted"])
        raise RunInterrupted(interrupted, world.step_index, world.time)
    return metrics

