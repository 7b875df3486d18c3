"""Run directories: names that cannot collide, ownership that only one process can take, and
runs that are never mixed or silently replaced (raf/io/run_dir.py)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from raf.errors import RunDirError
from raf.io.run_dir import LOCK, accuracy_tag, claim

ROOT = Path(__file__).resolve().parents[2]


def raf_sim(args, cwd, timeout=300):
    return subprocess.run([sys.executable, "-m", "raf.app", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def test_eight_launches_in_the_same_second_get_eight_directories(tmp_path):
    # each fails its config check at once (duration < 0), after Hydra and RAF made its directory
    procs = [subprocess.Popen([sys.executable, "-m", "raf.app", "scene.duration=-1", "accuracy.cfl=0.3"], cwd=tmp_path,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(8)]
    for p in procs:
        p.communicate(timeout=300)
        assert p.returncode == 1
    dirs = sorted((tmp_path / "outputs" / "gs_drop").iterdir())
    assert len(dirs) == 8
    # the name shows the changed knob: a run with accuracy.cfl=0.3 does not claim the default preset
    assert all(d.name.endswith("_none_default-cfl0.3") for d in dirs), [d.name for d in dirs]
    for d in dirs:  # each holds its own launch's config, and no lock once its process ended
        assert (d / ".hydra" / "config.yaml").is_file() and not (d / LOCK).exists()


def test_accuracy_tag_lists_every_accuracy_override():
    assert accuracy_tag("default", ["scene=block_drop", "accuracy=draft"]) == "default"
    assert accuracy_tag("draft", ["accuracy.dx=0.02", "+accuracy.cfl=0.3", "device=cpu"]) == "draft-dx0.02-cfl0.3"


def test_a_directory_another_process_owns_is_refused_and_left_untouched(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / LOCK).write_text(json.dumps({"pid": os.getpid(), "host": os.uname().nodename}))  # alive: this test
    (run / ".hydra").mkdir()
    (run / ".hydra" / "config.yaml").write_text("owner: the first run\n")
    r = raf_sim([f"hydra.run.dir={run}", "scene.duration=0.1"], ROOT)
    assert r.returncode == 1 and "another RAF process" in r.stderr and "Traceback" not in r.stderr
    assert (run / ".hydra" / "config.yaml").read_text() == "owner: the first run\n"  # its config is not overwritten
    assert json.loads((run / LOCK).read_text())["pid"] == os.getpid()


def test_a_lock_left_by_a_killed_process_is_taken_over(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / LOCK).write_text(json.dumps({"pid": dead.pid, "host": os.uname().nodename}))
    owner = claim(tmp_path)
    assert json.loads((tmp_path / LOCK).read_text())["pid"] == os.getpid()
    owner.release()
    assert not (tmp_path / LOCK).exists()


def test_a_finished_run_is_not_overwritten_unless_asked(tmp_path):
    (tmp_path / "metrics.json").write_text("{}")
    (tmp_path / "failure.json").write_text("{}")
    (tmp_path / "frames").mkdir()
    (tmp_path / "frames" / "donut_00000.ply").write_text("old")
    with pytest.raises(RunDirError, match=r"already holds a run \(failure.json, frames, metrics.json\).*overwrite=true"):
        claim(tmp_path)
    assert not (tmp_path / LOCK).exists()  # a refused claim leaves no lock behind
    claim(tmp_path, overwrite=True).release()
    # overwriting removes the old outputs first: no failure.json of an earlier run beside new metrics
    assert not any((tmp_path / n).exists() for n in ("metrics.json", "failure.json", "frames"))


def test_overwrite_through_raf_sim(tmp_path):
    run = tmp_path / "run"
    base = [f"hydra.run.dir={run}", "scene=block_drop", "accuracy=draft", "scene.duration=0.05", "output.rerun=false",
            "output.usd=false"]
    assert raf_sim(base, ROOT).returncode == 0
    (run / "failure.json").write_text("{}")  # as if an earlier run in this directory had failed
    again = raf_sim(base, ROOT)
    assert again.returncode == 1 and "already holds a run" in again.stderr
    assert raf_sim(base + ["overwrite=true"], ROOT).returncode == 0
    assert (run / "metrics.json").is_file() and not (run / "failure.json").exists()
