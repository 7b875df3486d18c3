"""MPM cases: the first longitudinal mode of a free-free elastic bar, whose period is 2 L / c
with the bar wave speed c = sqrt(E / rho) (Poisson's ratio 0, so that no lateral inertia
corrects it: exact for the continuum), in zero gravity with nothing to touch; and its energy,
kinetic plus elastic, which the free oscillation can only lose."""

from __future__ import annotations

import numpy as np

from raf.validation.case import Check, Curve, Stopwatch, case, device, fit_damped_cosine, quiet



def bar_mode(length: float, side: float, dx: float, youngs: float = 1.0e5, density: float = 1000.0,
             amplitude: float = 0.05, periods: float = 2.5, fps: float = 2000.0) -> dict:
    """A bar of ``length`` along x (square section ``side``) started in its first axial mode,
    v_x = amplitude sin(pi X / L) about its centre X = 0, stepped through World (one step a frame).
    Returns the modal coordinate q(t) = sum_p m_p u_p cos(pi X_p / L) / sum_p m_p and its period
    from the zero crossings, with the analytic period 2 L / sqrt(E / rho)."""
    import warp as wp

    from raf.config import compose
    from raf.engine.build import build_world
    c = np.sqrt(youngs / density)
    period = 2 * length / c
    cfg = compose([f"device={device()}", "scene=block_drop", "~scene.static.slab", "scene.gravity=[0,0,0]", f"scene.fps={fps}",
                   f"scene.duration={periods * period}", f"accuracy.dx={dx}",
                   f"scene.dynamic.block.size=[{length},{side},{side}]", "scene.dynamic.block.transform.position=[0,0,0.15]",
                   f"scene.dynamic.block.material.youngs_modulus={youngs}", "scene.dynamic.block.material.poisson_ratio=0.0",
                   f"scene.dynamic.block.material.density={density}",
                   f"scene.domain_lower=[{-length},-0.1,0.0]", f"scene.domain_upper=[{length},0.1,0.3]"])
    w = build_world(cfg, log=quiet)
    mpm = w.solvers["mpm"]
    x0 = mpm.x.numpy().astype(np.float64).copy()
    centre = x0.mean(0)
    X = x0[:, 0] - centre[0]
    L = length
    shape = np.sin(np.pi * X / L)  # the first free-free mode: u ~ sin(pi X / L) about the centre
    v = np.zeros_like(x0)
    v[:, 0] = amplitude * shape
    mpm.v.assign(wp.array(v.astype(np.float32), dtype=wp.vec3, device=mpm.x.device))

    def by_id(a):
        """A particle array in the particles' original order: on CUDA the World sorts them by
        grid cell every step (MPMSolver.reorder), and ``ids`` says who is where."""
        out = np.empty_like(a)
        out[mpm.ids.numpy()] = a
        return out

    def kinetic():
        """APIC's kinetic energy: sum_p m_p (|v_p|^2 + tr(C_p D C_p^T)) / 2 with D = dx^2 / 4 I for
        the quadratic B-spline (Jiang et al. 2015); the affine part holds what C carries."""
        m = mpm.mass.numpy().astype(np.float64)
        v = mpm.v.numpy().astype(np.float64)
        c = mpm.C.numpy().astype(np.float64)
        return 0.5 * float((m * ((v ** 2).sum(1) + 0.25 * dx * dx * (c ** 2).sum((1, 2)))).sum())

    q, t, ke, el = [0.0], [0.0], [kinetic()], [mpm.stored_energy()]
    with Stopwatch() as sw:
        for _ in range(w.n_steps):
            w.step()
            u = by_id(mpm.x.numpy()[:, 0].astype(np.float64)) - x0[:, 0]
            q.append(float((u * shape).sum() / (shape**2).sum()))
            t.append(w.time)
            ke.append(kinetic())
            el.append(mpm.stored_energy())
    q, t = np.array(q), np.array(t)
    # the displacement starts at 0 rising (velocity ~ shape), so the zero crossings after t = 0
    # fall at T/2, T, 3T/2 ...
    s = np.sign(q[1:])
    k = np.where(s[1:] * s[:-1] < 0)[0] + 1
    crossings = np.array([t[i] - q[i] * (t[i + 1] - t[i]) / (q[i + 1] - q[i]) for i in k])
    measured = 2 * float(np.mean(np.diff(np.concatenate([[0.0], crossings])))) if len(crossings) else float("nan")
    return {"t": t, "q": q, "period": measured, "expected": 2 * L / c, "length": L, "wall_s": sw.s,
            "particles": len(x0), "kinetic": np.array(ke), "elastic": np.array(el)}


