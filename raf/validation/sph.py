"""SPH cases: the hydrostatic column (analytic pressure), the Koshizuka & Oka (1996) dam break
(published experiment, ../shared/validation), the energy of a free-surface collapse (it can
only fall), the viscous decay of a Taylor-Green vortex cell between free-slip walls and of a
vortex spinning down in a no-slip cylinder (analytic rates)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pandas as pd
import trimesh

from raf.validation.case import Check, Curve, Stopwatch, case, device, quiet

G = 9.81
RHO0 = 1000.0
KO_COLUMN = 0.146  # m: the experiment's column width L (height 2L, tank 4L long)
KO_DATA = Path(__file__).resolve().parents[3] / "shared" / "validation" / "koshizuka_oka_1996_front.csv"



def mechanical_energy(fluid) -> float:
    """Kinetic plus m g z of a particle fluid's active particles (SPH or PBF, equal masses), in
    float64."""
    x = fluid.x.numpy()[:fluid.n_active].astype(np.float64)
    v = fluid.v.numpy()[:fluid.n_active].astype(np.float64)
    return fluid.m * (0.5 * (v**2).sum() + G * x[:, 2].sum())


def open_box(inner_extents, origin_xy, wall: float) -> trimesh.Trimesh:
    """A watertight tank: a box with a box-shaped, open-topped cavity whose floor is z = 0."""
    w = np.asarray(inner_extents, float)
    outer = trimesh.creation.box(extents=[w[0] + 2 * wall, w[1] + 2 * wall, w[2] + wall])
    outer.apply_translation([origin_xy[0] + w[0] / 2, origin_xy[1] + w[1] / 2, (w[2] + wall) / 2 - wall])
    cavity = trimesh.creation.box(extents=[w[0], w[1], 2 * w[2]])
    cavity.apply_translation([origin_xy[0] + w[0] / 2, origin_xy[1] + w[1] / 2, w[2]])
    return trimesh.boolean.difference([outer, cavity], engine="manifold")


def fluid_in_tank(inner, column, s, mu, c, wall=0.03, tension=0.0, **kw):
    """An SPHSolver with a fluid block ``column`` in the corner of a tank of ``inner`` extents,
    held by the tank's boundary particles (no SDF collider); the flow it expects (DFSPH's CFL) is
    free fall over the column's height, as a scene's is over its domain's."""
    from raf.geometry import StaticWorld
    from raf.abstraction.lattices import boundary_particles, fluid_block
    from raf.solvers.options import Domain
    from raf.solvers.sph import SPHConfig, SPHSolver

    tank = open_box(inner, (0.0, 0.0), wall)
    lo = np.array([-wall, -wall, -wall])
    hi = np.array([inner[0] + wall, inner[1] + wall, inner[2]])
    xb = boundary_particles(StaticWorld(tank, device()), lo, hi, s, 2 * s)
    x = fluid_block([0, 0, 0], column, s, lo)
    kw.setdefault("expected_speed", float(np.sqrt(2 * G * column[2])))
    config = SPHConfig(spacing=s, density=RHO0, speed_of_sound=c, viscosity=mu, surface_tension=tension, **kw)
    return SPHSolver(x, np.zeros_like(x), xb, config=config, domain=Domain(lower=lo, upper=hi), gravity=[0, 0, -G],
                     device=device())


