"""Metrics that count what a viewer sees (raf/metrics/score.py): the start reported apart from
what the run adds, the centres of the visible Gaussians scored like the particles, and the
displayed covariance made from what is exported."""

import numpy as np
import trimesh

from raf.io.trajectory import Trajectory
from raf.metrics.score import inter_body_gaussians, penetration


def slab_trajectory() -> tuple[Trajectory, trimesh.Trimesh]:
    """A 1 m slab with its top at z = 0; particle depths are -z below it (exact for a box)."""
    slab = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    slab.apply_translation([0.0, 0.0, -0.5])
    meta = {"impulse_sources": [], "assets": [{"name": "a"}, {"name": "b"}], "gravity": [0, 0, -9.81]}
    x0 = np.array([[0.0, 0.0, -0.005], [0.1, 0.0, 0.01], [0.3, 0.3, 0.2]], np.float32)
    # particle 0 starts 5 mm in and stays there; particle 1 starts 1 cm above and is 3 mm in at frame 2
    frames = [x0, x0 + [[0, 0, 0], [0, 0, -0.005], [0, 0, 0]], x0 + [[0, 0, 0], [0, 0, -0.013], [0, 0, 0]]]
    t = Trajectory(meta, x0, np.ones(3), np.array([0, 0, 1], np.int32), np.array([0.01, 0.01]),
                   times=[0.0, 0.1, 0.2], x=[f.astype(np.float32) for f in frames], v=[np.zeros((3, 3))] * 3,
                   impulses=[np.zeros((0, 3))] * 3, eval_asset=np.array([0, 0, 0], np.int32),
                   eval_visible=np.array([True, False, True]))
    # Gaussian 0 (visible) goes 4 mm in; Gaussian 1 (transparent) 10 mm; Gaussian 2 (visible) stays out
    g0 = np.array([[0.2, 0.0, 0.002], [0.2, 0.1, 0.0], [0.4, 0.4, 0.5]], np.float32)
    t.eval_x = [g0, g0 + [[0, 0, -0.004], [0, 0, -0.01], [0, 0, 0]], g0 + [[0, 0, -0.006], [0, 0, -0.01], [0, 0, 0]]]
    return t, slab


def test_the_start_is_reported_apart_from_what_the_run_adds():
    t, slab = slab_trajectory()
    p = penetration(t, slab)
    assert abs(p["initial_max_m"] - 0.005) < 1e-6 and abs(p["initial_fraction"] - 1 / 3) < 1e-9
    # particle 0's 5 mm were there at the start: the run added only particle 1's 3 mm
    assert abs(p["max_m"] - 0.003) < 1e-6
    assert abs(p["fraction"] - 1 / 6) < 1e-9  # one of three particles in one of two later frames
    assert abs(p["max_spacing"] - 0.3) < 1e-4  # 3 mm of a 1 cm spacing
    assert np.allclose(p["per_frame_max_m"], [0.005, 0.005, 0.005], atol=1e-6)  # raw depths


def test_visible_gaussian_centres_are_scored_and_transparent_ones_are_not():
    t, slab = slab_trajectory()
    v = penetration(t, slab)["visible_gaussians"]
    assert v["evaluated"] == 2
    # Gaussian 0 starts 2 mm above and ends 4 mm inside; the transparent one's 10 mm do not count
    assert abs(v["max_m"] - 0.004) < 1e-6 and v["initial_max_m"] == 0.0
    assert abs(v["fraction"] - 0.5) < 1e-9  # one of two visible centres in each later frame


def test_visible_gaussians_drawn_inside_another_asset():
    t, _ = slab_trajectory()
    # asset b's only particle sits at (0.3, 0.3, 0.2): move visible Gaussian 2 onto it in the last frame
    t.eval_x[2] = t.eval_x[2].copy()
    t.eval_x[2][2] = [0.3, 0.3, 0.2 + 0.004]  # 4 mm from b's particle, inside its 5 mm radius
    assert inter_body_gaussians(t) == {"a|b": 0.5}


def test_the_trajectory_holds_the_covariance_a_viewer_gets(compose_cfg, tmp_path):
    """The displayed covariance in the trajectory is R S^2 R^T of the exported frame's float32
    scales and rotation (formed in float64), not the recoupling kernel's float32 Sigma'."""
    from scipy.spatial import cKDTree

    from raf.assets.gaussians import read_gaussian_ply
    from raf.runner import run_scene

    cfg = compose_cfg(["accuracy=draft", "scene.duration=0.2", "output.rerun=false", "output.usd=false",
                       "output.eval_gaussians=500"])
    run_scene(cfg, tmp_path, log=lambda *_: None)
    t = Trajectory.load(tmp_path)
    g = read_gaussian_ply(tmp_path / "frames" / "donut_00006.ply")
    d, idx = cKDTree(g.means).query(t.eval_x[6], k=1)
    assert d.max() == 0.0  # every evaluated centre is an exported one
    s = np.exp(g.log_scales[idx].astype(np.float64))
    q = g.quats_wxyz[idx].astype(np.float64)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T  # the rotation matrix of a unit quaternion, written out here
    r = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                  np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                  np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)
    expect = np.einsum("eij,ej,ekj->eik", r, s * s, r)
    assert t.eval_cov[6].dtype == np.float64
    assert np.allclose(t.eval_cov[6], expect, rtol=1e-9, atol=1e-18)


def falling_trajectory(v_scale: float) -> Trajectory:
    """Two particles of 2 kg and 1 kg in free fall from rest, sampled at 10 frames: x = x0 + g t^2 / 2,
    v = v_scale g t (v_scale = 1 is the exact free fall)."""
    g = np.array([0.0, 0.0, -9.81])
    t = np.linspace(0.0, 0.5, 10)
    x0 = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 2.0]])
    meta = {"impulse_sources": [], "assets": [{"name": "a", "solver": "mpm"}, {"name": "b", "solver": "sph"}],
            "gravity": g.tolist()}
    return Trajectory(meta, x0.astype(np.float32), np.array([2.0, 1.0]), np.array([0, 1], np.int32),
                      np.array([0.01, 0.01]), times=list(t),
                      x=[(x0 + 0.5 * g * ti**2).astype(np.float32) for ti in t],
                      v=[np.tile(v_scale * g * ti, (2, 1)).astype(np.float32) for ti in t], impulses=[np.zeros((0, 3))] * 10)


def test_energy_of_a_free_fall_is_conserved_and_a_made_up_kick_is_caught():
    from raf.metrics.score import energy

    # exact free fall: kinetic energy M g^2 t^2 / 2 equals the potential energy released
    e = energy(falling_trajectory(1.0))
    t_end, m_tot = 0.5, 3.0
    assert abs(e["kinetic_J"][-1] - 0.5 * m_tot * (9.81 * t_end) ** 2) < 1e-3
    assert abs(e["potential_J"][-1] + 0.5 * m_tot * (9.81 * t_end) ** 2) < 1e-3
    assert abs(e["max_rise_fraction"]) < 1e-5  # float32 positions and velocities
    # velocities 10 % too fast: the kinetic energy is 1.21 x what the fall released, a 21 % rise
    k = energy(falling_trajectory(1.1))
    assert abs(k["max_rise_fraction"] - 0.21 / 1.21) < 1e-4
    assert abs(k["by_solver"]["sph"]["max_rise_J"] - 0.21 * 0.5 * 1.0 * (9.81 * t_end) ** 2) < 1e-3
