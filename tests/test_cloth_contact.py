"""Contact of PBF fluids and PBD soft bodies with cloth (raf/coupling/cloth_contact.py): a
fluid ball and a soft lemon thrown at a free sheet in free fall (no static world), so that the
momentum balance closes on gravity alone; neither goes through the sheet, and a contact pass
takes kinetic energy, never adds it."""

from types import SimpleNamespace

import numpy as np
import pytest
import warp as wp
from omegaconf import OmegaConf, open_dict

from raf.config import DynamicAssetConfig
from raf.coupling.cloth_contact import ClothContact
from raf.engine.build import build_world
from raf.validation.case import quiet

SHEET_Z = 0.2


def _world(compose_cfg, thrown: str):
    """A 20 cm sheet (0.3 kg/m^2, free) at z = 0.2 m and, 6 cm above it moving down at 1 m/s, the
    sauce ball as PBF or a soft lemon (XPBD); nothing else in the scene."""
    over = ["scene=sauce_on_donut", "accuracy=draft", "~scene.static.table", "~scene.static.plate",
            "~scene.dynamic.donut", "scene.duration=0.1"]
    if thrown == "pbf":
        over += ["scene.dynamic.sauce.solver=pbf", "scene.dynamic.sauce.transform.position=[0.0,0.0,0.26]",
                 "scene.dynamic.sauce.velocity=[0.0,0.0,-1.0]"]
    else:
        over += ["~scene.dynamic.sauce"]
    cfg = compose_cfg(over)
    with open_dict(cfg):
        cfg.scene.dynamic.cloth = OmegaConf.merge(OmegaConf.structured(DynamicAssetConfig), dict(
            kind="cloth", solver="pbd", size=[0.2, 0.2, 0.0], transform={"position": [0.0, 0.0, SHEET_Z]},
            material={"model": "xpbd_cloth", "areal_density": 0.3, "stretch_compliance": 1e-7,
                      "bend_compliance": 1e5}))
        if thrown == "soft":
            cfg.scene.dynamic.jelly = OmegaConf.merge(OmegaConf.structured(DynamicAssetConfig), dict(
                kind="mesh", solver="pbd", source="assets/meshes/lemon.obj", velocity=[0.0, 0.0, -1.0],
                transform={"position": [0.0, 0.0, 0.26]},
                material={"model": "xpbd_soft", "density": 1000.0, "youngs_modulus": 5.0e4, "poisson_ratio": 0.45}))
    return build_world(cfg, log=quiet)


def _momentum(w) -> np.ndarray:
    _, v = w.particle_state()
    return (w.particles.mass[:, None] * v.astype(np.float64)).sum(0)


def _kinetic(w) -> float:
    _, v = w.particle_state()
    return float(0.5 * (w.particles.mass * (v.astype(np.float64) ** 2).sum(1)).sum())


@pytest.mark.parametrize("thrown", ["pbf", "soft"])
def test_a_thrown_body_meets_a_free_sheet_and_momentum_balances(compose_cfg, thrown):
    w = _world(compose_cfg, thrown)
    assert w.couplings == [f"cloth_{thrown}_contact"]
    contact = w.coupling_objects["cloth_contact"]
    ps = w.particles
    sheet = next(a for a in ps.assets if a.kind == "cloth")
    other = next(a for a in ps.assets if a.kind != "cloth")
    p0 = _momentum(w)
    for _ in range(w.n_steps):
        w.step()
        x, _ = w.particle_state()
        xs, xo = x[sheet.slice], x[other.slice]
        # nothing went through: every particle over the sheet's footprint is above the sheet's
        # vertex nearest to it in plan (the sheet sags by centimetres; a leak is a whole radius)
        near = np.argmin(((xo[:, None, :2] - xs[None, :, :2]) ** 2).sum(-1), axis=1)
        inside = np.all(np.abs(xo[:, :2]) < 0.09, axis=1)
        assert np.all(xo[inside, 2] > xs[near[inside], 2]), f"{thrown} went through the sheet at t={w.time:.3f} s"
    got = contact.impulses()[thrown]
    assert got[2] > 1e-3  # the sheet slowed it: an upward impulse of over 1 mN s
    assert np.allclose(contact.impulses()["pinned_vertices"], 0.0)  # nothing pinned
    # P(t) - P(0) = M g t (the domain's walls, if reached, in the ledger): the contact is internal.
    # XPBD's and PBF's velocities are (p - x)/dt of float32 positions (tests/test_pbf.py): the same
    # scenes under ablation=no_coupling close to 5e-5 (soft) and 1e-5 (PBF) of M g t, hence 2e-4;
    # an exchange off by 1 % of what it moves would miss by 5e-3 or more
    mtot = ps.mass.sum()
    g = np.asarray(w.cfg.scene.gravity, np.float64)
    led = w.ledger()
    walls = led.get("static_collider", np.zeros(3)) + led.get("domain_walls", np.zeros(3))
    assert set(led) <= {"gravity", "static_collider", "domain_walls", "pinned_vertices", "vorticity_confinement"}
    err = np.linalg.norm(_momentum(w) - p0 - walls - mtot * g * w.time) / (mtot * np.linalg.norm(g) * w.time)
    assert err < 2e-4
    # and the exchange itself is equal and opposite: what the sheet gave, the sheet lost (it has
    # not reached the domain's floor by 0.1 s)
    assert np.allclose(walls, 0.0)
    sheet_p = (ps.mass[sheet.slice, None] * w.particle_state()[1][sheet.slice].astype(np.float64)).sum(0)
    assert np.linalg.norm(sheet_p - ps.mass[sheet.slice].sum() * g * w.time + got) < 0.05 * np.linalg.norm(got)


