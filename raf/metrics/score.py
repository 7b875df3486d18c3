"""Scoring: penetration, momentum error and covariance consistency from a saved trajectory.

``raf-sim`` writes ``metrics.json`` by calling :func:`score` on the trajectory it just saved,
and ``raf-score RUN_DIR`` calls the same function, so both give the same file.

Definitions (docs/metrics.md has them in full):
- penetration: depth = max(0, -d) of every physical particle against the scene's real
  M_static (also when an ablation simulated without it). The start is reported apart:
  ``initial_max_m`` and ``initial_fraction`` at frame 0; ``max_m``, ``mean_m`` (over points
  that penetrate) and ``fraction`` over the later frames count what the run added to each
  particle's depth, max(0, depth(t) - depth(0)), so they say what the simulation did, not
  where a scene put its assets; ``max_spacing`` is that max in units of the particle spacing
  (V_p^(1/3)) of the particle's asset; ``per_frame_max_m`` is the raw depth per frame.
  ``visible_gaussians``: the same for the displayed centres of the evaluated Gaussians a
  viewer draws (opacity above the asset's threshold), what a viewer sees inside the world.
- into bodies: per kinematic body, the largest depth of any particle inside its mesh at its
  recorded pose, over all frames.
- inter-body penetration: fraction of one asset's particles closer to another asset's particles
  than the sum of their radii, max over frames, per ordered pair; ``inter_body_gaussians``: the
  fraction of a 3DGS asset's visible evaluated Gaussian centres closer to another asset's
  particles than that asset's radius.
- momentum: e(t) = |P(t) - P(0) - J_ext(t)| / (M |g| t), with J_ext the ledger of gravity,
  collider, wall, body and emitter impulses (without gravity: / (M x 1 m/s); a scene without
  particles scores 0); ``relative_error`` is the max over frames with t > 0.
  ``coupling_net``: max per-step |sum of coupling impulses| (0 when no coupling exists).
- energy: kinetic, gravitational and stored (MPM elastic) energy per frame, in all and per solver,
  and the most the mechanical energy rose above its start (absolute and over the run's energy
  scale).
- covariance: per evaluated Gaussian, relative Frobenius error between the displayed
  covariance (R S^2 R^T from the exported float32 scales S and rotation R, formed and checked
  in float64) and F_emp Sigma_rest F_emp^T, with F_emp the weighted least-squares deformation
  gradient of the K = 16 particles of its asset nearest its rest centre (weights
  exp(-r^2 / (2 h^2)), h = particle spacing); mean and 95th percentile over Gaussians and
  frames after the first; SPD fraction of displayed covariances; and the mean of
  |det(Sigma')/det(Sigma_rest) - J^2| / J^2 with J = det(F_emp).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from raf.io.atomic import write_json
from raf.io.trajectory import BODIES_DIR, MESH_FILE, Trajectory

K_EMP = 16


def _depths_in(world, frames: list) -> list:
    """Per frame, each point's depth inside ``world`` (m, 0 outside)."""
    out = []
    for x in frames:
        sdf, _, _ = world.query(x, max_dist=10.0) if len(x) else (np.zeros(0),) * 3
        out.append(np.maximum(0.0, -np.asarray(sdf, np.float64)))
    return out


def _split_start(depths: list, spacing=None) -> dict:
    """What the run added to each point's depth after the first frame (the start is reported apart)."""
    start = depths[0]
    added = [np.maximum(0.0, d - start) for d in depths[1:]]
    a = np.concatenate(added) if added else np.zeros(0)
    pen = a > 0
    out = {"max_m": float(a.max()) if len(a) else 0.0, "mean_m": float(a[pen].mean()) if pen.any() else 0.0,
           "fraction": float(pen.mean()) if len(a) else 0.0,
           "initial_max_m": float(start.max()) if len(start) else 0.0,
           "initial_fraction": float((start > 0).mean()) if len(start) else 0.0,
           "per_frame_max_m": [float(d.max()) if len(d) else 0.0 for d in depths]}
    if spacing is not None:
        out["max_spacing"] = max([float((d / spacing).max()) for d in added if len(d)] or [0.0])
    return out