def hydrostatic_column(s: float, variant: str, settle_s: float, measure_s: float) -> dict:
    """A 0.2 m column of viscous fluid (1 Pa s) settled in a 0.1 m square tank, then measured:
    the interior density error, the floor load (the static boundary's vertical impulse over the
    measuring time and the floor's area) against the fluid's weight over that area, the column's
    height (its top particle layer plus s/2) against the height its mass fills at rho_0, and the
    pressure's depth slope (from a snapshot every 20 substeps)."""
    H = 0.2
    kw = {"variant": variant, "tolerance": 5e-4} if variant == "dfsph" else {}
    c = 10 * np.sqrt(2 * G * H) if variant == "wcsph" else 20.0  # WCSPH: 10x the free-fall speed
    sph = fluid_in_tank([0.1, 0.1, 0.3], [0.1, 0.1, H], s, mu=1.0, c=c, **kw)
    dt = sph.stable_dt(0.4, 2.0) if variant == "wcsph" else min(0.004, sph.stable_dt(0.4, 0.0))
    for _ in range(int(settle_s / dt)):
        sph.substep(dt)
    j0 = sph.ledger_numpy()["static_collider"].copy()
    snaps, steps = [], int(measure_s / dt)
    for k in range(steps):
        sph.substep(dt)
        if k % 20 == 0:
            snaps.append((sph.x.numpy().copy(), sph.p.numpy().copy(), sph.rho.numpy().copy()))
    x = np.concatenate([a[0] for a in snaps])
    p = np.concatenate([a[1] for a in snaps])
    rho = np.concatenate([a[2] for a in snaps])
    top = np.percentile(x[:, 2], 99.9) + s / 2
    interior = (x[:, 2] > 2 * s) & (x[:, 2] < top - 3 * s)
    force = (sph.ledger_numpy()["static_collider"] - j0)[2] / (steps * dt)
    area = 0.1 * 0.1
    return {"density_error": float(np.abs(rho[interior] / RHO0 - 1).mean()),
            "floor_pressure": float(force / area), "weight_pressure": sph.m * sph.n * G / area,
            "rest_height": sph.m * sph.n / (RHO0 * area),
            "slope": float(np.polyfit(x[interior, 2], p[interior], 1)[0]),
            "max_speed": float(np.abs(sph.v.numpy()).max()), "iterations": dict(sph.iterations),
            "z": x[interior, 2], "p": p[interior], "top": top}


def viscous_decay(sph, u0: float, duration: float):
    """Step a decaying flow at the solver's own stable dt (u0 its largest speed) for ``duration``:
    the times, the kinetic energy before each step, its decay rate fitted from t = 0.02 s (nan
    if it reached zero), the dt and the stopwatch."""
    dt = sph.stable_dt(0.4, u0)
    times, energy = [], []
    with Stopwatch() as sw:
        for i in range(int(np.ceil(duration / dt))):
            vv = sph.v.numpy().astype(np.float64)
            times.append(i * dt)
            energy.append(0.5 * sph.m * (vv ** 2).sum())
            sph.substep(dt)
    t_, e_ = np.array(times), np.array(energy)
    fit = t_ > 0.02
    rate = -np.polyfit(t_[fit], np.log(e_[fit]), 1)[0] if np.all(e_ > 0) else float("nan")
    return t_, e_, rate, dt, sw


def taylor_green(n_across: int, layers: int = 4, variant: str = "wcsph", mu: float = 1.0, u0: float = 0.01,
                 duration: float = 0.3, term: str = "paper") -> dict:
    """One Taylor-Green vortex cell in a closed box of side L = 0.1 m with free-slip walls (dummy
    boundary particles, whose dummy velocities carry the fluid's own into the viscous sum), a
    slab ``layers`` particles deep, no gravity: u = U sin(kx) cos(kz), w = -U cos(kx) sin(kz),
    k = pi / L. Every wall is a streamline without shear stress, so the cell is an exact
    Navier-Stokes solution whose kinetic energy decays as exp(-4 nu k^2 t); at Re = U L / nu = 1
    the flow is Stokes flow, and the fluid's clamped pressure has nothing to hold. Stepped at the
    solver's own stable dt. Returns the fitted decay rate (from t = 0.02 s) and the analytic one.
    ``term``: the viscous term (accuracy.sph_viscosity_term)."""
    from raf.abstraction.lattices import boundary_particles, fluid_block, lattice
    from raf.geometry import StaticWorld
    from raf.solvers.options import Domain
    from raf.solvers.sph import SPHConfig, SPHSolver

    L = 0.1
    s = L / n_across
    wall = 3 * s
    depth = layers * s
    lo, hi = np.array([-wall, -wall, -wall]), np.array([L + wall, depth + wall, L + wall])
    xb = boundary_particles(StaticWorld(open_box([L, depth, L], (0.0, 0.0), wall), device()), lo, hi, s, 2 * s)
    xb = np.concatenate([xb, lattice([-wall, -wall, L], [L + wall, depth + wall, L + 2 * s], s, lo)])  # the lid
    x = fluid_block([0, 0, 0], [L, depth, L], s, lo)
    k = np.pi / L
    v = np.zeros_like(x)
    v[:, 0] = u0 * np.sin(k * x[:, 0]) * np.cos(k * x[:, 2])
    v[:, 2] = -u0 * np.cos(k * x[:, 0]) * np.sin(k * x[:, 2])
    kw = {"variant": variant, "tolerance": 1e-4} if variant == "dfsph" else {}
    sph = SPHSolver(x, v, xb, config=SPHConfig(spacing=s, density=RHO0, speed_of_sound=100 * u0, viscosity=mu,
                                                    viscous_term=term, **kw),
                    domain=Domain(lower=lo, upper=hi), gravity=[0, 0, 0], device=device())
    t_, e_, rate, dt, sw = viscous_decay(sph, u0, duration)
    return {"rate": float(rate), "analytic": 4 * (mu / RHO0) * k * k, "t": t_, "energy": e_, "dt": dt,
            "n": len(x), "s": s, "wall_s": sw.s}


