"""Initial overlap: dynamic assets that start inside the static world or inside each other.

A solver resolves an overlap at t = 0 with a kick (MPM and SPH push particles out at the
collider's speed, XPBD projects them at once), so the first frame is a jump the scene did not
ask for, and the penetration metric then reports the start instead of the simulation. At build
each asset is checked, in scene order:

- against the collider the solvers use (M_static, or the ablation's ground plane): the depth
  ``-d(x)`` of its particle centres and of its visible Gaussian centres (opacity above the
  asset's ``opacity_threshold``);
- against every asset before it: its particles and visible Gaussian centres closer to that
  asset's particles than the sum of their radii (half the spacings; a centre has none), depth
  ``r_a + r_b - |x_a - x_b|``.

Depths up to ``scene.overlap_tolerance`` (m) pass. A deeper overlap is a ConfigError naming the
asset, the depth, the fraction of points involved and the offset along ``-gravity`` (+z without
gravity) that clears it; with ``scene.resolve_overlap`` the asset is moved by that offset
instead, and the move is logged. Nozzle fluids are not checked (their particles wait at the
nozzle until emitted; the nozzle disc has its own check).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from raf.errors import ConfigError

MAX_PASSES = 64  # offsets tried along -gravity before an overlap is declared unclearable
MARGIN = 1e-4  # m added to each pass's offset, so a flat contact ends strictly clear


def _depths(points: np.ndarray, collider, others: list[tuple[cKDTree, float]], r_self: float) -> np.ndarray:
    """Per point, its deepest overlap (m, <= 0 where clear) with the collider and earlier assets;
    ``others``: (tree of an earlier asset's particles, their radius), ``r_self``: these points' radius."""
    depth = np.full(len(points), -np.inf)
    if collider is not None and len(points):
        sdf, _, _ = collider.query(points, max_dist=1.0)
        depth = np.maximum(depth, -np.asarray(sdf, np.float64))
    for tree, r_other in others:
        if not len(points):
            continue
        d, _ = tree.query(points, k=1, distance_upper_bound=r_self + r_other)
        depth = np.maximum(depth, np.where(np.isfinite(d), r_self + r_other - d, -np.inf))
    return depth


def clearing_offset(points: np.ndarray, collider, others, r_self, up: np.ndarray, tol: float) -> float | None:
    """The distance along ``up`` that leaves every point at most ``tol`` deep; None if none found."""
    t = 0.0
    for _ in range(MAX_PASSES):
        d = _depths(points + t * up, collider, others, r_self)
        worst = float(d.max()) if len(d) else -np.inf
        if worst <= tol:
            return t
        t += worst - tol + MARGIN
    return None


def check_initial_overlap(world, cfg, log) -> None:
    """Check (and with ``scene.resolve_overlap`` resolve) every dynamic asset of ``world``."""
    sc = cfg.scene
    tol = float(sc.overlap_tolerance)
    g = np.asarray(sc.gravity, np.float64)
    up = -g / np.linalg.norm(g) if np.linalg.norm(g) > 0 else np.array([0.0, 0.0, 1.0])
    ps = world.particles
    collider = world.collider_world
    placed: list[tuple[cKDTree, float]] = []
    for a in ps.assets:
        if a.name in world.nozzles:
            continue
        r = 0.5 * a.spacing
        sets = {"particles": ps.x[a.slice]}
        if a.cache is not None:
            gs = a.cache.gaussians
            visible = gs.opacities > sc.dynamic[a.name].opacity_threshold
            sets["visible Gaussian centres"] = np.asarray(gs.means[visible], np.float64)
        worst = []
        for what, pts in sets.items():  # a Gaussian centre is a point: radius 0 against other assets
            d = _depths(pts, collider, placed, r if what == "particles" else 0.0)
            bad = d > tol
            if bad.any():
                worst.append((float(d.max()), float(bad.mean()), what))
        if worst:
            ts = [clearing_offset(sets["particles"], collider, placed, r, up, tol)]
            ts += [clearing_offset(p, collider, placed, 0.0, up, tol) for k, p in sets.items() if k != "particles"]
            depth, frac, what = max(worst)
            where = f"{collider_name(world)}" + (" or another asset" if placed else "")
            head = (f"scene.dynamic.{a.name}: starts inside {where}: {what} up to {depth * 1e3:.2f} mm deep "
                    f"({100 * frac:.2f} % of them beyond scene.overlap_tolerance = {tol * 1e3:.2f} mm)")
            if any(t is None for t in ts):
                raise ConfigError(f"{head}; no move along {up.round(3).tolist()} (against gravity) clears it: "
                                  "move the asset")
            t = max(ts)
            still = [k for k, p in sets.items()  # one set's offset may move the other into something
                     if _depths(p + t * up, collider, placed, r if k == "particles" else 0.0).max() > tol]
            if still:
                raise ConfigError(f"{head}; no single move along {up.round(3).tolist()} clears its {still[0]}: "
                                  "move the asset")
            offset = (t * up + 0.0).round(5).tolist()  # + 0.0: no "-0.0"
            if not sc.resolve_overlap:
                raise ConfigError(f"{head}; moving it by {offset} m clears it (set scene.resolve_overlap=true to do "
                                  "that, or move the asset)")
            if sc.dynamic[a.name].pin_points:  # its pins are points in the world: moved, they would hold nothing
                raise ConfigError(f"{head}; a pinned cloth is not moved by scene.resolve_overlap: move it and its "
                                  f"pin_points by {offset} m")
            _move(world, a, t * up)
            log(f"[abstraction] {a.name}: started inside {where} ({what} up to {depth * 1e3:.2f} mm deep); "
                f"moved by {offset} m (scene.resolve_overlap)")
        placed.append((cKDTree(ps.x[a.slice]), r))


def collider_name(world) -> str:
    return {"static_mesh": "M_static", "ground_plane": "the ground plane"}.get(world.collider_kind, "the collider")


def _move(world, a, offset: np.ndarray) -> None:
    """Translate asset ``a`` (its particles, Gaussians and skin template) by ``offset``."""
    ps = world.particles
    ps.x[a.slice] += offset
    if a.cache is not None:
        a.cache.gaussians.means += offset.astype(np.float32)
    skin = world.skins.get(a.name)
    if skin is not None:
        skin.rest_vertices += offset
