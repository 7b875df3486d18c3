"""What a run writes opens in other tools: USD (usd-core's own validators), Rerun's own .ply
loader, per-frame .splat and particle .ply files; mesh inputs in every supported format."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from raf.assets.gaussians import read_gaussian_ply
from raf.assets.meshes import read_mesh
from raf.assets.splat_formats import read_gaussians
from raf.io.particles_ply import read_particles_ply
from raf.io.trajectory import Trajectory

WARP_ASSETS = Path(__import__("warp").__file__).parent / "examples" / "assets"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    import sys as _s

    _s.path.insert(0, str(Path(__file__).parent))
    from raf.config import compose

    from raf.runner import run_scene

    d = tmp_path_factory.mktemp("run")
    cfg = compose(["accuracy=draft", "scene.duration=0.1", "output.eval_gaussians=256"])
    run_scene(cfg, d, log=lambda *_: None)
    return d


def usd_errors(stage):
    from pxr import UsdValidation

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    return [e.GetMessage() for e in UsdValidation.ValidationContext(validators).Validate(stage)]


def test_usd_scene_is_valid_and_matches_the_frames(run_dir):
    from pxr import Usd, UsdGeom, UsdVol

    stage = Usd.Stage.Open(str(run_dir / "scene.usdc"))
    # usd-core's own validators (the UsdValidation framework that usdchecker runs): no findings
    assert usd_errors(stage) == []
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetFramesPerSecond() == 30.0 and stage.GetTimeCodesPerSecond() == 30.0
    frames = sorted((run_dir / "frames").glob("donut_*.ply"))
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == len(frames) - 1
    static = UsdGeom.Mesh(stage.GetPrimAtPath("/World/StaticMesh"))
    m = trimesh.load(str(run_dir / "static_mesh.ply"), force="mesh", process=False)
    assert len(static.GetPointsAttr().Get()) == len(m.vertices)
    splats = UsdVol.ParticleField3DGaussianSplat(stage.GetPrimAtPath("/World/Assets/donut"))
    assert splats and splats.GetPositionsAttr().GetNumTimeSamples() == len(frames)
    for k in (0, len(frames) - 1):
        g = read_gaussian_ply(frames[k])
        pos = np.asarray(splats.GetPositionsAttr().Get(k))
        assert np.array_equal(pos, g.means)
        q = np.asarray([[x.GetReal(), *x.GetImaginary()] for x in splats.GetOrientationsAttr().Get(k)])
        assert np.allclose(np.abs((q * g.rotations_wxyz).sum(1)), 1.0, atol=1e-5)
        assert np.allclose(np.asarray(splats.GetScalesAttr().Get(k)), g.scales, rtol=1e-5)
        sh = np.asarray(splats.GetRadianceSphericalHarmonicsCoefficientsAttr().Get(k)).reshape(len(g), -1, 3)
        assert sh.shape[1] == (g.sh_degree + 1) ** 2 and np.allclose(sh[:, 1:], g.sh_rest, atol=1e-6)
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/Particles/donut"))
    assert pts.GetPurposeAttr().Get() == UsdGeom.Tokens.guide


def test_usd_validation_can_fail():
    """The validators do find problems: a stage without up axis / units metadata is flagged."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.Mesh.Define(stage, "/M")
    assert usd_errors(stage)


def test_usd_points_fallback(tmp_path):
    from pxr import Usd, UsdGeom

    from raf.assets.synthetic import sphere
    from raf.io.usd_export import UsdSceneWriter

    g = sphere(n_surface=300, n_interior=20)
    w = UsdSceneWriter(tmp_path / "s.usda", 24.0, gaussians_as="points")
    w.gaussians("ball", 0, g)
    w.gaussians("ball", 1, g)
    w.close()
    stage = Usd.Stage.Open(str(tmp_path / "s.usda"))
    assert usd_errors(stage) == []
    p = UsdGeom.Points(stage.GetPrimAtPath("/World/Assets/ball"))
    api = UsdGeom.PrimvarsAPI(p)
    assert len(api.GetPrimvar("orientations").Get(1)) == len(g)
    assert np.allclose(np.asarray(api.GetPrimvar("scales").Get(1)), g.scales, rtol=1e-5)
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