J11 = 3.8317059702  # the first zero of the Bessel function J1 (Abramowitz & Stegun, table 9.5)


def spin_down(n_across: int, layers: int = 8, wall: str = "no_slip", variant: str = "wcsph", mu: float = 1.0,
              u0: float = 0.01, duration: float = 0.2, term: str = "paper") -> dict:
    """The slowest viscous mode of a vortex in a cylinder of radius R = 0.05 m with a no-slip wall:
    u_theta = U J1(j11 r / R) exp(-nu j11^2 t / R^2), j11 the first zero of J1, an exact
    Navier-Stokes solution (a purely azimuthal flow: the pressure balances the centripetal term).
    The cylinder's axis is y, the fluid a slab ``layers`` particles deep between two end planes of
    boundary particles that are symmetry planes (free-slip under either wall model), so the flow is
    two-dimensional; ``n_across`` particles over the diameter, no gravity, Re = U R / nu = 0.5,
    stepped at the solver's own stable dt. Its kinetic energy decays at 2 nu j11^2 / R^2; with
    ``wall="free_slip"`` the wall holds no shear stress and the vortex relaxes toward a rigid
    rotation that does not decay. Returns the fitted rate (from t = 0.02 s) and the analytic one,
    and, at the end, the slip at the wall: the outermost layer's (R - s < r < R) mean azimuthal
    speed over the analytic profile's there, less 1, its amplitude fitted in the core (r < 0.6 R).
    The profile is linear in R - r near the wall, so a wall that sits s/8 off the mesh's surface
    moves the layer's speed by about 25 %."""
    from scipy.special import j1

    from raf.abstraction.lattices import boundary_particles, lattice
    from raf.geometry import StaticWorld
    from raf.solvers.options import Domain
    from raf.solvers.sph import SPHConfig, SPHSolver

    R = 0.05
    s = 2 * R / n_across
    depth = layers * s
    pad = 3 * s
    lo, hi = np.array([-R - pad, -pad, -R - pad]), np.array([R + pad, depth + pad, R + pad])
    shell = trimesh.creation.annulus(r_min=R, r_max=R + pad, height=depth + 2 * pad, sections=256)
    shell.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # axis z -> y
    shell.apply_translation([0.0, depth / 2, 0.0])
    walls = boundary_particles(StaticWorld(shell, device()), lo, hi, s, 2 * s)
    caps = np.concatenate([lattice([-R, -2 * s, -R], [R, 0, R], s, lo), lattice([-R, depth, -R], [R, depth + 2 * s, R], s, lo)])
    caps = caps[np.hypot(caps[:, 0], caps[:, 2]) < R]
    x = lattice([-R, 0, -R], [R, depth, R], s, lo)
    r = np.hypot(x[:, 0], x[:, 2])
    x, r = x[r < R], r[r < R]
    v = np.zeros_like(x)
    u = u0 * j1(J11 * r / R) / 0.5818652  # J1's largest value (at 1.8412): U is the peak speed
    v[:, 0], v[:, 2] = -u * x[:, 2] / r, u * x[:, 0] / r
    kw = {"variant": variant, "tolerance": 1e-4} if variant == "dfsph" else {}
    config = SPHConfig(spacing=s, density=RHO0, speed_of_sound=100 * u0, viscosity=mu, wall=wall, viscous_term=term,
                       **kw)
    sph = SPHSolver(x, v, np.concatenate([walls, caps]), config=config, domain=Domain(lower=lo, upper=hi),
                    gravity=[0, 0, 0], device=device(), symmetry=np.arange(len(walls) + len(caps)) >= len(walls))
    t_, e_, rate, dt, sw = viscous_decay(sph, u0, duration)
    xe, ve = sph.x.numpy().astype(np.float64), sph.v.numpy().astype(np.float64)
    re = np.hypot(xe[:, 0], xe[:, 2])
    ut = (ve[:, 2] * xe[:, 0] - ve[:, 0] * xe[:, 2]) / re
    shape = j1(J11 * re / R)
    core, layer = re < 0.6 * R, (re > R - s) & (re < R)
    amplitude = (ut[core] * shape[core]).sum() / (shape[core] ** 2).sum()
    return {"rate": float(rate), "analytic": 2 * (mu / RHO0) * J11**2 / R**2, "t": t_, "energy": e_, "dt": dt,
            "wall_slip": float(ut[layer].mean() / (amplitude * shape[layer].mean()) - 1),
            "n": len(x), "s": s, "wall_s": sw.s}


