"""XPBD soft bodies from tetrahedra (raf/solvers/pbd_soft.py, raf/abstraction/tetrahedra.py): the
tetrahedra fill the mesh, the skin is exact under affine motion, the volume holds under an impact,
a squashed block returns to its rest shape, a drop gains no energy, and a config selects it."""

import numpy as np
import pytest
import trimesh
from omegaconf import OmegaConf, open_dict

from raf.abstraction.tetrahedra import bind_to_tets, signed_volume, tetrahedralise
from raf.config import DynamicAssetConfig, validate
from raf.engine.build import build_world
from raf.errors import ConfigError
from raf.solvers.options import Domain, Walls
from raf.solvers.pbd import PBDConfig, PBDSolver
from raf.validation.case import quiet

G = 9.81


def _cube(side=0.06, z=0.2):
    box = trimesh.creation.box(extents=[side] * 3)
    box.apply_translation([0, 0, z])
    return box


def _soft(x, tets, youngs=1.0e5, nu=0.45, iterations=10, gravity=(0, 0, -G), rest=None, plane_z=None):
    n = len(x)
    mass = np.full(n, 1000.0 * abs(signed_volume(x[tets]).sum()) / n)
    pbd = PBDSolver(x, np.zeros_like(x), mass, np.zeros((0, 3), np.int32), np.zeros(n, bool),
                    config=PBDConfig(radius=0.005, iterations=iterations),
                    domain=Domain(lower=[-0.5, -0.5, -0.1], upper=[0.5, 0.5, 0.5]), gravity=list(gravity), device="cpu",
                    walls=Walls(plane_z=plane_z, friction=0.5),
                    soft=(tets, np.full(len(tets), youngs), np.full(len(tets), nu)))
    return pbd, mass


def _shape_error(x, rest):
    """RMS distance to the rest shape after the best rigid alignment (Kabsch), m."""
    a, b = x - x.mean(0), rest - rest.mean(0)
    u, _, vt = np.linalg.svd(a.T @ b)
    r = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    return float(np.sqrt(((a @ r - b) ** 2).sum(1).mean()))


@pytest.mark.parametrize("mesh", ["cube", "lemon"])
def test_tetrahedra_fill_the_mesh_and_the_skin_is_exact_under_affine_motion(mesh):
    """The kept tetrahedra's volumes add up to the mesh's (both are convex here, so exactly, to
    float64 rounding), every one is positively oriented, and the barycentric skin returns the
    render vertices at rest and under any affine map of the particles (to 1e-12 m)."""
    if mesh == "cube":
        m = _cube()
    else:
        from raf.assets.meshes import read_mesh
        from raf.config import resolve_path

        m = read_mesh(resolve_path("assets/meshes/lemon.obj"))
    x, tets = tetrahedralise(m, 0.01, "cpu", mesh)
    vol = signed_volume(x[tets])
    assert (vol > 0).all()
    assert vol.sum() == pytest.approx(m.volume, rel=1e-9)
    skin = bind_to_tets(m, x, tets)
    assert np.abs(skin.skin(x) - m.vertices).max() < 1e-12
    a = np.array([[1.1, 0.2, 0.0], [0.0, 0.9, 0.1], [0.05, 0.0, 1.2]])
    b = np.array([0.1, -0.2, 0.3])
    assert np.abs(skin.skin(x @ a.T + b) - (m.vertices @ a.T + b)).max() < 1e-12


def test_a_soft_block_keeps_its_volume_through_an_impact_and_gains_no_energy():
    """A 6 cm jelly cube (E = 100 kPa, nu = 0.49, 20 iterations) dropped 5 cm onto the ground
    (1 m/s at impact): the volume constraint (the paper's C_vol) holds the total volume within 1 %
    through the impact (measured -0.55 %; -13 % when the ground was only a projection after the
    iterations; -1.4 % from 17 cm), and the mechanical energy never rises above the start
    (float32: 1e-6 of it)."""
    x, tets = tetrahedralise(_cube(z=0.08), 0.01, "cpu", "cube")
    pbd, mass = _soft(x, tets, nu=0.49, iterations=20, plane_z=0.0)
    v0 = signed_volume(x[tets]).sum()
    e0 = (mass * G * x[:, 2]).sum()
    worst, e_max = 0.0, e0
    for k in range(300):  # 0.3 s at the default preset's largest PBD substep: the fall, the impact, the rebound
        pbd.substep(1e-3)
        if k % 2:
            continue
        xx = pbd.x.numpy().astype(np.float64)
        vv = pbd.v.numpy().astype(np.float64)
        worst = max(worst, abs(signed_volume(xx[tets]).sum() / v0 - 1))
        e_max = max(e_max, (mass * (0.5 * (vv**2).sum(1) + G * xx[:, 2])).sum())
    assert xx[:, 2].min() < 0.01  # it reached the ground
    assert worst < 0.01
    assert e_max <= e0 * (1 + 1e-6)


