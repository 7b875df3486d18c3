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
from raf.render.rasterize import Camera, colours, project, render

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


def _composite_over(C, T, done, a, ok, colour):
    """One Gaussian behind what is composited (C, transmittance T, pixels ``done``) where ``ok``:
    the 3DGS rule, a pixel stops before the Gaussian that would take T below 1e-4."""
    t_next = T * (1 - a)
    stop = ok & (t_next < 1e-4)
    done |= stop
    ok = ok & ~stop
    C[ok] += (a * T)[ok, None] * colour
    T[ok] = t_next[ok]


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
        jx = z * np.clip(x / z, -(cam.cx + 0.15 * W) / cam.fx, (W - cam.cx + 0.15 * W) / cam.fx)
        jy = z * np.clip(y / z, -(cam.cy + 0.15 * H) / cam.fy, (H - cam.cy + 0.15 * H) / cam.fy)
        J = np.array([[cam.fx / z, 0, -cam.fx * jx / z**2], [0, cam.fy / z, -cam.fy * jy / z**2]])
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
        _composite_over(C, T, done, a, inside & (power <= 0) & (a >= 1 / 255) & ~done, col[i])
    return C + T[..., None] * np.asarray(bg)


def _psnr(img, ref):
    return 10 * np.log10(ref.max() ** 2 / ((img - ref) ** 2).mean())


def _random_scene(n=400, spread=0.1):
    """``n`` degree-3 Gaussians in a cube of half-width ``spread`` m, seen from 0.47 m."""
    rng = np.random.default_rng(0)
    q = rng.normal(size=(n, 4))
    g = GaussianData.from_activated(rng.uniform(-spread, spread, (n, 3)), rng.uniform(0.002, 0.02, (n, 3)), q,
                                    rng.uniform(0.2, 0.95, n), rng.normal(0, 0.5, (n, 3)), rng.normal(0, 0.2, (n, 15, 3)))
    return g, look_at([0.35, -0.25, 0.2], [0, 0, 0], fov_deg=40, width=96, height=64)


def test_a_degree_3_scene_matches_a_brute_force_rendering_above_40_db():
    g, cam = _random_scene()
    img, ref = render(g, cam, (0.1, 0.2, 0.3)), _reference(g, cam, (0.1, 0.2, 0.3))
    psnr = _psnr(img, ref)
    # the same rules in float64: about 140 dB measured (float32 on the device); a rule that differs
    # (no 0.3 px^2 low-pass, a footprint of the smaller eigenvalue) falls to 40-60 dB
    assert psnr > 90.0, psnr
    # and the view direction matters: the same scene from the opposite side is another image
    back = look_at([-0.35, 0.25, 0.2], [0, 0, 0], fov_deg=40, width=96, height=64)
    assert np.abs(render(g, back, (0.1, 0.2, 0.3)) - img).mean() > 0.01


