"""Frames written by the background writer (raf/io/background.py), and the USD stage written by
its own process (raf/io/sink_process.py), are what the stepping thread would have written
itself; a writer failure stops the run instead of being lost."""

import filecmp

import pytest

from raf.io.background import BackgroundWriter
from raf.runner import run_scene


def test_background_and_inline_writes_give_the_same_files(compose_cfg, tmp_path):
    base = ["scene=gs_drop", "accuracy=draft", "scene.duration=0.2", "output.rerun=false"]
    dirs = {}
    for bw in (True, False):
        d = tmp_path / f"bw_{bw}"
        m = run_scene(compose_cfg(base + [f"output.background_writes={bw}"]), d, log=lambda *_: None)
        assert m["timing"]["background_writes"] is bw
        dirs[bw] = d
    frames = sorted(p.name for p in (dirs[True] / "frames").iterdir())
    assert frames == sorted(p.name for p in (dirs[False] / "frames").iterdir())
    assert len(frames) == 7 * 3  # frames 0-6 of the donut (.ply, .splat) and of the particles
    # byte for byte: same arrays, same writers, only the thread differs
    _, mismatch, errors = filecmp.cmpfiles(dirs[True] / "frames", dirs[False] / "frames", frames, shallow=False)
    assert mismatch == [] and errors == []
    # the stage built in a child process from pickled frames is the stage built in this one
    assert (dirs[True] / "scene.usdc").read_bytes() == (dirs[False] / "scene.usdc").read_bytes()


def test_a_failing_write_is_raised_in_the_main_thread_and_nothing_after_it_runs():
    w = BackgroundWriter()
    done = []
    w.submit("export", lambda: done.append(1))

    def fail():
        raise OSError("disk full")

    w.submit("export", fail)
    with pytest.raises(OSError, match="disk full"):  # at this submit if the failure ran already, else at close
        w.submit("export", lambda: done.append(3))  # behind the failure: never runs
        w.close()
    w.close()  # the thread has ended and no error is left
    assert done == [1]
    assert w.busy["export"] >= 0.0


def test_each_stage_has_its_own_worker_and_keeps_its_order():
    # the "usd" task can only finish once the "logging" task submitted after it has run: with one
    # worker for every stage it would wait out its timeout instead (the sinks would not overlap)
    import threading

    w = BackgroundWriter()
    logged = threading.Event()
    seen = {}
    order = []
    w.submit("usd", lambda: seen.setdefault("usd_saw_log", logged.wait(timeout=10.0)))
    w.submit("logging", logged.set)
    for i in range(5):
        w.submit("export", lambda i=i: order.append(i))
    w.close()
    assert seen["usd_saw_log"] is True
    assert order == [0, 1, 2, 3, 4]
    assert set(w.busy) == {"usd", "logging", "export"}
