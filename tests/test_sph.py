"""WCSPH against hydrostatics and the Koshizuka & Oka (1996) dam-break experiment (CPU)."""


import numpy as np
import pytest
import trimesh

from raf.engine.build import build_world
from raf.abstraction.lattices import fluid_block
from raf.kinds import SPHVariant
from raf.solvers.options import Domain, Walls
from raf.solvers.sph import SPHConfig, SPHSolver
from raf.validation.sph import KO_DATA, fluid_in_tank, hydrostatic_column, ko_data, mechanical_energy

G = 9.81


@pytest.mark.slow
def test_hydrostatic_column():
    # s = 10 mm, 0.2 m of 1 Pa s fluid settled 1 s, measured 0.2 s; c = 10x the fastest free-fall
    # speed: ~1 % compressibility
    r = hydrostatic_column(0.01, "wcsph", 1.0, 0.2)
    # WCSPH density error: the target is 1 %; measured 0.3 % mean here
    assert r["density_error"] < 0.01
    # the floor of a vertical-walled tank carries the fluid's whole weight (statics): the static
    # boundary's vertical impulse over 0.2 s, per floor area, within 2 % (the column still sways
    # by up to 1 % of its weight; measured +0.7 %); a ledger that missed part of the boundary's
    # reaction fails here
    assert r["floor_pressure"] == pytest.approx(r["weight_pressure"], rel=0.02)
    # and the column stands as high as its mass fills the tank at rho_0, within 5 % (measured
    # -2.5 %: the outer layer sits nearer the walls than s/2; at 7 mm -12 %, docs/validation.md)
    assert r["top"] == pytest.approx(r["rest_height"], rel=0.05)
    # and the SPH pressure field grows linearly with depth; its slope carries the discretisation
    # error of WCSPH on a disordered particle set (measured 1.2 rho g here), bounded at 25 %
    assert -1.25 * 1000 * G < r["slope"] < -0.9 * 1000 * G


@pytest.mark.slow
def test_dam_break_front_against_koshizuka_oka():
    data = ko_data()
    if data is None:
        pytest.skip(f"validation data not present at {KO_DATA}")
    L, s = 0.146, 0.01  # the experiment's 2:1 column of width L; a slab 6 particles deep
    sph = fluid_in_tank([4 * L, 6 * s, 0.4], [L, 6 * s, 2 * L], s, mu=0.0, c=10 * np.sqrt(2 * G * 2 * L))
    times = data[:, 0] / np.sqrt(2 * G / L)
    t, front = 0.0, []
    for tk in times:
        while t < tk - 1e-12:
            dt = min(sph.stable_dt(0.4, float(np.abs(sph.v.numpy()).max()) + 2.0), tk - t)
            sph.substep(dt)
            t += dt
        xx = np.sort(sph.x.numpy()[:, 0])
        front.append((xx[-3] + s / 2) / L)  # third-farthest particle: robust to a lone droplet
    front = np.asarray(front)
    # the surge front follows the experiment over its whole published range, ahead of it, as
    # inviscid free-slip SPH runs against this experiment, whose gate release and floor friction
    # slow the real front: measured -0.3 % to +22.1 %, +10.1 % on average. The band is what this
    # model achieves, so that a change of its physics shows in either direction (gravity 0.8 x
    # as strong: +2.5 % on average; the model's accuracy itself is a validation question)
    rel = (front - data[:, 1]) / data[:, 1]
    assert np.all((rel >= -0.05) & (rel <= 0.25)), rel
    assert 0.05 <= rel.mean() <= 0.15, rel.mean()
    assert np.all(np.diff(front) >= -0.05)  # the front only advances


