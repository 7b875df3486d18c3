"""Rigid bodies (Newton XPBD) in RAF scenes: restitution, Coulomb friction, and statics on an incline.

Analytic references: a ball dropped from h0 with restitution e bounces to h_k = e^(2k) h0; a block
sliding at v0 on a floor with friction mu stops after v0^2 / (2 mu g); a block on an incline of
angle theta stays put iff tan(theta) <= mu, else accelerates at g (sin theta - mu cos theta).
A contact's coefficients are the mean of its two shapes' (Newton XPBD's rule: newton/_src/solvers/
xpbd/kernels.py, restitution_kernels.py): the bodies and the static world get different materials
here, so a body that took the static world's material would fail."""

from __future__ import annotations

import numpy as np
import pytest
from omegaconf import OmegaConf, open_dict

from raf.config import BodyConfig
from raf.engine.build import build_world
from raf.validation.rigid import PLANE, bouncing_ball, sliding_block
from raf.validation.rigid import world_with as validation_world

G = 9.81
TOP = 0.0275  # block_drop's slab top


def quiet(*_):
    pass


def world_with(compose_cfg, bodies: dict, extra=()):
    """block_drop at draft with the given rigid bodies (the validation suite's builder)."""
    return validation_world(bodies, extra)


def body_z(w):
    return w.solvers["rigid"].frames()[1][0]


def test_bouncing_ball_heights_follow_e_to_the_2k():
    b = bouncing_ball()  # e = mean(0.9 ball, 0.5 slab) = 0.7, h0 = 0.2 m, 4 ms frames
    assert b["world"].effects[:1] == ["rigid_bodies"] and b["world"].order == ["rigid"]
    # the first three bounces within 5 % (+ 1 mm for the 4 ms frame sampling of the apex)
    assert len(b["apex"]) >= 3
    assert np.all(np.abs(b["apex"] - b["expected"]) <= 0.05 * b["expected"] + 1e-3), (b["apex"], b["expected"])


# Sliding and incline run on the ablation's ideal plane (a Newton plane primitive): on a triangle
# mesh, Newton 1.8's box-vs-triangle contacts at the mesh's internal edges push a small sliding box
# sideways (measured: 0.11 m slid and 3.7 cm of lateral drift for the 0.170 m of the analytic
# answer on block_drop's slab); see docs/coupling/bodies.md.


def test_sliding_block_stops_at_v0_squared_over_2_mu_g():
    s = sliding_block()  # mu = mean(0.5 block, 0.1 plane) = 0.3, v0 = 1 m/s
    assert s["distance"] == pytest.approx(s["expected"], rel=0.03)  # 0.170 m; measured 0.6 % short
    assert s["lateral"] < 1e-3 and s["speed"] < 1e-3


@pytest.mark.parametrize("theta_deg", [10.0, 20.0])
def test_block_on_an_incline_stays_iff_tan_theta_below_mu(compose_cfg, theta_deg):
    """The incline as gravity tilted by theta over a level plane (the same statics in the incline's frame)."""
    mu, a, th = 0.3, 0.02, np.radians(theta_deg)  # the block's 0.5 and the plane's 0.1
    g = [G * np.sin(th), 0.0, -G * np.cos(th)]
    w = world_with(compose_cfg, {"block": dict(kind="rigid", shape="box", size=[2 * a] * 3, friction=0.5,
                                               transform={"position": [0, 0, a]})},
                   PLANE + ["scene.fps=50", "scene.duration=0.6", "scene.contact.friction=0.1",
                            f"scene.gravity=[{g[0]},{g[1]},{g[2]}]"])
    for _ in range(w.n_steps):
        w.step()
    v = np.linalg.norm(w.solvers["rigid"].frames()[2][0])
    if np.tan(th) <= mu:
        assert v < 5e-3  # static friction holds it (XPBD creeps at ~1 mm/s)
    else:  # it slides down, accelerating at g (sin - mu cos): 0.59 m/s^2 at 20 deg
        assert v / 0.6 == pytest.approx(G * (np.sin(th) - mu * np.cos(th)), rel=0.1)


