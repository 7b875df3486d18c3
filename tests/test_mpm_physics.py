"""MLS-MPM against analytic solutions and conservation laws (CPU, a few hundred particles)."""

import numpy as np
import pytest

from raf.engine.build import build_world

G = 9.81


def build(compose_cfg, *over):
    cfg = compose_cfg(["scene=block_drop", "accuracy=draft", "accuracy.dx=0.02", *over])
    return build_world(cfg, log=lambda *_: None), cfg


def momentum(world):
    mpm = world.solvers["mpm"]
    return (mpm.mass.numpy().astype(np.float64)[:, None] * mpm.v.numpy().astype(np.float64)).sum(0)


def test_free_fall_matches_g_t(compose_cfg):
    w, cfg = build(compose_cfg)
    mpm = w.solvers["mpm"]
    x0 = mpm.x.numpy().copy()
    # 0.08 s: the block bottom (0.11 m) falls 3.1 cm; its lowest stencil nodes stay > 2 softness
    # lengths above the slab top (0.0275 m), so no contact acts yet
    dt, n = 1.0e-3, 80
    for _ in range(n):
        mpm.substep(dt)
    t = n * dt
    v = mpm.v.numpy().astype(np.float64)
    # a uniform velocity field is reproduced exactly by the B-spline transfers; float32 sums
    # of 27 weights round at ~1e-7 relative
    assert np.allclose(v[:, 2], -G * t, rtol=2e-6)
    assert np.abs(v[:, :2]).max() < 5e-6 * G * t
    # symplectic Euler: x_n = x_0 - g dt^2 n(n+1)/2 = -(1/2) g t^2 - (1/2) g dt t exactly
    dz = mpm.x.numpy().astype(np.float64)[:, 2] - x0[:, 2]
    assert np.allclose(dz, -0.5 * G * t * t - 0.5 * G * dt * t, atol=2e-6)
    # nothing touched a boundary: the ledger is empty
    assert np.abs(w.ledger()["static_mesh"]).max() == 0.0


@pytest.mark.parametrize("viscosity", [0.0, 5.0])
def test_momentum_balance_without_contact(compose_cfg, viscosity):
    """With stress active (spinning, sheared block; viscous or not) and no boundary contact,
    P(t) - P(0) - M g t = 0 to float precision: MLS-MPM transfers conserve momentum."""
    w, cfg = build(compose_cfg, f"scene.dynamic.block.material.viscosity={viscosity}")
    assert ("viscosity" in w.effects) == (viscosity > 0)
    mpm = w.solvers["mpm"]
    x = mpm.x.numpy().astype(np.float64)
    c = x.mean(0)
    omega = np.array([3.0, -2.0, 5.0])  # rad/s
    v = np.cross(omega, x - c) + np.array([0.3, 0.0, 0.5])
    mpm.v.assign(v.astype(np.float32))
    p0 = momentum(w)
    mtot = mpm.total_mass
    dt, n = 5e-4, 150
    for _ in range(n):
        mpm.substep(dt)
    t = n * dt
    err = np.linalg.norm(momentum(w) - p0 - mtot * np.array([0, 0, -G]) * t)
    assert np.abs(w.ledger()["static_mesh"]).max() == 0.0 and np.abs(w.ledger()["domain_walls"]).max() == 0.0
    # float32 state: relative error ~1e-7 per substep at worst, 150 substeps
    assert err / (mtot * G * t) < 1e-5
    # and the block really deformed (stress was active): F is no longer the identity
    assert np.abs(mpm.F.numpy() - np.eye(3)).max() > 1e-3


def test_elastic_block_settles_on_static_mesh(compose_cfg):
    w, cfg = build(compose_cfg)
    for _ in range(w.n_steps):
        w.step()
    mpm = w.solvers["mpm"]
    x, v = mpm.x.numpy(), mpm.v.numpy()
    sdf, _, _ = w.static_world.query(x)
    dx = w.dx
    # grid-node contact holds particles at or slightly above the surface: no particle may be
    # more than 0.1 dx inside the slab
    assert -sdf.min() < 0.1 * dx
    # it rests on the slab (bottom within about one cell of the top) and has stopped
    assert sdf.min() < 1.0 * dx
    assert np.abs(v).max() < 0.05
    # at rest the slab carries the weight: over the whole run, ledger(mesh) + M g t ~ P(t) - P(0) ~ 0
    led = w.ledger()
    p = momentum(w)
    bal = p - (led["gravity"] + led["static_mesh"] + led["domain_walls"])
    assert np.linalg.norm(bal) / (mpm.total_mass * G * w.time) < 1e-5