def test_a_squashed_block_returns_to_its_rest_shape():
    """Squashed to 80 % of its height and let go in zero gravity, the cube springs back: its shape,
    aligned rigidly, is within 1 % of the squash's 3.5 mm RMS of its rest shape after 0.5 s (the
    iterations' damping takes the oscillation out: 1e-7 m after 1 s)."""
    rest, tets = tetrahedralise(_cube(), 0.01, "cpu", "cube")
    c = rest.mean(0)
    squashed = c + (rest - c) * np.array([1.0, 1.0, 0.8])
    pbd, _ = _soft(squashed, tets, gravity=(0, 0, 0))
    from raf.solvers.pbd import colour
    from raf.solvers.pbd_soft import SoftTets

    pbd.soft = SoftTets(rest, tets, np.full(len(tets), 1e5), np.full(len(tets), 0.45), "cpu", colour)  # rest: unsquashed
    e_start = _shape_error(squashed, rest)
    for _ in range(250):
        pbd.substep(2e-3)
    assert _shape_error(pbd.x.numpy().astype(np.float64), rest) < 0.01 * e_start


def _jelly_scene(compose_cfg, extra=()):
    cfg = compose_cfg(["scene=block_drop", "accuracy=draft", "~scene.dynamic.block", "scene.duration=0.3", *extra])
    with open_dict(cfg):
        cfg.scene.dynamic = {"jelly": OmegaConf.merge(OmegaConf.structured(DynamicAssetConfig), dict(
            kind="mesh", solver="pbd", source="assets/meshes/lemon.obj", transform={"position": [0.0, 0.0, 0.12]},
            material={"model": "xpbd_soft", "density": 1000.0, "youngs_modulus": 5.0e4, "poisson_ratio": 0.45}))}
    return cfg


def test_a_config_selects_the_pbd_soft_body_and_it_lands_on_the_static_mesh(compose_cfg):
    cfg = _jelly_scene(compose_cfg)
    validate(cfg)
    w = build_world(cfg, log=quiet)
    assert list(w.solvers) == ["pbd"] and "soft_volume" in w.effects
    for _ in range(w.n_steps):
        w.step()
    x, v = w.particle_state()
    # the slab's top is at z = 0.0275; the collision radius (half the PBD spacing, 7.5 mm at draft)
    assert x[:, 2].min() == pytest.approx(0.0275 + 0.5 * 0.015, abs=2e-3)
    # resting on the slab, the ledger closes: M v = J_static + M g t (the pushes inside the
    # iterations are the slab's impulse too; without them the balance was off by 140 %)
    m = w.particles.mass
    led = w.ledger()
    p_now = (m[:, None] * v.astype(np.float64)).sum(0)
    weight_t = m.sum() * G * w.time
    assert np.linalg.norm(p_now - led["static_mesh"] - led["gravity"]) < 1e-3 * weight_t
    bad = _jelly_scene(compose_cfg)
    with open_dict(bad):
        bad.scene.dynamic.jelly.material.model = "fixed_corotated"
    with pytest.raises(ConfigError, match="xpbd_soft"):
        validate(bad)


def test_a_soft_body_and_mpm_conserve_momentum_through_the_grid(compose_cfg, grid_exchange_run):
    """A soft lemon (PBD) thrown at a falling donut (MPM), no static world: the grid exchange is
    internal, so what the PBD side gains the MPM side loses, and P(t) - P(0) = M g t up to the
    domain walls' impulse and float rounding."""
    cfg = compose_cfg(["scene=sauce_on_donut", "accuracy=draft", "~scene.static.table", "~scene.static.plate",
                       "~scene.dynamic.sauce", "scene.dynamic.donut.transform.position=[0.0,0.0,0.25]",
                       "scene.duration=0.1"])
    with open_dict(cfg):
        cfg.scene.dynamic.jelly = OmegaConf.merge(OmegaConf.structured(DynamicAssetConfig), dict(
            kind="mesh", solver="pbd", source="assets/meshes/lemon.obj", velocity=[0.0, 0.0, -2.5],
            transform={"position": [0.03, 0.0, 0.34]},
            material={"model": "xpbd_soft", "density": 1000.0, "youngs_modulus": 5.0e4, "poisson_ratio": 0.45}))
    w = build_world(cfg, log=quiet)
    assert w.couplings == ["mpm_pbd_grid_exchange"]
    # XPBD's velocities are (p - x)/dt of float32 positions, as PBF's (tests/test_pbf.py)
    assert grid_exchange_run(w) < 1e-4


def test_jelly_on_donut_couples_the_soft_body_mpm_and_a_rigid_body_under_every_ablation(compose_cfg):
    """The shipped scene: the PBD jelly, the MPM donut and Newton's ball on the captured table, with
    their couplings named in metrics.json, and each ablation building what it says."""
    w = build_world(compose_cfg(["scene=jelly_on_donut", "accuracy=draft"]), log=quiet)
    assert w.order == ["rigid", "mpm", "pbd"]
    assert w.couplings == ["mpm_pbd_grid_exchange", "body_sdf_impulse_mpm", "body_position_correction_pbd"]
    w.step()
    assert w.ledger()["static_mesh"][2] > 0  # the table and plate carry the donut
    w = build_world(compose_cfg(["scene=jelly_on_donut", "accuracy=draft", "ablation=no_coupling"]), log=quiet)
    assert "mpm_pbd_grid_exchange" not in w.couplings
    w = build_world(compose_cfg(["scene=jelly_on_donut", "accuracy=draft", "ablation=no_static_mesh"]), log=quiet)
    assert w.collider_kind == "ground_plane"
    w = build_world(compose_cfg(["scene=jelly_on_donut", "accuracy=draft", "ablation=no_recoupling"]), log=quiet)
    assert list(w.solvers) == ["rigid", "mpm", "pbd"]
