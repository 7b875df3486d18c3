"""A run's output sinks (the frame files, the Rerun recording, the USD stage), opened before the
solvers are imported.

Why a module of its own: opening a sink costs a fixed second or so (importing rerun-sdk or
usd-core and opening the recording), and a sink process does that on another core while this
one goes on. ``raf.app`` opens them right after the config is validated and only then imports
the runner, so the children's imports overlap with this process's own (Warp, Newton, SciPy,
about 1.3 s) as well as with building the world. This module therefore imports nothing heavy:
tests/test_sinks.py checks that importing it loads neither Warp nor a sink's library.
"""

from __future__ import annotations

import time
from pathlib import Path

from raf.io.run_dir import recording_id
from raf.io.sink_process import SinkProcess, build_sink

# modules a sink's child process treats as not installed. pyarrow's first conversion of a NumPy
# array (Rerun converts every logged array with it) imports pandas, if it is installed, to check
# whether the array is a pandas object: 0.45 s of a child's start on this project's CPU, for an
# object the recording never gets (tests/test_sinks.py)
CHILD_UNIMPORTABLE = {"logging": ("pandas",)}

# the per-frame scalars logged to Rerun (one time-series view each in the recording's blueprint)
METRIC_NAMES = ["kinetic_energy_J", "elastic_energy_J", "mechanical_energy_J", "body_work_J", "momentum_error",
                "max_penetration_m", "substeps"]


def open_sinks(cfg, run_dir: Path, seconds: dict, resume_from: Path | None = None) -> dict:
    """The output sinks by stage name (None where switched off), opened now; ``seconds`` gets
    this thread's time spent opening each. ``resume_from`` (a checkpoint folder) gives the
    recording and the USD stage the frames written before it. With background writes each lives in a child process
    of its own (raf/io/sink_process.py), which imports and opens it while this one goes on;
    without, here and now. The caller owns them: :func:`drop_sinks` if the run does not go on."""
    out = cfg.output
    run_dir = Path(run_dir)
    run_name = recording_id(cfg.scene.name, cfg.ablation.name, cfg.accuracy.name, run_dir)
    frame_files = out.export_ply or out.export_splat or out.export_particles

    def earlier(name):  # a resumed run's recording or stage up to its checkpoint
        p = Path(resume_from) / name if resume_from is not None else None
        return p if p is not None and p.is_file() else None

    wanted = {"export": (frame_files, "raf.io.frame_files:FrameFiles",
                         (run_dir / "frames", out.export_ply, out.export_splat, out.export_particles)),
              "logging": (out.rerun, "raf.logging.recording:Recorder", (run_dir / "recording.rrd", run_name, METRIC_NAMES,
                                                                       earlier("recording.rrd"))),
              "usd": (out.usd, "raf.io.usd_export:UsdSceneWriter",
                      (run_dir / "scene.usdc", float(cfg.scene.fps), out.usd_gaussians, earlier("scene.usdc")))}
    run_dir.mkdir(parents=True, exist_ok=True)
    sinks = {}
    try:
        for stage, (on, target, args) in wanted.items():
            t0 = time.perf_counter()
            if not on:
                sinks[stage] = None
            elif out.background_writes:
                sinks[stage] = SinkProcess(target, *args, name=stage, unimportable=CHILD_UNIMPORTABLE.get(stage, ()))
            else:
                sinks[stage] = build_sink(target, *args)
            seconds[stage] = time.perf_counter() - t0
    except BaseException:
        drop_sinks(sinks, discard=True)
        raise
    return sinks


def drop_sinks(sinks: dict, discard: bool) -> None:
    """The sinks still open: ``discard`` those of a run that never started (nothing is left);
    otherwise a failed run's sink processes are abandoned (what they wrote stays, a recording
    aside as .partial) and an in-process sink is left as it is."""
    for sink in sinks.values():
        if discard and sink is not None:
            sink.discard()
        elif isinstance(sink, SinkProcess):
            sink.abandon()
