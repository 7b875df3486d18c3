"""Signals at several points of a run: a stop at the next frame boundary with every output
complete, one log line and the shell's exit status (raf/interrupts.py); SIGKILL leaves only
whole files. Each run is a real ``raf-sim`` process."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from raf.assets.gaussians import read_gaussian_ply
from raf.io.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[2]
RERUN = Path(sys.executable).parent / "rerun"
SCENE = ["scene=gs_drop", "accuracy=draft", "scene.duration=2.0"]  # 60 frames: far longer than any wait here


def start(run: Path, extra=()):
    return subprocess.Popen([sys.executable, "-m", "raf.app", f"hydra.run.dir={run}", *SCENE, *extra], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(path: Path, proc, timeout=300.0):
    t0 = time.time()
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < timeout, f"{path} never appeared"
        time.sleep(0.02)


def verify_rrd(path: Path) -> None:
    r = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def check_interrupted(run: Path, proc, sig_name: str, code: int):
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == code, err
    assert "Traceback" not in err and "Traceback" not in out
    info = json.loads((run / "interrupted.json").read_text())
    assert info["signal"] == sig_name and info["frames_written"] == info["step"] + 1
    m = json.loads((run / "metrics.json").read_text())
    assert m["complete"] is False and m["interrupted"]["step"] == info["step"]
    t = Trajectory.load(run)
    assert len(t.times) == info["frames_written"]  # the trajectory holds every frame written, no more
    frames = sorted((run / "frames").glob("donut_*.ply"))
    assert len(frames) == info["frames_written"]
    verify_rrd(run / "recording.rrd")  # closed properly: a complete recording with its footer
    assert (run / "scene.usdc").is_file() and not list(run.glob(".*partial*"))
    log = (run / "app.log").read_text()
    assert log.count("RunInterrupted") == 1 and f"interrupted by {sig_name} after frame {info['step']}" in log
    assert f"{sig_name} received" in err  # the console says at once that it will stop
    return info


@pytest.mark.slow
@pytest.mark.parametrize("sig,code,after", [(signal.SIGINT, 130, 3), (signal.SIGTERM, 143, 3), (signal.SIGINT, 130, 0)])
def test_a_signal_mid_run_stops_at_a_frame_boundary(tmp_path, sig, code, after):
    """``after``: the frame whose file is on disk when the signal is sent (0: during the first
    step's substeps; 3: mid-run, while the output processes write the frames before it)."""
    run = tmp_path / "run"
    proc = start(run)
    wait_for(run / "frames" / f"particles_{after:05d}.ply", proc)
    proc.send_signal(sig)
    info = check_interrupted(run, proc, sig.name, code)
    assert after <= info["step"] < 60
    # raf-score and raf-report take the interrupted run and say so
    r = subprocess.run([sys.executable, "-m", "raf.metrics.score", str(run)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and f"interrupted by {sig.name} after frame {info['step']}" in r.stdout
    from raf.view import _label, find_recordings

    assert "interrupted" in _label(find_recordings([run])[0])
    rep = subprocess.run([sys.executable, "-m", "raf.experiments.report", str(run), "--out", str(tmp_path / "rep")],
                         capture_output=True, text=True, timeout=300)
    assert rep.returncode == 1 and "1 interrupted" in rep.stderr  # said, not silently dropped


@pytest.mark.slow
def test_raf_sim_resume_continues_a_stopped_run(tmp_path):
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "raf.app", f"hydra.run.dir={run}", "scene=gs_drop", "accuracy=draft",
                             "scene.duration=0.5", "output.checkpoint_every=2"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(run / "frames" / "particles_00003.ply", proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 143 and f"continue it with: raf-sim resume={run}" in err
    again = subprocess.run([sys.executable, "-m", "raf.app", "accuracy=draft"] + [f"resume={run}"], cwd=ROOT,
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 1 and "keeps the config it was started with" in again.stderr  # no other overrides
    r = subprocess.run([sys.executable, "-m", "raf.app", f"resume={run}"], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    m = json.loads((run / "metrics.json").read_text())
    assert m["complete"] and not (run / "interrupted.json").exists()
    assert len(Trajectory.load(run).times) == 16 and len(list((run / "frames").glob("donut_*.ply"))) == 16
    verify_rrd(run / "recording.rrd")  # the checkpoint's recording and the resumed one, merged
    assert "resuming" in (run / "app.log").read_text()
    done = subprocess.run([sys.executable, "-m", "raf.app", f"resume={run}"], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 1 and "nothing to resume" in done.stderr


@pytest.mark.slow
def test_a_signal_during_start_up_stops_after_the_first_frame(tmp_path):
    run = tmp_path / "run"
    proc = start(run)
    wait_for(run / "app.log", proc)  # Hydra is up; the scene is being abstracted
    proc.send_signal(signal.SIGINT)
    info = check_interrupted(run, proc, "SIGINT", 130)
    assert info["step"] == 0


@pytest.mark.slow
def test_a_second_signal_stops_at_once(tmp_path):
    run = tmp_path / "run"
    proc = start(run)
    wait_for(run / "frames" / "particles_00002.ply", proc)
    import threading

    err = []
    threading.Thread(target=lambda: err.extend(iter(proc.stderr.readline, "")), daemon=True).start()
    proc.send_signal(signal.SIGINT)
    t0 = time.time()  # two signals close together are one to Python: send the second once the first was handled
    while not any("SIGINT received" in line for line in err):
        assert time.time() - t0 < 60
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=120)
    assert proc.returncode == -signal.SIGINT  # the default action: ended by the signal
    assert not (run / "metrics.json").exists()  # no scoring: it stopped in the frame


@pytest.mark.slow
def test_sigkill_leaves_only_whole_files(tmp_path):
    run = tmp_path / "run"
    # 15 frames: ten more than the kill waits for, and fewer for the resume to finish
    proc = start(run, ["output.checkpoint_every=2", "scene.duration=0.5"])
    wait_for(run / "frames" / "particles_00005.ply", proc)
    proc.kill()
    proc.communicate(timeout=60)
    time.sleep(2.0)  # the sink processes see their pipe close and finish their partial files
    for f in (run / "frames").glob("*.ply"):  # every frame under its final name is whole
        if f.name.startswith("donut_"):
            assert len(read_gaussian_ply(f)) > 0
    assert not (run / "metrics.json").exists() and not (run / "trajectory.npz").exists()
    # the recording, readable up to its last frame, stays aside; the checkpoint is whole
    verify_rrd(run / ".recording.rrd.partial")
    from raf.io import checkpoint

    arrays, scalars, _, runner = checkpoint.load(run)
    assert runner["step"] % 2 == 0 and runner["step"] >= 2 and arrays
    assert np.isfinite(np.concatenate([a.ravel() for a in arrays.values() if a.dtype.kind == "f"])).all()
    # the killed run is resumed: its lock is stale, its checkpoint whole
    r = subprocess.run([sys.executable, "-m", "raf.app", f"resume={run}"], cwd=ROOT, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    assert json.loads((run / "metrics.json").read_text())["complete"] and len(Trajectory.load(run).times) == 16
    verify_rrd(run / "recording.rrd")
