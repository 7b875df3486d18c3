"""The trajectory file a run leaves for the scorer (``trajectory.npz`` + ``static_mesh.ply``).

It holds everything the metrics need and nothing they could not be recomputed from:
rest particle positions, masses, asset ids and spacings; per output frame the particles'
positions and velocities, the cumulative external impulses by source; and, for up to
``output.eval_gaussians`` Gaussians per 3DGS asset (a fixed random subset), their rest
centre and covariance, whether a viewer draws them (opacity above the asset's threshold), and
per frame the centre and covariance actually displayed at their place (the covariance made in
float64 from the exported scales and rotation);
every body's pose per frame (its mesh, in its own frame, is ``bodies/<name>.ply``); per frame
the potential energy each solver's state stores besides gravity's (MPM's elastic energy), in the
order of ``meta["stored_energy_solvers"]``; and per frame the work the moving bodies did on the
particles so far (``body_work``, J).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from raf.io.atomic import atomic_path

FILE = "trajectory.npz"
MESH_FILE = "static_mesh.ply"
BODIES_DIR = "bodies"  # <name>.ply: each body's mesh in its own frame


@dataclass
class Trajectory:
    meta: dict
    x_rest: np.ndarray
    mass: np.ndarray
    asset_id: np.ndarray
    spacing: np.ndarray  # per asset
    times: list = field(default_factory=list)
    x: list = field(default_factory=list)
    v: list = field(default_factory=list)
    impulses: list = field(default_factory=list)  # per frame: (S,3) cumulative, order = meta["impulse_sources"]
    eval_asset: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    eval_rest_centre: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    eval_rest_cov: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    eval_cov: list = field(default_factory=list)  # per frame (E,3,3), float64: made from the displayed scales and rotation
    eval_visible: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # (E,): opacity above the asset's threshold
    eval_x: list = field(default_factory=list)  # per frame (E,3): the displayed centres
    body_rot: list = field(default_factory=list)  # per frame (B,3,3), order = meta["bodies"]
    body_pos: list = field(default_factory=list)  # per frame (B,3)
    stored: list = field(default_factory=list)  # per frame (S,) J, order = meta["stored_energy_solvers"]
    work: list = field(default_factory=list)  # per frame, J: the moving bodies' work on the particles so far

    def record(self, t: float, x, v, impulses: dict, eval_cov=None, body_poses=None, eval_x=None,
               stored: dict | None = None, work: float | None = None) -> None:
        src = self.meta["impulse_sources"]
        self.times.append(float(t))
        self.x.append(np.asarray(x, np.float32))
        self.v.append(np.asarray(v, np.float32))
        self.impulses.append(np.array([impulses[s] for s in src], np.float64).reshape(len(src), 3))
        if eval_cov is not None:
            self.eval_cov.append(np.asarray(eval_cov, np.float64))
        if eval_x is not None:
            self.eval_x.append(np.asarray(eval_x, np.float32))
        if body_poses is not None:
            self.body_rot.append(np.asarray(body_poses[0], np.float64))
            self.body_pos.append(np.asarray(body_poses[1], np.float64))
        if stored is not None:
            self.stored.append(np.array([stored[s] for s in self.meta.get("stored_energy_solvers", [])], np.float64))
        if work is not None:
            self.work.append(float(work))

    def resume_from(self, earlier: "Trajectory") -> None:
        """Take the frames ``earlier`` (a checkpoint's trajectory of the same run) recorded."""
        for name in ("times", "x", "v", "impulses", "eval_cov", "eval_x", "body_rot", "body_pos", "stored", "work"):
            setattr(self, name, list(getattr(earlier, name)))

    def save(self, run_dir: Path) -> None:
        with atomic_path(Path(run_dir) / FILE) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(
                    fh, meta=np.array(json.dumps(self.meta)), x_rest=self.x_rest, mass=self.mass,
                    asset_id=self.asset_id, spacing=self.spacing, times=np.array(self.times),
                    x=np.array(self.x), v=np.array(self.v), impulses=np.array(self.impulses),
                    eval_asset=self.eval_asset, eval_rest_centre=self.eval_rest_centre,
                    eval_rest_cov=self.eval_rest_cov,
                    eval_cov=np.array(self.eval_cov) if self.eval_cov else np.zeros((len(self.times), 0, 3, 3)),
                    eval_visible=self.eval_visible,
                    eval_x=np.array(self.eval_x) if self.eval_x else np.zeros((len(self.times), 0, 3), np.float32),
                    body_rot=np.array(self.body_rot) if self.body_rot else np.zeros((len(self.times), 0, 3, 3)),
                    body_pos=np.array(self.body_pos) if self.body_pos else np.zeros((len(self.times), 0, 3)),
                    stored_energy=np.array(self.stored) if self.stored else np.zeros((len(self.times), 0)),
                    body_work=np.array(self.work, np.float64))

    @staticmethod
    def read_meta(run_dir: Path) -> dict:
        """The run's meta alone (scene, dx, fps, assets, ...), without its per-frame arrays."""
        path = Path(run_dir) / FILE
        if not path.is_file():
            from raf.errors import RafError

            raise RafError(f"{path}: no trajectory file (is {run_dir} a raf-sim run directory?)")
        with np.load(path, allow_pickle=False) as d:
            return json.loads(str(d["meta"]))

    @classmethod
    def load(cls, run_dir: Path) -> "Trajectory":
        path = Path(run_dir) / FILE
        if not path.is_file():
            from raf.errors import RafError

            raise RafError(f"{path}: no trajectory file (is {run_dir} a raf-sim run directory?)")
        d = np.load(path, allow_pickle=False)
        def frames(key):  # per-frame arrays; none where the run had nothing of the kind (no bodies)
            return list(d[key]) if key in d and d[key].ndim > 1 and d[key].shape[1] else []

        t = cls(json.loads(str(d["meta"])), d["x_rest"], d["mass"], d["asset_id"], d["spacing"],
                list(d["times"]), list(d["x"]), list(d["v"]), list(d["impulses"]),
                d["eval_asset"], d["eval_rest_centre"], d["eval_rest_cov"], frames("eval_cov"),
                d["eval_visible"] if "eval_visible" in d else np.zeros(0, bool), frames("eval_x"),
                frames("body_rot"), frames("body_pos"), frames("stored_energy") if "stored_energy" in d else [],
                list(d["body_work"]) if "body_work" in d else [])
        return t