@case("mpm_bar_wave")
def bar_case(size: str) -> list[Check]:
    side = 0.04 if size == "full" else 0.06
    out = []
    for dx in (0.02,) if size == "ci" else (0.02, 0.01, 0.005):  # full: its convergence
        r = bar_mode(0.3, side, dx)
        e0 = r["kinetic"][0] + r["elastic"][0]
        total = (r["kinetic"] + r["elastic"]) / e0
        at = {"resolution": f"dx = {dx * 1e3:.0f} mm, {r['particles']} particles", "spacing": dx, "wall_s": r["wall_s"]}
        curve = None
        if dx == (0.02 if size == "ci" else 0.01):
            curve = Curve("time (s)", "modal displacement (m)", {f"MPM, dx = {dx * 1e3:.0f} mm": (r["t"].tolist(), r["q"].tolist())},
                          reference=("(v0 T / 2 pi) sin(2 pi t / T), T = 2 L / sqrt(E / rho)", r["t"].tolist(),
                                     (0.05 * r["expected"] / (2 * np.pi) * np.sin(2 * np.pi * r["t"] / r["expected"])).tolist()))
        out += [Check("mpm_bar_wave", "mpm", "first axial period of a free bar", "elasticity: T = 2 L / sqrt(E / rho)",
                      r["period"], r["expected"], r["period"] / r["expected"] - 1, 0.05,
                      note="fixed corotated, E = 100 kPa, nu = 0, rho = 1000 kg/m^3", curve=curve, **at),
                Check("mpm_bar_wave", "mpm", "largest rise of kinetic + elastic energy",
                      "energy: a free oscillation only loses energy", float(total.max() - 1), 0.0, float(total.max() - 1),
                      0.015, note=f"APIC kinetic energy with its affine part; {total[-1]:.3f} E0 after "
                                  f"{r['t'][-1] / r['expected']:.1f} periods", **at)]
    return out


def cantilever(length: float, thickness: float, dx: float, youngs: float, density: float = 1000.0,
               periods: float = 2.5, fps: float = 800.0, grip: float | None = None) -> dict:
    """A square beam of ``length`` along x, clamped at x = 0 (``scene.clamps``: the nodes of its
    gripped end, x <= 0, held at rest; the beam runs ``grip`` into the clamp), released straight
    under gravity. Undamped, its tip swings about the static deflection at the first bending
    frequency (the first mode carries almost all of a uniform load's response), so a fitted
    z(t) = z_eq + a exp(-g t) cos(w t + phi) of the tip particles' mean displacement gives both.
    Euler-Bernoulli: w(x) = q x^2 (6 L^2 - 4 L x + x^2) / (24 E I) with q = rho g A, I = h^4 / 12,
    and f_1 = (1.8751^2 / 2 pi) sqrt(E I / (rho A L^4))."""
    from raf.config import compose
    from raf.engine.build import build_world

    grip = 3 * dx if grip is None else grip
    h, L, g = thickness, length, 9.81
    area, inertia = h * h, h**4 / 12.0
    f1 = 1.8751**2 / (2 * np.pi) * np.sqrt(youngs * inertia / (density * area * L**4))
    margin = 4 * dx  # beyond the domain walls' 3 cells
    z0 = 0.5  # the beam's axis height, 0.2 m above the domain's floor: room for its swing
    lo = [-dx * np.ceil((grip + margin) / dx), -(h / 2 + margin)]  # a node plane at x = 0: the clamp ends there
    hi = [L + margin, h / 2 + margin, z0 + h / 2 + margin]
    cfg = compose([f"device={device()}", "scene=block_drop", "~scene.static.slab", f"scene.fps={fps}",
                   f"scene.duration={periods / f1}", f"accuracy.dx={dx}",
                   f"scene.dynamic.block.size=[{L + grip},{h},{h}]",
                   f"scene.dynamic.block.transform.position=[{(L - grip) / 2},0,{z0}]",
                   f"scene.dynamic.block.material.youngs_modulus={youngs}", "scene.dynamic.block.material.poisson_ratio=0.0",
                   f"scene.dynamic.block.material.density={density}",
                   f"scene.domain_lower=[{lo[0]},{lo[1]},{z0 - 0.2}]", f"scene.domain_upper=[{hi[0]},{hi[1]},{hi[2]}]",
                   f"+scene.clamps=[{{lower: [{lo[0] - 1.0},{lo[1] - 1.0},-1.0], upper: [0.0,{hi[1] + 1.0},{hi[2] + 1.0}]}}]"])
    w = build_world(cfg, log=quiet)
    mpm = w.solvers["mpm"]

    def by_id(a):
        out = np.empty_like(a)
        out[mpm.ids.numpy()] = a
        return out

    x0 = mpm.x.numpy().astype(np.float64).copy()
    tip = x0[:, 0] >= L - dx  # the particles of the last cell
    q = density * g * area
    expected = float(np.mean(q * x0[tip, 0]**2 * (6 * L**2 - 4 * L * x0[tip, 0] + x0[tip, 0]**2) / (24 * youngs * inertia)))
    t, z = [0.0], [0.0]
    with Stopwatch() as sw:
        for _ in range(w.n_steps):
            w.step()
            t.append(w.time)
            z.append(float((by_id(mpm.x.numpy()[:, 2].astype(np.float64))[tip] - x0[tip, 2]).mean()))
    t, z = np.array(t), np.array(z)
    z_eq, _, _, omega, _ = fit_damped_cosine(t, z)
    # the momentum the beam has against what gravity, the walls and the clamp gave it (it starts at rest)
    m = mpm.mass.numpy().astype(np.float64)
    ledger = w.ledger()
    residual = (m[:, None] * mpm.v.numpy().astype(np.float64)).sum(0) - sum(ledger.values())
    return {"t": t, "z": z, "deflection": -z_eq, "expected": expected, "frequency": abs(omega) / (2 * np.pi),
            "expected_frequency": f1, "particles": len(x0), "wall_s": sw.s, "substeps": w.substeps,
            "momentum_residual": float(np.linalg.norm(residual) / np.linalg.norm(ledger["gravity"])),
            "clamp_impulse": ledger["clamps"]}


