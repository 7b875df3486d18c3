"""Shared test helpers: Hydra composition of RAF configs and tiny CPU scenes.

Warp caches compiled kernels on disk, so every kernel variant compiles once per machine;
test scenes keep to a few thousand particles so the suite stays within minutes on 2 cores.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import warp as wp

from raf.config import compose

wp.config.quiet = True

ROOT = Path(__file__).resolve().parent.parent
SHARED_DONUT = ROOT.parent / "shared" / "assets" / "donut" / "donut.ply"


@pytest.fixture
def compose_cfg():
    return compose


@pytest.fixture
def real_donut():
    if not SHARED_DONUT.is_file():
        pytest.skip(f"real 3DGS donut not present at {SHARED_DONUT} (it lives in ../shared, outside the project)")
    return SHARED_DONUT


def _momentum(w) -> np.ndarray:
    _, v = w.particle_state()
    return (w.particles.mass[:, None] * v.astype(np.float64)).sum(0)


@pytest.fixture
def grid_exchange_run():
    """Step a World with an MPM grid exchange and no static world to its end: the bodies must have
    exchanged momentum (> 1e-3 N s), and what one side gained the other lost (to 1e-6 of it).
    Returns the momentum balance's error, |P(t) - P(0) - J_walls - M g t| / (M |g| t)."""

    def run(w) -> float:
        p0 = _momentum(w)
        for _ in range(w.n_steps):
            w.step()
        ci = w.coupling_objects["grid_exchange"].impulses()
        exchanged = np.linalg.norm(ci["to_particles"])
        assert exchanged > 1e-3  # they collided
        assert np.linalg.norm(ci["to_mpm"] + ci["to_particles"]) < 1e-6 * exchanged
        led = w.ledger()
        walls = led.get("static_collider", np.zeros(3)) + led.get("domain_walls", np.zeros(3))
        mtot = w.particles.mass.sum()
        g = np.asarray(w.cfg.scene.gravity, np.float64)
        return float(np.linalg.norm(_momentum(w) - p0 - walls - mtot * g * w.time) / (mtot * np.linalg.norm(g) * w.time))

    return run

