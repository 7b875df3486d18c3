"""One output frame of a run: what the World's state looks like to a viewer and to the scorer.

``FrameMaker`` turns the World after a step into a ``Frame``: particle state in scene order,
each 3DGS asset's recoupled Gaussians (or the no_recoupling ablation's particle splats), the
deforming meshes (cloth vertices, skinned soft bodies), the bodies' poses, the ledger, and the
evaluated Gaussians' displayed covariances and centres for covariance and penetration scoring.
``FrameScalars`` computes the per-frame numbers the recording plots (energies, momentum error,
penetration); the metrics themselves come from the trajectory (raf/metrics/score.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from raf.assets.gaussians import covariance_from_scale_rotation
from raf.kinds import AssetKind
from raf.recoupling.gaussians import particle_splats


class EvalSubset:
    """Per 3DGS asset: the Gaussians kept in the trajectory for covariance scoring (a seeded random
    subset of ``output.eval_gaussians``), the colours of its particle splats (no_recoupling), and
    which splat stands where each evaluated Gaussian was."""

    def __init__(self, world, cfg, rng: np.random.Generator):
        ps = world.particles
        self.sel, self.splat_rgb, self.splat_of = {}, {}, {}
        for a in ps.assets:
            if a.cache is None:
                continue
            n = len(a.cache.gaussians)
            self.sel[a.name] = np.sort(rng.choice(n, size=min(n, cfg.output.eval_gaussians), replace=False))
            _, gi = cKDTree(a.cache.gaussians.means).query(ps.x[a.real], k=1)
            self.splat_rgb[a.name] = a.cache.gaussians.colors[gi]
            self.splat_of[a.name] = cKDTree(ps.x[a.real]).query(a.cache.gaussians.means[self.sel[a.name]], k=1)[1]
        self.asset = np.concatenate([np.full(len(self.sel[a.name]), ai, np.int32) for ai, a in enumerate(ps.assets)
                                     if a.name in self.sel] or [np.zeros(0, np.int32)])
        owners = [ps.assets[ai] for ai in np.unique(self.asset)]
        self.rest_centre = np.concatenate([a.cache.gaussians.means[self.sel[a.name]] for a in owners] or [np.zeros((0, 3))])
        self.rest_cov = np.concatenate([a.cache.cov_rest[self.sel[a.name]] for a in owners] or [np.zeros((0, 3, 3))])
        # the evaluated Gaussians a viewer draws (opacity above the asset's threshold): their centres' penetration counts
        self.visible = np.concatenate([a.cache.gaussians.opacities[self.sel[a.name]]
                                       > cfg.scene.dynamic[a.name].opacity_threshold for a in owners]
                                      or [np.zeros(0, bool)])


@dataclass
class Frame:
    step: int
    time: float
    x: np.ndarray  # (N,3) float32, scene order
    v: np.ndarray
    shown: np.ndarray  # (N,) bool: what outputs show (no inactive nozzle particles, no ghosts)
    displays: dict  # 3DGS asset -> its Gaussians as displayed
    meshes: dict  # deforming mesh asset -> (vertices, faces)
    poses: tuple | None  # (R, p) of every body
    ledger: dict
    shown_cov: np.ndarray | None  # of the evaluated Gaussians, as displayed (float64)
    shown_x: np.ndarray | None
    stored: dict  # per solver, the potential energy its state stores besides gravity's (J)
    work: float = 0.0  # the work moving bodies did on the particles so far (J)


class FrameMaker:
    def __init__(self, world, cfg, subset: EvalSubset):
        self.world, self.cfg, self.subset = world, cfg, subset

    def make(self, step: int) -> Frame:
        w, out = self.world, self.cfg.output
        ps, timer = w.particles, w.timer
        x, v = w.particle_state()
        shown_cov, shown_x, displays = [], [], {}
        with timer("recoupling"):
            for a in ps.assets:
                rc = w.recouplers.get(a.name)
                if rc is None:
                    continue
                sel = self.subset.sel[a.name]
                if self.cfg.ablation.recoupling:
                    owner = w.solvers[a.solver]  # the solver the asset's particles are bound in
                    g = displays[a.name] = rc.gaussians(rc.deform(owner.x, owner.visual_F(), owner.slot))
                    # what a viewer gets is the exported float32 scales and rotation: the covariance
                    # they make, in float64 (a float32 Sigma' of a needle is not SPD to round-off)
                    shown_cov.append(covariance_from_scale_rotation(np.exp(g.log_scales[sel].astype(np.float64)),
                                                                    g.quats_wxyz[sel]))
                    shown_x.append(g.means[sel])
                else:
                    r = out.particle_splat_scale * a.spacing
                    displays[a.name] = particle_splats(x[a.real], r, self.subset.splat_rgb[a.name])
                    # what is displayed where each evaluated Gaussian should be is the splat
                    # nearest to it; all splats share the isotropic covariance r^2 I
                    shown_cov.append(np.tile(np.eye(3) * r * r, (len(sel), 1, 1)))
                    shown_x.append(x[a.real][self.subset.splat_of[a.name]])
        meshes = {}  # a cloth's vertices are its particles; a soft body's template is skinned to them
        with timer("recoupling"):
            for a in ps.assets:
                if a.kind == AssetKind.CLOTH:
                    meshes[a.name] = (x[a.slice], w.cloth_faces[a.name])
                elif a.name in w.skins:
                    sk = w.skins[a.name]
                    meshes[a.name] = (sk.skin(x[a.slice]).astype(np.float32), sk.faces)
        return Frame(step, w.time, x, v, w.shown(), displays, meshes,
                     w.bodies.poses() if w.bodies is not None else None, w.ledger(),
                     np.concatenate(shown_cov) if shown_cov else None, np.concatenate(shown_x) if shown_x else None,
                     w.stored_energy(), w.body_work())


class FrameScalars:
    """What the recording plots per frame: kinetic, stored (elastic) and mechanical energy (kinetic +
    gravitational + stored, from frame 0's potential energy), the momentum balance error against
    the ledger, the deepest particle in M_static, the step's substeps. Its reference values (frame
    0's) travel in a checkpoint."""

    def __init__(self, world, restored: dict | None = None):
        self.world = world
        self.p0 = None  # momentum at frame 0
        self.j0 = sum(world.ledger().values())  # external impulses at frame 0
        self.pe0 = None  # potential energy at frame 0
        if restored is not None:
            self.p0, self.j0, self.pe0 = np.array(restored["p0"]), np.array(restored["j0"]), restored.get("pe0")

    def state(self) -> dict:
        return {"p0": self.p0.tolist(), "j0": np.asarray(self.j0).tolist(), "pe0": self.pe0}

    def __call__(self, f: Frame) -> dict:
        w = self.world
        x, v = f.x, f.v
        m = w.particles.mass.astype(np.float64)
        pm = (m[:, None] * v).sum(0)
        self.p0 = pm if self.p0 is None else self.p0
        jsum = sum(f.ledger.values())
        mg = m.sum() * np.linalg.norm(w.gravity) * max(f.time, 1e-12)
        pen = 0.0
        if w.static_world is not None and len(x):
            sdf, _, _ = w.static_world.query(x, max_dist=10.0)
            pen = float(max(0.0, -sdf.min()))
        ke = 0.5 * float((m * (v.astype(np.float64) ** 2).sum(1)).sum())
        pe = -float((m * (x.astype(np.float64) @ w.gravity)).sum())
        self.pe0 = pe if self.pe0 is None else self.pe0
        stored = float(sum(f.stored.values()))
        return {"kinetic_energy_J": ke, "elastic_energy_J": stored, "mechanical_energy_J": ke + pe - self.pe0 + stored,
                "body_work_J": f.work,
                "momentum_error": float(np.linalg.norm(pm - self.p0 - (jsum - self.j0))) / mg if f.step and mg > 0 else 0.0,
                "max_penetration_m": pen, "substeps": w.last_substeps}
