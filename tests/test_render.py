"""raf-render's rasteriser (raf/render/rasterize.py): one Gaussian against the compositing rule
by hand, two in depth order, and a random degree-3 scene against a brute-force float64 rendering
written here (every Gaussian for every pixel, no tiles and no sort on the device); then the
command on a run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from raf.assets.gaussians import GaussianData
from raf.recoupling.sh import C0
from raf.render.cameras import keyframed, look_at
from raf.render.rasterize import Camera, colours, render

ROOT = Path(__file__).resolve().parent.parent


def _camera(w=64, h=48):
    # at the origin looking along +z; pixel (31, 23) has its centre at the principal point
    return Camera(np.eye(3), np.zeros(3), 80.0, 80.0, 31.5, 23.5, w, h)


def _one(x, colour, opacity, scale=0.01):
    rgb = np.asarray(colour, np.float64)
    return GaussianData.from_activated(np.array([x]), np.full((1, 3), scale), np.array([[1.0, 0, 0, 0]]),
                                       np.array([opacity]), ((rgb - 0.5) / C0)[None])


def test_one_gaussian_at_its_centre_is_alpha_over_the_background():
    """At the pixel under its mean the Gaussian's weight is 1: C = o c + (1 - o) bg."""
    img = render(_one([0, 0, 1.0], [0.9, 0.2, 0.1], 0.7), _camera(), background=(0.0, 0.0, 1.0))
    assert np.allclose(img[23, 31], 0.7 * np.array([0.9, 0.2, 0.1]) + 0.3 * np.array([0, 0, 1.0]), atol=1e-5)
    assert np.allclose(img[0, 0], [0, 0, 1.0], atol=1e-6)  # far from it: the background


def test_the_nearer_gaussian_is_composited_first():
    """Red at 1 m over blue at 2 m, both on the axis: C = o_r r + (1 - o_r) o_b b, whichever is
    listed first."""
    red, blue = _one([0, 0, 1.0], [1, 0, 0], 0.6), _one([0, 0, 2.0], [0, 0, 1], 0.8)
    expect = 0.6 * np.array([1, 0, 0]) + 0.4 * 0.8 * np.array([0, 0, 1])
    for parts in ([red, blue], [blue, red]):
        img = render(GaussianData.concatenate(parts), _camera())
        assert np.allclose(img[23, 31], expect, atol=1e-5)


