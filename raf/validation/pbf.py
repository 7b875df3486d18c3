"""PBF cases: a column at rest in a tank (its density and the floor load against its weight), a
block dropped onto the tank floor (a free drop can only lose energy) and the Koshizuka & Oka
(1996) dam break (published experiment, ../shared/validation), the last through the shipped scene
with ``scene.dynamic.water.solver=pbf``."""

from __future__ import annotations

import numpy as np

from raf.validation.case import Check, Curve, Stopwatch, case, device
from raf.validation.sph import (G, KO_COLUMN, KO_DATA, RHO0, dam_break, energy_rise, front_error, ko_data,
                                mechanical_energy, open_box)


def pbf_in_tank(inner, block_lo, block_hi, s: float, iterations: int, viscosity: float = 0.1, wall: float = 0.03):
    """A PBFSolver with a fluid block [block_lo, block_hi] in a tank of ``inner`` extents (floor at
    z = 0), held as in a scene: the tank's boundary particles and its SDF (M_static)."""
    from raf.abstraction.lattices import boundary_particles, fluid_block
    from raf.geometry import StaticWorld
    from raf.solvers.options import Domain, Walls
    from raf.solvers.pbf import PBFConfig, PBFSolver

    tank = StaticWorld(open_box(inner, (0.0, 0.0), wall), device())
    lo = np.array([-wall, -wall, -wall])
    hi = np.array([inner[0] + wall, inner[1] + wall, inner[2]])
    xb = boundary_particles(tank, lo, hi, s, 2 * s)
    x = fluid_block(block_lo, block_hi, s, lo)
    pbf = PBFSolver(x, np.zeros_like(x), xb, config=PBFConfig(spacing=s, density=RHO0, iterations=iterations,
                                                              viscosity=viscosity),
                    domain=Domain(lower=lo, upper=hi), gravity=[0.0, 0.0, -G], device=device(), walls=Walls.of(tank))
    pbf.tank = tank  # the StaticWorld holds the wp.Mesh the solver queries
    return pbf


def column_at_rest(s: float = 0.01, height: float = 0.1, iterations: int = 8, settle_s: float = 0.4,
                   measure_s: float = 0.1) -> dict:
    """A column of viscous fluid (0.1 Pa s) settled in a 0.1 m square tank, then measured at the
    solver's own substep: the mean interior density (the solver's estimate, particles more than
    2 spacings from the walls and the surface), the mean density by volume (mass over the floor
    area times twice the particles' mean height, which a lattice column gives exactly), the floor
    load (the static ledger's rate) over the weight, and the RMS speed."""
    pbf = pbf_in_tank([0.1, 0.1, 0.3], [0, 0, 0], [0.1, 0.1, height], s, iterations)
    dt = pbf.stable_dt(0.4, 0.0)
    for _ in range(int(settle_s / dt)):
        pbf.substep(dt)
    j0 = pbf.ledger_numpy()["static_collider"].copy()
    steps = int(measure_s / dt)
    for _ in range(steps):
        pbf.substep(dt)
    load = (pbf.ledger_numpy()["static_collider"] - j0)[2] / (steps * dt)
    x = pbf.x.numpy().astype(np.float64)
    v = pbf.v.numpy().astype(np.float64)
    rho = pbf.density()
    top = x[:, 2].max()
    inner = np.all((x[:, :2] > 2 * s) & (x[:, :2] < 0.1 - 2 * s), axis=1) & (x[:, 2] > 2 * s) & (x[:, 2] < top - 2 * s)
    mass = pbf.m * pbf.n
    return {"density": float(rho[inner].mean()), "volume_density": mass / (0.1 * 0.1 * 2 * x[:, 2].mean()),
            "load_over_weight": float(load / (mass * G)), "v_rms": float(np.sqrt((v**2).sum(1).mean())),
            "dt": dt, "n": pbf.n}


def free_drop(s: float = 0.01, side: float = 0.06, drop: float = 0.05, iterations: int = 4,
              duration: float = 0.4) -> dict:
    """A cube of fluid (0.1 Pa s) dropped from ``drop`` above the floor of a 0.2 m square tank:
    its mechanical energy (kinetic plus m g z) after every substep."""
    c = 0.1
    pbf = pbf_in_tank([0.2, 0.2, 0.3], [c - side / 2, c - side / 2, drop], [c + side / 2, c + side / 2, drop + side], s,
                      iterations)
    dt = pbf.stable_dt(0.4, float(np.sqrt(2 * G * drop)))

    e = [mechanical_energy(pbf)]
    for _ in range(int(duration / dt)):
        pbf.substep(dt)
        e.append(mechanical_energy(pbf))
    return {"t": np.arange(len(e)) * dt, "energy": np.array(e), "floor_energy": pbf.m * pbf.n * G * 0.5 * s,
            "n": pbf.n, "dt": dt}