def _gsplat_rendering(g, cam, bg):
    """The image by gsplat's pure-PyTorch reference functions (gsplat.cuda._torch_impl, float64):
    its covariances from quaternion and scale, its EWA projection (0.3 px^2 low-pass, near plane
    0.01 m), its degree-3 SH; composited here front to back over every pixel by the rule of the
    3DGS papers' CUDA rasteriser (gsplat's own compositing needs CUDA). Returns the image and
    gsplat's projection."""
    import torch
    from gsplat.cuda import _torch_impl as ref

    T = lambda a: torch.tensor(np.asarray(a, np.float64), dtype=torch.float64)
    covars, _ = ref._quat_scale_to_covar_preci(T(g.quats_wxyz), T(np.exp(g.log_scales)), compute_preci=False)
    view = torch.eye(4, dtype=torch.float64)
    view[:3, :3], view[:3, 3] = T(cam.R), T(cam.t)
    K = T([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]])
    radii, mean2d, depth, conic, _ = ref._fully_fused_projection(T(g.means), covars, view[None], K[None],
                                                                 cam.width, cam.height, eps2d=0.3, near_plane=0.01)
    mean2d, depth, conic, radii = mean2d[0].numpy(), depth[0].numpy(), conic[0].numpy(), radii[0].numpy()
    coeffs = T(np.concatenate([g.sh_dc[:, None, :], g.sh_rest], axis=1))
    rgb = ref._spherical_harmonics(3, T(g.means) - T(cam.centre), coeffs).numpy()
    rgb = np.maximum(rgb + 0.5, 0.0)
    op = 1 / (1 + np.exp(-g.opacity_logit.astype(np.float64)))
    ys, xs = np.mgrid[0 : cam.height, 0 : cam.width] + 0.5
    C, Tr, done = np.zeros((cam.height, cam.width, 3)), np.ones((cam.height, cam.width)), np.zeros(xs.shape, bool)
    for i in np.argsort(depth):
        if not (radii[i] > 0).all():
            continue
        dx, dy = xs - mean2d[i, 0], ys - mean2d[i, 1]
        power = -0.5 * (conic[i, 0] * dx * dx + conic[i, 2] * dy * dy) - conic[i, 1] * dx * dy
        a = np.minimum(0.99, op[i] * np.exp(power))
        _composite_over(C, Tr, done, a, (power <= 0) & (a >= 1 / 255) & ~done, rgb[i])
    return C + Tr[..., None] * np.asarray(bg), {"mean2d": mean2d, "conic": conic, "depth": depth, "colour": rgb}


def test_projection_colours_and_image_match_gsplats_reference_functions():
    """An independent implementation: gsplat 1.5's pure-PyTorch functions. Half the Gaussians of
    a 0.4 m cube are off the 96 x 64 image or on its edge, so the Jacobian's clamp to the view
    counts too."""
    pytest.importorskip("torch")
    pytest.importorskip("gsplat.cuda._torch_impl")
    g, cam = _random_scene(spread=0.2)
    bg = (0.1, 0.2, 0.3)
    img, (ref, theirs) = render(g, cam, bg), _gsplat_rendering(g, cam, bg)
    ours = project(g, cam)
    drawn = ours["drawn"]
    assert 0.3 < drawn.mean() < 0.95  # the scene reaches past the image's edges
    # float32 on the device against float64: pixel positions to 1e-3 px, conics to 1e-4 relative
    assert np.abs(ours["mean2d"][drawn] - theirs["mean2d"][drawn]).max() < 1e-3
    assert np.allclose(ours["conic"][drawn], theirs["conic"][drawn], rtol=1e-4, atol=1e-4 * np.abs(theirs["conic"]).max())
    assert np.allclose(ours["depth"][drawn], theirs["depth"][drawn], rtol=1e-6)
    assert np.allclose(colours(g, cam.centre), theirs["colour"], atol=1e-9)  # both in float64
    # the images differ where a Gaussian's 3-sigma tile cover cuts off its faint rim (the tiled
    # rasteriser's rule, which this dense composite does not apply): 40 dB is the floor the 3DGS
    # field asks of a re-implementation
    psnr = _psnr(img, ref)
    assert psnr > 40.0, psnr


def test_surface_splats_close_a_square_and_follow_its_vertices():
    """A 0.2 m square face-on from 1 m: its splats cover the square's projected area (no holes)
    and nothing beyond a splat's width outside it; moved vertices carry the samples along."""
    from raf.render.splats import SurfaceSamples

    v = np.array([[-0.1, -0.1, 1.0], [0.1, -0.1, 1.0], [0.1, 0.1, 1.0], [-0.1, 0.1, 1.0]])
    f = np.array([[0, 2, 1], [0, 3, 2]])  # facing the camera at the origin (normal along -z)
    samples = SurfaceSamples.on(v, f, 0.01)
    assert len(samples.face) == 400  # one per spacing^2 of its 0.04 m^2
    g = samples.splats(v, f, [1.0, 0.0, 0.0], eye=[0, 0, 0])
    assert len(g) == 400 and np.allclose(g.means[:, 2], 1.0)
    cam = Camera(np.eye(3), np.zeros(3), 200.0, 200.0, 40.0, 40.0, 80, 80)  # the square: pixels 20-60
    img = render(g, cam, background=(0.0, 0.0, 1.0))
    inside, outside = img[24:56, 24:56], img[:, :10]
    assert (inside[..., 2] < 0.05).all() and (inside[..., 0] > 0.3).all()
    assert (outside[..., 2] > 0.99).all()
    assert len(samples.splats(v, f, [1.0, 0, 0], eye=[0, 0, 2.0])) == 0  # seen from behind: culled
    moved = samples.splats(v + [0.0, 0.0, 0.5], f, [1.0, 0, 0])
    assert np.allclose(moved.means, g.means + [0.0, 0.0, 0.5], atol=1e-6)