@pytest.mark.slow
def test_hydrostatic_column_dfsph():
    """DFSPH keeps the settled column within 0.1 % of rho_0 (WCSPH: 1 %) at a time step set by the
    flow speed alone (4 ms here, 10x the WCSPH step)."""
    s, H = 0.01, 0.2
    sph = fluid_in_tank([0.1, 0.1, 0.3], [0.1, 0.1, H], s, mu=1.0, c=20.0, variant="dfsph", tolerance=5e-4)
    dt = 0.004
    assert sph.stable_dt(0.4, 0.5) > dt
    for _ in range(125):  # 0.5 s
        sph.substep(dt)
    x, rho = sph.x.numpy(), sph.rho.numpy()
    top = np.percentile(x[:, 2], 99.9) + s / 2
    interior = (x[:, 2] > 2 * s) & (x[:, 2] < top - 3 * s)
    assert np.abs(rho[interior] / 1000 - 1).mean() < 1e-3  # measured 0.06 %
    assert np.abs(sph.v.numpy()).max() < 0.1  # at rest: measured 0.07 m/s
    it = sph.iterations
    assert it["steps"] == 125 and it["density"] >= 2 * it["steps"]  # the solver iterated
    # the warm start (half of last step's kappa) cuts the density iterations from 96 to 63 a step here
    assert it["density"] < 80 * it["steps"]


@pytest.mark.parametrize("expected", [True, False])
def test_a_deep_dfsph_column_at_rest_gains_no_energy(expected):
    """Water at rest in a closed tank has no work done on it, so its mechanical energy (kinetic +
    m g z) can only fall. A column 80 particles deep (10 x 5 across, s = 3.65 mm, the dam break's
    spacing at 40 across), DFSPH at tolerance 1e-3, stepped as World steps it (the solver's dt at
    the fastest speed plus what gravity adds in a 1/240 s frame, at most a frame): with the CFL at
    the scene's expected speed (free fall over the column, 2.4 m/s: 1.2 ms steps) it settles,
    measured -1.2 % after 0.05 s and -2.1 % after 0.1 s, never above its start; with the current
    speed alone (``expected_speed=0``) the steps grow to the frame's and the column blows up
    (+4.8 % and 4.1 m/s by 0.04 s). Bound 0.1 %: what settling a resting lattice may leave."""
    s = 0.146 / 40
    kw = {} if expected else {"expected_speed": 0.0}
    sph = fluid_in_tank([10 * s, 5 * s, 100 * s], [10 * s, 5 * s, 80 * s], s, mu=1e-3, c=20.0, variant="dfsph",
                        tolerance=1e-3, **kw)
    e0, rise, t, frame = mechanical_energy(sph), 0.0, 0.0, 1 / 240
    while t < 0.1:
        dt = min(frame, sph.stable_dt(0.4, float(np.abs(sph.v.numpy()).max()) + 9.81 * frame))
        sph.substep(dt)
        t += dt
        rise = max(rise, mechanical_energy(sph) / e0 - 1)
        if rise > 0.01:
            break
    if expected:
        assert rise <= 1e-3, rise
        assert np.abs(sph.v.numpy()).max() < 1.0  # measured 0.40 m/s at 0.1 s: a lattice settling
    else:
        assert rise > 0.01, rise  # the failure the expected speed removes


def test_dfsph_leaves_two_distant_droplets_alone():
    """Two lone particles 0.9 h apart closing at 2 m/s (a splash) have about 1 of DFSPH's 33 bulk
    neighbours and a density near zero: no pressure can act between them, so after a substep
    they keep their velocities (no gravity here). Without the divergence solve's neighbour rule
    (DF_MIN_NEIGHBOURS) their alpha, 1e4 times the bulk's, threw them back at full speed; that is
    what drove fluid_in_bowl at high accuracy to blow up."""
    s = 0.01
    x = np.array([[0.5, 0.5, 0.5], [0.5 + 0.9 * 2 * s, 0.5, 0.5]])
    v = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    sph = SPHSolver(x, v, np.zeros((0, 3)), config=SPHConfig(spacing=s, density=1000.0, speed_of_sound=20.0,
                                                            variant=SPHVariant.DFSPH),
                    domain=Domain(lower=np.zeros(3), upper=np.ones(3)), gravity=[0, 0, 0], device="cpu")
    sph.substep(1e-3)
    assert np.allclose(sph.v.numpy(), v, atol=1e-6)