def _reference(g, cam, bg):
    """Brute force in float64: Gaussians by depth, each over every pixel its 3-sigma footprint's
    tiles touch, with the rasteriser's rules written out again."""
    R, t = cam.R, cam.t
    p = g.means.astype(np.float64) @ R.T + t
    cov, col = g.covariances(), colours(g, cam.centre)
    op = 1 / (1 + np.exp(-g.opacity_logit.astype(np.float64)))
    order = [i for i in np.argsort(p[:, 2]) if p[i, 2] >= 0.01]
    H, W = cam.height, cam.width
    ys, xs = np.mgrid[0:H, 0:W] + 0.5
    C, T, done = np.zeros((H, W, 3)), np.ones((H, W)), np.zeros((H, W), bool)
    for i in order:
        x, y, z = p[i]
        J = np.array([[cam.fx / z, 0, -cam.fx * x / z**2], [0, cam.fy / z, -cam.fy * y / z**2]])
        c2 = J @ R @ cov[i] @ R.T @ J.T + 0.3 * np.eye(2)
        det = np.linalg.det(c2)
        mid = 0.5 * (c2[0, 0] + c2[1, 1])
        r = np.ceil(3 * np.sqrt(mid + np.sqrt(max(0.1, mid * mid - det))))
        u, v = cam.fx * x / z + cam.cx, cam.fy * y / z + cam.cy
        tx = max(int(np.floor((u - r) / 16)), 0), min(int(np.floor((u + r) / 16)) + 1, (W + 15) // 16)
        ty = max(int(np.floor((v - r) / 16)), 0), min(int(np.floor((v + r) / 16)) + 1, (H + 15) // 16)
        if tx[1] <= tx[0] or ty[1] <= ty[0]:
            continue
        inv = np.linalg.inv(c2)
        dx, dy = xs - u, ys - v
        power = -0.5 * (inv[0, 0] * dx * dx + inv[1, 1] * dy * dy) - inv[0, 1] * dx * dy
        a = np.minimum(0.99, op[i] * np.exp(power))
        inside = (xs >= tx[0] * 16) & (xs < tx[1] * 16) & (ys >= ty[0] * 16) & (ys < ty[1] * 16)
        ok = inside & (power <= 0) & (a >= 1 / 255) & ~done
        t_next = T * (1 - a)
        stop = ok & (t_next < 1e-4)
        done |= stop
        ok &= ~stop
        C[ok] += (a * T)[ok, None] * col[i]
        T[ok] = t_next[ok]
    return C + T[..., None] * np.asarray(bg)


def test_a_degree_3_scene_matches_a_brute_force_rendering_above_40_db():
    rng = np.random.default_rng(0)
    n = 400
    q = rng.normal(size=(n, 4))
    g = GaussianData.from_activated(rng.uniform(-0.1, 0.1, (n, 3)), rng.uniform(0.002, 0.02, (n, 3)), q,
                                    rng.uniform(0.2, 0.95, n), rng.normal(0, 0.5, (n, 3)), rng.normal(0, 0.2, (n, 15, 3)))
    cam = look_at([0.35, -0.25, 0.2], [0, 0, 0], fov_deg=40, width=96, height=64)
    img, ref = render(g, cam, (0.1, 0.2, 0.3)), _reference(g, cam, (0.1, 0.2, 0.3))
    psnr = 10 * np.log10(ref.max() ** 2 / ((img - ref) ** 2).mean())
    # the same rules in float64: about 140 dB measured (float32 on the device); a rule that differs
    # (no 0.3 px^2 low-pass, a footprint of the smaller eigenvalue) falls to 40-60 dB
    assert psnr > 90.0, psnr
    # and the view direction matters: the same scene from the opposite side is another image
    back = look_at([-0.35, 0.25, 0.2], [0, 0, 0], fov_deg=40, width=96, height=64)
    assert np.abs(render(g, back, (0.1, 0.2, 0.3)) - img).mean() > 0.01


def test_keyframed_cameras_interpolate_in_time_and_hold_outside():
    keys = [{"time": 0.0, "eye": [1.0, 0.0, 0.0], "target": [0, 0, 0], "fov_deg": 40.0},
            {"time": 1.0, "eye": [3.0, 2.0, 0.0], "target": [0, 0, 1.0], "fov_deg": 60.0}]
    before, mid, after = keyframed(keys, [-1.0, 0.5, 2.0], 64, 48)
    assert np.allclose(before.centre, [1, 0, 0]) and np.allclose(after.centre, [3, 2, 0])
    assert np.allclose(mid.centre, [2, 1, 0])
    # it looks at the interpolated target: (0, 0, 0.5) projects onto the principal point
    p = mid.R @ np.array([0, 0, 0.5]) + mid.t
    assert np.allclose([mid.fx * p[0] / p[2] + mid.cx, mid.fy * p[1] / p[2] + mid.cy], [32, 24], atol=1e-9)
    assert mid.fx == pytest.approx(32 / np.tan(np.radians(25)))  # 50 degrees across 64 px


@pytest.mark.slow
def test_raf_render_turns_a_run_into_frames_and_a_video(tmp_path):
    run = tmp_path / "run"
    bindir = Path(sys.executable).parent
    subprocess.run([str(bindir / "raf-sim"), "scene=gs_drop", "accuracy=draft", "scene.duration=0.1", "output.rerun=false",
                    "output.usd=false", f"hydra.run.dir={run}",
                    "scene.camera_path=[{time: 0.0, eye: [0.4, -0.4, 0.45], target: [0, 0, 0.35]}, "
                    "{time: 0.1, eye: [0.4, 0.4, 0.45], target: [0, 0, 0.33]}]"],
                   cwd=ROOT, check=True, capture_output=True, timeout=600)
    r = subprocess.run([str(bindir / "raf-render"), str(run), str(run), "--width", "160", "--height", "90", "--rerun",
                        "--out", str(tmp_path / "render")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    import imageio.v3 as iio

    frames = sorted((tmp_path / "render").glob("frame_*.png"))
    assert len(frames) == 4
    img = iio.imread(frames[-1])
    assert img.shape == (90, 320, 3)  # two runs side by side
    assert (img < 250).any(axis=2).mean() > 0.01  # the donut is in view on the white background
    assert (tmp_path / "render" / "video.mp4").stat().st_size > 1000
    assert (tmp_path / "render" / "render.rrd").stat().st_size > 1000  # the images, for the recording
    # the scene's own camera path: the frames differ from the orbit's
    r = subprocess.run([str(bindir / "raf-render"), str(run), "--camera", "scene", "--width", "160", "--height", "90",
                        "--no-video", "--out", str(tmp_path / "keyed")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    keyed = iio.imread(sorted((tmp_path / "keyed").glob("frame_*.png"))[-1])
    assert np.abs(keyed.astype(float) - img[:, :160].astype(float)).mean() > 1.0
    bad = subprocess.run([str(bindir / "raf-render"), str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode == 1 and "no Gaussian frames" in bad.stderr