def test_static_splats_in_front_of_what_moves_are_ghosted():
    from raf.render.splats import ghost_occluders, particle_splats

    cam = Camera(np.eye(3), np.zeros(3), 100.0, 100.0, 32.0, 32.0, 64, 64)
    moving = particle_splats(np.array([[0.0, 0.0, 1.0]]), np.array([0.01]), [0.2, 0.45, 0.85])
    assert np.allclose(moving.scales, 0.008)
    static = particle_splats(np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 2.0], [0.2, 0.2, 0.5]]), np.full(3, 0.01), [1, 1, 1])
    opacity = 1 / (1 + np.exp(-ghost_occluders(static, moving, cam).opacity_logit))
    # in front and over it: faint; behind it, or in front but off to the side: as they were
    assert np.allclose(opacity, [0.06, 0.9, 0.9], atol=1e-6)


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
    assert bad.returncode == 1 and "no frames to draw" in bad.stderr


@pytest.mark.slow
def test_raf_render_draws_a_fluid_run_and_its_static_mesh(tmp_path):
    """A run with no Gaussians at all: the fluid as particle splats, the bowl and table from the
    static collision mesh; two runs that differ in one override are labelled with it."""
    bindir = Path(sys.executable).parent
    runs = []
    for v in ("0.001", "0.002"):
        run = tmp_path / f"run_{v}"
        subprocess.run([str(bindir / "raf-sim"), "scene=fluid_in_bowl", "accuracy=draft", "scene.duration=0.1",
                        f"scene.dynamic.water.material.viscosity={v}", "output.rerun=false", "output.usd=false",
                        f"hydra.run.dir={run}"], cwd=ROOT, check=True, capture_output=True, timeout=600)
        runs.append(str(run))
    out = tmp_path / "render"
    r = subprocess.run([str(bindir / "raf-render"), *runs, "--width", "160", "--height", "90", "--no-video",
                        "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    import imageio.v3 as iio

    img = iio.imread(sorted(out.glob("frame_*.png"))[-1]).astype(float)
    blue = (img[..., 2] > img[..., 0] + 60)  # the fluid's colour, (0.20, 0.45, 0.85)
    grey = (np.abs(img[..., 0] - img[..., 2]) < 20) & (img[..., 0] < 235)  # the static mesh's
    assert blue[:, :160].any() and blue[:, 160:].any() and grey.mean() > 0.2
    bare = subprocess.run([str(bindir / "raf-render"), runs[0], "--width", "160", "--height", "90", "--no-video",
                           "--static-mesh", "off", "--out", str(tmp_path / "bare")], capture_output=True, text=True)
    assert bare.returncode == 0, bare.stderr
    lone = iio.imread(sorted((tmp_path / "bare").glob("frame_*.png"))[-1]).astype(float)
    assert ((np.abs(lone[..., 0] - lone[..., 2]) < 20) & (lone[..., 0] < 235)).mean() < 0.01
    # the labels: what differs between the two runs, drawn in the top-left corner of each panel
    from raf.render.cli import panel_labels

    assert panel_labels([Path(x) for x in runs], "auto") == ["viscosity=0.001", "viscosity=0.002"]
    assert (img[:12, :60] < 100).any() and (img[:12, 160:220] < 100).any()
    assert not (lone[:12, :60] < 100).any()  # one run: no label