@case("mpm_cantilever")
def cantilever_case(size: str) -> list[Check]:
    # a 10:1 beam, 4 cells through its thickness at the default accuracy's dx (0.01 m); the CI
    # version is the same beam at twice the size and dx. E puts the tip's static deflection near
    # 2 % of the length (a small load). Timoshenko's shear term adds 0.8 % to Euler-Bernoulli's
    # tip deflection at this slenderness (nu = 0: E / G = 2, kappa = 5/6), within the tolerance
    runs = [(0.02, 0.08, 0.8, 5.9e7)] if size == "ci" else [(0.01, 0.04, 0.4, 2.95e7), (0.005, 0.04, 0.4, 2.95e7)]
    out, series = [], {}
    for dx, h, L, E in runs:
        r = cantilever(L, h, dx, E, periods=1.5 if size == "ci" else 2.5)
        res = f"dx = {dx * 1e3:g} mm ({h / dx:g} cells through the thickness), {r['particles']} particles"
        note = f"fixed corotated, E = {E:.3g} Pa, nu = 0, rho = 1000 kg/m^3, {L} x {h} x {h} m, clamped at x = 0"
        series[f"MPM, dx = {dx * 1e3:g} mm"] = (r["t"].tolist(), r["z"].tolist())
        out.append(Check("mpm_cantilever", "mpm", "static tip deflection of a clamped beam under its weight",
                         "Euler-Bernoulli: w(L) = q L^4 / (8 E I)", r["deflection"], r["expected"],
                         r["deflection"] / r["expected"] - 1, 0.05, resolution=res, spacing=dx, wall_s=r["wall_s"],
                         note=note))
        out.append(Check("mpm_cantilever", "mpm", "first bending frequency of the clamped beam",
                         "Euler-Bernoulli: f1 = (1.8751^2 / 2 pi) sqrt(E I / (rho A L^4))", r["frequency"],
                         r["expected_frequency"], r["frequency"] / r["expected_frequency"] - 1, 0.05, resolution=res,
                         spacing=dx, wall_s=r["wall_s"], note=note))
    out[0].curve = Curve("time (s)", "tip displacement (m)", series,
                         reference=("Euler-Bernoulli static deflection", [0.0, float(r["t"][-1])], [-r["expected"]] * 2))
    return out
