"""Coupling case: Archimedes. A rigid box of density rho_b let down onto still water floats with a
draft d = (rho_b / rho_f) H (its weight equals that of the water it displaces). The water is a
2.5D slab between free-slip walls, as in the dam break (raf/validation/sph.py), and the box spans
the slab, so the water level rises by what the box displaces: the box's bottom should come to
rest at z_b = (V_w + d A_b) / A_t - d, with V_w the water's volume (its particles' rest volume),
A_b the box's footprint and A_t the tank's. The box is dropped from just above the surface and
heaves about its equilibrium; a damped cosine z_b(t) = z_eq + A exp(-g t) cos(w t + phi) fitted
from its first trough on gives z_eq (a mean over a part of a period would not)."""

from __future__ import annotations

import numpy as np

from raf.validation.case import Check, Curve, Stopwatch, case, device, fit_damped_cosine, quiet

TANK = (0.24, 0.05)  # m: inner length and depth of the slab
WATER_DEPTH = 0.10  # m
BOX = (0.08, 0.046, 0.08)  # m: spans the slab with 2 mm to each side wall
# how far above the water each kind of box starts: a soft box's particles reach up to 3 mm past
# its faces (the overlap check refused 2 mm)
START_GAP = {"rigid": 0.001, "mpm": 0.004}
# the soft box: stiff enough that its weight strains it by 0.4 % (rho g H / E)
MPM_BOX_MATERIAL = {"model": "fixed_corotated", "youngs_modulus": 1.0e5, "poisson_ratio": 0.3}


def floating_box_world(spacing: float, density: float = 500.0, duration: float = 2.0, variant: str = "wcsph",
                       viscosity: float = 0.1, fps: float = 100.0, dev: str | None = None, body: str = "rigid"):
    """The World of the case: the box (``density`` kg/m^3) just above the slab of water at
    particle ``spacing``, on ``dev`` (the validation's device by default); ``body`` rigid (Newton)
    or mpm (a soft MPM box, MPM_BOX_MATERIAL, coupled through the grid exchange)."""
    from omegaconf import OmegaConf, open_dict

    from raf.config import BodyConfig, DynamicAssetConfig, compose
    from raf.engine.build import build_world

    L, W = TANK
    H = WATER_DEPTH
    # the dam_break scene's tank with its right wall moved in to x = L
    cfg = compose([f"device={dev or device()}", "scene=dam_break", f"scene.fps={fps}", f"scene.duration={duration}",
                   f"accuracy.dx={2 * spacing}", f"accuracy.sph_variant={variant}", f"scene.dynamic.water.size=[{L},{W},{H}]",
                   f"scene.dynamic.water.transform.position=[{L / 2},{W / 2},{H / 2}]",
                   f"scene.dynamic.water.material.viscosity={viscosity}",
                   f"scene.static.wall_right.transform.position=[{L + 0.02},{W / 2},0.2]",
                   f"scene.domain_upper=[{L + 0.08},0.13,0.45]"])
    at = {"position": [L / 2, W / 2, H + BOX[2] / 2 + START_GAP[body]]}
    with open_dict(cfg):
        if body == "rigid":
            cfg.scene.bodies = {"box": OmegaConf.merge(OmegaConf.structured(BodyConfig), dict(
                kind="rigid", shape="box", size=list(BOX), density=density, transform=at))}
        else:
            cfg.scene.dynamic["box"] = OmegaConf.merge(OmegaConf.structured(DynamicAssetConfig), dict(
                kind="box", size=list(BOX), solver="mpm", transform=at, material=dict(MPM_BOX_MATERIAL, density=density)))
    return build_world(cfg, log=quiet)


def bottom_track(w, body: str = "rigid") -> tuple[np.ndarray, np.ndarray, float]:
    """Step ``w`` (a floating_box_world) to its end: the times, the box bottom's height after
    every step (the rigid box's centre, or the soft box's centre of mass, less half its height)
    and the wall time."""
    if body == "rigid":
        centre = lambda: float(w.solvers["rigid"].frames()[1][0][2])
    else:  # the soft box's centre of mass (a uniform box's centre)
        centre = lambda: float(w.solvers["mpm"].x.numpy()[:, 2].astype(np.float64).mean())
    t, bottom = [0.0], [centre() - BOX[2] / 2]
    with Stopwatch() as sw:
        for _ in range(w.n_steps):
            w.step()
            t.append(w.time)
            bottom.append(centre() - BOX[2] / 2)
    return np.array(t), np.array(bottom), sw.s


