"""Accuracy of a run against a reference run of the same scene (e.g. accuracy=reference).

Per output frame present in both (matched by time):
- ``chamfer_m``: symmetric Chamfer distance, (mean_a d(a, B) + mean_b d(b, A)) / 2, between the
  asset's point sets: the Gaussians' centres (frames/<asset>_<NNNNN>.ply) where the run exported
  them, else the asset's simulation particles. The two runs may have different resolutions, so
  the sets are compared as shapes (up to 20000 points each, a fixed random subset).
- ``com_m``: distance between the asset's (mass-weighted particle) centres of mass, and between
  each body's origins.
Reported per asset / body: mean and max over frames, and their maxima over assets and bodies.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from raf.io.trajectory import Trajectory

MAX_POINTS = 20000


def chamfer(a: np.ndarray, b: np.ndarray, seed: int = 0) -> float:
    rng = np.random.default_rng(seed)
    if len(a) > MAX_POINTS:
        a = a[rng.choice(len(a), MAX_POINTS, replace=False)]
    if len(b) > MAX_POINTS:
        b = b[rng.choice(len(b), MAX_POINTS, replace=False)]
    if len(a) == 0 or len(b) == 0:
        return float("nan")
    return 0.5 * float(cKDTree(b).query(a, workers=-1)[0].mean() + cKDTree(a).query(b, workers=-1)[0].mean())


def _centres(run_dir: Path, traj: Trajectory, ai: int, name: str, frame: int, digits: int):
    from raf.assets.gaussians import read_gaussian_ply

    ply = Path(run_dir) / "frames" / f"{name}_{frame:0{digits}d}.ply"
    if name in traj.meta.get("gaussians", {}) and ply.is_file():
        return read_gaussian_ply(ply).means.astype(np.float64)
    return traj.x[frame][traj.asset_id == ai].astype(np.float64)


def trajectory_error(run_dir: Path, ref_dir: Path) -> dict:
    run, ref = Trajectory.load(run_dir), Trajectory.load(ref_dir)
    if run.meta["scene"] != ref.meta["scene"]:
        from raf.errors import RafError

        raise RafError(f"{run_dir} is scene {run.meta['scene']!r}, its reference {ref_dir} is {ref.meta['scene']!r}")
    t_ref = np.asarray(ref.times)
    pairs = [(i, int(np.argmin(np.abs(t_ref - t)))) for i, t in enumerate(run.times)]
    pairs = [(i, j) for i, j in pairs if abs(t_ref[j] - run.times[i]) < 1e-6]
    names = [a["name"] for a in run.meta["assets"]]
    ref_names = [a["name"] for a in ref.meta["assets"]]
    dig = (max(5, len(str(len(run.times) - 1))), max(5, len(str(len(ref.times) - 1))))
    out = {"frames": len(pairs), "assets": {}, "bodies": {}}
    for ai, name in enumerate(names):
        if name not in ref_names:
            continue
        bi = ref_names.index(name)
        ch, com = [], []
        for i, j in pairs:
            ch.append(chamfer(_centres(run_dir, run, ai, name, i, dig[0]), _centres(ref_dir, ref, bi, name, j, dig[1])))
            ma, mb = run.mass[run.asset_id == ai], ref.mass[ref.asset_id == bi]
            ca = (ma[:, None] * run.x[i][run.asset_id == ai]).sum(0) / ma.sum()
            cb = (mb[:, None] * ref.x[j][ref.asset_id == bi]).sum(0) / mb.sum()
            com.append(float(np.linalg.norm(ca - cb)))
        out["assets"][name] = {"chamfer_mean_m": float(np.nanmean(ch)), "chamfer_max_m": float(np.nanmax(ch)),
                               "com_mean_m": float(np.mean(com)), "com_max_m": float(np.max(com))}
    rb, bb = run.meta.get("bodies", []), ref.meta.get("bodies", [])
    for k, name in enumerate(rb):
        if name in bb and run.body_pos and ref.body_pos:
            kb = bb.index(name)
            d = [float(np.linalg.norm(run.body_pos[i][k] - ref.body_pos[j][kb])) for i, j in pairs]
            out["bodies"][name] = {"com_mean_m": float(np.mean(d)), "com_max_m": float(np.max(d))}
    vals = list(out["assets"].values())
    out["chamfer_mean_m"] = max([v["chamfer_mean_m"] for v in vals], default=0.0)
    out["com_max_m"] = max([v["com_max_m"] for v in vals + list(out["bodies"].values())], default=0.0)
    return out