@pytest.mark.parametrize("model", ["neo_hookean", "von_mises"])
def test_other_models_are_stable(compose_cfg, model):
    w, cfg = build(compose_cfg, f"scene.dynamic.block.material.model={model}",
                   "scene.dynamic.block.material.yield_stress=2000", "scene.duration=0.3")
    for _ in range(w.n_steps):
        w.step()
    x = w.solvers["mpm"].x.numpy()
    assert np.isfinite(x).all() and x[:, 2].min() > 0.0


def test_von_mises_return_mapping_stays_on_yield_surface(compose_cfg):
    w, cfg = build(compose_cfg, "scene.dynamic.block.material.model=von_mises",
                   "scene.dynamic.block.material.yield_stress=1000")
    mpm = w.solvers["mpm"]
    mu = float(mpm.mu.numpy()[0])
    shear = np.array([[1.0, 0.6, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], np.float32)
    mpm.F.assign(np.tile(shear, (mpm.n, 1, 1)))
    mpm.substep(1e-5)
    s = np.linalg.svd(mpm.F.numpy().astype(np.float64), compute_uv=False)
    e = np.log(s)
    dev = e - e.mean(1, keepdims=True)
    # radial return: |dev(Hencky strain)| = tau_y / (2 mu) after projection (float32 SVD)
    assert np.allclose(np.linalg.norm(dev, axis=1), 1000 / (2 * mu), rtol=1e-3)


def test_stiff_material_is_stable_at_default_cfl(compose_cfg):
    """E = 1e8 Pa (wave speed ~370 m/s): the CFL rule picks the substeps, nothing blows up."""
    w, cfg = build(compose_cfg, "scene.dynamic.block.material.youngs_modulus=1.0e8", "scene.duration=0.15")
    for _ in range(w.n_steps):
        w.step()
    assert w.substeps > 100
    assert np.isfinite(w.solvers["mpm"].x.numpy()).all()


def test_viscosity_damps_vibration_not_free_flight(compose_cfg):
    """Kelvin-Voigt damping: an oscillating block loses kinetic energy of deformation faster
    with viscosity, while a rigid translation (C = 0) is untouched."""
    ke = {}
    for eta in (0.0, 20.0):
        w, cfg = build(compose_cfg, f"scene.dynamic.block.material.viscosity={eta}", "~scene.static.slab",
                       "scene.gravity=[0.0,0.0,0.0]")
        mpm = w.solvers["mpm"]
        x = mpm.x.numpy().astype(np.float64)
        c = x.mean(0)
        mpm.v.assign((2.0 * (x - c) * [1.0, -1.0, 0.0]).astype(np.float32))  # a pure-shear breathing mode
        for _ in range(400):
            mpm.substep(2e-4)
        ke[eta] = float((mpm.mass.numpy() * (mpm.v.numpy() ** 2).sum(1)).sum())
    assert ke[20.0] < 0.5 * ke[0.0]
    w, cfg = build(compose_cfg, "scene.dynamic.block.material.viscosity=20.0", "~scene.static.slab",
                   "scene.gravity=[0.0,0.0,0.0]")
    mpm = w.solvers["mpm"]
    mpm.v.assign(np.tile(np.float32([0.3, 0.1, -0.2]), (mpm.n, 1)))
    for _ in range(50):
        mpm.substep(2e-4)
    assert np.allclose(mpm.v.numpy(), [0.3, 0.1, -0.2], atol=1e-5)


@pytest.mark.parametrize("sort", [False, True])
def test_runs_p2g_matches_atomic_p2g(sort):
    """The runs P2G (runs of same-cell particles summed in registers, each node plane on its own
    thread) must give the plain atomic P2G's result: run both on CPU from the same shuffled,
    spinning block for 20 substeps (with the ground contact) and compare. ``sort``: both first
    sort their arrays by cell (MPMSolver.reorder), so that the runs hold several particles, not
    single ones. They sum the same float32 terms in a different order, so they agree to float32
    rounding (a few 1e-6 relative), not bit for bit."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    from bench_mpm import setup

    runs = []
    for t in ("atomic", "runs"):
        s = setup(3000, "cpu", transfer=t, shuffle=True)
        x = s.x.numpy().astype(np.float64)
        v = np.cross([0.0, 0.0, 4.0], x - x.mean(0)) + [0.2, -0.1, -0.5]
        s.v.assign(v.astype(np.float32))
        if sort:
            s.reorder()
        for _ in range(20):
            s.substep(2e-4)
        by_id = lambda a: a[s.slot.numpy()]  # back in the order the particles were built
        runs.append((s.grid_m.numpy(), by_id(s.x.numpy()), by_id(s.v.numpy()), by_id(s.F.numpy())))
    (m0, x0, v0, f0), (m1, x1, v1, f1) = runs
    assert np.abs(m1 - m0).max() <= 1e-5 * m0.max()
    assert np.abs(x1 - x0).max() < 1e-6
    assert np.abs(v1 - v0).max() <= 1e-4 * np.abs(v0).max()
    assert np.abs(f1 - f0).max() < 1e-4


def _cuda_available() -> bool:
    import warp as wp

    return wp.is_cuda_available()


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=pytest.mark.skipif(
    not _cuda_available(), reason="no CUDA device: the red.global.add.v4.f32 path runs only on sm_90 cards"))])
@pytest.mark.parametrize("transfer", ["atomic", "runs"])
def test_vector_atomic_p2g_matches_scalar_atomics(device, transfer):
    """P2G's node adds as one 16-byte vector reduction (sm_90) must give the grid of four float
    atomics. Where the card lacks the instruction (the CPU here) the snippet falls back to Warp's
    atomic_add, so the grids are bit for bit equal (on the CPU the two paths are one, and what can
    fail there is the check against the particles' mass and momentum); on an H100 the order of the
    float adds differs, so they agree to float32 rounding (measured 1.1e-6 of the largest node
    value at 262k particles, results/performance/README.md): the bound is 1e-5."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    from bench_mpm import setup

    grids = []
    for va in (False, True):
        s = setup(3000, device, transfer=transfer, shuffle=True, vector_atomics=va)
        x = s.x.numpy().astype(np.float64)
        s.v.assign((np.cross([0.0, 0.0, 4.0], x - x.mean(0)) + [0.2, -0.1, -0.5]).astype(np.float32))
        s.reorder()
        s.transfer_to_grid(2e-4)
        grid = s.grid.numpy().astype(np.float64)
        grids.append(grid)
        # what either path must scatter, whatever the device: the particles' mass and momentum
        # (B-spline weights sum to 1, APIC's affine part and the stress have no net momentum);
        # float32 sums of 3000 x 27 adds: 1e-6
        m, v = s.mass.numpy().astype(np.float64), s.v.numpy().astype(np.float64)
        assert grid[..., 3].sum() == pytest.approx(m.sum(), rel=1e-6)
        p = (m[:, None] * v).sum(0)
        assert np.abs(grid[..., :3].reshape(-1, 3).sum(0) - p).max() <= 1e-6 * np.abs(p).max()
    scalar, vector = grids
    assert np.abs(scalar[..., 3]).max() > 0  # the block scattered its mass
    if device == "cpu":
        assert np.array_equal(scalar, vector)
    else:
        assert np.abs(vector - scalar).max() <= 1e-5 * np.abs(scalar).max()


def test_reordered_particle_arrays_give_the_same_outputs(compose_cfg):
    """MPMSolver.reorder() (on CUDA once a step) sorts the particle arrays spatially in memory.
    Nothing outside the solver may see it: after three steps of the falling donut, the particle
    state in ParticleSet order and the recoupled Gaussians agree with a run that never reorders,
    to float32 rounding (the sums run in another order: measured 2.2e-7 m)."""
    runs = []
    for every in (0, 1):
        w = build_world(compose_cfg(["scene=gs_drop", "accuracy=draft"]), log=lambda *_: None)
        w.solvers["mpm"].reorder_every = every
        for _ in range(3):
            w.step()
        mpm = w.solvers["mpm"]
        rc = w.recouplers["donut"]
        runs.append((w.particle_state()[0], rc.deform(mpm.x, mpm.visual_F(), mpm.slot).centres, mpm.ids.numpy()))
    (x0, g0, ids0), (x1, g1, ids1) = runs
    assert (ids0 == np.arange(len(ids0))).all() and not (ids1 == np.arange(len(ids1))).all()  # it did reorder
    assert np.abs(x1 - x0).max() < 1e-5
    assert np.abs(g1 - g0).max() < 1e-5


def angular_momentum(mpm, dx: float) -> np.ndarray:
    """Total angular momentum about the origin: sum m (x x v) plus APIC's affine part, m D : C with
    D = dx^2 / 4 I for quadratic B-splines (Jiang et al. 2015, APIC, section 5.3): L_i = m (dx^2/4) e_ijk C_kj."""
    m = mpm.mass.numpy().astype(np.float64)
    x, v, c = (a.numpy().astype(np.float64) for a in (mpm.x, mpm.v, mpm.C))
    lin = (m[:, None] * np.cross(x, v)).sum(0)
    axial = np.stack([c[:, 2, 1] - c[:, 1, 2], c[:, 0, 2] - c[:, 2, 0], c[:, 1, 0] - c[:, 0, 1]], 1)
    return lin + (m[:, None] * 0.25 * dx * dx * axial).sum(0)


@pytest.mark.parametrize("viscosity", [0.0, 5.0])
def test_angular_momentum_of_a_spinning_block_is_conserved(compose_cfg, viscosity):
    """A spinning, deforming block without gravity or contact: APIC transfers and a symmetric
    Kirchhoff stress conserve angular momentum (a stress with an antisymmetric part, e.g. a
    viscous term eta 2C instead of eta (C + C^T), would torque the block)."""
    w, cfg = build(compose_cfg, f"scene.dynamic.block.material.viscosity={viscosity}", "~scene.static.slab",
                   "scene.gravity=[0.0,0.0,0.0]")
    mpm = w.solvers["mpm"]
    x = mpm.x.numpy().astype(np.float64)
    c = x.mean(0)
    omega = np.array([3.0, -2.0, 5.0])  # rad/s, with a shear on top so that stress acts
    v = np.cross(omega, x - c) + 2.0 * (x - c) * [1.0, -1.0, 0.0]
    mpm.v.assign(v.astype(np.float32))
    l0 = angular_momentum(mpm, cfg.accuracy.dx)
    for _ in range(200):
        mpm.substep(5e-4)
    l1 = angular_momentum(mpm, cfg.accuracy.dx)
    assert np.abs(mpm.F.numpy() - np.eye(3)).max() > 1e-2  # it deformed
    # float32 state over 200 substeps: 1e-4 of |L| (measured ~1e-6)
    assert np.linalg.norm(l1 - l0) < 1e-4 * np.linalg.norm(l0)


def start_simple_shear(mpm, gamma: float) -> None:
    """v = (gamma z, 0, 0) about the block's mid-height, with APIC's C = grad v to match."""
    x = mpm.x.numpy().astype(np.float64)
    z = x[:, 2] - x[:, 2].mean()
    mpm.v.assign(np.stack([gamma * z, 0 * z, 0 * z], 1).astype(np.float32))
    mpm.C.assign(np.tile(np.float32([[0, 0, gamma], [0, 0, 0], [0, 0, 0]]), (mpm.n, 1, 1)))


def apic_kinetic_energy(mpm, dx: float) -> float:
    """sum m |v|^2 / 2 plus APIC's affine part, m tr(C D C^T) / 2 with D = dx^2 / 4 I (quadratic B-splines)."""
    m = mpm.mass.numpy().astype(np.float64)
    v, c = mpm.v.numpy().astype(np.float64), mpm.C.numpy().astype(np.float64)
    return 0.5 * float((m * (v**2).sum(1)).sum()) + 0.5 * 0.25 * dx * dx * float((m * (c**2).sum((1, 2))).sum())


def test_viscous_dissipation_of_a_simple_shear_is_eta_gamma_squared(compose_cfg):
    """Kelvin-Voigt: sigma = eta (grad v + grad v^T) dissipates 2 eta eps:eps = eta gamma^2 per unit
    volume in a simple shear v = (gamma z, 0, 0). Over the first 0.1 ms (before the free faces,
    where the traction must vanish, reshape the profile: by 2 ms the rate is 6 % lower) the
    kinetic energy of a nearly stress-free (E = 1 Pa) block, APIC's affine part m tr(C D C^T) / 2
    included, drops by eta gamma^2 V t more with viscosity than without, to 2 % (measured 0.2 %)."""
    eta, gamma, dt, n = 5.0, 2.0, 1e-5, 10
    dx = 0.01
    drop = {}
    for visc in (0.0, eta):
        w, cfg = build(compose_cfg, f"accuracy.dx={dx}", f"scene.dynamic.block.material.viscosity={visc}",
                       "scene.dynamic.block.material.youngs_modulus=1.0", "~scene.static.slab",
                       "scene.gravity=[0.0,0.0,0.0]")
        mpm = w.solvers["mpm"]
        start_simple_shear(mpm, gamma)
        k0 = apic_kinetic_energy(mpm, dx)
        for _ in range(n):
            mpm.substep(dt)
        drop[visc] = k0 - apic_kinetic_energy(mpm, dx)
        volume = float(mpm.vol.numpy().sum())
    want = eta * gamma**2 * volume * n * dt
    assert (drop[eta] - drop[0.0]) == pytest.approx(want, rel=0.02), (drop, want)


def test_elastic_energy_of_a_simple_shear_is_mu_gamma_squared_over_two(compose_cfg):
    """A block sheared at rate gamma (v = (gamma z, 0, 0), no viscosity): after t its shear strain is
    gamma t and the kinetic energy lost is the elastic energy stored, mu (gamma t)^2 / 2 per unit
    volume (fixed corotated reduces to linear elasticity at small strain: mu = E / (2 (1 + nu))).
    t = 0.5 ms, before shear waves (6.2 m/s) from the free faces reach beyond a cell. Symplectic
    Euler evaluates the stress at the start of each substep, so the work done in n substeps is
    mu gamma^2 dt^2 n (n - 1) / 2 per unit volume (1 - 1/n of the continuous value); to 4 %
    (measured 1.9 % low: the faces' cells). A halved shear modulus fails here."""
    e_mod, nu, gamma, dt, n, dx = 1.0e5, 0.3, 2.0, 1e-5, 50, 0.01
    mu = e_mod / (2 * (1 + nu))
    w, cfg = build(compose_cfg, f"accuracy.dx={dx}", "~scene.static.slab", "scene.gravity=[0.0,0.0,0.0]",
                   f"scene.dynamic.block.material.youngs_modulus={e_mod}",
                   f"scene.dynamic.block.material.poisson_ratio={nu}")
    mpm = w.solvers["mpm"]
    start_simple_shear(mpm, gamma)
    k0 = apic_kinetic_energy(mpm, dx)
    for _ in range(n):
        mpm.substep(dt)
    lost = k0 - apic_kinetic_energy(mpm, dx)
    want = mu * gamma**2 * dt**2 * n * (n - 1) / 2 * float(mpm.vol.numpy().sum())
    assert lost == pytest.approx(want, rel=0.04), (lost, want)


def test_free_bar_trades_kinetic_for_elastic_energy():
    """The free bar of raf.validation.mpm.bar_mode (dx = 20 mm), started in its first axial mode
    with only kinetic energy E0: at a quarter period the continuum holds it all as elastic energy
    (MPMSolver.stored_energy, sum V_p psi(F_p)) and the free oscillation can only lose energy. The
    measured elastic peak is 0.975 E0 at 0.26 T; APIC's kinetic energy (with the affine part) plus
    the elastic energy oscillates by about 1 % about a slow decay (+1.06 % at most, 0.80 E0 after
    2.5 periods), so the bounds are: peak within 5 % of E0 between 0.2 and 0.3 T, never more than
    1.5 % above E0, and below E0 at the end."""
    from raf.validation.mpm import bar_mode

    r = bar_mode(0.3, 0.06, 0.02)
    e0 = r["kinetic"][0] + r["elastic"][0]
    assert r["elastic"][0] < 1e-6 * e0  # undeformed at the start (float32 round-off of psi(I))
    first = r["t"] < 0.5 * r["expected"]
    k = int(np.argmax(r["elastic"][first]))
    assert 0.95 < r["elastic"][k] / e0 < 1.02 and 0.2 < r["t"][k] / r["expected"] < 0.3
    total = (r["kinetic"] + r["elastic"]) / e0
    assert total.max() < 1.015 and total[-1] < 1.0
