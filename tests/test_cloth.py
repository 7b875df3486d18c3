"""XPBD cloth: stretch under its own weight, momentum and energy, a sharp edge, and the
cloth_on_statue scene with its ablation."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from raf.engine.build import build_world
from raf.engine.world import World

ROOT = Path(__file__).resolve().parent.parent
G = 9.81


def quiet(*_):
    pass


def cloth_cfg(compose_cfg, extra=()):
    return compose_cfg(["scene=cloth_on_statue", "~scene.static.statue"] + list(extra))


def energy(w):
    x, v = w.particle_state()
    m = w.particles.mass
    return float((0.5 * m * (v.astype(np.float64) ** 2).sum(1)).sum() + (m * G * x[:, 2]).sum())


def test_hanging_cloth_stretch_at_default_accuracy(compose_cfg):
    """A 0.3 m square cloth hanging from its top edge (pinned along it), default accuracy (1 cm
    vertex spacing, 10 XPBD iterations): after 1 s no edge is more than 2 % longer than at rest
    (the target is a stated percentage; measured 0.5 % max here)."""
    top = [[round(float(x), 4), 0.0, 0.45] for x in np.linspace(-0.15, 0.15, 31)]
    w = build_world(cloth_cfg(compose_cfg, ["scene.dynamic.cloth.size=[0.3,0.3,0.0]",
                                            "scene.dynamic.cloth.transform.position=[0.0,0.0,0.3]",
                                            "scene.dynamic.cloth.transform.rotation_deg=[90.0,0.0,0.0]",
                                            f"scene.dynamic.cloth.pin_points={top}", "scene.dynamic.cloth.pin_radius=0.004",
                                            "scene.duration=1.0"]), log=quiet)
    pbd = w.solvers["pbd"]
    assert int((pbd.w.numpy() == 0).sum()) == 31
    for _ in range(w.n_steps):
        w.step()
    s = pbd.strain()
    assert s.max() < 0.02
    assert np.abs(pbd.v.numpy()).max() < 0.05  # it has come to rest
    x = pbd.x.numpy()
    assert x[:, 2].min() == pytest.approx(0.15, abs=0.01)  # hangs down its full length


def test_falling_cloth_on_the_floor_closes_the_ledger_and_loses_energy(compose_cfg):
    """Dropped flat on the floor: P(t) - P(0) = J_gravity + J_floor (all of the cloth's external
    impulses), and KE + PE never grows (XPBD constraints and inelastic contact only dissipate)."""
    w = build_world(cloth_cfg(compose_cfg, ["accuracy=draft", "scene.dynamic.cloth.transform.position=[0.0,0.0,0.1]",
                                            "scene.duration=0.4"]), log=quiet)
    e = [energy(w)]
    for _ in range(w.n_steps):
        w.step()
        e.append(energy(w))
    assert np.all(np.diff(e) <= 1e-6 * e[0])
    x, v = w.particle_state()
    p = (w.particles.mass[:, None] * v.astype(np.float64)).sum(0)
    j = sum(w.ledger().values())
    mg_t = w.particles.mass.sum() * G * w.time
    assert np.linalg.norm(p - j) < 1e-4 * mg_t
    assert np.allclose(x[:, 2], 0.0075, atol=1e-3)  # flat on the floor at its collision radius


def test_cloth_on_a_sharp_edge_stays_stable_and_outside(compose_cfg):
    """A cloth dropped across a 2 mm knife edge (much thinner than its 15 mm vertex spacing at draft):
    finite, no vertex inside the edge's box, energy does not grow."""
    from omegaconf import open_dict

    from raf.config import StaticSourceConfig, TransformConfig

    cfg = cloth_cfg(compose_cfg, ["accuracy=draft", "scene.dynamic.cloth.transform.position=[0.0,0.0,0.3]",
                                  "scene.duration=0.6"])
    with open_dict(cfg.scene.static):
        cfg.scene.static["knife"] = StaticSourceConfig(kind="box", size=[0.002, 0.6, 0.2],
                                                       transform=TransformConfig(position=[0.0, 0.0, 0.1]))
    w = build_world(cfg, log=quiet)
    e0 = energy(w)
    for _ in range(w.n_steps):
        w.step()
        x, _ = w.particle_state()
        inside = (np.abs(x[:, 0]) < 0.001) & (x[:, 2] < 0.2) & (np.abs(x[:, 1]) < 0.3)
        assert np.isfinite(x).all() and not inside.any()
    assert energy(w) <= e0


