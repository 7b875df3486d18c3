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

from raf import provenance
from raf.config import check_device, validate
from raf.engine.build import build_world
from raf.engine.world import World
from raf.errors import OutputError, RunInterrupted, SimulationBlowUp
from raf.interrupts import StopRequest
from raf.io import checkpoint
from raf.io.atomic import write_json
from raf.io.sink_process import SinkError
from raf.io.sinks import drop_sinks, open_sinks
from raf.io.trajectory import Trajectory
from raf.metrics.score import score
from raf.run.fanout import SinkFanout
from raf.run.frame import EvalSubset, FrameMaker, FrameScalars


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
    """The frame loop: frame 0, then step, frame, checkpoint and progress until the end, a
    blow-up or a signal; then the trajectory, the score and metrics.json (:func:`_finish`)."""
    subset = EvalSubset(world, cfg, np.random.default_rng(cfg.seed))
    meta = _meta(cfg, world, prov)
    ps = world.particles
    traj = Trajectory(meta, ps.x.astype(np.float32), ps.mass, ps.asset_id, np.array([a.spacing for a in ps.assets]),
                      eval_asset=subset.asset, eval_rest_centre=subset.rest_centre, eval_rest_cov=subset.rest_cov,
                      eval_visible=subset.visible)
    if restored is not None:  # the frames before the checkpoint, as the interrupted run recorded them
        traj.resume_from(Trajectory.load(run_dir / checkpoint.DIR))
    fanout = SinkFanout(world, cfg, run_dir, sinks, sink_seconds, prov)
    fanout.write_static()
    frames, scalars = FrameMaker(world, cfg, subset), FrameScalars(world, restored)

    def emit(step: int) -> None:  # frame ``step``: recorded here, written by the sinks' threads
        f = frames.make(step)
        traj.record(f.time, f.x, f.v, f.ledger, f.shown_cov, f.poses, f.shown_x, f.stored, f.work)
        fanout.submit(f, scalars(f))

    def save_checkpoint() -> None:  # once every output of the frames so far is on disk
        fanout.sync()

        def extras(folder):
            traj.save(folder)
            fanout.snapshot(folder)

        with world.timer("checkpoint"):
            checkpoint.save(run_dir, world, baseline, {"step": world.step_index, **scalars.state()}, extras)

    failure = None
    first = world.step_index  # 0, or the frame a resumed run's checkpoint was written after
    every_ckpt = int(cfg.output.checkpoint_every)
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
        fanout.writer.close()  # every frame submitted so far is written (or its error raised) before anything else
    interrupted = stop.signal_name if stop and world.step_index < world.n_steps and failure is None else None
    # the recording and the USD stage are finished before the wall time is read: closing them is part of a run
    fanout.close()
    return _finish(cfg, run_dir, log, world, meta, traj, prov, time.perf_counter() - t_start, fanout.stage_totals(),
                   failure, interrupted)


def _meta(cfg, world: World, prov: dict) -> dict:
    """The trajectory's description of the run (what raf-score reads besides the arrays)."""
    ps = world.particles
    return {
        "scene": cfg.scene.name, "ablation": cfg.ablation.name, "accuracy": cfg.accuracy.name, "device": world.device,
        "solvers": world.solver_names, "couplings": world.couplings, "effects": world.effects,
        "gravity": list(map(float, cfg.scene.gravity)), "dx": world.dx, "fps": float(cfg.scene.fps),
        "impulse_sources": list(world.ledger().keys()), "coupling_net": 0.0,
        "stored_energy_solvers": world.solver_names,
        "bodies": [b.name for b in (world.bodies.bodies if world.bodies is not None else [])],
        "assets": [{"name": a.name, "kind": a.kind, "solver": a.solver, "particles": a.count, "spacing_m": a.spacing,
                    "model": a.material.model} for a in ps.assets],
        "gaussians": {a.name: len(a.cache.gaussians) for a in ps.assets if a.cache is not None},
        "config": OmegaConf.to_container(cfg, resolve=True),
        "provenance": prov,
    }


def _finish(cfg, run_dir: Path, log, world: World, meta: dict, traj, prov: dict, wall: float, stages: dict,
            failure: SimulationBlowUp | None, interrupted: str | None) -> dict:
    """The trajectory and provenance; failure.json and the blow-up re-raised, or the score in
    metrics.json (and interrupted.json with RunInterrupted after a signal)."""
    meta.update(world.report())  # per-body impulses, Newton's inferred contacts, the exchange's net impulse
    meta["timing"] = {"wall_s": wall, "sim_time_s": world.time, "steps": world.step_index, "substeps": world.substeps,
                      "wall_s_per_sim_s": wall / max(world.time, 1e-12),
                      "background_writes": bool(cfg.output.background_writes),
                      "stages_s": {k: round(v, 4) for k, v in stages.items()}}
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