def ko_data() -> np.ndarray | None:
    """Koshizuka & Oka's surge front: (T = t sqrt(2 g / L), Z = x / L), or None where absent."""
    if not KO_DATA.is_file():
        return None
    return pd.read_csv(KO_DATA, comment="#").to_numpy()


def dam_break(n_across: int, variant: str, tolerance: float = 1e-3, duration: float = 0.3,
              extra: tuple = ()) -> dict:
    """The shipped dam_break scene at ``n_across`` particles across the column, run through World
    at 240 steps a second with ``variant`` wcsph, dfsph (solver sph) or pbf (solver pbf). Returns
    the times, the surge front x_front / L (the third-farthest particle's x plus s/2: robust to a
    lone droplet) and the mechanical energy (kinetic plus m g z) after every step."""
    from raf.config import compose
    from raf.engine.build import build_world

    s = KO_COLUMN / n_across
    solver = "pbf" if variant == "pbf" else "sph"
    chosen = ["scene.dynamic.water.solver=pbf"] if solver == "pbf" else [f"accuracy.sph_variant={variant}"]
    cfg = compose([f"device={device()}", "scene=dam_break", "scene.fps=240", f"scene.duration={duration}", f"accuracy.dx={2 * s}",
                   f"accuracy.sph_tolerance={tolerance}", *chosen, *extra])
    w = build_world(cfg, log=quiet)
    sph = w.solvers[solver]

    def front():
        xx = np.sort(sph.x.numpy()[:sph.n_active, 0])
        return (xx[-3] + s / 2) / KO_COLUMN

    from raf.errors import SimulationBlowUp

    times, fronts, energies, blow_up = [0.0], [front()], [mechanical_energy(sph)], None
    with Stopwatch() as sw:
        try:
            for _ in range(int(round(duration * cfg.scene.fps))):
                w.step()
                times.append(w.time)
                fronts.append(front())
                energies.append(mechanical_energy(sph))
        except SimulationBlowUp as exc:  # reported in the check's row, not hidden
            blow_up = str(exc)
    return {"t": np.array(times), "front": np.array(fronts), "energy": np.array(energies), "wall_s": sw.s,
            "n": sph.n, "s": s, "iterations": sph.iterations, "blow_up": blow_up}


def front_error(run: dict, data: np.ndarray) -> np.ndarray:
    """Relative error of the surge front against the experiment at its published times."""
    tau = run["t"] * np.sqrt(2 * G / KO_COLUMN)
    model = np.interp(data[:, 0], tau, run["front"])
    return (model - data[:, 1]) / data[:, 1]


def energy_rise(run: dict) -> float:
    """Largest rise of the mechanical energy above its start, over the start."""
    e = run["energy"]
    return float((e.max() - e[0]) / abs(e[0]))


