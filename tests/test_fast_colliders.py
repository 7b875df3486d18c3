"""Hard cases: a kinematic paddle much faster than anything else in the scene. Every solver sees a
body's pose once a substep and does not sweep it between, so the substep rule counts the bodies'
surface speed (World._body_speed): a body moves at most cfl x the solver's contact reach (MPM: a
cell; cloth: the collision radius; SPH: s/2, its collider band) a substep. With the particles'
speed alone the paddle jumps past what it should push."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
import warp as wp
from omegaconf import OmegaConf, open_dict

from raf.config import BodyConfig
from raf.coupling.body_contact import half_thickness
from raf.engine.build import build_world
from raf.engine.world import World

U, HALF = 20.0, 0.003  # m/s, the paddle's speed; m, half its 6 mm thickness


def quiet(*_):
    pass


def with_paddle(cfg, z0: float, travel_s: float):
    """The scene plus a 0.2 x 0.2 m paddle, 6 mm thick, flat, rising from z0 at U for travel_s."""
    with open_dict(cfg):
        cfg.scene.bodies = {"paddle": OmegaConf.merge(OmegaConf.structured(BodyConfig), dict(
            kind="kinematic", shape="box", size=[0.2, 0.2, 2 * HALF],
            keyframes=[{"t": 0.0, "position": [0, 0, z0]}, {"t": travel_s, "position": [0, 0, z0 + U * travel_s]}]))}
    return cfg


def pushed_ahead(w, solver, reached_z: float, near: float, clearance: float = 0.0) -> None:
    """Step w to its end. From the first frame on the paddle's top face is past reached_z and no
    particle of ``solver`` over it lies below it plus ``clearance`` (1 mm margin); at the end those
    within ``near`` of it move at the paddle's speed, within 5 %."""
    for _ in range(w.n_steps):
        w.step()
        top = float(w.bodies.bodies[0].pose(w.time)[1][2]) + HALF
        assert top > reached_z
        x = solver.x.numpy()
        over = np.abs(x[:, :2]).max(1) < 0.09  # over the paddle (splash past its edge at 0.1 m is not tunnelling)
        assert float(x[over, 2].min()) > top + clearance - 1e-3
    close = solver.x.numpy()[:, 2] < top + near
    assert close.sum() > 40 and abs(float(solver.v.numpy()[close, 2].mean()) - U) < 0.05 * U


def test_fast_paddle_lifts_the_cloth_instead_of_passing_through(compose_cfg):
    """A flat 9 cm cloth at rest at z = 0.1, no gravity, draft (15 mm spacing, PBD substep cap
    2 ms); the paddle comes up from z = 0.05 at 20 m/s. At the cap it would move 40 mm a substep
    and pass the cloth between two substeps; counted in the substep rule it moves at most
    cfl (r + 3 mm), 5.25 mm. After it reaches the cloth every vertex stays above its top face
    (the cloth's collision radius is where the position correction puts a vertex; 1 mm margin for
    the constraints' give) and, carried along, moves at the paddle's speed within 5 %."""
    cfg = compose_cfg(["scene=cloth_on_statue", "~scene.static.statue", "~scene.static.floor", "accuracy=draft",
                       "scene.gravity=[0.0,0.0,0.0]", "scene.dynamic.cloth.size=[0.09,0.09,0.0]",
                       "scene.dynamic.cloth.transform.position=[0.0,0.0,0.1]",
                       "scene.dynamic.cloth.transform.rotation_deg=[0.0,0.0,0.0]", "scene.fps=400",
                       "scene.duration=0.01"])
    w = build_world(with_paddle(cfg, 0.05, 0.01), log=quiet)
    pushed_ahead(w, w.solvers["pbd"], 0.1, near=1.0, clearance=w.solvers["pbd"].radius)
    # the paddle's pushes inside the iterations are its impulse on the cloth: the cloth's momentum
    # is what the ledger says the kinematic body gave it (without them it came out 10 % short)
    _, v = w.particle_state()
    p = (w.particles.mass[:, None] * v.astype(np.float64)).sum(0)
    led = w.ledger()
    assert np.linalg.norm(p - led["kinematic_bodies"] - led.get("static_collider", 0.0)) < 1e-3 * np.linalg.norm(p)