@pytest.mark.parametrize("variant", ["wcsph", "dfsph"])
def test_reordered_fluid_gives_the_same_outputs(compose_cfg, variant):
    """SPHSolver.reorder() (on CUDA once a step) sorts the active fluid particles by hash cell in
    memory. Nothing outside the solver may see it: while the nozzle of fluid_in_bowl pours, the
    particle state in ParticleSet order after four steps agrees with a run that never reorders
    (inactive tail and DFSPH warm start included). The sums then run in another order, so the two
    differ by float32 rounding amplified over the substeps of a jet (477 with WCSPH): bounded by
    1e-4 m, 1.3 % of the particle spacing at draft (measured 3.5e-7 m WCSPH, 3.8e-7 m DFSPH)."""
    runs = []
    for every in (0, 1):
        w = build_world(compose_cfg(["scene=fluid_in_bowl", "accuracy=draft", f"accuracy.sph_variant={variant}"]),
                        log=lambda *_: None)
        w.solvers["sph"].reorder_every = every
        for _ in range(4):
            w.step()
        sph = w.solvers["sph"]
        runs.append((w.particle_state(), w.active(), sph.ids.numpy(), sph.n_active))
    ((x0, v0), a0, ids0, n0), ((x1, v1), a1, ids1, n1) = runs
    assert n0 == n1 and n0 > 0 and (a0 == a1).all()
    assert (ids0 == np.arange(len(ids0))).all() and not (ids1 == np.arange(len(ids1))).all()  # it did reorder
    assert (ids1[n1:] == np.arange(n1, len(ids1))).all()  # what the nozzle has not emitted kept its slots
    assert np.abs(x1 - x0)[a0].max() < 1e-4
    assert np.abs(v1 - v0)[a0].max() < 1e-2


@pytest.mark.parametrize("variant,fluid_list", [("wcsph", None), ("wcsph", 4), ("dfsph", None), ("dfsph", 4)])
def test_neighbour_lists_give_the_grid_query_sums(monkeypatch, variant, fluid_list):
    """The passes after the density pass (WCSPH's forces; DFSPH's alpha, every solver iteration's
    rate and apply, and the forces) read the neighbours the density pass listed instead of
    querying the hash grids again. Both visit the same neighbours in the same order, so a
    collapsing viscous, cohesive column in a tank (fluid and boundary neighbours, the dam-break's
    splash) must give bit for bit the states of a run without lists, over 60 substeps (DFSPH: 20,
    at its larger step, with the same solver iteration counts). ``fluid_list`` = 4 makes the
    lists too short for every particle of the bulk: those particles must fall back to the grid
    query (and still agree bit for bit), not drop neighbours."""
    import raf.solvers.sph as sph_module

    if fluid_list is not None:
        monkeypatch.setattr(sph_module, "FLUID_LIST", fluid_list)
    s = 0.02
    runs = []
    for lists in (False, True):
        sph = fluid_in_tank([0.4, 0.2, 0.3], [0.16, 0.2, 0.2], s, 0.01, 25.0, tension=0.05, neighbour_lists=lists,
                            variant=variant, tolerance=1e-3)
        dt = sph.stable_dt(0.4, 2.0)
        for _ in range(60 if variant == "wcsph" else 20):
            sph.substep(dt)
        runs.append((sph.x.numpy(), sph.v.numpy(), sph.nbr_count.numpy(), dict(sph.iterations)))
    (x0, v0, _, it0), (x1, v1, counts, it1) = runs
    assert counts.max() > (fluid_list or 0)  # the lists were built (and, with 4, overflowed)
    assert np.abs(v0).max() > 0.1  # the column is collapsing, not at rest
    assert it0 == it1
    assert np.array_equal(x0, x1) and np.array_equal(v0, v1)


