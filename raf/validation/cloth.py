"""Cloth case: a strip hanging between two supports closer together than its length settles into
a catenary. An inextensible, perfectly flexible sheet of length S pinned along two parallel
lines D apart takes the shape z = a (cosh(x / a) - cosh(D / 2a)) with S = 2 a sinh(D / 2a), so
its sag is a (cosh(D / 2a) - 1), whatever its weight and gravity; what the solver can get wrong
is how well its distance constraints hold the length (XPBD's residual stretch) and whether the
sheet comes to the equilibrium at all."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from raf.validation.case import Check, Curve, Stopwatch, case, device, quiet

SUPPORT_Z = 0.40  # m: the supports' height, well above cloth_on_statue's floor


def catenary_sag(length: float, span: float) -> tuple[float, float]:
    """(a, sag) of the catenary of ``length`` between supports ``span`` apart at one height."""
    a = brentq(lambda a: 2 * a * np.sinh(span / (2 * a)) - length, 1e-4 * length, 1e3 * length)
    return a, a * (np.cosh(span / (2 * a)) - 1)


def strip_mesh(length: float, span: float, width: float, spacing: float, path: Path) -> np.ndarray:
    """A strip folded into a V between its supports (each half straight, vertices ``spacing``
    apart along it; the cloth sheet's own grid, raf.abstraction.lattices.cloth_grid), written to
    ``path`` (OBJ). Returns its vertices."""
    from raf.abstraction.lattices import cloth_grid

    sheet = cloth_grid([length, width], spacing)
    s = sheet.vertices[:, 0] + length / 2  # arc length from the first support
    depth = np.sqrt((length / 2) ** 2 - (span / 2) ** 2)
    v = np.column_stack([-span / 2 + s * span / length, sheet.vertices[:, 1],
                         SUPPORT_Z - depth * (1 - np.abs(s - length / 2) / (length / 2))])
    sheet.vertices = v
    sheet.export(str(path))
    return v


def hanging_strip(length: float = 0.30, span: float = 0.24, width: float = 0.06, spacing: float = 0.01,
                  accuracy: str = "default", duration: float = 3.0, fps: float = 50.0) -> dict:
    """The strip released from its V, stepped ``duration`` s: the centre line's sag over time
    (the mean over the second half is the equilibrium it swings about) and its profile at the end."""
    from raf.config import compose
    from raf.engine.build import build_world

    with tempfile.TemporaryDirectory(prefix="raf-catenary-") as tmp:
        mesh = Path(tmp) / "strip.obj"
        v = strip_mesh(length, span, width, spacing, mesh)
        ends = [[round(float(p[0]), 6), round(float(p[1]), 6), round(float(p[2]), 6)] for p in v
                if abs(abs(p[0]) - span / 2) < 1e-9]
        # cloth_on_statue's sheet and floor, without the statue; bending made soft (1e-7 N m) so
        # the sheet is the flexible one the catenary assumes
        cfg = compose([f"device={device()}", "scene=cloth_on_statue", "~scene.static.statue", f"accuracy={accuracy}",
                       f"scene.dynamic.cloth.source={mesh}", "scene.dynamic.cloth.transform.position=[0,0,0]",
                       "scene.dynamic.cloth.transform.rotation_deg=[0,0,0]", f"scene.dynamic.cloth.pin_points={ends}",
                       f"scene.dynamic.cloth.pin_radius={0.2 * spacing}", "scene.dynamic.cloth.material.bend_compliance=1e7",
                       f"scene.duration={duration}", f"scene.fps={fps}"])
        w = build_world(cfg, log=quiet)
    pbd = w.solvers["pbd"]
    pinned = int((pbd.w.numpy() == 0).sum())
    mid = np.abs(v[:, 0]) < 1e-9
    centre = np.abs(v[:, 1]) == np.abs(v[:, 1]).min()  # the line along the strip's middle
    t, sag = [], []
    with Stopwatch() as sw:
        for _ in range(w.n_steps):
            w.step()
            t.append(w.time)
            sag.append(SUPPORT_Z - float(pbd.x.numpy()[mid, 2].mean()))
    x = pbd.x.numpy().astype(np.float64)
    line = x[centre]
    line = line[np.argsort(line[:, 0])]
    sag = np.array(sag)
    return {"t": np.array(t), "sag": sag, "mean_sag": float(sag[len(sag) // 2:].mean()),
            "swing": float(0.5 * np.ptp(sag[len(sag) // 2:])), "strain": float(pbd.strain().max()),
            "profile": line[:, [0, 2]], "pinned": pinned, "pins_expected": len(ends), "wall_s": sw.s,
            "vertices": len(v)}


@case("cloth_catenary")
def cloth_case(size: str) -> list[Check]:
    length, span = 0.30, 0.24
    a, expected = catenary_sag(length, span)
    runs = [("default", 0.01)] if size == "ci" else [("draft", 0.01), ("default", 0.01), ("default", 0.005)]
    out, series = [], {}
    xs = np.linspace(-span / 2, span / 2, 61)
    for acc, h in runs:
        r = hanging_strip(length, span, spacing=h, accuracy=acc)
        if r["pinned"] != r["pins_expected"]:
            raise RuntimeError(f"cloth_catenary: {r['pinned']} vertices pinned, {r['pins_expected']} expected")
        series[f"RAF XPBD, {acc}, {h * 1000:g} mm, at {r['t'][-1]:.1f} s"] = (
            r["profile"][:, 0].tolist(), (r["profile"][:, 1] - SUPPORT_Z).tolist())
        res = f"{acc}, {h * 1000:g} mm vertex spacing ({r['vertices']} vertices)"
        out.append(Check("cloth_catenary", "pbd", "sag at mid-span (mean over the last half)",
                         "catenary: S = 2 a sinh(D / 2a), sag = a (cosh(D / 2a) - 1)", r["mean_sag"], expected,
                         (r["mean_sag"] - expected) / expected, 0.02, resolution=res, spacing=h, series=acc,
                         wall_s=r["wall_s"],
                         note=f"S = {length} m between supports D = {span} m apart; still swinging "
                              f"+-{r['swing'] * 1000:.1f} mm"))
        out.append(Check("cloth_catenary", "pbd", "largest edge strain at the end", "inextensible sheet",
                         r["strain"], 0.0, r["strain"], 0.02, resolution=res, spacing=h, series=acc, wall_s=r["wall_s"],
                         note="XPBD's residual stretch (stretch compliance 1e-7 m/N)"))
    out[0].curve = Curve("x along the strip (m)", "height relative to the supports (m)", series,
                         reference=("catenary, S = 2a sinh(D/2a)", xs.tolist(),
                                    (a * (np.cosh(xs / a) - np.cosh(span / (2 * a)))).tolist()))
    return out