def test_fast_paddle_pushes_the_mpm_block_instead_of_passing_through(compose_cfg):
    """block_drop's 8 cm elastic block (E = 1e5 Pa; its bottom at z = 0.11) at rest, no gravity,
    draft (dx 15 mm); the paddle comes up into it at 20 m/s. The block's wave speed, 11.6 m/s, alone
    sets a 0.65 ms substep, in which the paddle moves 13 mm: it jumps past the 7.5 mm band of the
    grid nodes' contact and the safety net after G2P puts the particles it overran on its far
    face (measured: 26 mm below its top). Counted, it moves at most cfl dx, 7.5 mm, a substep;
    every particle stays above its top face (1 mm margin) and the particles within dx/2 of that
    face move with it, within 5 %."""
    cfg = compose_cfg(["scene=block_drop", "~scene.static.slab", "accuracy=draft", "scene.gravity=[0.0,0.0,0.0]",
                       "scene.fps=400", "scene.duration=0.01", "scene.domain_upper=[0.15,0.15,0.5]"])
    w = build_world(with_paddle(cfg, 0.09, 0.01), log=quiet)
    pushed_ahead(w, w.solvers["mpm"], 0.11, near=0.5 * w.dx)

def test_fast_paddle_pushes_the_dfsph_fluid_instead_of_passing_through(compose_cfg):
    """A 6 x 6 x 4 cm block of water at rest (its bottom at z = 0.08), no gravity, DFSPH at draft
    (spacing s = 7.5 mm): DFSPH has no sound speed in its CFL, so at rest one substep a frame, and
    even the rule cfl h / v lets the paddle move 7 mm, more than the collider band s/2 plus its
    half-thickness (measured: particles left 18 mm behind it in the first frame, and more after).
    Counted, it moves at most cfl (s/2 + 3 mm), 3.4 mm; every particle over it stays above its top
    face (1 mm margin; the rule puts a particle that ended inside back onto the surface) and those within 1 cm
    of it move with it, within 5 %. (Water splashed past its edge and left behind is not counted.)"""
    cfg = compose_cfg(["scene=fluid_in_bowl", "accuracy=draft", "accuracy.sph_variant=dfsph", "~scene.static.table",
                       "~scene.static.bowl", "scene.dynamic.water.shape=box", "scene.dynamic.water.size=[0.06,0.06,0.04]",
                       "scene.dynamic.water.transform.position=[0,0,0.1]", "scene.dynamic.water.velocity=[0,0,0]",
                       "scene.gravity=[0.0,0.0,0.0]", "scene.fps=400", "scene.duration=0.01"])
    w = build_world(with_paddle(cfg, 0.05, 0.01), log=quiet)
    pushed_ahead(w, w.solvers["sph"], 0.08, near=0.01)


def _wp_mesh(m: trimesh.Trimesh) -> wp.Mesh:
    return wp.Mesh(points=wp.array(np.asarray(m.vertices, np.float32), dtype=wp.vec3, device="cpu"),
                   indices=wp.array(np.asarray(m.faces, np.int32).ravel(), dtype=int, device="cpu"))


def test_half_thickness_is_half_the_thinnest_wall():
    """The rule's body term: a box gives half its smallest edge; a hollow tank (15 mm walls and
    floor in a 10 x 10 x 8 cm box) half its wall, 7.5 mm, where half its smallest extent would say
    40 mm; a sphere its radius, within 2 % (an icosphere's face normals miss its centre slightly)."""
    box = trimesh.creation.box(extents=[0.03, 0.012, 0.1])
    assert half_thickness(box, _wp_mesh(box), "cpu") == pytest.approx(0.006, rel=1e-4)
    cavity = trimesh.creation.box(extents=[0.07, 0.07, 0.08])
    cavity.apply_translation([0, 0, 0.015])
    tank = trimesh.creation.box(extents=[0.1, 0.1, 0.08]).difference(cavity, engine="manifold")
    assert half_thickness(tank, _wp_mesh(tank), "cpu") == pytest.approx(0.0075, rel=1e-4)
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.02)
    assert half_thickness(ball, _wp_mesh(ball), "cpu") == pytest.approx(0.02, rel=0.02)