def penetration(traj: Trajectory, mesh, device: str = "cpu") -> dict:
    """Particles, and the visible evaluated Gaussians' centres, against M_static."""
    empty = {"max_m": 0.0, "mean_m": 0.0, "fraction": 0.0, "initial_max_m": 0.0, "initial_fraction": 0.0,
             "per_frame_max_m": []}
    if mesh is None or len(traj.x_rest) == 0:
        return {**empty, "max_spacing": 0.0, "visible_gaussians": {**empty, "evaluated": 0}}
    from raf.geometry import StaticWorld

    world = StaticWorld(mesh, device)
    out = _split_start(_depths_in(world, traj.x), traj.spacing[traj.asset_id])
    vis = np.asarray(traj.eval_visible, bool)
    if traj.eval_x and vis.any():
        out["visible_gaussians"] = {**_split_start(_depths_in(world, [x[vis] for x in traj.eval_x])),
                                    "evaluated": int(vis.sum())}
    else:
        out["visible_gaussians"] = {**empty, "evaluated": 0}
    return out


def into_bodies(traj: Trajectory, run_dir: Path, device: str = "cpu") -> dict:
    """Per body: the deepest any particle lay inside it over all frames (m), from the body's mesh
    (bodies/<name>.ply, in its frame) at its recorded pose."""
    import trimesh

    from raf.geometry import StaticWorld

    out = {}
    for bi, name in enumerate(traj.meta.get("bodies", [])):
        mesh = trimesh.load(str(Path(run_dir) / BODIES_DIR / f"{name}.ply"), force="mesh", process=False)
        world, worst = StaticWorld(mesh, device), 0.0
        for x, rot, pos in zip(traj.x, traj.body_rot, traj.body_pos):
            local = (x.astype(np.float64) - pos[bi]) @ rot[bi]  # R^T (x - p), row-wise
            sdf, _, _ = world.query(local, max_dist=10.0)
            worst = max(worst, float(max(0.0, -sdf.min())) if len(sdf) else 0.0)
        out[name] = worst
    return out


def inter_body(traj: Trajectory) -> dict:
    """Per ordered asset pair "a|b": the largest fraction (over frames) of a's particles closer to
    one of b's particles than the sum of their radii (half spacings): a lying inside b."""
    names = [a["name"] for a in traj.meta["assets"]]
    out = {}
    for ia, na in enumerate(names):
        for ib, nb in enumerate(names):
            if ia == ib:
                continue
            sa, sb = traj.asset_id == ia, traj.asset_id == ib
            reach = 0.5 * (traj.spacing[ia] + traj.spacing[ib])
            worst = 0.0
            for x in traj.x:
                d, _ = cKDTree(x[sb]).query(x[sa], k=1)
                worst = max(worst, float((d < reach).mean()))
            out[f"{na}|{nb}"] = worst
    return out


def inter_body_gaussians(traj: Trajectory) -> dict:
    """Per ordered pair "a|b" of a 3DGS asset a and another asset b: the largest fraction (over
    frames) of a's visible evaluated Gaussian centres closer to one of b's particles than b's
    radius (half its spacing): what a viewer sees of a drawn inside b."""
    names = [a["name"] for a in traj.meta["assets"]]
    vis = np.asarray(traj.eval_visible, bool)
    out = {}
    if not traj.eval_x or not vis.any():
        return out
    for ia in np.unique(traj.eval_asset):
        mine = (traj.eval_asset == ia) & vis
        for ib, nb in enumerate(names):
            if ib == ia or not mine.any():
                continue
            sb = traj.asset_id == ib
            worst = 0.0
            for x, gx in zip(traj.x, traj.eval_x):
                d, _ = cKDTree(x[sb]).query(gx[mine], k=1)
                worst = max(worst, float((d < 0.5 * traj.spacing[ib]).mean()))
            out[f"{names[ia]}|{nb}"] = worst
    return out


def momentum(traj: Trajectory) -> dict:
    m = traj.mass.astype(np.float64)
    g = np.linalg.norm(traj.meta["gravity"])
    mtot = m.sum()
    p = np.array([(m[:, None] * v.astype(np.float64)).sum(0) for v in traj.v])
    j = np.array([imp.sum(0) for imp in traj.impulses])
    t = np.asarray(traj.times)
    err = np.linalg.norm(p - p[0] - (j - j[0]), axis=1)
    # M |g| t; without gravity M x (1 m/s); a scene without particles has no particle momentum to check
    scale = mtot * (g if g > 0 else 1.0) * (np.maximum(t - t[0], 1e-12) if g > 0 else 1.0) * np.ones_like(t)
    if mtot == 0:
        scale = np.ones_like(t)
    rel = err[1:] / scale[1:] if len(t) > 1 else np.zeros(0)
    by_source = {s: (traj.impulses[-1][i] - traj.impulses[0][i]).tolist() for i, s in enumerate(traj.meta["impulse_sources"])}
    return {"relative_error": float(rel.max()) if len(rel) else 0.0, "coupling_net": float(traj.meta.get("coupling_net", 0.0)),
            "per_frame_relative_error": rel.tolist(), "external_impulse_N_s": by_source}