@case("sph_hydrostatic")
def hydrostatic_case(size: str) -> list[Check]:
    out = []
    for s in (0.01,) if size == "ci" else (0.014, 0.01, 0.007):  # full: its convergence
        for variant in ("wcsph", "dfsph"):
            with Stopwatch() as sw:
                r = hydrostatic_column(s, variant, 1.0, 0.2)
            res = f"s = {s * 1000:g} mm, 0.2 m column"
            at = {"resolution": res, "spacing": s, "wall_s": sw.s}
            curve = None
            if variant == "wcsph" and s == 0.01:
                curve = Curve("depth below the surface (m)", "pressure (Pa)",
                              {variant.upper(): ((r["top"] - r["z"]).tolist(), r["p"].tolist())},
                              reference=("rho g (h - z)", [0.0, r["top"]], [0.0, RHO0 * G * r["top"]]))
            out.append(Check("sph_hydrostatic", variant, "floor load / weight", "statics: the floor carries the weight",
                             r["floor_pressure"], r["weight_pressure"], r["floor_pressure"] / r["weight_pressure"] - 1,
                             0.02, note="2 %: the column still sways, by up to 1 % of its weight (measured)", curve=curve,
                             **at))
            out.append(Check("sph_hydrostatic", variant, "column height / mass over (rho_0 floor area)",
                             "incompressibility: h = N m / (rho_0 A)", r["top"], r["rest_height"],
                             r["top"] / r["rest_height"] - 1, 0.05, **at))
            if variant == "wcsph":  # DFSPH's pressure lives in its solves' kappa, not in the EOS field p
                out.append(Check("sph_hydrostatic", variant, "pressure slope / (-rho g)", "hydrostatics: dp/dz = -rho g",
                                 r["slope"], -RHO0 * G, r["slope"] / (-RHO0 * G) - 1, 0.25,
                                 note="SPH's pressure gradient on a disordered particle set", **at))
            out.append(Check("sph_hydrostatic", variant, "mean interior density error", "incompressibility",
                             r["density_error"], 0.0, r["density_error"], 0.01 if variant == "wcsph" else 1e-3, **at))
    return out


@case("sph_dam_break")
def dam_break_case(size: str) -> list[Check]:
    data = ko_data()
    if data is None:
        return [Check("sph_dam_break", "sph", "surge front", f"Koshizuka & Oka (1996): {KO_DATA} absent",
                      float("nan"), None, float("nan"), 0.05, note="not run: validation data absent")]
    levels = [15] if size == "ci" else [20, 30]
    walls = ["free_slip"] if size == "ci" else ["free_slip", "no_slip"]
    out = []
    for variant in ("wcsph", "dfsph"):
        series = {}
        for wall, n in itertools.product(walls, levels):
            r = dam_break(n, variant, 1e-3, extra=(f"scene.contact.fluid_wall={wall}",))
            rel = front_error(r, data)
            if r["blow_up"]:
                rel = np.full(len(data), np.nan)
            named = wall.replace("_", "-")
            series[f"{variant.upper()}, {n} across, {named}"] = ((r["t"] * np.sqrt(2 * G / KO_COLUMN)).tolist(),
                                                                 r["front"].tolist())
            out.append(Check("sph_dam_break", variant, "surge front, mean error",
                             "Koshizuka & Oka (1996) experiment", float(np.mean(rel)), 0.0, float(np.mean(rel)), 0.05,
                             resolution=f"{n} particles across L ({r['n']} particles)", spacing=r["s"],
                             series=f"{named} walls", wall_s=r["wall_s"],
                             note=r["blow_up"] or f"largest error {rel[np.argmax(np.abs(rel))]:+.1%}; "
                                                      f"{named} walls, no Coulomb friction"))
        out[-1].curve = Curve("T = t sqrt(2g/L)", "surge front x / L", series,
                              reference=("Koshizuka & Oka (1996)", data[:, 0].tolist(), data[:, 1].tolist()),
                              band=((0.95 * data[:, 1]).tolist(), (1.05 * data[:, 1]).tolist()))
    return out


