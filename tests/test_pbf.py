"""Position-based fluids (raf/solvers/pbf.py): the rest lattice, a column at rest, a free drop, the
Koshizuka-Oka dam break, momentum through its ledger, and the solver chosen from a config."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from raf.config import validate
from raf.errors import ConfigError
from raf.engine.build import build_world
from raf.solvers.pbf import JACOBI_OMEGA
from raf.validation.case import quiet
from raf.validation.pbf import column_at_rest, free_drop, pbf_in_tank
from raf.validation.sph import RHO0, dam_break, energy_rise, front_error, ko_data

ROOT = Path(__file__).resolve().parent.parent


def _jacobi_spectral_radius(spacing: float, h: float = 2.0, n: int = 8) -> float:
    """lambda_max(D^-1 A) of the density constraints of an n^3 lattice block (A = J J^T for equal
    masses, J the Spiky-gradient Jacobian of rho_i / rho_0 - 1), computed here in numpy."""
    g = np.arange(n) * spacing
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    jac = np.zeros((len(x), 3 * len(x)))
    for i, nbrs in enumerate(cKDTree(x).query_ball_point(x, h)):
        for j in nbrs:
            d = x[i] - x[j]
            r = np.linalg.norm(d)
            if j == i or r >= h:
                continue
            gw = -45.0 / (np.pi * h**6) * (h - r) ** 2 / r * d
            jac[i, 3 * i:3 * i + 3] += gw
            jac[i, 3 * j:3 * j + 3] -= gw
    a = jac @ jac.T
    dg = np.sqrt(np.diag(a))
    return float(np.linalg.eigvalsh(a / np.outer(dg, dg)).max())


def test_jacobi_relaxation_converges_even_compressed():
    """Jacobi on the density constraints converges iff omega lambda_max(D^-1 A) < 2; the rest
    lattice at h = 2 s and the same lattice compressed by 10 % (denser neighbourhoods)."""
    for spacing in (1.0, 0.9):
        assert JACOBI_OMEGA * _jacobi_spectral_radius(spacing) < 2.0


def test_the_rest_lattice_has_the_rest_density():
    """A block filling a closed tank, before any step: Poly6's kernel sum is normalised on the
    lattice, so every particle with a full neighbourhood (fluid or boundary) reads rho_0. The
    normalisation is about 1 %: leaving it out fails this by two orders of magnitude."""
    pbf = pbf_in_tank([0.1, 0.1, 0.1], [0, 0, 0], [0.1, 0.1, 0.1], 0.01, iterations=1)
    pbf.substep(1e-9)  # one pass of the constraint at no motion: it computes rho
    rho = pbf.density()
    x = pbf.x.numpy()
    below_top = x[:, 2] < 0.1 - 2 * 0.01  # the top is a free surface (the tank is open)
    assert np.abs(rho[below_top] / RHO0 - 1).max() < 1e-4


def test_a_column_at_rest_keeps_its_density_and_the_floor_carries_its_weight():
    """A 0.1 m column of 10 mm particles settled at 8 iterations. The solver's interior density
    within 1 % of rho_0 (measured +0.2 %); the floor load from the static ledger equals the weight
    within 1 % (statics, measured 0.04 %; a halved boundary impulse gives 0.5). By volume (mass over
    twice the mean height times the area) it reads +5.9 %: the settled, disordered packing is
    denser than the lattice the kernel sum is normalised on (docs/solvers/pbf.md); 8 % bounds it."""
    r = column_at_rest(0.01, iterations=8)
    assert abs(r["density"] / RHO0 - 1) < 0.01
    assert abs(r["load_over_weight"] - 1) < 0.01
    assert abs(r["volume_density"] / RHO0 - 1) < 0.08


def test_a_free_drop_onto_the_static_mesh_never_gains_energy():
    """A 6 cm cube of fluid falls 5 cm onto the tank floor (M_static's SDF and boundary particles):
    mechanical energy can only fall (conservation law; float32 rounding is ~1e-6 of it), and most
    of it is gone once it has splashed and settled (measured: -91 % after 0.4 s)."""
    r = free_drop()
    e = r["energy"]
    assert energy_rise(r) < 1e-5
    assert e[-1] < 0.3 * e[0]


def test_dam_break_front_against_koshizuka_oka():
    """The shipped dam break at 15 particles across with solver pbf, against the published surge
    front (../shared/validation): mean error within 10 % (measured +5.1 %, largest +14 % late, where
    the free-slip floor lets the front run ahead, as for SPH), and the collapse gains no energy."""
    data = ko_data()
    if data is None:
        pytest.skip("../shared/validation/koshizuka_oka_1996_front.csv is absent")
    r = dam_break(15, "pbf")
    assert r["blow_up"] is None
    assert abs(np.mean(front_error(r, data))) < 0.10
    assert energy_rise(r) < 1e-3


def test_pbf_and_mpm_conserve_momentum_through_the_grid(compose_cfg, grid_exchange_run):
    """Sauce (as PBF) thrown at a falling donut (MPM), no static world: the grid exchange is
    internal, so P(t) - P(0) = M g t up to float rounding; what PBF gains MPM loses."""
    cfg = compose_cfg(["scene=sauce_on_donut", "accuracy=draft", "~scene.static.table", "~scene.static.plate",
                       "scene.dynamic.sauce.solver=pbf", "scene.dynamic.donut.transform.position=[0.0,0.0,0.25]",
                       "scene.dynamic.sauce.transform.position=[0.07,0.0,0.38]",
                       "scene.dynamic.sauce.velocity=[0.0,0.0,-2.5]", "scene.duration=0.1"])
    w = build_world(cfg, log=quiet)
    assert w.order == ["mpm", "pbf"] and w.couplings == ["mpm_pbf_grid_exchange"]
    # PBF's velocities are (p - x)/dt of float32 positions near 0.3 m (3e-8 m apart): 2e-5 measured
    assert grid_exchange_run(w) < 1e-4


def test_vorticity_confinement_is_in_the_ledger():
    """Confinement adds momentum by design; with it on, a swirling blob in free space (no gravity,
    no walls in reach) changes momentum by exactly what the ledger's entry says."""
    from raf.abstraction.lattices import fluid_block
    from raf.solvers.options import Domain
    from raf.solvers.pbf import PBFConfig, PBFSolver

    s = 0.01
    x = fluid_block([-0.04] * 3, [0.04] * 3, s, [-0.5] * 3)
    v = np.random.default_rng(0).normal(0.0, 0.2, x.shape)  # a random swirl: confinement does not cancel
    pbf = PBFSolver(x, v, np.zeros((0, 3)), config=PBFConfig(spacing=s, density=RHO0, vorticity=0.5),
                    domain=Domain(lower=[-0.5] * 3, upper=[0.5] * 3), gravity=[0.0, 0.0, 0.0], device="cpu")
    p0 = pbf.m * pbf.v.numpy().astype(np.float64).sum(0)
    for _ in range(20):
        pbf.substep(2e-3)
    p1 = pbf.m * pbf.v.numpy().astype(np.float64).sum(0)
    led = pbf.ledger_numpy()
    j = np.linalg.norm(led["vorticity_confinement"])
    assert j > 0.1 * np.linalg.norm(p0)  # it acted
    assert np.linalg.norm(p1 - p0 - led["vorticity_confinement"] - led["static_collider"]) < 1e-3 * j


def test_a_viscous_drop_at_rest_in_zero_gravity_stays_at_rest(compose_cfg):
    """A honey-like drop (5 Pa s, the sauce) at rest with no gravity and nothing to touch: no force
    acts, so it must keep zero kinetic energy. The viscosity's bound on dt is taken at rho0; the
    deficient densities of the drop's rim (a fifth of rho0) in the viscosity made it explode to
    tens of joules within 0.1 s."""
    cfg = compose_cfg(["scene=sauce_on_donut", "accuracy=draft", "~scene.static.table", "~scene.static.plate",
                       "~scene.dynamic.donut", "scene.dynamic.sauce.solver=pbf", "scene.gravity=[0.0,0.0,0.0]",
                       "scene.dynamic.sauce.velocity=[0.0,0.0,0.0]", "scene.duration=0.1"])
    w = build_world(cfg, log=quiet)
    for _ in range(w.n_steps):
        w.step()
    _, v = w.particle_state()
    # m/s: float32 positions near 0.26 m are 3e-8 m apart, 2e-5 m/s over a 1.5 ms substep (2e-6 seen)
    assert np.abs(v).max() < 1e-4


def test_the_config_chooses_pbf_and_checks_its_keys(compose_cfg):
    cfg = compose_cfg(["scene=fluid_in_bowl", "accuracy=draft", "scene.dynamic.water.solver=pbf"])
    validate(cfg)
    with pytest.raises(ConfigError, match="surface_tension"):
        validate(compose_cfg(["scene=fluid_in_bowl", "scene.dynamic.water.solver=pbf",
                              "scene.dynamic.water.material.surface_tension=1.0"]))
    with pytest.raises(ConfigError, match="kind 'cloth' with solver 'pbf'"):
        validate(compose_cfg(["scene=cloth_on_statue", "scene.dynamic.cloth.solver=pbf"]))
    with pytest.raises(ConfigError, match="pbf_iterations"):
        validate(compose_cfg(["scene=fluid_in_bowl", "accuracy.pbf_iterations=0"]))


def test_fluid_in_bowl_runs_with_pbf(tmp_path):
    """As a user runs it: the nozzle pours every particle into the bowl, metrics name the solver."""
    run = tmp_path / "run"
    r = subprocess.run([str(Path(sys.executable).parent / "raf-sim"), "scene=fluid_in_bowl", "accuracy=draft",
                        "scene.dynamic.water.solver=pbf", "output.rerun=false", "output.usd=false",
                        f"hydra.run.dir={run}"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    m = json.loads((run / "metrics.json").read_text())
    assert m["solvers"] == ["pbf"] and "emitter" in m["effects"]
    t = np.load(run / "trajectory.npz", allow_pickle=True)
    x = t["x"][-1]
    # the bowl (rim radius 0.10 m, on the table top at z ~ 0.014 m) holds the water
    assert np.linalg.norm(x[:, :2], axis=1).max() < 0.1 and x[:, 2].min() > 0.0