def energy(traj: Trajectory) -> dict:
    """Kinetic, gravitational and stored (MPM's elastic) energy per frame (J), all of them and per
    solver; the potential is -sum m g.x measured from frame 0, so the mechanical energy (their sum)
    starts at the kinetic plus the stored. ``max_rise_J``: the most it ever rose above its start (a
    passive scene can only lose energy: a rise is energy a solver made, or work a moving body or a
    nozzle did); ``max_rise_fraction``: that rise over the energy scale of the run (the largest of
    the kinetic energy, of the stored energy and of the potential energy released). ``body_work_J``:
    the moving bodies' work on the particles so far, per frame; ``max_rise_net_J`` (and its
    fraction): the rise of the mechanical energy less that work, what no external agent put in
    (docs/metrics.md)."""
    g = np.asarray(traj.meta["gravity"], np.float64)
    solver_of = [a.get("solver", "?") for a in traj.meta["assets"]]
    groups = {"all": np.ones(len(traj.mass), bool)}
    for s in sorted(set(solver_of)):
        groups[s] = np.isin(traj.asset_id, [i for i, si in enumerate(solver_of) if si == s])
    stored_names = traj.meta.get("stored_energy_solvers", [])
    stored = np.array(traj.stored, np.float64).reshape(len(traj.stored), len(stored_names)) if traj.stored else None
    m = traj.mass.astype(np.float64)
    out = {}
    for name, sel in groups.items():
        ke = np.array([0.5 * float((m[sel] * (v[sel].astype(np.float64) ** 2).sum(1)).sum()) for v in traj.v])
        pe = np.array([-float((m[sel] * (x[sel].astype(np.float64) @ g)).sum()) for x in traj.x])
        pe = pe - pe[0] if len(pe) else pe
        el = np.zeros(len(ke))
        if stored is not None and len(stored) == len(ke):
            cols = range(len(stored_names)) if name == "all" else [i for i, s in enumerate(stored_names) if s == name]
            el = stored[:, list(cols)].sum(1) if len(cols) else el
        e = ke + pe + el
        rise = float((e - e[0]).max()) if len(e) else 0.0
        scale = max(float(ke.max()) if len(ke) else 0.0, float(el.max()) if len(el) else 0.0,
                    float(-pe.min()) if len(pe) else 0.0, 1e-30)
        out[name] = {"kinetic_J": ke.tolist(), "potential_J": pe.tolist(), "elastic_J": el.tolist(),
                     "max_rise_J": rise, "max_rise_fraction": rise / scale}
    whole = out.pop("all")
    # what is left of the rise once the moving bodies' work on the particles is taken off: energy
    # no external agent put in (the bodies' work is counted for all particles, not per solver)
    work = np.array(traj.work, np.float64) if len(traj.work) == len(traj.times) else np.zeros(len(traj.times))
    ke, pe, el = (np.array(whole[k]) for k in ("kinetic_J", "potential_J", "elastic_J"))
    e = ke + pe + el
    net = float((e - e[0] - (work - work[0])).max()) if len(e) else 0.0
    scale = max([1e-30] + [float(a.max()) for a in (ke, el, -pe, np.abs(work)) if len(a)])
    return {**whole, "body_work_J": work.tolist(), "max_rise_net_J": net, "max_rise_net_fraction": net / scale,
            "by_solver": out}


def _emp_F(xr_nb, x_nb, centre, h):
    """Weighted LSQ F with x - xbar ~ F (X - Xbar) over neighbours; batched (E,K,3)."""
    w = np.exp(-np.sum((xr_nb - centre[:, None]) ** 2, 2) / (2 * h[:, None] ** 2))
    w /= w.sum(1, keepdims=True)
    xbar_r = np.einsum("ek,eki->ei", w, xr_nb)
    xbar = np.einsum("ek,eki->ei", w, x_nb)
    dX = xr_nb - xbar_r[:, None]
    dx = x_nb - xbar[:, None]
    a = np.einsum("ek,eki,ekj->eij", w, dx, dX)
    b = np.einsum("ek,eki,ekj->eij", w, dX, dX)
    return a @ np.linalg.inv(b)