def floating_box(spacing: float, density: float = 500.0, duration: float = 2.0, variant: str = "wcsph",
                 viscosity: float = 0.1, fps: float = 100.0, body: str = "rigid") -> dict:
    """The box (``density`` kg/m^3, ``body`` rigid or mpm) dropped into the slab of water at
    particle ``spacing``: its bottom's height over time, and the equilibrium of its heave."""
    L, W = TANK
    w = floating_box_world(spacing, density, duration, variant, viscosity, fps, body=body)
    cfg = w.cfg
    sph = w.solvers["sph"]
    volume = sph.n_active * spacing**3
    draft = density / float(cfg.scene.dynamic.water.material.density) * BOX[2]
    expected = (volume + draft * BOX[0] * BOX[1]) / (L * W) - draft
    t, bottom, wall_s = bottom_track(w, body)
    late = t >= 0.75 * t[-1]
    sinking = -float(np.polyfit(t[late], bottom[late], 1)[0])  # m/s over the last quarter
    if body == "rigid":
        z_eq, heave = equilibrium(t, bottom)
    else:  # the soft box does not heave (docs/validation.md): where it is over the last quarter
        z_eq, heave = float(bottom[late].mean()), float(np.ptp(bottom[late]) / 2)
    level = expected + draft  # the water level the measured bottom is compared against
    return {"t": t, "bottom": bottom, "equilibrium": z_eq, "expected_bottom": expected, "draft": draft,
            "measured_draft": level - z_eq, "heave": heave, "sinking": sinking, "particles": sph.n_active,
            "wall_s": wall_s}


def equilibrium(t: np.ndarray, z: np.ndarray) -> tuple[float, float]:
    """(z_eq, the amplitude left at the end) of a damped heave z(t), fitted from its first trough."""
    first = int(np.argmax((z[1:-1] < z[:-2]) & (z[1:-1] <= z[2:]))) + 1  # the first trough
    tt, zz = t[first:] - t[first], z[first:]
    z_eq, a, g, _, _ = fit_damped_cosine(tt, zz, decay0=1.0)
    return z_eq, float(abs(a) * np.exp(-g * tt[-1]))


@case("archimedes")
def archimedes_case(size: str) -> list[Check]:
    # WCSPH at both spacings; DFSPH at the coarser one (the finer takes the CPU ten minutes a variant)
    runs = [("wcsph", 0.01)] if size == "ci" else [("wcsph", 0.01), ("wcsph", 0.005), ("dfsph", 0.01)]
    out, series = [], {}
    for variant, s in runs:
        r = floating_box(s, duration=0.8 if size == "ci" else 2.0, variant=variant)
        err = (r["measured_draft"] - r["draft"]) / r["draft"]
        series[f"RAF, {variant.upper()} + Newton, s = {s * 1000:g} mm"] = (r["t"].tolist(), r["bottom"].tolist())
        solver = "sph+rigid" if variant == "wcsph" else f"{variant}+rigid"
        out.append(Check("archimedes", solver, "draft of a floating box (its heave's equilibrium)",
                         "Archimedes: d = (rho_b / rho_f) H", r["measured_draft"], r["draft"], err, 0.05,
                         resolution=f"s = {s * 1000:g} mm ({r['particles']} particles)", spacing=s, wall_s=r["wall_s"],
                         note=f"rho_b = 500 kg/m^3, box {BOX[0]} x {BOX[1]} x {BOX[2]} m in a {TANK[0]} x {TANK[1]} m "
                              f"slab, water {WATER_DEPTH} m deep; heaving +-{r['heave'] * 1000:.1f} mm at the end"))
    ts = np.linspace(0.0, float(r["t"][-1]), 50)
    out[0].curve = Curve("time (s)", "height of the box's bottom (m)", series,
                         reference=("Archimedes' equilibrium", ts.tolist(), [r["expected_bottom"]] * len(ts)))
    return out


@case("archimedes_mpm")
def archimedes_mpm_case(size: str) -> list[Check]:
    """The same box as a soft MPM body, coupled to the water by the grid exchange (S6.3)."""
    s = 0.01
    r = floating_box(s, duration=0.8 if size == "ci" else 2.0, body="mpm")
    err = (r["measured_draft"] - r["draft"]) / r["draft"]
    m = MPM_BOX_MATERIAL
    check = Check("archimedes_mpm", "sph+mpm", "draft of a floating soft box (its place over the last quarter)",
                  "Archimedes: d = (rho_b / rho_f) H", r["measured_draft"], r["draft"], err, 0.05,
                  resolution=f"s = {s * 1000:g} mm ({r['particles']} particles), MPM dx = {2 * s * 1000:g} mm",
                  spacing=s, wall_s=r["wall_s"],
                  note=f"rho_b = 500 kg/m^3, {m['model'].replace('_', ' ')}, E = {m['youngs_modulus']:g} Pa, "
                       f"nu = {m['poisson_ratio']}; sinking {r['sinking'] * 1000:.2f} mm/s at the end"
                       + ("; it rests on the water (docs/validation.md)" if abs(err) > 0.05 else ""))
    ts = np.linspace(0.0, float(r["t"][-1]), 50)
    check.curve = Curve("time (s)", "height of the box's bottom (m)",
                        {f"RAF, WCSPH + MPM, s = {s * 1000:g} mm": (r["t"].tolist(), r["bottom"].tolist())},
                        reference=("Archimedes' equilibrium", ts.tolist(), [r["expected_bottom"]] * len(ts)))
    return [check]
