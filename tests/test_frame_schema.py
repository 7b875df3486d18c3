"""A simulated frame keeps every property of its input file: normals (turned with the Gaussian),
every SH band and any extra per-Gaussian property, so a frame sequence is a drop-in replacement
for the input."""

import numpy as np
import warp as wp
from plyfile import PlyData

from raf.abstraction.particles import bind_gaussians
from raf.assets.gaussians import GaussianData, read_gaussian_ply, write_gaussian_ply
from raf.assets.synthetic import sphere
from raf.recoupling.gaussians import GaussianRecoupler


def recoupled_normals(a_mat: np.ndarray, normals: np.ndarray) -> np.ndarray:
    g = sphere(seed=3)
    g.normals = normals.astype(np.float32)
    xp = np.random.default_rng(0).uniform(-0.06, 0.06, size=(400, 3))
    rc = GaussianRecoupler(bind_gaussians(g, xp, 0, 8, 0.01, "nearest", 0.005), xp, "cpu")
    d = rc.deform(wp.array((xp @ a_mat.T).astype(np.float32), dtype=wp.vec3),
                  wp.array(np.tile(a_mat, (len(xp), 1, 1)).astype(np.float32), dtype=wp.mat33),
                  wp.array(np.arange(len(xp), dtype=np.int32), dtype=int))
    return rc.gaussians(d).normals


def test_normals_turn_with_the_rotation_of_the_deformation():
    n = len(sphere(seed=3))
    normals = np.random.default_rng(1).normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    # a rigid rotation of 40 degrees about z: every normal turns by it
    c, s = np.cos(np.radians(40)), np.sin(np.radians(40))
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    assert np.allclose(recoupled_normals(rot, normals), normals @ rot.T, atol=1e-5)
    # a stretch and shear: normals turn by polar(A) (the rotation the SH and orientations get), not by A
    a_mat = np.array([[1.3, 0.2, 0.0], [-0.1, 0.8, 0.3], [0.05, 0.0, 1.1]])
    u, _, vt = np.linalg.svd(a_mat)
    got = recoupled_normals(a_mat, normals)
    assert np.allclose(got, normals @ (u @ vt).T, atol=1e-5)
    assert np.allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-5)


def test_a_degree_3_file_with_normals_and_an_extra_property_keeps_its_schema(compose_cfg, tmp_path):
    rng = np.random.default_rng(2)
    n = 600
    g = GaussianData.from_activated(rng.normal(0.0, 0.015, (n, 3)), np.full((n, 3), 0.006),
                                    np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), np.full(n, 0.9), rng.normal(0, 0.3, (n, 3)),
                                    sh_rest=rng.normal(0, 0.1, (n, 15, 3)), normals=np.tile([0.0, 0.0, 1.0], (n, 1)))
    g.extra = {"f_label": np.arange(n, dtype=np.float32)}
    src = tmp_path / "in.ply"
    write_gaussian_ply(src, g)
    names_in = [p.name for p in PlyData.read(str(src))["vertex"].properties]
    assert len(names_in) == 3 + 3 + 3 + 45 + 1 + 3 + 4 + 1  # xyz, normals, dc, rest, opacity, scales, rot, label
    # the round trip through RAF's reader and writer is exact
    again = tmp_path / "again.ply"
    write_gaussian_ply(again, read_gaussian_ply(src))
    assert again.read_bytes() == src.read_bytes()
    from raf.runner import run_scene

    cfg = compose_cfg(["accuracy=draft", "scene.duration=0.1", f"scene.dynamic.donut.source={src}", "output.rerun=false",
                       "output.usd=false", "output.export_splat=false"])
    run_scene(cfg, tmp_path / "run", log=lambda *_: None)
    frame = PlyData.read(str(tmp_path / "run" / "frames" / "donut_00003.ply"))["vertex"]
    assert [p.name for p in frame.properties] == names_in
    # the label rides along unchanged; the normals stay unit vectors
    assert np.array_equal(np.asarray(frame["f_label"]), np.arange(n, dtype=np.float32))
    nrm = np.stack([np.asarray(frame[k]) for k in ("nx", "ny", "nz")], 1)
    assert np.allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-5)