def test_particle_deep_inside_the_static_mesh_is_pushed_out():
    """The SPH integration searches M_static only within 2 h of a particle, so that a jet in the
    air costs no BVH walk. A particle that got deeper than that into M_static must still be
    found and put back on the surface: a 10 cm thick slab, a particle 4 cm inside it (4x the reach
    at s = 5 mm), one substep; it must end on the slab's top (the integration's wall rule puts a
    particle that ended inside onto the surface), moving outward or not at all. The particle
    and a second one far above the slab (no surface within reach, nothing to do) are the whole
    fluid: there are no boundary particles, so only the SDF rule can move the first one up."""
    import warp as wp

    s = 0.005
    slab = trimesh.creation.box(extents=[0.4, 0.4, 0.1])
    slab.apply_translation([0.0, 0.0, -0.05])  # top face at z = 0
    mesh = wp.Mesh(points=wp.array(np.asarray(slab.vertices, np.float32), dtype=wp.vec3),
                   indices=wp.array(np.asarray(slab.faces, np.int32).ravel(), dtype=int))
    x = np.array([[0.01, -0.02, -0.04], [0.0, 0.0, 0.3]])
    lo, hi = np.array([-0.3, -0.3, -0.2]), np.array([0.3, 0.3, 0.5])
    sph = SPHSolver(x, np.zeros_like(x), np.zeros((0, 3)), config=SPHConfig(spacing=s, density=1000.0, speed_of_sound=10.0),
                    domain=Domain(lower=lo, upper=hi), gravity=[0, 0, -G], device="cpu", walls=Walls(mesh_id=mesh.id))
    assert sph.reach < 0.04  # the particle lies beyond the bounded search
    sph.substep(1e-4)
    xs, vs = sph.x.numpy(), sph.v.numpy()
    assert abs(xs[0, 2]) < 1e-6 and np.allclose(xs[0, :2], [0.01, -0.02], atol=1e-6)
    assert vs[0, 2] >= 0.0
    assert abs(xs[1, 2] - (0.3 - G * 1e-8)) < 1e-6  # the free one only fell for 1e-4 s


def test_a_particle_midway_between_two_walls_is_outside_them():
    """Warp's normal-based sign calls a point inside a mesh when it lies exactly as near two
    faces whose normals cancel (the mid-plane between two walls). A slab of
    water 5 particles deep has its middle layer there: each of its particles was put 'back' on a
    wall's far side, 30 mm into the wall, and the water at rest blew up within one frame. Two
    walls 50 mm apart, one particle on their mid-plane and one 1 mm off it: one substep moves
    neither farther than gravity does."""
    import warp as wp

    s = 0.01
    walls = trimesh.util.concatenate([trimesh.creation.box(extents=[0.2, 0.04, 0.2]).apply_translation([0, y, 0])
                                      for y in (-0.045, 0.045)])  # inner faces at y = -0.025 and 0.025
    mesh = wp.Mesh(points=wp.array(np.asarray(walls.vertices, np.float32), dtype=wp.vec3),
                   indices=wp.array(np.asarray(walls.faces, np.int32).ravel(), dtype=int))
    x = np.array([[0.0, 0.0, 0.0], [0.03, 0.001, 0.0]])
    lo, hi = np.array([-0.3, -0.3, -0.3]), np.array([0.3, 0.3, 0.3])
    sph = SPHSolver(x, np.zeros_like(x), np.zeros((0, 3)), config=SPHConfig(spacing=s, density=1000.0, speed_of_sound=10.0),
                    domain=Domain(lower=lo, upper=hi), gravity=[0, 0, -G], device="cpu", walls=Walls(mesh_id=mesh.id))
    assert sph.reach > 0.025  # both walls are within the search
    sph.substep(1e-4)
    moved = sph.x.numpy() - x - np.array([0.0, 0.0, -G * 1e-8])
    assert np.abs(moved).max() < 1e-6, moved