def test_usd_meshes_fluids_and_bodies(tmp_path):
    """The exporter's other prim kinds (used by mesh, fluid and rigid-body assets) validate and
    hold what was written."""
    from pxr import Gf, Usd, UsdGeom

    from raf.io.usd_export import UsdSceneWriter

    box = trimesh.creation.box()
    w = UsdSceneWriter(tmp_path / "s.usda", 30.0)
    for k in range(3):
        w.mesh("cloth", k, box.vertices + [0, 0, 0.1 * k], box.faces)
        w.fluid("water", k, np.random.default_rng(k).random((50, 3)), 0.01)
        w.body("cube", k, [0.0, 0.0, 0.1 * k], [np.cos(0.1 * k), 0.0, 0.0, np.sin(0.1 * k)])
    w.close()
    stage = Usd.Stage.Open(str(tmp_path / "s.usda"))
    assert usd_errors(stage) == []
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Meshes/cloth"))
    assert np.allclose(np.asarray(mesh.GetPointsAttr().Get(2)), box.vertices + [0, 0, 0.2], atol=1e-6)
    assert len(UsdGeom.Points(stage.GetPrimAtPath("/World/Fluids/water")).GetPointsAttr().Get(1)) == 50
    xf = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Bodies/cube"))
    m = xf.ComputeLocalToWorldTransform(Usd.TimeCode(2))
    assert np.allclose(np.asarray(m.ExtractTranslation()), [0, 0, 0.2], atol=1e-6)
    r = Gf.Rotation(m.ExtractRotationQuat())
    assert abs(r.GetAngle() - np.degrees(0.4)) < 1e-3 and np.allclose(np.asarray(r.GetAxis()), [0, 0, 1], atol=1e-5)


def test_per_frame_splat_and_particle_files(run_dir):
    traj = Trajectory.load(run_dir)
    frames = sorted((run_dir / "frames").glob("donut_*.splat"))
    assert len(frames) == len(traj.times)
    g = read_gaussians(frames[-1])
    ply = read_gaussian_ply(frames[-1].with_suffix(".ply"))
    assert len(g) == len(ply) and np.array_equal(g.means, ply.means)
    parts = sorted((run_dir / "frames").glob("particles_*.ply"))
    assert len(parts) == len(traj.times)
    x, v, aid, radius = read_particles_ply(parts[-1])
    assert np.array_equal(x, traj.x[-1]) and np.array_equal(v, traj.v[-1])
    assert np.array_equal(aid, traj.asset_id) and np.allclose(radius, 0.5 * traj.spacing[aid])


def _rerun_columns(tmp_path, ply: Path) -> str:
    rrd = tmp_path / "loaded.rrd"
    code = ("import rerun as rr, sys; r = rr.RecordingStream('t', recording_id='x'); r.save(sys.argv[2]); "
            "r.log_file_from_path(sys.argv[1]); r.flush(); r.disconnect()")
    subprocess.run([sys.executable, "-c", code, str(ply), str(rrd)], check=True, timeout=120)
    rerun = Path(sys.executable).parent / "rerun"
    return subprocess.run([str(rerun), "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=120).stdout


def test_rerun_loads_our_3dgs_frames_as_splats(run_dir, tmp_path):
    frame = sorted((run_dir / "frames").glob("donut_*.ply"))[-1]
    out = _rerun_columns(tmp_path, frame)
    for col in ("GaussianSplats3D:centers", "GaussianSplats3D:scales", "GaussianSplats3D:quaternions",
                "GaussianSplats3D:sh_coefficients"):
        assert col in out, col
    # control: Rerun's loader does not call an ordinary mesh .ply a splat file
    mesh_ply = tmp_path / "box.ply"
    trimesh.creation.box().export(str(mesh_ply))
    assert "GaussianSplats3D" not in _rerun_columns(tmp_path, mesh_ply)


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "off", "glb"])
def test_mesh_formats(tmp_path, ext):
    box = trimesh.creation.box(extents=[1.0, 2.0, 3.0])
    p = tmp_path / f"box.{ext}"
    box.export(str(p))
    m = read_mesh(p)
    assert len(m.faces) == 12 and m.is_watertight
    ext_xyz = np.ptp(m.vertices, axis=0)
    # glTF is y-up by specification: its y becomes RAF's z
    want = [1.0, 3.0, 2.0] if ext == "glb" else [1.0, 2.0, 3.0]
    assert np.allclose(ext_xyz, want)


@pytest.mark.parametrize("name", ["bear.usd", "bunny.usd"])
def test_usd_meshes_shipped_with_warp(name):
    path = WARP_ASSETS / name
    if not path.is_file():
        pytest.skip(f"{path} not shipped by this warp-lang")
    m = read_mesh(path)
    assert m.is_watertight and len(m.faces) > 1000
    # both stages are y-up: after conversion the animal stands along +z
    ext = np.ptp(m.vertices, axis=0)
    assert m.bounds[0][2] > -0.1 * ext[2] and ext[2] > 0.9 * ext.min()


def test_usd_mesh_as_a_static_source(tmp_path):
    from types import SimpleNamespace as NS

    from raf.abstraction.static_world import compose_static_mesh

    path = WARP_ASSETS / "bunny.usd"
    if not path.is_file():
        pytest.skip("bunny.usd not shipped by this warp-lang")
    src = {"bunny": NS(kind="mesh", path=str(path), transform=NS(position=[0, 0, 0], rotation_deg=[0, 0, 0], scale=0.1))}
    m = compose_static_mesh(src, "cpu")
    assert m.is_watertight and np.ptp(m.vertices, axis=0).max() < 0.3
