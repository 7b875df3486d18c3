"""The nozzle emitter: it pours the volume it was asked for, its jet falls ballistically, and the
momentum it brings in is accounted for in the ledger."""

from __future__ import annotations

import numpy as np
import pytest

from raf.abstraction.emitters import make_nozzle
from raf.errors import ConfigError
from raf.engine.build import build_world

NOZZLE = ["scene=fluid_in_bowl", "accuracy=draft", "~scene.static.table", "~scene.static.bowl",
          "scene.dynamic.water.rate=2e-4", "scene.dynamic.water.start=0.0", "scene.dynamic.water.pour_duration=0.1",
          "scene.dynamic.water.velocity=[0.0,0.0,-0.5]"]


def quiet(*_):
    pass


def test_nozzle_layers_pour_the_requested_volume():
    s = 0.005
    nz = make_nozzle("k", [0, 0, 0.2], [0.3, 0.0, -0.4], rate=3e-4, start=0.2, duration=0.6, spacing=s)
    u = np.array([0.3, 0.0, -0.4]) / 0.5
    rel = nz.layer - [0, 0, 0.2]
    assert np.abs(rel @ u).max() < 1e-12  # the disc is normal to the exit velocity
    assert np.linalg.norm(rel, axis=1).max() <= nz.radius + 1e-12
    assert nz.radius == pytest.approx(np.sqrt(3e-4 / 0.5 / np.pi))
    # the layers realise the rate exactly; the volume is rate x time to within half a layer
    assert nz.rate == pytest.approx(3e-4, rel=1e-12)
    assert abs(nz.count * s**3 - 3e-4 * 0.6) <= 0.5 * len(nz.layer) * s**3 + 1e-15
    assert nz.times[0] == 0.2 and nz.times[-1] < 0.2 + 0.6


def test_nozzle_narrower_than_a_particle_is_an_error():
    with pytest.raises(ConfigError, match="scene.dynamic.tap.*narrower than the fluid spacing"):
        make_nozzle("scene.dynamic.tap", [0, 0, 0], [0, 0, -2.0], rate=1e-8, start=0, duration=1, spacing=0.005)
    with pytest.raises(ConfigError, match="rate > 0"):
        make_nozzle("scene.dynamic.tap", [0, 0, 0], [0, 0, -2.0], rate=0.0, start=0, duration=1, spacing=0.005)


def test_jet_falls_ballistically_and_the_ledger_closes(compose_cfg):
    w = build_world(compose_cfg(NOZZLE), log=quiet)
    sph, nz = w.solvers["sph"], w.nozzles["water"]
    assert sph.n_active == 0 and "emitter" in w.effects
    g = w.gravity
    for _ in range(3):  # 0.1 s: the jet is in free fall, the first layer has not reached the floor
        w.step()
    # layers emitted so far: those with t_k <= the last substep's start time (one substep late at most)
    due = int((nz.times <= w.time + 1e-12).sum())
    assert due - 1 <= sph.n_active // len(nz.layer) <= due
    x, v = w.particle_state()
    active = w.active()
    first = x[w.solvers["sph"].scene_index[:len(nz.layer)]]  # the first layer, emitted at t = 0
    # analytic: x0 + u t + g t^2 / 2. Tolerance 1.5 mm (0.2 spacings): the stream's own pressure and
    # the emission's one-substep timing are all that move it off the parabola
    t = w.time
    expect = nz.layer + nz.velocity * t + 0.5 * g * t * t
    assert np.abs(first - expect).max() < 1.5e-3
    # momentum: P(t) = J_gravity + J_walls + J_emitter (what the nozzle brought in); inactive at rest
    assert np.all(v[~active] == 0)
    m = w.particles.mass
    p = (m[:, None] * v.astype(np.float64)).sum(0)
    j = sum(w.ledger().values())
    scale = sph.total_mass * np.linalg.norm(g) * t
    assert np.linalg.norm(p - j) / scale < 1e-5  # float32 velocities summed over ~1e3 particles
    assert np.linalg.norm(w.ledger()["emitter"] - sph.total_mass * nz.velocity) < 1e-6 * scale


def test_nozzle_inside_the_static_mesh_is_an_error(compose_cfg):
    cfg = compose_cfg(["scene=fluid_in_bowl", "accuracy=draft", "scene.dynamic.water.transform.position=[0.0,0.0,0.016]",
                       "scene.dynamic.water.rate=1e-4"])  # in the bowl's 12 mm floor
    with pytest.raises(ConfigError, match="scene.dynamic.water.transform.position.*inside the static_mesh"):
        build_world(cfg, log=quiet)