@pytest.mark.parametrize("walls", [True, False])
def test_dfsph_thrown_into_a_corner_of_the_domain_box_gains_no_energy(walls):
    """A DFSPH block thrown at 3.2 m/s into a corner of the domain box, with no M_static: the
    box's walls hold it. A viscous fluid against inelastic walls can only lose mechanical energy
    (kinetic + potential), so its energy must never exceed the initial value; 2 % is left for
    SPH's exchange with compression energy and the time discretisation (measured: 0.0 %). With
    the walls' boundary particles (domain_wall_particles, what World gives DFSPH) that holds; the
    walls as a clamp alone let the pile in the corner blow up (measured: 3.8x the initial
    energy within 115 substeps, 55 m/s), which the second case asserts, so that this setup is
    known to be a hard case and not one any solver passes."""
    from raf.abstraction.lattices import domain_wall_particles

    s = 0.005
    lo, hi = np.zeros(3), np.array([0.1, 0.1, 0.15])
    x = fluid_block([0.02, 0.02, 0.03], [0.06, 0.06, 0.07], s, lo)
    v = np.tile([-1.0, -3.0, 0.0], (len(x), 1))
    xb = domain_wall_particles(None, lo, hi, s, 2 * s) if walls else np.zeros((0, 3))
    sph = SPHSolver(x, v, xb, config=SPHConfig(spacing=s, density=1000.0, speed_of_sound=20.0, viscosity=0.05,
                                               variant=SPHVariant.DFSPH, tolerance=5e-4),
                    domain=Domain(lower=lo, upper=hi), gravity=[0, 0, -G], device="cpu")

    def energy():
        xx, vv = sph.x.numpy().astype(np.float64), sph.v.numpy().astype(np.float64)
        return sph.m * (0.5 * (vv**2).sum() + G * xx[:, 2].sum())

    e0, e_max, t = energy(), energy(), 0.0
    while t < 0.3 and e_max < 2 * e0:
        vmax = float(np.linalg.norm(sph.v.numpy(), axis=1).max())
        dt = min(sph.stable_dt(0.4, vmax), 1e-3)
        sph.substep(dt)
        t += dt
        e_max = max(e_max, energy())
    if walls:
        assert e_max <= 1.02 * e0
        assert energy() < 0.5 * e0  # and it did dissipate: the block hit the walls and settled
    else:
        assert e_max > 1.5 * e0


def test_taylor_green_vortex_decays_at_the_analytic_viscous_rate():
    """A Taylor-Green vortex cell in a free-slip box (raf.validation.sph.taylor_green), 30 particles
    across, 4 layers deep, Re = 1, Morris et al.'s viscous term (the paper's depends on the flow's
    direction on the lattice: test below), stepped at the solver's own stable dt: its kinetic
    energy decays as exp(-4 nu k^2 t) (the analytic Navier-Stokes solution). Measured -5.1 %; the
    tolerance of 10 % fails a halved viscosity (about -50 %) and free-slip walls that leave the
    boundary out of the viscous sum (-17 % at 8 layers); the viscous time-step bound on the
    support radius instead of the smoothing length blows the paper's term up."""
    from raf.validation.sph import taylor_green

    r = taylor_green(30, layers=4, term="morris")
    assert abs(r["rate"] / r["analytic"] - 1) < 0.10, (r["rate"], r["analytic"])
    # the paper's term at its own stable dt (the bound is set for it: Morris's term stays stable
    # at 4x that step, the paper's blows up) only loses energy; its rate is +22 % here
    paper = taylor_green(30, layers=4)
    assert np.all(np.diff(paper["energy"]) < 1e-6 * paper["energy"][0]), np.diff(paper["energy"]).max()