def test_a_contact_pass_takes_kinetic_energy_and_never_adds_it(compose_cfg):
    """In the middle of the fluid's impact, one more pass of the contact (positions projected, the
    inelastic and frictional impulses) must lower the kinetic energy: its impulses only remove
    approach and slip, and its position change carries no velocity."""
    w = _world(compose_cfg, "pbf")
    contact = w.coupling_objects["cloth_contact"]
    for _ in range(3):
        w.step()
    before = _kinetic(w)
    w.solvers["pbf"].v.assign(w.solvers["pbf"].v.numpy() + np.array([0.0, 0.0, -0.5], np.float32))  # drive it in
    driven = _kinetic(w)
    contact.end_substep()
    after = _kinetic(w)
    assert driven > before
    assert after < driven - 1e-4 * driven  # it took energy (the pass acted) ...
    assert after <= driven  # ... and added none


def _one_contact(u_t: float, friction: float):
    """One particle (1 g) 2 mm into a triangle of three 1 g vertices (a cloth alone, no solver),
    approaching at 1 m/s with u_t m/s of slip; the state after one contact pass."""
    dev = "cpu"
    tri = np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [0.0, 0.03, 0.0]], np.float32)
    cloth = SimpleNamespace(x=wp.array(tri, dtype=wp.vec3, device=dev), v=wp.zeros(3, dtype=wp.vec3, device=dev),
                            w=wp.array(np.full(3, 1e3, np.float32), device=dev), n_active=3, device=dev,
                            contact_radius=0.002)
    xp = np.array([[0.01, 0.01, 0.002]], np.float32)  # R = 0.002 + 0.002: 2 mm too close
    vp = np.array([[u_t, 0.0, -1.0]], np.float32)
    ball = SimpleNamespace(x=wp.array(xp, dtype=wp.vec3, device=dev), v=wp.array(vp, dtype=wp.vec3, device=dev),
                           w=wp.array(np.full(1, 1e3, np.float32), device=dev), n_active=1, contact_radius=0.002)
    c = ClothContact(cloth, np.arange(3), np.array([[0, 1, 2]]), [(ball, np.arange(1), "pbf")], friction)
    c.end_substep()
    return ball.x.numpy()[0], ball.v.numpy()[0], cloth.v.numpy(), c.impulses()["pbf"]


def test_one_contact_is_perfectly_inelastic_at_the_contact_point():
    """Alone, a contact's impulse is the inelastic one of the contact point's effective mass
    (1/W with W = w_p + sum_k b_k^2 w_k): the relative normal speed of the particle and the point
    of the triangle under it ends at 0, momentum is unchanged, the particle ends at r_p + r_c."""
    b = np.array([1 / 3, 1 / 3, 1 / 3])  # (0.01, 0.01) is the centroid
    x, v, vc, j = _one_contact(0.0, 0.0)
    assert x[2] == pytest.approx(0.004, abs=1e-7)
    assert v[2] - b @ vc[:, 2] == pytest.approx(0.0, abs=1e-6)
    # analytic: j_n = 1 m/s / W, W = 1e3 + 3 (1/9) 1e3 = 4/3 1e3 kg^-1: 0.75 mN s
    assert j[2] == pytest.approx(0.75e-3, rel=1e-5)
    assert np.allclose(1e-3 * v + 1e-3 * vc.sum(0), [0.0, 0.0, -1e-3], atol=1e-9)  # total momentum kept


@pytest.mark.parametrize("friction", [0.1, 10.0])
def test_one_contact_takes_slip_by_coulomb(friction):
    """Slip of 0.5 m/s under Coulomb's law: the tangential impulse is mu j_n until it stops the
    slip at the contact point (mu = 10), then no more."""
    b = np.array([1 / 3, 1 / 3, 1 / 3])
    _, v, vc, j = _one_contact(0.5, friction)
    slip = v[0] - b @ vc[:, 0]
    if friction * 0.75e-3 < 0.5 / (4 / 3 * 1e3):  # mu j_n below what stops the slip
        assert j[0] == pytest.approx(-friction * 0.75e-3, rel=1e-5)
        assert slip == pytest.approx(0.5 - friction * 1.0, rel=1e-4)  # each m/s of u_n takes mu m/s of slip
    else:
        assert slip == pytest.approx(0.0, abs=1e-6)