def run(tmp_path, name, *over):
    run_dir = tmp_path / name
    r = subprocess.run([str(Path(sys.executable).parent / "raf-sim"), "scene=cloth_on_statue", "accuracy=draft",
                        f"hydra.run.dir={run_dir}", *over], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    from raf.io.trajectory import Trajectory

    return json.loads((run_dir / "metrics.json").read_text()), Trajectory.load(run_dir), run_dir


@pytest.mark.slow
def test_cloth_on_statue_drapes_and_the_ablation_falls_through(tmp_path):
    m, t, run_dir = run(tmp_path, "none")
    assert m["solvers"] == ["pbd"] and "cloth_bending" in m["effects"]
    assert m["penetration"]["max_m"] < 1e-3  # never inside the statue or the floor
    i = int(np.argmin(np.abs(np.array(t.times) - 0.5)))
    # 0.5 s: it lies over the statue (0.30 m tall), most of it held well above the floor
    assert (t.x[i][:, 2] > 0.05).mean() > 0.7 and t.x[i][:, 2].max() > 0.25
    # and it slides off: by 1.5 s most of it has reached the floor
    assert (t.x[-1][:, 2] > 0.05).mean() < (t.x[i][:, 2] > 0.05).mean() - 0.3
    assert (run_dir / "frames" / "cloth_00045.ply").is_file()
    from pxr import Usd

    stage = Usd.Stage.Open(str(run_dir / "scene.usdc"))
    assert stage.GetPrimAtPath("/World/Meshes/cloth").IsValid()
    # no_static_mesh: the statue is not there for the cloth; it lands flat on the ideal plane
    m, t, _ = run(tmp_path, "plane", "ablation=no_static_mesh")
    assert m["penetration"]["max_m"] > 0.05  # the scorer, against the real M_static, sees it inside the statue
    assert np.all(t.x[i][:, 2] < 0.03)


def test_cloth_and_mpm_exchange_momentum_through_the_grid(compose_cfg):
    """A cloth thrown down onto an elastic MPM block, no static world and no gravity: the grid
    exchange's two sides cancel to float precision and the total momentum stays what it was."""
    from omegaconf import OmegaConf, open_dict

    from raf.config import DynamicAssetConfig

    cfg = compose_cfg(["scene=block_drop", "accuracy=draft", "~scene.static.slab", "scene.gravity=[0.0,0.0,0.0]",
                       "scene.duration=0.15", "scene.dynamic.block.transform.position=[0.0,0.0,0.15]"])
    with open_dict(cfg):
        cfg.scene.dynamic["sheet"] = OmegaConf.merge(OmegaConf.structured(DynamicAssetConfig), dict(
            kind="cloth", solver="pbd", size=[0.12, 0.12, 0.0], transform={"position": [0.0, 0.0, 0.22]},
            velocity=[0.0, 0.0, -1.5], material={"model": "xpbd_cloth", "areal_density": 2.0}))
    w = build_world(cfg, log=quiet)
    assert w.couplings[0] == "mpm_pbd_grid_exchange" and w.order == ["mpm", "pbd"]

    def momentum():
        _, v = w.particle_state()
        return (w.particles.mass[:, None] * v.astype(np.float64)).sum(0)

    p0 = momentum()
    for _ in range(w.n_steps):
        w.step()
    ci = w.coupling_objects["grid_exchange"].impulses()
    exchanged = np.linalg.norm(ci["to_particles"])
    assert exchanged > 0.2 * np.linalg.norm(p0)  # the block stopped a good part of the cloth's momentum
    assert np.linalg.norm(ci["to_mpm"] + ci["to_particles"]) < 1e-6 * exchanged
    # float32 velocities summed over ~1e3 particles and ~100 substeps: 1e-4 of the initial momentum
    assert np.linalg.norm(momentum() - p0 - w.ledger()["domain_walls"]) < 1e-4 * np.linalg.norm(p0)


def test_rigid_ball_is_caught_by_a_cloth_hammock(compose_cfg):
    """Two-way rigid-cloth coupling by position correction: a 295 g ball dropped into a light cloth
    (44 g) pinned at its four corners. Inside the XPBD iterations the vertices are pushed out of the
    ball and the ball back by its inverse-mass share, and it takes that as its reaction, so the cloth
    catches it and throws it back up (the nearly inextensible cloth is an undamped trampoline):
    it never gets through the cloth or near the floor, and each rebound is lower than the last.
    Without the reaction the ball fell straight through to the floor (measured before it existed)."""
    from omegaconf import OmegaConf, open_dict

    from raf.config import BodyConfig

    corners = [[sx * 0.15, sy * 0.15, 0.3] for sx in (-1, 1) for sy in (-1, 1)]
    cfg = cloth_cfg(compose_cfg, ["accuracy=draft", "scene.dynamic.cloth.size=[0.3,0.3,0.0]",
                                  "scene.dynamic.cloth.transform.position=[0.0,0.0,0.3]",
                                  "scene.dynamic.cloth.transform.rotation_deg=[0.0,0.0,0.0]",
                                  "scene.dynamic.cloth.material.areal_density=0.5",
                                  f"scene.dynamic.cloth.pin_points={corners}", "scene.dynamic.cloth.pin_radius=0.01",
                                  "scene.duration=1.2"])
    with open_dict(cfg):
        cfg.scene.bodies = {"ball": OmegaConf.merge(OmegaConf.structured(BodyConfig), dict(
            kind="rigid", shape="sphere", radius=0.04, density=1100.0, transform={"position": [0.0, 0.0, 0.4]}))}
    w = build_world(cfg, log=quiet)
    assert w.order == ["rigid", "pbd"] and "body_position_correction_pbd" in w.couplings
    z = []
    for _ in range(w.n_steps):
        w.step()
        _, pos, _, _ = w.solvers["rigid"].frames()
        x = w.solvers["pbd"].x.numpy()
        z.append(pos[0][2])
        assert pos[0][2] > 0.15  # caught well above the floor (the ball's bottom would be at 0.04 on it)
        assert pos[0][2] - 0.04 > x[:, 2].min() - 0.01  # on the cloth, not through it
    z = np.array(z)
    apex = [z[i] for i in range(1, len(z) - 1) if z[i] >= z[i - 1] and z[i] > z[i + 1]]
    assert len(apex) >= 2 and np.all(np.diff(apex) < 0) and apex[0] < 0.4