@pytest.mark.parametrize("term, at_0, at_45", [("morris", (0.97, 1.03), (0.97, 1.03)), ("paper", (1.3, 1.6), (0.6, 0.8))])
def test_the_viscous_terms_on_a_lattice_against_the_exact_laplacian(term, at_0, at_45):
    """The viscous acceleration of a Taylor-Green field u = U (sin kx cos kz, 0, -cos kx sin kz)
    on the particles' cubic lattice (s = 5 mm, k = pi / 0.1 m, interior particles at least h from
    the block's faces, one substep from the start) against the exact nu grad^2 u = -2 nu k^2 u,
    with the field along the lattice's axes and turned 45 degrees about y. Morris et al.'s term
    gives the Laplacian within 3 % both ways (measured 0.988, 0.987); the paper's term, whose pair
    forces lie along x_ij, depends on the direction on a lattice (measured 1.43 and 0.70, the
    same at 2.5 mm: a property of the lattice's fourth moments, not of the spacing), which is the
    Taylor-Green case's +43 % bulk excess (docs/validation.md)."""
    s, L, U, mu = 0.005, 0.1, 0.01, 1.0
    lo, hi = np.array([-0.05, -0.05, -0.05]), np.array([0.25, 0.11, 0.25])
    x = fluid_block([0.0, 0.0, 0.0], [2 * L, 12 * s, 2 * L], s, lo)
    k = np.pi / L
    inner = (np.abs(x[:, 0] - L) < 0.3 * L) & (np.abs(x[:, 2] - L) < 0.3 * L) & (np.abs(x[:, 1] - 6 * s) < 0.6 * s)
    for turn, (low, high) in ((0.0, at_0), (45.0, at_45)):
        c, sn = np.cos(np.radians(turn)), np.sin(np.radians(turn))
        xr, zr = (x[:, 0] - L) * c + (x[:, 2] - L) * sn, -(x[:, 0] - L) * sn + (x[:, 2] - L) * c
        ur, wr = U * np.sin(k * xr) * np.cos(k * zr), -U * np.cos(k * xr) * np.sin(k * zr)
        v = np.zeros_like(x)
        v[:, 0], v[:, 2] = ur * c - wr * sn, ur * sn + wr * c
        config = SPHConfig(spacing=s, density=1000.0, speed_of_sound=1.0, viscosity=mu, viscous_term=term)
        sph = SPHSolver(x, v, np.zeros((0, 3)), config=config, domain=Domain(lower=lo, upper=hi), gravity=[0, 0, 0],
                        device="cpu")
        sph.substep(1e-4)
        a = sph.a.numpy().astype(np.float64)[inner]
        exact = -2 * k * k * (mu / 1000.0) * v[inner]
        ratio = (a * exact).sum() / (exact * exact).sum()
        assert low < ratio < high, (term, turn, ratio)


def test_a_vortex_in_a_no_slip_cylinder_spins_down_at_the_analytic_rate():
    """The slowest viscous mode of a vortex in a no-slip cylinder (raf.validation.sph.spin_down,
    20 particles across, 8 layers deep between free-slip end planes, Re = 0.5, Morris et al.'s
    viscous term): u_theta = U J1(j11 r/R) exp(-nu j11^2 t/R^2) is an exact Navier-Stokes
    solution, so the kinetic energy decays at 2 nu j11^2 / R^2. Measured +2.2 %; the tolerance of
    10 % is the Taylor-Green test's, the same viscous term. Free-slip walls give -52 % (the vortex
    relaxes toward a rigid rotation), and the energy may only fall: the no-slip wall's dummy
    velocities must not feed it. The rate alone need not see a weak wall: the layer next to the
    wall does, whose speed must follow the analytic profile within 25 % (a wall s/8 off the
    surface; measured +2.7 %)."""
    from raf.validation.sph import spin_down

    r = spin_down(20, layers=8, term="morris")
    assert abs(r["rate"] / r["analytic"] - 1) < 0.10, (r["rate"], r["analytic"])
    assert abs(r["wall_slip"]) < 0.25, r["wall_slip"]
    e = r["energy"]
    assert np.all(np.diff(e) < 1e-6 * e[0]), np.diff(e).max() / e[0]
    slip = spin_down(20, layers=8, wall="free_slip", term="morris")
    assert slip["rate"] / slip["analytic"] - 1 < -0.3, slip["rate"]


