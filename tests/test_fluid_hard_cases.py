"""Hard cases stay numerically stable: no NaN, bounded energy, or a clear error."""

import numpy as np
import pytest

from raf.errors import SimulationBlowUp
from raf.engine.build import build_world

G = 9.81


def quiet(*_):
    pass


def energy(w):
    x, v = w.particle_state()
    m = w.particles.mass
    return float((0.5 * m * (v.astype(np.float64) ** 2).sum(1)).sum() + (m * G * x[:, 2]).sum())


def run(w):
    for _ in range(w.n_steps):
        w.step()


def test_very_stiff_fluid_cfl_picks_the_step(compose_cfg):
    """c = 300 m/s (30x the usual): the CFL rule takes ~15x more substeps and stays stable."""
    base = ["scene=sauce_on_donut", "accuracy=draft", "~scene.dynamic.donut", "scene.duration=0.1"]
    soft = build_world(compose_cfg(base), log=quiet)
    stiff = build_world(compose_cfg(base + ["scene.dynamic.sauce.material.speed_of_sound=300.0"]), log=quiet)
    e0 = energy(stiff)
    run(soft)
    run(stiff)
    assert stiff.substeps > 10 * soft.substeps
    x, v = stiff.particle_state()
    assert np.isfinite(x).all() and np.isfinite(v).all()
    assert energy(stiff) <= e0 * (1 + 1e-3)  # falling and splashing only dissipate energy


def test_too_stiff_for_the_substep_budget_is_a_clear_error(compose_cfg):
    cfg = compose_cfg(["scene=sauce_on_donut", "accuracy=draft", "~scene.dynamic.donut",
                       "scene.dynamic.sauce.material.speed_of_sound=1.0e5"])
    w = build_world(cfg, log=quiet)
    with pytest.raises(SimulationBlowUp, match=r"^sph: .*step 0.*CFL needs"):
        w.step()


@pytest.mark.parametrize("fluid_softness", [0.0, 0.25])
def test_fast_jet_into_a_wall(compose_cfg, fluid_softness):
    """A 6 m/s jet of fluid against a 6 mm wall (less than one particle spacing, 7.5 mm, at draft)
    that spans the domain: nothing passes through and no energy appears, with a hard or a soft
    contact blend."""
    from omegaconf import open_dict

    from raf.config import StaticSourceConfig, TransformConfig

    cfg = compose_cfg(["scene=sauce_on_donut", "accuracy=draft", "~scene.dynamic.donut", "~scene.static.table",
                       "~scene.static.plate",
                       "scene.dynamic.sauce.transform.position=[0.0,0.0,0.3]", "scene.dynamic.sauce.velocity=[6.0,0.0,0.0]",
                       "scene.dynamic.sauce.material.viscosity=0.01", "scene.duration=0.1", "scene.gravity=[0.0,0.0,0.0]",
                       f"scene.contact.fluid_softness_dx={fluid_softness}"])
    with open_dict(cfg.scene.static):
        cfg.scene.static["wall"] = StaticSourceConfig(kind="box", size=[0.006, 0.5, 0.7],  # spans the domain
                                                      transform=TransformConfig(position=[0.103, 0.0, 0.25]))
    w = build_world(cfg, log=quiet)
    e0 = energy(w)
    run(w)
    x, v = w.particle_state()
    assert np.isfinite(x).all()
    assert x[:, 0].max() <= 0.1 + 1e-6  # the wall's near face: no particle inside or behind it
    assert energy(w) <= e0 * (1 + 1e-3)


@pytest.mark.parametrize("density", [10.0, 1.0e4])
def test_fluid_much_lighter_or_denser_than_the_soft_body(compose_cfg, density):
    """Sauce 40x lighter or 25x denser than the 400 kg/m^3 donut: stable, and the coupling still
    balances. The light sauce (5 Pa s at 10 kg/m^3: nu = 0.5 m^2/s) needs about 2400 substeps a
    frame for its explicit viscosity, past draft's cap of 2000."""
    cfg = compose_cfg(["scene=sauce_on_donut", "accuracy=draft", "scene.duration=0.1",
                       "accuracy.max_substeps_per_step=3000",
                       f"scene.dynamic.sauce.material.density={density}", "scene.dynamic.sauce.velocity=[0.0,0.0,-2.0]"])
    w = build_world(cfg, log=quiet)
    run(w)
    x, v = w.particle_state()
    assert np.isfinite(x).all() and np.isfinite(v).all()
    ci = w.coupling_objects["grid_exchange"].impulses()
    assert np.linalg.norm(ci["to_particles"]) > 0  # they met
    assert ci["net_max_per_substep"] < 1e-6 * max(np.linalg.norm(ci["to_particles"]), 1e-12)