@case("dfsph_energy")
def dfsph_energy_case(size: str) -> list[Check]:
    """A free-surface collapse can only lose mechanical energy: its rise above the start must stay
    under 0.5 % (time stepping and the solver tolerance leave a little) at every resolution and
    tolerance, and a tighter tolerance must not make it worse."""
    grid = [(30, 5e-4)] if size == "ci" else [(n, tol) for n in (20, 30, 40) for tol in (1e-3, 5e-4, 1e-4)]
    duration = 0.08 if size == "ci" else 0.3
    out, series = [], {}
    for n, tol in grid:
        r = dam_break(n, "dfsph", tol, duration)
        rise = float("nan") if r["blow_up"] else energy_rise(r)
        series[f"{n} across, tolerance {tol:g}"] = (r["t"].tolist(), (r["energy"] / r["energy"][0] - 1).tolist())
        out.append(Check("dfsph_energy", "dfsph", "largest rise of mechanical energy",
                         "energy conservation: a free collapse only loses energy", rise, 0.0, rise, 0.005,
                         resolution=f"{n} across, tolerance {tol:g}, {duration} s", spacing=r["s"],
                         series=f"tolerance {tol:g}", wall_s=r["wall_s"],
                         note=r["blow_up"] or ""))
    out[-1].curve = Curve("time (s)", "mechanical energy / initial - 1", series)
    return out


@case("sph_taylor_green")
def taylor_green_case(size: str) -> list[Check]:
    """The viscous terms against the analytic decay of a Taylor-Green vortex cell (Stokes regime):
    Morris et al.'s, which holds 10 %, and the paper's, whose strength on the lattice depends on
    the flow's direction (+43 % for this cell in the bulk, tests/test_sph.py), as a row each."""
    levels = [(20, 8)] if size == "ci" else [(20, 8), (30, 8), (40, 8)]
    out, series = [], {}
    for term, (n, layers) in itertools.product(("morris", "paper"), levels):
        r = taylor_green(n, layers, term=term)
        err = r["rate"] / r["analytic"] - 1
        series[f"{term}, {n} across"] = (r["t"].tolist(), (r["energy"] / r["energy"][0]).tolist())
        note = "free-slip walls; Re = 1" + ("" if term == "morris" else "; the paper's term: direction-dependent on the lattice")
        out.append(Check("sph_taylor_green", "wcsph", f"kinetic energy decay rate ({term} term)",
                         "Taylor-Green: 4 nu k^2 (analytic)", r["rate"], r["analytic"], err, 0.10,
                         resolution=f"{n} across, {layers} layers deep ({r['n']} particles), dt {r['dt']:.2e} s",
                         spacing=r["s"], series=f"{term} term, {layers} layers deep", wall_s=r["wall_s"], note=note))
    t_end = max(max(x) for x, _ in series.values())
    k2nu = out[0].expected
    ts = np.linspace(0.0, t_end, 50)
    out[-1].curve = Curve("t (s)", "kinetic energy / its start", series,
                          reference=("exp(-4 nu k^2 t)", ts.tolist(), np.exp(-k2nu * ts).tolist()))
    return out


@case("sph_spin_down")
def spin_down_case(size: str) -> list[Check]:
    """The no-slip wall model against the analytic spin-down of a vortex in a cylinder, with each
    viscous term."""
    levels = [20] if size == "ci" else [20, 30, 40]
    out, series = [], {}
    for term, n in itertools.product(("morris", "paper"), levels):
        r = spin_down(n, layers=8, term=term)
        at = {"resolution": f"{n} across the diameter, 8 layers deep ({r['n']} particles), dt {r['dt']:.2e} s",
              "spacing": r["s"], "wall_s": r["wall_s"], "series": f"{term} term"}
        series[f"{term}, {n} across"] = (r["t"].tolist(), (r["energy"] / r["energy"][0]).tolist())
        out.append(Check("sph_spin_down", "wcsph", f"kinetic energy decay rate ({term} term)",
                         "no-slip cylinder: 2 nu j11^2 / R^2 (analytic)", r["rate"], r["analytic"],
                         r["rate"] / r["analytic"] - 1, 0.10, note="no-slip wall, free-slip end planes; Re = 0.5", **at))
        out.append(Check("sph_spin_down", "wcsph", f"speed of the layer at the wall / the analytic profile's ({term} term)",
                         "no-slip: u_theta = U J1(j11 r / R), zero at the wall", r["wall_slip"], 0.0, r["wall_slip"], 0.25,
                         note="25 %: the wall s/8 off the surface", **at))
    rate = out[0].expected
    ts = np.linspace(0.0, max(max(x) for x, _ in series.values()), 50)
    out[-1].curve = Curve("t (s)", "kinetic energy / its start", series,
                          reference=("exp(-2 nu j11^2 t / R^2)", ts.tolist(), np.exp(-rate * ts).tolist()))
    return out
