"""The captured-scene showcases end to end at draft accuracy on CPU, scored like every scene."""

import json

import numpy as np
import pytest

from raf.assets.gaussians import read_gaussian_ply
from raf.runner import run_scene


def test_bear_in_garden_runs_and_scores(tmp_path, compose_cfg):
    """The bear, split out of the captured garden, slides down the 12 degree lawn (friction 0.1
    < tan 12 deg = 0.21) and is pushed sideways by the splash; the run is scored like any other."""
    cfg = compose_cfg(["scene=bear_in_garden", "accuracy=draft"])
    m = run_scene(cfg, tmp_path, log=lambda *_: None)
    assert json.loads((tmp_path / "metrics.json").read_text())["scene"] == "bear_in_garden"
    assert m["solvers"] == ["mpm", "sph"] and "mpm_sph_grid_exchange" in m["couplings"]
    t = np.load(tmp_path / "trajectory.npz", allow_pickle=True)
    bear = t["asset_id"] == 0
    com = (t["x"][:, bear] * t["mass"][bear, None]).sum(1) / t["mass"][bear].sum()
    # sliding: a rigid block on a 12 degree incline with mu = 0.1 would travel
    # g (sin 12 - 0.1 cos 12) t^2 / 2 = 0.35 m in 0.8 s; the soft bear on the bumpy captured lawn
    # (grid contact, a rest gap of about 0.7 dx) travels less, but clearly downhill (+x) and down
    assert com[-1, 0] - com[0, 0] > 0.02 and com[-1, 2] < com[0, 2]
    assert com[-1, 1] - com[0, 1] > 0.002  # the splash came from -y
    # penetration: below 1.5 grid cells after the first frame (the bear starts touching the lawn)
    assert max(m["penetration"]["per_frame_max_m"][1:]) < 1.5 * cfg.accuracy.dx
    assert m["momentum"]["relative_error"] < 1e-4 and abs(m["momentum"]["coupling_net"]) < 1e-6
    # the static garden is exported without the bear and without its footprint
    rest = read_gaussian_ply(tmp_path / "static" / "garden.ply")
    assert 60000 < len(rest) < 92155 - 18000


def test_real_donut_split_off_its_table(tmp_path, compose_cfg, real_donut):
    cfg = compose_cfg(["scene=donut_split", "accuracy=draft", "scene.duration=0.2"])
    m = run_scene(cfg, tmp_path, log=lambda *_: None)
    # the donut capture has 45,624 Gaussians; the component selection takes 95.9 % of them plus
    # 1871 of the table's under its base (the real donut's bottom dips 9 mm into the slab's shell)
    n = m["gaussians"]["donut"]
    assert 0.9 * 45624 < n < 45624 + 2500
    assert max(m["penetration"]["per_frame_max_m"][1:]) < 1.5 * cfg.accuracy.dx
    assert m["momentum"]["relative_error"] < 1e-4