def test_a_no_slip_wall_drags_the_fluid_only_as_it_moves_past_it():
    """Fluid gliding at 0.1 m/s over a plate of boundary particles (a moving body's, no-slip, 1 Pa s):
    a plate at rest drags the fluid next to it back, and the impulse its particles give the fluid
    (the body takes the reaction) is all the fluid loses: momentum is conserved to float rounding;
    a plate moving with the fluid drags nothing (the dummies' velocities 2 v_wall - v~ equal the
    fluid's), which fails if the wall's velocity is left out of them."""
    from types import SimpleNamespace

    import warp as wp

    s, u = 0.01, 0.1
    lo, hi = np.full(3, -0.1), np.full(3, 0.3)
    x = fluid_block([0.0, 0.0, 0.0], [0.1, 0.1, 0.06], s, lo)
    v = np.tile([u, 0.0, 0.0], (len(x), 1))
    plate = fluid_block([-0.05, -0.05, -0.02], [0.05, 0.05, 0.0], s, np.array([-0.05, -0.05, -0.1]))  # body frame
    config = SPHConfig(spacing=s, density=1000.0, speed_of_sound=5.0, viscosity=1.0, wall="no_slip")

    def glide(plate_speed):
        sph = SPHSolver(x, v, np.zeros((0, 3)), config=config, domain=Domain(lower=lo, upper=hi), gravity=[0, 0, 0],
                        device="cpu")
        f32 = lambda a, t: wp.array(np.asarray([a], np.float32), dtype=t, device="cpu")
        z = lambda t: wp.zeros(1, dtype=t, device="cpu")
        bodies = SimpleNamespace(n=1, rot=f32(np.eye(3), wp.mat33), pos=f32([0.05, 0.05, 0.0], wp.vec3),
                                 vlin=f32([plate_speed, 0.0, 0.0], wp.vec3), wang=z(wp.vec3), impulse=z(wp.vec3),
                                 moment=z(wp.vec3), work=z(float))
        sph.attach_body_particles(bodies, [plate])
        sph.substep(1e-4)
        dv = sph.v.numpy().astype(np.float64)[:, 0] - u
        return dv, float(bodies.impulse.numpy()[0, 0])

    dv, impulse = glide(0.0)
    assert dv.min() < -1e-3 * u  # the layer next to the plate is dragged back
    # what the plate's particles gave the fluid (the body takes its reaction): the fluid's whole loss
    assert impulse < 0 and abs(impulse - config.density * s**3 * dv.sum()) < 1e-3 * abs(impulse)
    dv_with, impulse_with = glide(u)
    assert np.abs(dv_with).max() < 1e-3 * np.abs(dv).max(), np.abs(dv_with).max()


def test_a_moving_bodys_boundary_particles_are_found_in_its_own_frame():
    """A moving body's boundary particles are queried in the body's frame, in a grid built once
    (so that no boundary grid is rebuilt as bodies move): a fluid beside a body turned 30 degrees
    about z must get the densities it gets with the same particles held static where the pose
    puts them (to float rounding: the sums visit them in another order)."""
    from types import SimpleNamespace

    import warp as wp

    s = 0.02
    lo, hi = np.full(3, -0.1), np.full(3, 0.5)
    x = fluid_block([0.0, 0.0, 0.0], [0.2, 0.2, 0.2], s, lo)
    local = fluid_block([-0.05, -0.05, -0.05], [0.1, 0.1, 0.1], s, np.full(3, -0.05))  # a cube, body frame
    c, sn = np.cos(np.pi / 6), np.sin(np.pi / 6)
    rot = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
    pos = np.array([0.27, 0.1, 0.1])  # its nearest corner within the support of the block's side
    config = SPHConfig(spacing=s, density=1000.0, speed_of_sound=20.0)

    def densities(boundary, body=None):
        sph = SPHSolver(x, np.zeros_like(x), boundary, config=config, domain=Domain(lower=lo, upper=hi),
                        gravity=[0, 0, 0], device="cpu")
        if body is not None:
            f32 = lambda a, t: wp.array(np.asarray([a], np.float32), dtype=t, device="cpu")
            z = lambda t: wp.zeros(1, dtype=t, device="cpu")
            sph.attach_body_particles(SimpleNamespace(n=1, rot=f32(rot, wp.mat33), pos=f32(pos, wp.vec3), vlin=z(wp.vec3),
                                                      wang=z(wp.vec3), impulse=z(wp.vec3), moment=z(wp.vec3),
                                                      work=z(float)), [body])
        sph.substep(1e-5)
        return sph.rho.numpy().astype(np.float64)

    moving = densities(np.zeros((0, 3)), local)
    static = densities(local @ rot.T + pos)
    alone = densities(np.zeros((0, 3)))
    near = static > alone + 1.0  # the particles the body's boundary reaches
    assert near.sum() > 20
    np.testing.assert_allclose(moving, static, rtol=1e-6)