@pytest.mark.parametrize("solver", ["mpm", "sph", "pbf", "pbd"])
def test_rigid_particle_coupling_conserves_momentum(compose_cfg, solver):
    """A rigid ball thrown at a free elastic block (MPM), a free blob of water (SPH, PBF) or a soft
    lemon (PBD tetrahedra), no gravity, nothing else in the scene: what the particles gain the ball loses (Newton's third law
    through the SDF impulse, PBF's position constraints and the reaction wrench). The reaction acts
    one substep later, so the impulse still pending at the end is counted with the ball."""
    extra = ["~scene.static.slab", "scene.gravity=[0.0,0.0,0.0]", "scene.duration=0.25", "scene.fps=40",
             "scene.dynamic.block.transform.position=[0.0,0.0,0.15]"]
    if solver == "pbd":  # a soft body: the lemon mesh as XPBD tetrahedra
        extra += ["scene.dynamic.block.kind=mesh", "scene.dynamic.block.solver=pbd",
                  "scene.dynamic.block.source=assets/meshes/lemon.obj", "scene.dynamic.block.material.model=xpbd_soft",
                  "accuracy.pbd_iterations=4"]  # the balance holds at any count; fewer launches
    if solver in ("sph", "pbf"):
        extra += ["scene.dynamic.block.kind=fluid", f"scene.dynamic.block.solver={solver}",
                  "scene.dynamic.block.material.model=newtonian", "scene.dynamic.block.material.viscosity=0.05"]
    cfg = compose_cfg(["scene=block_drop", "accuracy=draft"] + extra)
    with open_dict(cfg):
        cfg.scene.bodies = {"ball": OmegaConf.merge(OmegaConf.structured(BodyConfig), dict(
            kind="rigid", shape="sphere", radius=0.025, density=1500.0,
            transform={"position": [-0.1, 0, 0.15]}, velocity=[1.0, 0, 0]))}
    w = build_world(cfg, log=quiet)
    label = f"body_position_correction_{solver}" if solver in ("pbf", "pbd") else f"body_sdf_impulse_{solver}"
    assert w.order == ["rigid", solver] and label in w.couplings

    def total():
        x, v = w.particle_state()
        p = (w.particles.mass[:, None] * v.astype(np.float64)).sum(0)
        pending = w.solvers["rigid"].pending.numpy()[w.solvers["rigid"].index[0], :3].astype(np.float64)
        return p, w.solvers["rigid"].momentum() + pending

    p0 = total()[0] + total()[1]
    for _ in range(w.n_steps):
        w.step()
    pp, pb = total()
    ball0 = w.solvers["rigid"].mass[w.solvers["rigid"].index[0]] * 1.0
    assert np.linalg.norm(pp) > 0.2 * ball0  # they collided: the particles took a good part of it
    led = w.ledger()  # the pushed block may reach the domain's walls (PBF lists them with the collider)
    walls = led.get("domain_walls", np.zeros(3)) + led.get("static_collider", np.zeros(3))
    # float32 state and impulses over ~1e3 substeps: 1e-4 of the ball's momentum
    assert np.linalg.norm(pp + pb - p0 - walls) < 1e-4 * ball0


