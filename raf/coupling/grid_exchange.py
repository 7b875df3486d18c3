"""Grid-mediated momentum exchange between MPM and Lagrangian particles (SPH fluid, PBD cloth).

Paper supplement S6.3, with one correction (the particles' share, below). Each substep, after the
MPM grid update and before G2P, the external particles i are splatted onto the MPM grid with the
same quadratic B-spline weights w_gi: M_g = sum_i w_gi m_i, P_g = sum_i w_gi m_i v_i. At every node
holding MPM mass m_g and external mass M_g, a perfectly inelastic collision gives the common
velocity v*_g = (m_g v_g + P_g) / (m_g + M_g); the grid takes dP_g = m_g (v*_g - v_g), and the
particles take -dP_g split by their weights and masses, dv_i = -sum_g w_gi dP_g / M_g, so that
sum_i m_i dv_i = -sum_g dP_g exactly (the paper's v_i -= dP_g / m_i would over-correct when
several particles share a node). Both sides are summed into a coupling ledger; their sum, the
net coupling impulse, is zero up to float rounding.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from raf.coupling.base import Coupling
from raf.solvers.stencil import bspline_stencil, stencil_weight

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile


@wp.func
def _inside(base: wp.vec3i, nx: int, ny: int, nz: int) -> bool:
    # particles in the wall band of the MPM grid (where no MPM material can be) are not coupled
    return base[0] >= 0 and base[1] >= 0 and base[2] >= 0 and base[0] + 2 < nx and base[1] + 2 < ny and base[2] + 2 < nz


@wp.kernel
def _splat_external(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), mass: wp.array(dtype=float), origin: wp.vec3,
                    inv_dx: float, ext_m: wp.array3d(dtype=float), ext_mv: wp.array3d(dtype=wp.vec3)):
    p = wp.tid()
    m = mass[p]
    base, fx, w0, w1, w2 = bspline_stencil((x[p] - origin) * inv_dx)
    if not _inside(base, ext_m.shape[0], ext_m.shape[1], ext_m.shape[2]):
        return
    for i in range(3):
        for j in range(3):
            for k in range(3):
                w = stencil_weight(w0, w1, w2, i, j, k)
                wp.atomic_add(ext_m, base[0] + i, base[1] + j, base[2] + k, w * m)
                wp.atomic_add(ext_mv, base[0] + i, base[1] + j, base[2] + k, w * m * v[p])


@wp.kernel
def _exchange(grid_m: wp.array3d(dtype=float), grid_v: wp.array3d(dtype=wp.vec3), ext_m: wp.array3d(dtype=float),
              ext_mv: wp.array3d(dtype=wp.vec3), dv_per_mass: wp.array3d(dtype=wp.vec3), ledger: wp.array(dtype=wp.vec3)):
    i, j, k = wp.tid()
    mg = grid_m[i, j, k]
    me = ext_m[i, j, k]
    dv_per_mass[i, j, k] = wp.vec3(0.0)
    if mg > 0.0 and me > 0.0:
        vg = grid_v[i, j, k]
        v_star = (mg * vg + ext_mv[i, j, k]) / (mg + me)
        dp = mg * (v_star - vg)
        grid_v[i, j, k] = v_star
        dv_per_mass[i, j, k] = -dp / me
        wp.atomic_add(ledger, 0, dp)  # impulse given to the MPM side


@wp.kernel
def _feedback(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), mass: wp.array(dtype=float), origin: wp.vec3,
              inv_dx: float, dv_per_mass: wp.array3d(dtype=wp.vec3), ledger: wp.array(dtype=wp.vec3)):
    p = wp.tid()
    m = mass[p]
    base, fx, w0, w1, w2 = bspline_stencil((x[p] - origin) * inv_dx)
    if not _inside(base, dv_per_mass.shape[0], dv_per_mass.shape[1], dv_per_mass.shape[2]):
        return
    dv = wp.vec3(0.0)
    for i in range(3):
        for j in range(3):
            for k in range(3):
                dv += stencil_weight(w0, w1, w2, i, j, k) * dv_per_mass[base[0] + i, base[1] + j, base[2] + k]
    v[p] = v[p] + dv
    if wp.length_sq(dv) > 0.0:  # one shared address: only particles the exchange reached
        wp.atomic_add(ledger, 1, m * dv)  # impulse given to the external particles


@wp.kernel
def _fold(step: wp.array(dtype=wp.vec3), total: wp.array(dtype=wp.vec3d), net_max: wp.array(dtype=wp.float64)):
    a = step[0]
    b = step[1]
    total[0] = total[0] + wp.vec3d(wp.float64(a[0]), wp.float64(a[1]), wp.float64(a[2]))
    total[1] = total[1] + wp.vec3d(wp.float64(b[0]), wp.float64(b[1]), wp.float64(b[2]))
    n = wp.length(wp.vec3d(wp.float64(a[0] + b[0]), wp.float64(a[1] + b[1]), wp.float64(a[2] + b[2])))
    net_max[0] = wp.max(net_max[0], n)
    step[0] = wp.vec3(0.0)
    step[1] = wp.vec3(0.0)


class GridExchange(Coupling):
    """MPM <-> Lagrangian particles (SPH fluid, PBD cloth) through the MPM grid, built only when a
    scene has MPM and at least one of them and the ablation keeps coupling. ``external``: objects
    with x, v, a per-particle ``mass`` array and ``n_active``; all of them are splatted together,
    so they also exchange momentum with each other where they share nodes with MPM material."""

    name = "grid_exchange"
    order = 1  # after the moving bodies set their nodes: the exchange shares what they left

    @classmethod
    def applies(cls, solvers: dict, scene) -> bool:
        return (bool(scene.cfg.ablation.coupling) and any(s.owns_grid for s in solvers.values())
                and any(s.exchanges_on_grid for s in solvers.values()))

    @classmethod
    def from_solvers(cls, solvers: dict, scene) -> "GridExchange":
        grid = next(s for s in solvers.values() if s.owns_grid)
        return cls(grid, [s for s in solvers.values() if s.exchanges_on_grid], scene.cfg.accuracy.coupling_iterations)

    def __init__(self, mpm, external: list, iterations: int = 1):
        self.mpm, self.external = mpm, list(external)
        self.iterations = int(iterations)
        dev = mpm.device
        self.ext_m = wp.zeros(mpm.shape, dtype=float, device=dev)
        self.ext_mv = wp.zeros(mpm.shape, dtype=wp.vec3, device=dev)
        self.dv = wp.zeros(mpm.shape, dtype=wp.vec3, device=dev)
        self.ledger = wp.zeros(2, dtype=wp.vec3, device=dev)
        self.total = wp.zeros(2, dtype=wp.vec3d, device=dev)
        self.net_max = wp.zeros(1, dtype=wp.float64, device=dev)

    @property
    def labels(self) -> list[str]:
        return ["mpm_" + "_".join(e.name for e in self.external) + "_grid_exchange"]

    def after_grid(self, solver) -> None:
        if solver is self.mpm:
            self()

    def report(self) -> dict:
        ci = self.impulses()
        return {"coupling_net": ci["net_max_per_substep"],
                "coupling_impulse_N_s": {"to_mpm": ci["to_mpm"].tolist(), "to_particles": ci["to_particles"].tolist()}}

    def __call__(self) -> None:
        """Run between the MPM grid update and G2P (MPMSolver.substep's after_grid hook)."""
        mpm, dev = self.mpm, self.mpm.device
        o = wp.vec3(*mpm.origin.astype(np.float32))
        # each pass conserves momentum exactly; repeating it (Gauss-Seidel) drives the particles'
        # velocities to their nodes' common velocity, which one pass reaches only on average
        for _ in range(self.iterations):
            self._splat(o)
            wp.launch(_exchange, dim=mpm.shape, inputs=[mpm.grid_m, mpm.grid_v, self.ext_m, self.ext_mv, self.dv,
                                                         self.ledger], device=dev)
            for e in self.external:
                wp.launch(_feedback, dim=e.n_active, inputs=[e.x, e.v, e.mass, o, mpm.inv_dx, self.dv, self.ledger],
                          device=dev)
        wp.launch(_fold, dim=1, inputs=[self.ledger, self.total, self.net_max], device=dev)

    def _splat(self, o) -> None:
        self.ext_m.zero_()
        self.ext_mv.zero_()
        for e in self.external:
            wp.launch(_splat_external, dim=e.n_active, inputs=[e.x, e.v, e.mass, o, self.mpm.inv_dx, self.ext_m,
                                                               self.ext_mv], device=self.mpm.device)

    def residual(self) -> float:
        """Momentum still to exchange now, sum_g |m_g M_g / (m_g + M_g) (v_g - P_g / M_g)| (N s): zero
        when every coupled node and the particles on it move together."""
        self._splat(wp.vec3(*self.mpm.origin.astype(np.float32)))
        mg, vg = self.mpm.grid_m.numpy().astype(np.float64), self.mpm.grid_v.numpy().astype(np.float64)
        me, pe = self.ext_m.numpy().astype(np.float64), self.ext_mv.numpy().astype(np.float64)
        both = (mg > 0) & (me > 0)
        mu = mg[both] * me[both] / (mg[both] + me[both])
        return float(np.linalg.norm(mu[:, None] * (vg[both] - pe[both] / me[both][:, None]), axis=1).sum())

    def impulses(self) -> dict:
        t = self.total.numpy().astype(np.float64)
        return {"to_mpm": t[0], "to_particles": t[1], "net_max_per_substep": float(self.net_max.numpy()[0])}
