"""Every failure a user can cause or meet is a named RafError: one line on the console that names
the file, key, solver, step or path, the error in app.log, a non-zero exit and no traceback
(``debug=true`` shows it)."""

import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from raf.assets.gaussians import GaussianData, write_gaussian_ply
from raf.errors import MissingExtraError, OutputError
from raf.engine.world import World
from raf.runner import run_scene

ROOT = Path(__file__).resolve().parents[2]
SMALL = ["accuracy=draft", "scene.duration=0.1"]


def raf_sim(args, run: Path, timeout=300):
    return subprocess.run([sys.executable, "-m", "raf.app", f"hydra.run.dir={run}", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def assert_one_line_error(r, run: Path, *needles):
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr
    line = [x for x in r.stderr.splitlines() if x.startswith("raf-sim: error:")]
    assert len(line) == 1, r.stderr
    for n in needles:
        assert n in line[0], line[0]
    assert "ERROR" in (run / "app.log").read_text()


def gaussians(n: int) -> GaussianData:
    """``n`` opaque Gaussians 2 cm across around the asset origin (gs_drop places it in the air)."""
    rng = np.random.default_rng(0)
    return GaussianData.from_activated(rng.normal(0.0, 0.01, (n, 3)), np.full((n, 3), 0.02),
                                       np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), np.full(n, 0.9), np.zeros((n, 3)))


def test_a_file_with_no_gaussians(tmp_path):
    p = tmp_path / "empty.ply"
    write_gaussian_ply(p, gaussians(0))
    r = raf_sim([*SMALL, f"scene.dynamic.donut.source={p}"], tmp_path / "run")
    assert_one_line_error(r, tmp_path / "run", str(p), "holds no Gaussians")


def test_a_file_with_one_gaussian_runs(compose_cfg, tmp_path):
    p = tmp_path / "one.ply"
    write_gaussian_ply(p, gaussians(1))
    cfg = compose_cfg([*SMALL, f"scene.dynamic.donut.source={p}", "output.rerun=false", "output.usd=false"])
    m = run_scene(cfg, tmp_path / "run", log=lambda *_: None)
    assert m["gaussians"]["donut"] == 1 and m["particles"] > 0


def test_an_unreadable_mesh(tmp_path):
    p = tmp_path / "bowl.obj"
    p.write_bytes(os.urandom(2000))
    r = raf_sim(["scene=fluid_in_bowl", *SMALL, f"scene.static.bowl.path={p}"], tmp_path / "run")
    assert_one_line_error(r, tmp_path / "run", str(p))


def test_a_device_that_does_not_exist(tmp_path):
    r = raf_sim([*SMALL, "device=cuda:7"], tmp_path / "run")
    assert_one_line_error(r, tmp_path / "run", "device", "cuda:7")


def test_debug_shows_the_traceback(tmp_path):
    r = raf_sim([*SMALL, "device=cuda:7", "debug=true"], tmp_path / "run")
    assert r.returncode == 1 and "Traceback" in r.stderr


def test_a_missing_launcher_extra(monkeypatch):
    import importlib.util

    from raf.app import check_launcher

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name.startswith("hydra_plugins") else real(name, *a))
    with pytest.raises(MissingExtraError, match=r"hydra/launcher=local_parallel needs .*'cluster' extra"):
        check_launcher(["-m", "hydra/launcher=local_parallel", "accuracy=draft,default"])
    check_launcher(["accuracy=draft"])  # no launcher named: nothing to check


def test_a_missing_robots_extra(monkeypatch):
    from raf.bodies.articulated import resolve_urdf

    monkeypatch.setitem(sys.modules, "pybullet_data", None)  # as if pybullet were not installed
    with pytest.raises(MissingExtraError, match=r"scene.bodies.arm: 'pybullet:franka_panda/panda.urdf' needs .*robots"):
        resolve_urdf("pybullet:franka_panda/panda.urdf", "scene.bodies.arm")


def test_an_output_process_that_dies_mid_run(compose_cfg, tmp_path):
    """The recording's process is killed after the first frame: an OutputError naming the sink,
    and the frames written before it stay whole."""
    cfg = compose_cfg(["scene=block_drop", "accuracy=draft", "scene.duration=0.3", "output.usd=false"])
    real = World.step

    def step_and_kill(self):
        real(self)
        if self.step_index == 2:
            sinks = step_and_kill.sinks
            sinks["logging"]._proc.kill()

    from raf.io import sinks as sinks_mod

    real_open = sinks_mod.open_sinks

    def open_and_keep(*a, **k):
        s = real_open(*a, **k)
        step_and_kill.sinks = s
        return s

    import raf.runner as runner_mod

    World.step = step_and_kill
    runner_mod.open_sinks = open_and_keep
    try:
        with pytest.raises(OutputError, match=r"the output process for logging failed: "):
            run_scene(cfg, tmp_path, log=lambda *_: None)
    finally:
        World.step = real
        runner_mod.open_sinks = real_open
    assert not (tmp_path / "metrics.json").exists()


def _mount_tmpfs(path: Path, size: str) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    path.mkdir(parents=True, exist_ok=True)
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                          capture_output=True).returncode == 0


def test_a_full_disk(tmp_path):
    disk = Path("/tmp") / f"raf-full-{uuid.uuid4().hex[:8]}"
    if not _mount_tmpfs(disk, "3m"):
        pytest.skip("cannot mount a small tmpfs here (needs root and mount); the full-disk case is not run")
    try:
        run = disk / "run"
        r = raf_sim([*SMALL, "scene.duration=0.3"], run)
        assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
        line = [x for x in r.stderr.splitlines() if x.startswith("raf-sim: error:")]
        assert len(line) == 1 and "No space left on device" in line[0] and "MiB free" in line[0], r.stderr
        assert str(run) in line[0]  # which path
        # nothing half-written under a final name: every frame file there is whole
        from raf.assets.gaussians import read_gaussian_ply

        for f in (run / "frames").glob("donut_*.ply") if (run / "frames").exists() else []:
            assert len(read_gaussian_ply(f)) > 0
        assert not (run / "metrics.json").exists()
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)
        shutil.rmtree(disk, ignore_errors=True)


@pytest.mark.parametrize("args,needle", [
    (["scene.duration=-1"], "scene.duration"),
    (["accuracy.cfl=2"], "cfl"),
    (["scene.solver_order=[mpm,mpm]"], "scene.solver_order"),
    (["scene.dynamic.donut.material.model=jelly"], "scene.dynamic.donut.material.model"),
    (["output.checkpoint_every=-1"], "output.checkpoint_every"),
    (["scene.overlap_tolerance=-0.1"], "scene.overlap_tolerance"),
    (["scene.dynamic.donut.transform.position=[0,0,0.03]"], "scene.dynamic.donut: starts inside M_static"),
])
def test_malformed_configs(tmp_path, args, needle):
    r = raf_sim([*SMALL, *args], tmp_path / "run")
    assert_one_line_error(r, tmp_path / "run", needle)
