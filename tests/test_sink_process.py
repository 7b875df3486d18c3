"""Output sinks owned by a child process (raf/io/sink_process.py): calls arrive in order, a
failure or a dead child is raised in the parent with the sink's name, and a sink that is
dropped leaves what the runner's failure rules say it leaves."""

import numpy as np
import pytest
from pxr import Usd

from raf.config import ConfigError
from raf.io.sink_process import SinkError, SinkProcess
from raf.io.sinks import open_sinks
from raf.runner import run_scene

USD = "raf.io.usd_export:UsdSceneWriter"
RERUN = "raf.logging.recording:Recorder"


def test_calls_run_in_order_in_the_child(tmp_path):
    path = tmp_path / "s.usda"
    usd = SinkProcess(USD, path, 10.0, name="usd")
    for frame in range(5):  # frame f puts every particle at height f
        usd.particles("p", frame, np.full((4, 3), float(frame), np.float32), 0.01)
    usd.close()
    assert usd.busy > 0.0
    stage = Usd.Stage.Open(str(path))
    attr = stage.GetPrimAtPath("/World/Particles/p").GetAttribute("points")
    assert attr.GetTimeSamples() == [0.0, 1.0, 2.0, 3.0, 4.0]
    for frame in range(5):
        assert np.array(attr.Get(frame))[:, 2].tolist() == [float(frame)] * 4


def test_a_failure_in_the_child_is_raised_with_the_sink_name_and_its_traceback(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    usd = SinkProcess(USD, blocker / "s.usdc", 10.0, name="usd")  # its parent is a file: close cannot write
    usd.particles("p", 0, np.zeros((2, 3), np.float32), 0.01)
    with pytest.raises(SinkError, match=r"(?s)output sink usd failed in its process.*Error"):
        usd.close()
    assert usd._proc.returncode is not None  # the child is gone, not left waiting


def test_a_child_that_dies_is_reported_not_waited_for(tmp_path):
    usd = SinkProcess(USD, tmp_path / "s.usdc", 10.0, name="usd")
    usd._proc.kill()
    with pytest.raises(SinkError, match=r"(?s)output sink usd.*exited with code -9"):
        for frame in range(1000):  # at the first call after the reader saw the end, or at close
            usd.particles("p", frame, np.zeros((2, 3), np.float32), 0.01)
        usd.close()


def test_discarded_recording_leaves_no_file_and_abandoned_one_stays_aside(tmp_path):
    gone, kept = tmp_path / "gone", tmp_path / "kept"
    gone.mkdir()
    kept.mkdir()
    rec = SinkProcess(RERUN, gone / "recording.rrd", "discarded", ["a"], name="rerun")
    rec.scalars({"a": 1.0})
    rec.discard()
    assert list(gone.iterdir()) == []
    rec = SinkProcess(RERUN, kept / "recording.rrd", "abandoned", ["a"], name="rerun")
    rec.set_step(0, 0.0)
    rec.scalars({"a": 1.0})
    rec.abandon()  # a failed run: the partial recording stays aside, never in the final name
    assert [p.name for p in kept.iterdir()] == [".recording.rrd.partial"]


@pytest.mark.parametrize("background,opened_by", [(True, "runner"), (False, "runner"), (True, "caller")])
def test_a_scene_that_fails_to_build_leaves_an_empty_run_directory(compose_cfg, tmp_path, background, opened_by):
    # the sinks open before the world is built (a sink process imports meanwhile; raf.app opens
    # them even before importing the runner); a bad scene must still leave nothing behind, as
    # before any work starts
    cfg = compose_cfg(["scene=block_drop", "accuracy=draft", "scene.dynamic.block.transform.position=[0.0,0.0,0.33]",
                       f"output.background_writes={background}"])
    seconds = {}
    sinks = open_sinks(cfg, tmp_path / "run", seconds) if opened_by == "caller" else None
    with pytest.raises(ConfigError, match="outside the grid interior"):
        run_scene(cfg, tmp_path / "run", log=lambda *_: None, sinks=sinks, sink_seconds=seconds)
    assert list((tmp_path / "run").iterdir()) == []
