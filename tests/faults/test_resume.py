"""Checkpoint and resume (raf/io/checkpoint.py): on the CPU a run stopped after a checkpoint and
resumed from it writes the same bytes as a run that was never stopped: every frame file, every
trajectory array, every metric but the wall times and the provenance (which name when and where
each part ran). One scene per kind of state: MPM + SPH with their coupling, XPBD cloth, and
Newton rigid bodies."""

import json
from pathlib import Path

import numpy as np
import pytest

from raf.errors import RunInterrupted
from raf.interrupts import StopRequest
from raf.io import checkpoint
from raf.engine.build import build_world
from raf.engine.world import World
from raf.runner import run_scene

QUIET = dict(log=lambda *_: None)


def stop_after(step: int) -> StopRequest:
    """A stop request that arrives while step ``step`` runs, as a signal would."""
    stop = StopRequest()
    real = World.step

    def step_and_maybe_stop(self):
        real(self)
        if self.step_index == step:
            stop.signal_name = "SIGTERM"

    stop.patch = (real, step_and_maybe_stop)
    return stop


def assert_same_run(a: Path, b: Path) -> None:
    def files(run):  # a scene of rigid bodies alone writes no frame files, only body poses
        return sorted(p.relative_to(run) for p in (run / "frames").iterdir()) if (run / "frames").exists() else []

    fa = files(a)
    assert fa == files(b)
    differ = [str(f) for f in fa if (a / f).read_bytes() != (b / f).read_bytes()]
    assert not differ, differ
    with np.load(a / "trajectory.npz") as ta, np.load(b / "trajectory.npz") as tb:
        assert ta.files == tb.files
        for k in ta.files:
            if k == "meta":
                ma, mb = json.loads(str(ta[k])), json.loads(str(tb[k]))
                for m in (ma, mb):
                    m.pop("timing"), m.pop("provenance")
                assert ma == mb
            else:
                assert ta[k].dtype == tb[k].dtype and ta[k].tobytes() == tb[k].tobytes(), k
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    for m in (ma, mb):
        m.pop("timing"), m.pop("provenance")
    assert ma == mb
    assert mb["complete"] is True and not (b / "interrupted.json").exists()


def run_stop_resume(cfg, tmp_path, stop_step: int) -> tuple[Path, Path]:
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    run_scene(cfg, whole, **QUIET)
    stop = stop_after(stop_step)
    World.step = stop.patch[1]
    try:
        with pytest.raises(RunInterrupted):
            run_scene(cfg, parts, stop=stop, **QUIET)
    finally:
        World.step = stop.patch[0]
    info = json.loads((parts / "interrupted.json").read_text())
    assert info["step"] == stop_step
    ckpt = json.loads((parts / checkpoint.DIR / checkpoint.RUNNER).read_text())["runner"]["step"]
    assert ckpt < stop_step  # the resumed run simulates the frames after the checkpoint again
    (parts / "interrupted.json").unlink()  # as raf-sim resume=<dir> does before it goes on
    (parts / "metrics.json").unlink()
    run_scene(cfg, parts, resume=True, **QUIET)
    return whole, parts


@pytest.mark.slow
@pytest.mark.parametrize("scene,duration", [("sauce_on_donut", 0.2), ("cloth_on_statue", 0.2), ("fruits_in_basket", 0.2)])
def test_a_resumed_run_is_bit_identical_to_an_uninterrupted_one(compose_cfg, tmp_path, scene, duration):
    cfg = compose_cfg([f"scene={scene}", "accuracy=draft", f"scene.duration={duration}", "output.checkpoint_every=2"])
    whole, parts = run_stop_resume(cfg, tmp_path, stop_step=3)
    assert_same_run(whole, parts)
    # the recording and the USD stage of the resumed run hold every frame, the checkpoint's and its own
    from pxr import Usd

    ends = [Usd.Stage.Open(str(d / "scene.usdc")).GetEndTimeCode() for d in (whole, parts)]
    assert ends[0] == ends[1] == round(duration * cfg.scene.fps)


def test_a_checkpoint_holds_only_what_the_run_changed(compose_cfg):
    cfg = compose_cfg(["scene=block_drop", "accuracy=draft"])
    w = build_world(cfg, **QUIET)
    base = checkpoint.Baseline(w)
    arrays, scalars, _ = checkpoint.changed_state(w, base)
    assert not arrays and not scalars  # nothing changed yet
    w.step()
    arrays, scalars, _ = checkpoint.changed_state(w, base)
    assert "world.solvers['mpm'].x" in arrays and scalars["world.step_index"] == 1
    # a rebuilt world with the state put back steps exactly as the original does
    w2 = build_world(cfg, **QUIET)
    checkpoint.restore(w2, arrays, scalars)
    w2.eager_until = w2.step_index
    w.step()
    w2.step()
    assert w.solvers["mpm"].x.numpy().tobytes() == w2.solvers["mpm"].x.numpy().tobytes()


def test_resume_without_a_checkpoint_is_a_named_error(tmp_path):
    with pytest.raises(checkpoint.CheckpointError, match=r"no checkpoint \(run with output.checkpoint_every=N"):
        checkpoint.load(tmp_path)