def covariance(traj: Trajectory) -> dict:
    if len(traj.eval_rest_cov) == 0 or len(traj.times) < 2:
        return {"relative_error_mean": 0.0, "relative_error_p95": 0.0, "spd_fraction": 1.0, "det_error_mean": 0.0,
                "evaluated": 0}
    errs, spd, dets = [], [], []
    for a in np.unique(traj.eval_asset):
        sel = traj.eval_asset == a
        pidx = np.flatnonzero(traj.asset_id == a)
        tree = cKDTree(traj.x_rest[pidx])
        centre = traj.eval_rest_centre[sel].astype(np.float64)
        _, nb = tree.query(centre, k=min(K_EMP, len(pidx)))
        nb = pidx[nb]
        h = np.full(len(centre), float(traj.spacing[a]))
        xr_nb = traj.x_rest[nb].astype(np.float64)
        s_rest = traj.eval_rest_cov[sel].astype(np.float64)
        for fi in range(1, len(traj.times)):
            f = _emp_F(xr_nb, traj.x[fi][nb].astype(np.float64), centre, h)
            expect = f @ s_rest @ np.swapaxes(f, 1, 2)
            shown = traj.eval_cov[fi][sel].astype(np.float64)
            errs.append(np.linalg.norm(shown - expect, axis=(1, 2)) / np.linalg.norm(expect, axis=(1, 2)))
            spd.append(np.all(np.linalg.eigvalsh(0.5 * (shown + np.swapaxes(shown, 1, 2))) > 0, axis=1))
            j2 = np.linalg.det(f) ** 2
            dets.append(np.abs(np.linalg.det(shown) / np.linalg.det(s_rest) - j2) / j2)
    e = np.concatenate(errs)
    return {"relative_error_mean": float(e.mean()), "relative_error_p95": float(np.percentile(e, 95)),
            "spd_fraction": float(np.concatenate(spd).mean()), "det_error_mean": float(np.concatenate(dets).mean()),
            "evaluated": int(len(traj.eval_asset))}


def score(run_dir: Path) -> dict:
    """metrics.json content for a run directory, from its trajectory and static mesh alone."""
    import trimesh

    run_dir = Path(run_dir)
    traj = Trajectory.load(run_dir)
    mesh_path = run_dir / MESH_FILE
    mesh = trimesh.load(str(mesh_path), force="mesh", process=False) if mesh_path.is_file() else None
    meta = traj.meta
    return {
        "scene": meta["scene"], "ablation": meta["ablation"], "accuracy": meta["accuracy"], "device": meta["device"],
        "solvers": meta["solvers"], "couplings": meta["couplings"], "effects": meta["effects"],
        "particles": int(len(traj.x_rest)), "gaussians": meta.get("gaussians", {}),
        "penetration": {**penetration(traj, mesh), "inter_body": inter_body(traj),
                        "inter_body_gaussians": inter_body_gaussians(traj), "bodies": into_bodies(traj, run_dir)},
        "momentum": momentum(traj),
        "covariance": covariance(traj),
        "energy": energy(traj),
        "timing": meta["timing"],
        # an interrupted run's metrics cover the frames it wrote (meta "interrupted" says how many)
        "complete": bool(meta.get("complete", True)),
        "interrupted": meta.get("interrupted"),
        "provenance": meta.get("provenance"),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="raf-score", description="Recompute metrics.json of a raf-sim run from its trajectory.")
    ap.add_argument("run_dirs", nargs="+", type=Path, help="run directories (multirun: pass each job's directory)")
    ap.add_argument("--print-only", action="store_true", help="print the metrics instead of rewriting metrics.json")
    args = ap.parse_args(argv)
    from raf.errors import RafError

    for rd in args.run_dirs:
        try:
            m = score(rd)
        except RafError as exc:
            print(f"raf-score: error: {exc}", file=sys.stderr)
            return 1
        if args.print_only:
            print(json.dumps(m, indent=2))
        else:
            write_json(rd / "metrics.json", m)
            p, mo, c = m["penetration"], m["momentum"], m["covariance"]
            part = "" if m["complete"] else (f" [interrupted by {m['interrupted']['signal']} after frame "
                                             f"{m['interrupted']['step']}: the metrics cover the frames written]")
            print(f"{rd}: penetration max {p['max_m']:.2e} m ({p['max_spacing']:.2f} spacing), "
                  f"momentum error {mo['relative_error']:.2e}, covariance error mean {c['relative_error_mean']:.3f}{part}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
