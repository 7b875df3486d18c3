"""Mesh soft bodies: particles inside a watertight mesh, and the skin that brings them back."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from raf.abstraction.meshes import bind_skin, particles_in_mesh
from raf.errors import AssetError
from raf.engine.build import build_world
from raf.engine.world import World


def quiet(*_):
    pass


@pytest.fixture(scope="module")
def ellipsoid():
    m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    m.apply_scale([0.05, 0.035, 0.03])
    x, vol = particles_in_mesh(m, 0.01, 0.005, 0, "cpu", "test")
    return m, x, vol


def test_particles_fill_the_mesh(ellipsoid):
    m, x, vol = ellipsoid
    assert vol == pytest.approx(4 / 3 * np.pi * 0.05 * 0.035 * 0.03, rel=0.02)  # icosphere vs the true ellipsoid
    r = (x / [0.05, 0.035, 0.03]) ** 2
    assert np.all(r.sum(1) < 1.0 + 1e-6)  # all inside
    assert len(x) > 8 * vol / 0.01**3 * 0.5  # ~8 per cell (r_min = dx/2)


def test_skin_is_exact_at_rest_and_under_rigid_motion(ellipsoid):
    m, x, _ = ellipsoid
    sk = bind_skin(m, x, k=8)
    assert np.allclose(sk.weight.sum(1), 1.0, atol=1e-9)
    # at rest the skinned mesh is the template (to float64 rounding)
    assert np.abs(sk.skin(x) - m.vertices).max() < 1e-10
    # a rigid motion of the particles moves the skin by the same motion
    r = Rotation.from_euler("xyz", [30, -50, 110], degrees=True).as_matrix()
    t = np.array([0.3, -0.2, 1.1])
    assert np.abs(sk.skin(x @ r.T + t) - (m.vertices @ r.T + t)).max() < 1e-10
    # and so does any affine map (a shear and a stretch)
    a = np.array([[1.2, 0.3, 0.0], [0.0, 0.9, 0.1], [0.05, 0.0, 1.1]])
    assert np.abs(sk.skin(x @ a.T) - m.vertices @ a.T).max() < 1e-10


def test_open_mesh_is_an_error():
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    m.update_faces(np.arange(len(m.faces)) != 0)  # a hole
    with pytest.raises(AssetError, match="scene.dynamic.jelly.*not watertight"):
        particles_in_mesh(m, 0.01, 0.005, 0, "cpu", "scene.dynamic.jelly")


def test_mesh_soft_body_drops_and_its_skin_follows(compose_cfg):
    """The shipped lemon mesh, scaled 2x, as an elastic MPM body dropped on block_drop's slab (it
    bounces: an undamped elastic ball). Every frame the skinned mesh follows the particles (its
    lowest vertex within one particle spacing of the lowest particle) and keeps its volume within
    10 % (the impact squashes it); it reaches the slab and never goes through it."""
    cfg = compose_cfg(["scene=block_drop", "accuracy=draft", "scene.dynamic.block.kind=mesh",
                       "scene.dynamic.block.source=assets/meshes/lemon.obj", "scene.dynamic.block.transform.scale=2.0",
                       "scene.duration=0.5"])
    w = build_world(cfg, log=quiet)
    sk = w.skins["block"]
    vol0 = trimesh.Trimesh(sk.rest_vertices, sk.faces).volume
    spacing = w.particles.assets[0].spacing
    lowest = []
    for _ in range(w.n_steps):
        w.step()
        x, _ = w.particle_state()
        verts = sk.skin(x.astype(np.float64))
        assert np.isfinite(verts).all()
        assert abs(verts[:, 2].min() - x[:, 2].min()) < spacing
        assert trimesh.Trimesh(verts, sk.faces).volume == pytest.approx(vol0, rel=0.10)
        lowest.append(verts[:, 2].min())
    assert 0.0275 - 1e-3 < min(lowest) < 0.0275 + w.dx


def test_mesh_soft_body_run_exports_the_skinned_mesh(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    run = tmp_path / "run"
    r = subprocess.run([str(Path(sys.executable).parent / "raf-sim"), "scene=block_drop", "accuracy=draft",
                        "scene.dynamic.block.kind=mesh", "scene.dynamic.block.source=assets/meshes/pear.obj",
                        "scene.duration=0.2", f"hydra.run.dir={run}"], cwd=root, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    template = trimesh.load(str(root / "assets" / "meshes" / "pear.obj"), force="mesh", process=False)
    f0 = trimesh.load(str(run / "frames" / "block_00000.ply"), force="mesh", process=False)
    f4 = trimesh.load(str(run / "frames" / "block_00004.ply"), force="mesh", process=False)
    assert len(f4.vertices) == len(template.vertices) and np.array_equal(f4.faces, template.faces)
    # frame 0 is the template where the scene put it (block_drop's position), frame 4 has fallen
    assert np.abs(np.asarray(f0.vertices) - (np.asarray(template.vertices) + [0, 0, 0.15])).max() < 1e-6
    assert np.asarray(f4.vertices)[:, 2].mean() < np.asarray(f0.vertices)[:, 2].mean() - 0.02
    from pxr import Usd

    assert Usd.Stage.Open(str(run / "scene.usdc")).GetPrimAtPath("/World/Meshes/block").IsValid()
