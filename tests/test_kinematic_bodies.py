"""Kinematic bodies: prescribed motion, and one-way colliders for MPM and SPH that close the ledger.

The physics checks are Newton's second law on what the bodies carry: a body that holds a load
at rest supplies M g; one that lifts it at constant speed u brings it to u; and the impulse
the body gave, as recorded, is exactly what changed the load's momentum besides gravity."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from omegaconf import OmegaConf, open_dict

from raf.bodies.kinematic import KinematicBody
from raf.config import BodyConfig
from raf.errors import ConfigError
from raf.engine.build import build_world
from raf.engine.world import World

U = 0.2  # lift speed, m/s


def quiet(*_):
    pass


def body(**kw):
    return OmegaConf.merge(OmegaConf.structured(BodyConfig), kw)


def test_keyframes_interpolate_pose_and_velocity():
    rz = lambda deg: trimesh.transformations.rotation_matrix(np.radians(deg), [0, 0, 1])[:3, :3]
    b = KinematicBody("b", trimesh.creation.box(), np.array([0.0, 1.0, 2.0]),
                      np.array([[0, 0, 0], [1.0, 0, 0], [1.0, 2.0, 0]]), np.stack([rz(0), rz(90), rz(90)]))
    r, p = b.pose(0.5)
    assert np.allclose(p, [0.5, 0, 0]) and np.allclose(r, rz(45))
    v, w = b.velocity(0.5)
    assert np.allclose(v, [1.0, 0, 0]) and np.allclose(w, [0, 0, np.pi / 2])
    assert np.allclose(b.velocity(1.5)[0], [0, 2.0, 0]) and np.allclose(b.velocity(1.5)[1], 0)
    # before the first and after the last keyframe the body holds still
    assert np.allclose(b.pose(5.0)[1], [1.0, 2.0, 0]) and np.allclose(b.velocity(5.0)[0], 0)
    assert np.allclose(b.pose(-1.0)[1], 0) and np.allclose(b.velocity(-1.0)[0], 0)


def test_bad_keyframes_are_errors(compose_cfg):
    cfg = compose_cfg(["scene=block_drop", "accuracy=draft"])
    with open_dict(cfg):
        cfg.scene.bodies = {"lift": body(keyframes=[{"t": 1.0}, {"t": 0.5}])}
    with pytest.raises(ConfigError, match=r"scene.bodies.lift.keyframes: times \[1.0, 0.5\] must increase"):
        build_world(cfg, log=quiet)


def _history(w, solver, steps, energy: list | None = None):
    """Per step: (t, mean velocity, lowest z, the bodies' impulse); into ``energy``, if given, the
    solver's mechanical energy (kinetic + m g z, J) and the work the bodies did on it."""
    sol, out = w.solvers[solver], []
    m = sol.mass.numpy().astype(np.float64)
    for _ in range(steps):
        w.step()
        v = sol.v.numpy().astype(np.float64)
        out.append((w.time, v.mean(0), sol.x.numpy()[:, 2].min(), w.ledger()["kinematic_bodies"].copy()))
        if energy is not None:
            z = sol.x.numpy()[:, 2].astype(np.float64)
            energy.append((0.5 * float((m * (v ** 2).sum(1)).sum()) + 9.81 * float((m * z).sum()), w.body_work()))
    return out


def test_platform_lifts_an_elastic_block(compose_cfg):
    """MPM: a block dropped on a platform that rises at U from t = 0."""
    cfg = compose_cfg(["scene=block_drop", "accuracy=draft", "~scene.static.slab", "scene.duration=0.6"])
    with open_dict(cfg):
        cfg.scene.bodies = {"lift": body(shape="box", size=[0.2, 0.2, 0.04],
                                         keyframes=[{"t": 0.0, "position": [0, 0, 0.05]},
                                                    {"t": 1.0, "position": [0, 0, 0.05 + U]}])}
    w = build_world(cfg, log=quiet)
    assert "kinematic_bodies" in w.effects and "body_sdf_impulse_mpm" in w.couplings
    h = _history(w, "mpm", 12)
    mass = w.solvers["mpm"].total_mass
    g = 9.81
    # carried (t >= 0.3 s): support force = M g (Newton's second law at constant velocity), 2 %:
    # the block still rings elastically at a few % of U
    t1, _, _, j1 = h[5]
    t2, _, _, j2 = h[-1]
    assert (j2[2] - j1[2]) / (t2 - t1) == pytest.approx(mass * g, rel=0.02)
    # it moves with the platform: mean vertical velocity over the carried frames within 10 % of U
    assert np.mean([vm[2] for _, vm, _, _ in h[5:]]) == pytest.approx(U, rel=0.10)
    # and rests on it: lowest particle above the platform top, within a grid cell of it
    for t, _, zmin, _ in h[3:]:
        top = 0.07 + U * t
        assert top - 1e-4 < zmin < top + w.dx


def tank_mesh(path):
    outer = trimesh.creation.box(extents=[0.1, 0.1, 0.08])
    cavity = trimesh.creation.box(extents=[0.07, 0.07, 0.08])
    cavity.apply_translation([0, 0, 0.015])  # 15 mm floor and walls (two fluid spacings at draft)
    tank = outer.difference(cavity, engine="manifold")
    tank.export(path)
    return path


def test_tank_holds_and_lifts_fluid(compose_cfg, tmp_path):
    """SPH: fluid in a tank that rests until 0.3 s and then rises at U. Boundary particles move with
    the tank, so nothing leaks through its 15 mm walls."""
    cfg = compose_cfg(["scene=fluid_in_bowl", "accuracy=draft", "~scene.static.table", "~scene.static.bowl",
                       "scene.dynamic.water.shape=box", "scene.dynamic.water.size=[0.06,0.06,0.04]",
                       "scene.dynamic.water.transform.position=[0,0,0.075]", "scene.dynamic.water.velocity=[0,0,0]",
                       "scene.duration=0.8"])
    with open_dict(cfg):
        cfg.scene.bodies = {"tank": body(shape="mesh", path=str(tank_mesh(tmp_path / "tank.obj")),
                                         keyframes=[{"t": 0.0, "position": [0, 0, 0.07]},
                                                    {"t": 0.3, "position": [0, 0, 0.07]},
                                                    {"t": 1.3, "position": [0, 0, 0.07 + U]}])}
    w = build_world(cfg, log=quiet)
    sph = w.solvers["sph"]
    assert sph.n_moving_boundary > 0
    energy = []
    h = _history(w, "sph", 24, energy)
    mass, g = sph.total_mass, 9.81
    # at rest (0.1-0.27 s): the tank carries the fluid's weight, 3 % (WCSPH density ripples)
    (ta, _, _, ja), (tb, _, _, jb) = h[2], h[7]
    assert (jb[2] - ja[2]) / (tb - ta) == pytest.approx(mass * g, rel=0.03)
    # ledger closure: M dv = J_tank + J_gravity (no static collider; walls untouched), float32 sums
    (t1, v1, _, j1), (t2, v2, _, j2) = h[3], h[-1]
    dp = mass * (v2 - v1)
    expect = (j2 - j1) + mass * np.array([0, 0, -g]) * (t2 - t1)
    assert np.linalg.norm(dp - expect) < 1e-4 * mass * g * (t2 - t1)
    # lifted: the fluid's mean vertical velocity over the last 0.3 s within 15 % of U (it sloshes)
    assert np.mean([vm[2] for _, vm, _, _ in h[-9:]]) == pytest.approx(U, rel=0.15)
    # no leak: every particle stays inside the cavity, above its floor, for the whole run
    for t, _, zmin, _ in h:
        floor = 0.045 + U * max(0.0, t - 0.3)
        assert zmin > floor
    x = sph.x.numpy()
    assert np.abs(x[:, :2]).max() < 0.035
    # energy: from 0.1 s after the lift starts, the fluid gains what the tank's work puts in (W =
    # sum u . dp over its contacts: measured to 0.2 %, bound 2 %), and never more (an impulse
    # against a body moving at u can only dissipate beyond u . dp: 1/2 m |u - v|^2 >= 0)
    e, work = np.array(energy).T
    k = 12  # t = 0.4 s
    assert work[k] > 0.01 and (e[-1] - e[k]) == pytest.approx(work[-1] - work[k], rel=0.02)
    assert np.all(np.diff(e - work)[k:] < 1e-3 * (work[-1] - work[k]))


@pytest.mark.slow
def test_stir_in_bowl_run_exports_the_spoon(tmp_path):
    """End to end: the spoon's mesh, its pose per frame (trajectory, USD, recording) and the
    impulse it gave the fluid reach the run directory; no fluid ends up inside it."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    from pxr import Usd, UsdGeom

    from raf.io.trajectory import Trajectory

    root = Path(__file__).resolve().parent.parent
    run = tmp_path / "run"
    r = subprocess.run([str(Path(sys.executable).parent / "raf-sim"), "scene=stir_in_bowl", "accuracy=draft",
                        "scene.duration=0.7", f"hydra.run.dir={run}"], cwd=root, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    m = json.loads((run / "metrics.json").read_text())
    assert "kinematic_bodies" in m["effects"] and m["momentum"]["relative_error"] < 1e-5
    # the spoon stirred the fluid (a horizontal impulse), and no particle lay inside it
    # deeper than a quarter of the fluid spacing (the SDF rule resets at s/4)
    assert m["penetration"]["bodies"]["spoon"] < 0.25 * 0.0075
    imp = np.array(m["momentum"]["external_impulse_N_s"]["kinematic_bodies"])
    assert np.linalg.norm(imp[:2]) > 1e-4
    t = Trajectory.load(run)
    assert (run / "bodies" / "spoon.ply").is_file() and len(t.body_pos) == len(t.times)
    # recorded pose = the keyframes' interpolation: at 0.6 s the spoon is at (0, 0.045, 0.085), turned 90 deg
    i = int(np.argmin(np.abs(np.array(t.times) - 0.6)))
    assert np.allclose(t.body_pos[i][0], [0.0, 0.045, 0.085], atol=1e-5)
    assert np.allclose(t.body_rot[i][0] @ [1, 0, 0], [0, 1, 0], atol=1e-5)
    stage = Usd.Stage.Open(str(run / "scene.usdc"))
    xf = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Bodies/spoon"))
    assert stage.GetPrimAtPath("/World/Bodies/spoon/mesh").IsValid()
    m_usd = np.array(xf.ComputeLocalToWorldTransform(Usd.TimeCode(i)))  # row-vector convention
    assert np.allclose(m_usd[3, :3], [0.0, 0.045, 0.085], atol=1e-5)
    assert np.allclose(m_usd[0, :3], [0, 1, 0], atol=1e-5)
    assert (run / "recording.rrd").stat().st_size > 0


def test_a_body_does_the_work_its_impulse_carries():
    """A particle falling at 1 m/s (and sliding at 0.3 m/s) onto a box that rises at 0.5 m/s
    (moving 0.2 m/s sideways), e = 0, mu = 0: it leaves with the box's normal speed and its own
    tangential slip, v' = (0.3, 0, 0.5). The box did work u . dp = u . m (v' - v) on it, and the
    kinetic energy it gained is that less the perfectly inelastic impact's loss, 1/2 m (u_n - v_n)^2
    (both exact; float32 rounding)."""
    from types import SimpleNamespace as NS

    import warp as wp

    from raf.coupling.body_contact import BodyColliders

    box = KinematicBody("box", trimesh.creation.box(extents=[0.1, 0.1, 0.1]), np.array([0.0]), np.zeros((1, 3)),
                        np.eye(3)[None])
    colliders = BodyColliders([box], "cpu")
    u, v0, m = np.array([0.0, 0.2, 0.5]), np.array([0.3, 0.0, -1.0]), 0.01
    colliders.set_frames([np.eye(3)], [np.zeros(3)], [u], [np.zeros(3)])
    x = wp.array(np.array([[0.0, 0.0, 0.0505]], np.float32), dtype=wp.vec3, device="cpu")
    v = wp.array(v0[None].astype(np.float32), dtype=wp.vec3, device="cpu")
    colliders.particles(x, v, wp.array([m], dtype=float, device="cpu"), 1, 0.002, 0.0, 0.0,
                        NS(restitution=0.0, friction=0.0))
    colliders.fold()
    v1 = v.numpy()[0].astype(np.float64)
    assert np.allclose(v1, [0.3, 0.0, 0.5], atol=1e-6)
    work = colliders.work_done()
    assert work == pytest.approx(m * u @ (v1 - v0), rel=1e-6)
    gained = 0.5 * m * (v1 @ v1 - v0 @ v0)
    assert work - gained == pytest.approx(0.5 * m * 1.5 ** 2, rel=1e-6)


def test_batched_poses_match_single_queries_and_velocities_are_their_rate():
    """KinematicBody.poses/velocities (a step's substeps at once, BodyColliders.schedule_step)
    give the single-time queries' values exactly, and inside a segment v and w are the rates of
    change of p and R (central differences, h = 1e-6 s: agreement to 1e-6)."""
    from raf.assets.gaussians import euler_xyz_deg_to_matrix

    rot = np.stack([euler_xyz_deg_to_matrix(a) for a in ([0, 0, 0], [30, 10, 90], [0, 45, -20])])
    body = KinematicBody("b", trimesh.creation.box(), np.array([0.1, 0.4, 0.9]),
                         np.array([[0.0, 0.0, 0.0], [0.1, 0.2, 0.0], [0.3, -0.1, 0.2]]), rot)
    ts = np.linspace(-0.1, 1.2, 131)  # before, inside and after the keyframes
    r, p = body.poses(ts)
    v, w = body.velocities(ts)
    for i, t in enumerate(ts):
        assert np.array_equal(r[i], body.pose(t)[0]) and np.array_equal(p[i], body.pose(t)[1])
        assert np.array_equal(v[i], body.velocity(t)[0]) and np.array_equal(w[i], body.velocity(t)[1])
    h = 1e-6
    for t in (0.2, 0.55, 0.8):
        (r0,), (p0,) = (a[:1] for a in body.poses([t - h]))
        (r1,), (p1,) = (a[:1] for a in body.poses([t + h]))
        vt, wt = body.velocity(t)
        assert np.allclose((p1 - p0) / (2 * h), vt, atol=1e-6)
        dr = (r1 - r0) / (2 * h) @ body.pose(t)[0].T  # = [w]x, the skew matrix of w
        assert np.allclose([dr[2, 1], dr[0, 2], dr[1, 0]], wt, atol=1e-6)
    assert np.array_equal(v[ts < 0.1], np.zeros(((ts < 0.1).sum(), 3)))  # still before the first keyframe
