"""MPM cases: the first longitudinal mode of a free-free elastic bar, whose period is 2 L / c
with the bar wave speed c = sqrt(E / rho) (Poisson's ratio 0, so that no lateral inertia
corrects it: exact for the continuum), in zero gravity with nothing to touch; and its energy,
kinetic plus elastic, which the free oscillation can only lose."""

from __future__ import annotations

import numpy as np

from raf.validation.case import Check, Curve, Stopwatch, case, device, quiet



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
    dx = 0.02 if size == "ci" else 0.01
    r = bar_mode(0.3, 0.04 if size == "full" else 0.06, dx)
    curve = Curve("time (s)", "modal displacement (m)", {f"MPM, dx = {dx * 1e3:.0f} mm": (r["t"].tolist(), r["q"].tolist())},
                  reference=("(v0 T / 2 pi) sin(2 pi t / T), T = 2 L / sqrt(E / rho)", r["t"].tolist(),
                             (0.05 * r["expected"] / (2 * np.pi) * np.sin(2 * np.pi * r["t"] / r["expected"])).tolist()))
    e0 = r["kinetic"][0] + r["elastic"][0]
    total = (r["kinetic"] + r["elastic"]) / e0
    res = f"dx = {dx * 1e3:.0f} mm, {r['particles']} particles"
    return [Check("mpm_bar_wave", "mpm", "first axial period of a free bar", "elasticity: T = 2 L / sqrt(E / rho)",
                  r["period"], r["expected"], r["period"] / r["expected"] - 1, 0.05,
                  resolution=res, wall_s=r["wall_s"],
                  note="fixed corotated, E = 100 kPa, nu = 0, rho = 1000 kg/m^3", curve=curve),
            Check("mpm_bar_wave", "mpm", "largest rise of kinetic + elastic energy", "energy: a free oscillation only loses energy",
                  float(total.max() - 1), 0.0, float(total.max() - 1), 0.015, resolution=res, wall_s=r["wall_s"],
                  note=f"APIC kinetic energy with its affine part; {total[-1]:.3f} E0 after {r['t'][-1] / r['expected']:.1f} periods")]