def _run_scene(tmp_path, name, *overrides):
    import subprocess
    import sys
    from pathlib import Path

    from raf.io.trajectory import Trajectory

    root = Path(__file__).resolve().parent.parent
    run = tmp_path / name
    r = subprocess.run([str(Path(sys.executable).parent / "raf-sim"), "scene=fruits_in_basket", "accuracy=draft",
                        "output.rerun=false", f"hydra.run.dir={run}", *overrides], cwd=root, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return Trajectory.load(run)


@pytest.mark.slow
def test_fruits_come_to_rest_in_the_captured_basket(tmp_path):
    """Six fruits (spheres, and convex meshes) dropped into the basket whose collision mesh was
    extracted from its Gaussians: after 2 s every one lies inside it (within the rim, above the
    floor, below the rim's top) and has stopped; with ablation=no_static_mesh they end on the plane."""
    t = _run_scene(tmp_path, "none")
    assert t.meta["bodies"] == ["apple", "orange", "plum", "lemon", "pear", "apricot"]
    p_end, p_before = np.array(t.body_pos[-1]), np.array(t.body_pos[-4])
    rim_r, foot, rim_top = 0.14, 0.012, 0.012 + 0.112
    assert np.all(np.linalg.norm(p_end[:, :2], axis=1) < rim_r - 0.02)
    assert np.all(p_end[:, 2] > foot + 0.017) and np.all(p_end[:, 2] < rim_top)  # on the floor, below the rim
    assert np.all(np.linalg.norm(p_end - p_before, axis=1) / 0.1 < 0.01)  # at rest: < 1 cm/s (XPBD creep)
    # the ablation: the same spheres fall through the basket's place onto the ideal plane z = 0
    t = _run_scene(tmp_path, "plane", "ablation=no_static_mesh", "~scene.bodies.lemon", "~scene.bodies.pear")
    radii = np.array([0.035, 0.04, 0.022, 0.025])
    assert np.allclose(np.array(t.body_pos[-1])[:, 2], radii, atol=2e-3)


@pytest.mark.parametrize("speed", [10.0, 30.0])
def test_fast_ball_does_not_tunnel_through_a_thin_wall(compose_cfg, speed):
    """Hard case: a 4 cm ball at 10 and 30 m/s against a 6 mm static wall, default accuracy. The CFL
    bound on the ball's size sets the substep (it moves 8 mm a substep), and Newton's contact margin
    catches it: it ends on the near side, in front of the wall's face."""
    from raf.config import StaticSourceConfig, TransformConfig

    cfg = compose_cfg(["scene=block_drop", "~scene.dynamic.block", "~scene.static.slab", "scene.gravity=[0.0,0.0,0.0]",
                       "scene.fps=50", "scene.duration=0.1"])
    with open_dict(cfg):
        cfg.scene.static["wall"] = StaticSourceConfig(kind="box", size=[0.006, 0.3, 0.4],
                                                      transform=TransformConfig(position=[0.1, 0.0, 0.15]))
        cfg.scene.bodies = {"ball": OmegaConf.merge(OmegaConf.structured(BodyConfig), dict(
            kind="rigid", shape="sphere", radius=0.02, transform={"position": [-0.1, 0, 0.15]}, velocity=[speed, 0, 0]))}
    w = build_world(cfg, log=quiet)
    for _ in range(w.n_steps):
        w.step()
        x = w.solvers["rigid"].frames()[1][0][0]
        assert x < 0.097 - 0.02 + 2e-3  # never past the wall's near face (minus its radius, 2 mm margin)


def test_fast_kinematic_paddle_pushes_the_ball_instead_of_passing_through(compose_cfg):
    """Hard case: a 6 mm kinematic paddle at 20 m/s hits a 4 cm ball at rest, no gravity. Newton
    poses a kinematic body once a substep and does not sweep it, so the substep must
    keep the paddle's move as short as a dynamic body's: the CFL rule counts its speed. (With the
    ball's speed alone the substep was 2 ms, the paddle jumped 4 cm into the ball and pushed it out
    backwards.) In every output frame (the poses the recording and the USD stage get) the ball
    lies in front of the paddle, at most 0.1 mm inside (measured 0.00001 mm; 7.7 mm while Newton was
    given the paddle's pose at the start of each substep, as it resolves contacts against that
    pose and the frames show the end's), and, restitution 0, it leaves at the paddle's speed
    (within 5 %)."""
    u, half = 20.0, 0.003
    cfg = compose_cfg(["scene=block_drop", "~scene.dynamic.block", "~scene.static.slab", "scene.gravity=[0.0,0.0,0.0]",
                       "scene.fps=200", "scene.duration=0.03", "scene.domain_lower=[-0.2,-0.2,-0.2]",
                       "scene.domain_upper=[0.8,0.2,0.2]"])
    with open_dict(cfg):
        cfg.scene.bodies = {k: OmegaConf.merge(OmegaConf.structured(BodyConfig), v) for k, v in dict(
            paddle=dict(kind="kinematic", shape="box", size=[2 * half, 0.1, 0.1],
                        keyframes=[{"t": 0.0, "position": [-0.1, 0, 0]}, {"t": 0.015, "position": [-0.1 + u * 0.015, 0, 0]}]),
            ball=dict(kind="rigid", shape="sphere", radius=0.02)).items()}
    w = build_world(cfg, log=quiet)
    names = [b.name for b in w.bodies.bodies]
    pi, bi = names.index("paddle"), names.index("ball")
    for _ in range(w.n_steps):
        w.step()
        pos = w.bodies.poses()[1]
        assert pos[bi][0] > pos[pi][0] + half + 0.02 - 1e-4
    vel = w.solvers["rigid"].frames()[2]
    assert pos[bi][0] > 0.2 and abs(vel[bi][0] - u) < 0.05 * u


def test_contact_gap_is_set_or_derived_from_the_substep(compose_cfg):
    """contact.gap given: Newton gets it (half on each shape, which it sums). Null: twice what two
    bodies close in one substep, 2 x 2 x dt_scale x cfl x the smallest dynamic half-size; for a 2 cm
    ball at draft (cfl 0.5) 40 mm, and twice that at dt_scale 2."""
    bodies = dict(ball=dict(kind="rigid", shape="sphere", radius=0.02, transform={"position": [0.05, 0, 0.15]}),
                  big=dict(kind="rigid", shape="box", size=[0.1, 0.1, 0.1], transform={"position": [-0.05, 0, 0.15]}))
    assert world_with(compose_cfg, bodies).solvers["rigid"].gap == pytest.approx(0.04, rel=1e-6)
    assert world_with(compose_cfg, bodies, ["accuracy.dt_scale=2.0"]).solvers["rigid"].gap == pytest.approx(0.08, rel=1e-6)
    w = world_with(compose_cfg, bodies, ["scene.contact.gap=0.05"])
    assert w.solvers["rigid"].gap == 0.05 and np.allclose(w.solvers["rigid"].model.shape_gap.numpy(), 0.025)
    from raf.config import validate
    from raf.errors import ConfigError

    with pytest.raises(ConfigError, match=r"scene.contact.gap: 0.0 m; need > 0"):
        validate(compose_cfg(["scene=block_drop", "scene.contact.gap=0.0"]))


def test_articulated_pendulum_period(compose_cfg):
    """A URDF pendulum (assets/robots/pendulum.urdf: a 4 cm bob 0.3 m below a hinge) that Newton
    simulates as an articulation, released from 5 degrees: its period is the physical pendulum's
    T = 2 pi sqrt((L^2 + 2/5 r^2) / (g L)) = 1.0997 s (small-angle error at 5 deg: 0.05 %), 1 %."""
    cfg = compose_cfg(["scene=block_drop", "~scene.dynamic.block", "~scene.static.slab", "scene.fps=100",
                       "scene.duration=3.4", "scene.domain_upper=[0.15,0.15,0.8]"])
    with open_dict(cfg):
        cfg.scene.bodies = {"pendulum": OmegaConf.merge(OmegaConf.structured(BodyConfig), dict(
            kind="articulated", path="assets/robots/pendulum.urdf", transform={"position": [0, 0, 0.6]},
            joint_q=[float(np.radians(5.0))]))}
    w = build_world(cfg, log=quiet)
    names = [b.name for b in w.bodies.bodies]
    assert names == ["pendulum/bob"] and "rigid_bodies" in w.effects
    ang = []
    for _ in range(w.n_steps):
        w.step()
        rot = w.solvers["rigid"].frames()[0][0]
        ang.append(np.arctan2(rot[0, 2], rot[2, 2]))  # rotation about y
    ang = np.array(ang)
    assert abs(ang.max() - np.radians(5.0)) < np.radians(0.5)
    up = np.flatnonzero((ang[:-1] < 0) & (ang[1:] >= 0))
    t = np.array(w.frame_dt * (up + 1 - ang[up + 1] / (ang[up + 1] - ang[up])))  # interpolated crossings
    period = np.diff(t).mean()
    L, r = 0.3, 0.02
    assert period == pytest.approx(2 * np.pi * np.sqrt((L * L + 0.4 * r * r) / (G * L)), rel=0.01)


def test_mjcf_ant_lands_on_the_plane(compose_cfg):
    """MJCF import: Newton's nv_ant.xml (a free-floating torso and eight hinged leg links) dropped from
    0.3 m onto the ablation's plane: all nine collide, it stays finite and ends resting on its legs
    (torso above the plane, nothing below it by more than 5 mm)."""
    cfg = compose_cfg(["scene=block_drop", "~scene.dynamic.block", "ablation=no_static_mesh", "scene.fps=50",
                       "scene.duration=1.0", "scene.domain_lower=[-1,-1,-0.1]", "scene.domain_upper=[1,1,1]"])
    with open_dict(cfg):
        cfg.scene.bodies = {"ant": OmegaConf.merge(OmegaConf.structured(BodyConfig), dict(
            kind="articulated", path="newton:nv_ant.xml", transform={"position": [0, 0, 0.3]}))}
    w = build_world(cfg, log=quiet)
    assert len(w.bodies.bodies) == 9
    for _ in range(w.n_steps):
        w.step()
    rot, pos, vel, _ = w.solvers["rigid"].frames()
    torso = [b.name for b in w.bodies.bodies].index("ant/torso")
    assert np.isfinite(pos).all() and pos[torso][2] > 0.1
    for (r, p), b in zip(zip(rot, pos), w.bodies.bodies):
        lowest = (np.asarray(b.mesh.vertices) @ r.T + p)[:, 2].min()
        assert lowest > -5e-3, b.name
    assert np.linalg.norm(vel[torso]) < 0.1  # settled


def test_resting_ball_contact_impulse_is_its_weight(compose_cfg):
    """Bookkeeping of the inferred rigid-contact impulses (Newton's XPBD reports none, so RAF takes
    each body's momentum change less gravity and the particles' reaction): for a ball resting on the
    plane for 0.5 s it must be M g t, upward, with nothing sideways. This checks the signs, the
    gravity term and that the contact really holds the ball; it is not an independent measurement."""
    w = world_with(compose_cfg, {"ball": dict(kind="rigid", shape="sphere", radius=0.02,
                                              transform={"position": [0, 0, 0.02]})},
                   PLANE + ["scene.fps=50", "scene.duration=0.5"])
    for _ in range(w.n_steps):
        w.step()
    j = w.solvers["rigid"].contact_impulses()["ball"]
    m = w.solvers["rigid"].mass[w.solvers["rigid"].index[0]]
    assert j == pytest.approx([0.0, 0.0, m * G * 0.5], abs=1e-3 * m * G * 0.5)


def test_solver_order_must_list_rigid_when_the_scene_has_rigid_bodies(compose_cfg):
    from raf.config import validate
    from raf.errors import ConfigError

    cfg = compose_cfg(["scene=block_drop", "accuracy=draft", "scene.solver_order=[mpm]"])
    with open_dict(cfg):
        cfg.scene.bodies = {"ball": OmegaConf.merge(OmegaConf.structured(BodyConfig), dict(kind="rigid", shape="sphere"))}
    with pytest.raises(ConfigError, match=r"scene.solver_order: \['mpm'\] leaves out \['rigid'\]"):
        validate(cfg)


def test_dynamic_surface_speed_bounds_the_fastest_vertex_about_the_centre_of_mass(compose_cfg, tmp_path):
    """The substep rules take a dynamic body's surface speed as |v| + |w| r, v its centre of mass's
    velocity (Newton's) and r its farthest vertex from the centre of mass. For a box whose centre of
    mass lies 0.1 m off its frame origin, spinning about z at 10 rad/s, the fastest vertex moves at
    |w| x its xy distance from the centre of mass (exact, v = w x r); the bound must not be below it,
    and is above it only by the box's half-height in r (sqrt(0.05^2 + 0.05^2 + 0.02^2) /
    sqrt(0.05^2 + 0.05^2) = 1.039). (|w| x the bounding-box diagonal, the rule before, gave 2.08.)"""
    import trimesh

    box = trimesh.creation.box(extents=[0.1, 0.1, 0.04])
    box.apply_translation([0.1, 0.0, 0.0])
    path = tmp_path / "offset_box.stl"
    box.export(path)
    w = world_with(compose_cfg, dict(spinner=dict(kind="rigid", shape="mesh", path=str(path), angular_velocity=[0, 0, 10.0],
                                                  transform={"position": [0, 0, 0.2]})), ["scene.gravity=[0.0,0.0,0.0]"])
    r = box.vertices - box.center_mass
    exact = np.max(np.linalg.norm(np.cross([0, 0, 10.0], r), axis=1))
    bound = w.solvers["rigid"].surface_speeds()[[b.name for b in w.bodies.bodies].index("spinner")]
    assert exact == pytest.approx(10 * np.hypot(0.05, 0.05), rel=1e-9)
    assert exact <= bound <= 1.04 * exact