@case("pbf_rest")
def rest_case(size: str) -> list[Check]:
    out = []
    for s in (0.01,) if size == "ci" else (0.01, 0.005):  # full: its convergence
        with Stopwatch() as sw:
            r = column_at_rest(s)
        at = {"resolution": f"s = {s * 1000:g} mm, 0.1 m column, 8 iterations, dt {r['dt'] * 1e3:.2f} ms "
                            f"({r['n']} particles)", "spacing": s, "wall_s": sw.s}
        out.append(Check("pbf_rest", "pbf", "mean interior density / rho_0 - 1", "incompressibility",
                         r["density"] / RHO0 - 1, 0.0, r["density"] / RHO0 - 1, 0.01,
                         note="the solver's Poly6 estimate", **at))
        out.append(Check("pbf_rest", "pbf", "mass / volume / rho_0 - 1", "incompressibility",
                         r["volume_density"] / RHO0 - 1, 0.0, r["volume_density"] / RHO0 - 1, 0.01,
                         note="volume from the particles' mean height; the settled, disordered packing "
                              "sums the kernel differently from the lattice K is normalised on "
                              "(docs/solvers/pbf.md)", **at))
        out.append(Check("pbf_rest", "pbf", "floor load / weight", "statics: the floor carries the weight",
                         r["load_over_weight"], 1.0, r["load_over_weight"] - 1, 0.01, **at))
    return out


@case("pbf_free_drop")
def free_drop_case(size: str) -> list[Check]:
    with Stopwatch() as sw:
        r = free_drop()
    rise = energy_rise(r)
    e = r["energy"]
    return [Check("pbf_free_drop", "pbf", "largest rise of mechanical energy", "a free drop only loses energy",
                  rise, 0.0, rise, 1e-4, resolution=f"s = 10 mm, a 6 cm cube from 5 cm, {r['n']} particles", spacing=0.01,
                  wall_s=sw.s,
                  note=f"energy at the end {e[-1] / e[0] - 1:+.1%} of the start",
                  curve=Curve("time (s)", "mechanical energy / initial", {"PBF": (r["t"].tolist(), (e / e[0]).tolist())}))]


@case("pbf_dam_break")
def dam_break_case(size: str) -> list[Check]:
    data = ko_data()
    if data is None:
        return [Check("pbf_dam_break", "pbf", "surge front", f"Koshizuka & Oka (1996): {KO_DATA} absent",
                      float("nan"), None, float("nan"), 0.1, note="not run: validation data absent")]
    levels = [15] if size == "ci" else [15, 20, 30]
    out, series = [], {}
    for n in levels:
        r = dam_break(n, "pbf")
        rel = np.full(len(data), np.nan) if r["blow_up"] else front_error(r, data)
        series[f"PBF, {n} across"] = ((r["t"] * np.sqrt(2 * G / KO_COLUMN)).tolist(), r["front"].tolist())
        res = f"{n} particles across L ({r['n']} particles)"
        out.append(Check("pbf_dam_break", "pbf", "surge front, mean error", "Koshizuka & Oka (1996) experiment",
                         float(np.mean(rel)), 0.0, float(np.mean(rel)), 0.1, resolution=res, spacing=r["s"],
                         wall_s=r["wall_s"],
                         note=r["blow_up"] or f"largest error {rel[np.argmax(np.abs(rel))]:+.1%}; free-slip walls"))
        rise = float("nan") if r["blow_up"] else energy_rise(r)
        out.append(Check("pbf_dam_break", "pbf", "largest rise of mechanical energy",
                         "energy conservation: a free collapse only loses energy", rise, 0.0, rise, 0.005,
                         resolution=res, spacing=r["s"], wall_s=r["wall_s"]))
    out[0].curve = Curve("T = t sqrt(2g/L)", "surge front x / L", series,
                         reference=("Koshizuka & Oka (1996)", data[:, 0].tolist(), data[:, 1].tolist()),
                         band=((0.9 * data[:, 1]).tolist(), (1.1 * data[:, 1]).tolist()))
    return out
