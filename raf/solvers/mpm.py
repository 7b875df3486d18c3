"""MLS-MPM with APIC transfers and quadratic B-splines (Hu et al. 2018; paper supplement S4.2).

One substep of size dt:
  P2G   m_i  = sum_p w_ip m_p
        (mv)_i = sum_p w_ip [ m_p v_p + (m_p C_p - dt V_p (4/dx^2) tau_p) (x_i - x_p) ]
        with the Kirchhoff stress tau_p = P(F_p) F_p^T (MLS force fused into the affine term)
  grid  v_i = (mv)_i / m_i + dt g, then the static-collider impulse rule, then domain walls
  G2P   v_p = sum_i w_ip v_i,  C_p = (4/dx^2) sum_i w_ip v_i (x_i - x_p)^T,  x_p += dt v_p
        F_p <- (I + dt C_p) F_p, then the plastic return mapping (SVD).
Elastic models: fixed-corotated, neo-Hookean; plastic: von Mises on Hencky strain (StVK-Hencky
elasticity); each is a class of raf/solvers/mpm_materials.py that owns its stress and return
mapping. Only the models present in a scene are composed into its kernels (``wp.static``), and
the collider and plasticity paths exist only when used.

Collision (supplement S6.1, applied at grid nodes against a static collider, v_r = 0): with
signed distance d and outward normal n cached per node once at start-up, a node moving
inward (v_n < 0) and within the contact band gets
  v_n* = -e v_n,  v_t* = v_t max(0, 1 - mu |v_n| / |v_t|),  v = w(d) v* + (1 - w(d)) v,
  w(d) = min(exp(-d / max(eta, eps)), 1).
Every velocity change at a node, m_i (v_after - v_before), is added to the impulse ledger.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from raf.errors import SimulationBlowUp
from raf.kinds import P2GTransfer, SolverName
from raf.solvers.base import Solver
from raf.solvers.binning import BlockBins, invert, permute_in_place
from raf.solvers.common import contact_blend, coulomb_tangent, fold_ledger
from raf.solvers.mpm_materials import MATERIALS, energy_of, return_mapping_of, stress_of
from raf.solvers.options import Domain
from raf.solvers.stencil import bspline_stencil, stencil_weight

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile

LEDGER_SLOTS = {"static_collider": 0, "domain_walls": 1, "clamps": 2}  # "clamps" reported where a scene has them
WALL_CELLS = 3  # nodes this close to the domain edge are walls (keeps the B-spline stencil inside)
# P2G variants: "atomic" (one global atomic per node and particle: the CPU's default) and "runs"
# (runs of consecutive particles in one cell summed in registers, one atomic per node and run: the
# GPU's). Tiled (shared-memory) and gather (per-node) variants, chunks aligned to cells and one
# thread for all three node planes were measured slower on an H100 and removed
# (results/performance/README.md, "MLS-MPM step"; the git history has them).
TRANSFERS = tuple(map(str, P2GTransfer))
RUN = 8  # particles per thread of the runs P2G: 8 was faster than 16 on an H200 (whole substep, 1M and 4M)
# with the particle arrays sorted by cell once a step (MPMSolver.reorder_every), the runs P2G was the
# fastest measured: 2.73e9 particle-substeps/s at 1M particles on an H100 (3 node planes per chunk,
# each on its own thread)
GPU_TRANSFER = P2GTransfer.RUNS
# P2G adds a node's (m v, m) with one 16-byte vector reduction (red.global.add.v4.f32) where the
# card has it (sm_90: H100, H200) instead of four float atomics; elsewhere it is Warp's atomic_add
VECTOR_ATOMICS = True


_Plane = wp.types.matrix(shape=(9, 4), dtype=wp.float32)  # (m v, m) of one 3x3 plane of a stencil's nodes


# sm_90's vector reduction adds all four floats of a node in one L2 transaction; the address is
# converted to the global window first, as the instruction's .global form requires. Anywhere else
# (the CPU, older cards) the snippet falls back to Warp's component-wise atomic_add.
_RED_V4 = """
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 900)
    wp::vec4* ptr = wp::address(grid, i, j, k);
    asm volatile("{ .reg .u64 g; cvta.to.global.u64 g, %0; red.global.add.v4.f32 [g], {%1, %2, %3, %4}; }"
                 :: "l"(ptr), "f"(value[0]), "f"(value[1]), "f"(value[2]), "f"(value[3]) : "memory");
#else
    wp::atomic_add(grid, i, j, k, value);
#endif
"""


@wp.func_native(_RED_V4)
def _add_node_v4(grid: wp.array3d(dtype=wp.vec4), i: int, j: int, k: int, value: wp.vec4): ...


@wp.func
def _in_grid(base: wp.vec3i, nx: int, ny: int, nz: int) -> bool:
    # a particle whose state went non-finite (or flew off within a substep) has no valid stencil:
    # skip it rather than index out of the grid; the end-of-step check then reports the blow-up
    return base[0] >= 0 and base[1] >= 0 and base[2] >= 0 and base[0] + 2 < nx and base[1] + 2 < ny and base[2] + 2 < nz


@wp.func
def _node_term(mv: wp.vec3, affine: wp.mat33, m: float, weight: float, fx: wp.vec3, i: int, j: int, k: int,
               dx: float) -> wp.vec4:
    """What a particle adds to node (i, j, k) of its stencil: w (m v + A (x_i - x_p)), w m."""
    q = weight * (mv + affine * ((wp.vec3(float(i), float(j), float(k)) - fx) * dx))
    return wp.vec4(q[0], q[1], q[2], weight * m)


@wp.func
def _cell_end(src_x: wp.array(dtype=wp.vec3), p: int, lim: int, cell: wp.vec3i, origin: wp.vec3, inv_dx: float) -> int:
    """The first index q >= p (at most lim) whose particle's base cell is not ``cell``."""
    q = int(p)  # declared: it changes inside the dynamic loop
    same = bool(True)
    while q < lim and same:
        b, f_, u0, u1, u2 = bspline_stencil((src_x[q] - origin) * inv_dx)
        same = b[0] == cell[0] and b[1] == cell[1] and b[2] == cell[2]
        if same:
            q += 1
    return q


def _make_kernels(models: frozenset, collider: bool, viscous: bool = False, vector_atomics: bool = VECTOR_ATOMICS,
                  clamped: bool = False):
    materials = sorted((MATERIALS[name] for name in models), key=lambda m: m.id)
    single = len(materials) == 1
    plastic = any(m.plastic() for m in materials)
    kirchhoff = stress_of(materials)
    return_mapping = return_mapping_of(materials, single) if plastic else None

    @wp.func
    def add_node(grid: wp.array3d(dtype=wp.vec4), i: int, j: int, k: int, value: wp.vec4):
        if wp.static(vector_atomics):
            _add_node_v4(grid, i, j, k, value)
        else:
            wp.atomic_add(grid, i, j, k, value)

    @wp.func
    def source(p: int, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), c: wp.array(dtype=wp.mat33),
               f: wp.array(dtype=wp.mat33), mass: wp.array(dtype=float), vol: wp.array(dtype=float),
               mu: wp.array(dtype=float), lam: wp.array(dtype=float), model: wp.array(dtype=int),
               visc: wp.array(dtype=float), origin: wp.vec3, inv_dx: float, dt: float):
        """What particle p scatters: its stencil, m v and the fused APIC + stress affine matrix."""
        base, fx, w0, w1, w2 = bspline_stencil((x[p] - origin) * inv_dx)
        m = mass[p]
        tau = kirchhoff(f[p], mu[p], lam[p], model[p])
        if wp.static(viscous):
            # Kelvin-Voigt viscosity: tau_v = J eta (grad v + grad v^T), grad v ~ C (APIC);
            # an internal force, so it damps deformation but not rigid motion or momentum
            cp = c[p]
            tau += wp.determinant(f[p]) * visc[p] * (cp + wp.transpose(cp))
        affine = -dt * vol[p] * 4.0 * inv_dx * inv_dx * tau + m * c[p]
        return base, fx, w0, w1, w2, m * v[p], affine, m

    @wp.kernel(module="unique", module_options={"enable_backward": False})
    def p2g(
        x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), c: wp.array(dtype=wp.mat33),
        f: wp.array(dtype=wp.mat33), mass: wp.array(dtype=float), vol: wp.array(dtype=float),
        mu: wp.array(dtype=float), lam: wp.array(dtype=float), model: wp.array(dtype=int),
        visc: wp.array(dtype=float),
        origin: wp.vec3, inv_dx: float, dt: float, grid: wp.array3d(dtype=wp.vec4),
    ):
        """P2G with one global atomic per node and particle (the default on the CPU)."""
        p = wp.tid()
        base, fx, w0, w1, w2, mv, affine, m = source(p, x, v, c, f, mass, vol, mu, lam, model, visc, origin, inv_dx, dt)
        if not _in_grid(base, grid.shape[0], grid.shape[1], grid.shape[2]):
            return
        dx = 1.0 / inv_dx
        for i in range(3):
            for j in range(3):
                for k in range(3):
                    term = _node_term(mv, affine, m, stencil_weight(w0, w1, w2, i, j, k), fx, i, j, k, dx)
                    add_node(grid, base[0] + i, base[1] + j, base[2] + k, term)

    @wp.kernel(module="unique", module_options={"enable_backward": False})
    def p2g_sources(
        x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), c: wp.array(dtype=wp.mat33),
        f: wp.array(dtype=wp.mat33), mass: wp.array(dtype=float), vol: wp.array(dtype=float),
        mu: wp.array(dtype=float), lam: wp.array(dtype=float), model: wp.array(dtype=int),
        visc: wp.array(dtype=float), origin: wp.vec3, inv_dx: float, dt: float, shape: wp.vec3i,
        src_x: wp.array(dtype=wp.vec3), src_mv: wp.array(dtype=wp.vec4), src_affine: wp.array(dtype=wp.mat33),
    ):
        """First pass of the runs P2G: what each particle scatters (position, m v and m, the fused
        affine matrix), in memory order. A particle without a valid stencil scatters nothing (m = 0)."""
        p = wp.tid()
        base, fx, w0, w1, w2, mv, affine, m = source(p, x, v, c, f, mass, vol, mu, lam, model, visc, origin, inv_dx, dt)
        if not _in_grid(base, shape[0], shape[1], shape[2]):
            m = 0.0
            mv = wp.vec3(0.0)
            affine = wp.mat33(0.0)
        src_x[p] = x[p]
        src_mv[p] = wp.vec4(mv[0], mv[1], mv[2], m)
        src_affine[p] = affine

    @wp.kernel(module="unique", module_options={"enable_backward": False})
    def p2g_runs(
        src_x: wp.array(dtype=wp.vec3), src_mv: wp.array(dtype=wp.vec4), src_affine: wp.array(dtype=wp.mat33),
        n: int, run: int, origin: wp.vec3, inv_dx: float, grid: wp.array3d(dtype=wp.vec4),
    ):
        """The runs P2G's scatter: thread (t, i) takes particles [t run, (t+1) run) in memory order,
        splits them into runs of consecutive particles with the same base cell, and adds each
        run's sum to its stencil's node plane i (9 nodes, summed in registers while the run is
        read) with one atomic per node. With the arrays sorted by cell (MPMSolver.reorder) a run
        holds about a cell's particles, so the global atomics drop by that factor; unsorted arrays
        give runs of one particle (the atomic P2G's count). The three planes of a chunk are three
        adjacent threads reading the same particles."""
        t, i = wp.tid()
        p = int(t * run)
        end = wp.min(p + run, n)
        dx = 1.0 / inv_dx
        while p < end:
            base, fx0, w00, w10, w20 = bspline_stencil((src_x[p] - origin) * inv_dx)
            q = _cell_end(src_x, p + 1, end, base, origin, inv_dx)
            if _in_grid(base, grid.shape[0], grid.shape[1], grid.shape[2]):
                acc = _Plane()
                for r in range(p, q):
                    b, fx, w0, w1, w2 = bspline_stencil((src_x[r] - origin) * inv_dx)
                    smv = src_mv[r]
                    mv = wp.vec3(smv[0], smv[1], smv[2])
                    aff = src_affine[r]
                    for j in range(3):
                        for k in range(3):
                            acc[j * 3 + k] = acc[j * 3 + k] + _node_term(
                                mv, aff, smv[3], stencil_weight(w0, w1, w2, i, j, k), fx, i, j, k, dx)
                for j in range(3):
                    for k in range(3):
                        add_node(grid, base[0] + i, base[1] + j, base[2] + k, acc[j * 3 + k])
            p = q

    @wp.kernel(module="unique", module_options={"enable_backward": False})
    def grid_update(
        grid: wp.array3d(dtype=wp.vec4), grid_m: wp.array3d(dtype=float), grid_v: wp.array3d(dtype=wp.vec3),
        gravity: wp.vec3, dt: float,
        node_sdf: wp.array3d(dtype=float), node_n: wp.array3d(dtype=wp.vec3),
        restitution: float, friction: float, softness: float, band: float,
        origin: wp.vec3, dx: float, clamp_lo: wp.array(dtype=wp.vec3), clamp_hi: wp.array(dtype=wp.vec3),
        ledger: wp.array(dtype=wp.vec3),
    ):
        i, j, k = wp.tid()
        g = grid[i, j, k]
        m = g[3]
        grid_m[i, j, k] = m
        vel = wp.vec3(0.0)
        if m > 0.0:
            vel = wp.vec3(g[0], g[1], g[2]) / m + dt * gravity
            if wp.static(collider):
                d = node_sdf[i, j, k]
                if d < band:
                    n = node_n[i, j, k]
                    vn = wp.dot(vel, n)
                    if vn < 0.0:
                        v_new = contact_blend(coulomb_tangent(vel, n, vn, friction) - restitution * vn * n, vel, d, softness)
                        wp.atomic_add(ledger, 0, m * (v_new - vel))
                        vel = v_new
            # domain walls: free-slip boxes that keep the stencil inside the grid
            nx = grid_m.shape[0]
            ny = grid_m.shape[1]
            nz = grid_m.shape[2]
            before = vel
            if i < WALL_CELLS and vel[0] < 0.0:
                vel = wp.vec3(0.0, vel[1], vel[2])
            if i >= nx - WALL_CELLS and vel[0] > 0.0:
                vel = wp.vec3(0.0, vel[1], vel[2])
            if j < WALL_CELLS and vel[1] < 0.0:
                vel = wp.vec3(vel[0], 0.0, vel[2])
            if j >= ny - WALL_CELLS and vel[1] > 0.0:
                vel = wp.vec3(vel[0], 0.0, vel[2])
            if k < WALL_CELLS and vel[2] < 0.0:
                vel = wp.vec3(vel[0], vel[1], 0.0)
            if k >= nz - WALL_CELLS and vel[2] > 0.0:
                vel = wp.vec3(vel[0], vel[1], 0.0)
            if wp.length_sq(vel - before) > 0.0:
                wp.atomic_add(ledger, 1, m * (vel - before))
            if wp.static(clamped):
                # a clamp holds every node inside its box at rest (a Dirichlet condition on the
                # grid): what it takes is an external impulse, like a wall's
                xn = origin + dx * wp.vec3(float(i), float(j), float(k))
                for b in range(clamp_lo.shape[0]):
                    lo = clamp_lo[b]
                    hi = clamp_hi[b]
                    if xn[0] >= lo[0] and xn[0] <= hi[0] and xn[1] >= lo[1] and xn[1] <= hi[1] and xn[2] >= lo[2] \
                            and xn[2] <= hi[2]:
                        wp.atomic_add(ledger, 2, -m * vel)
                        vel = wp.vec3(0.0)
        grid_v[i, j, k] = vel

    @wp.kernel(module="unique", module_options={"enable_backward": False})
    def g2p(
        x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), c: wp.array(dtype=wp.mat33),
        f: wp.array(dtype=wp.mat33), f_total: wp.array(dtype=wp.mat33),
        mu: wp.array(dtype=float), yield_stress: wp.array(dtype=float), model: wp.array(dtype=int),
        mass: wp.array(dtype=float),
        origin: wp.vec3, inv_dx: float, dt: float, grid_v: wp.array3d(dtype=wp.vec3),
        node_sdf: wp.array3d(dtype=float), node_n: wp.array3d(dtype=wp.vec3), friction: float,
        lo_clamp: wp.vec3, hi_clamp: wp.vec3, escaped: wp.array(dtype=int), ledger: wp.array(dtype=wp.vec3),
    ):
        # in memory order: through the binned order the particle arrays are read scattered,
        # measured 2x slower on an H100 (results/performance/README.md)
        p = wp.tid()
        base, fx, w0, w1, w2 = bspline_stencil((x[p] - origin) * inv_dx)
        if not _in_grid(base, grid_v.shape[0], grid_v.shape[1], grid_v.shape[2]):
            wp.atomic_add(escaped, 0, 1)
            return
        dx = 1.0 / inv_dx
        new_v = wp.vec3(0.0)
        new_c = wp.mat33(0.0)
        for i in range(3):
            for j in range(3):
                for k in range(3):
                    weight = stencil_weight(w0, w1, w2, i, j, k)
                    dpos = (wp.vec3(float(i), float(j), float(k)) - fx) * dx
                    gv = grid_v[base[0] + i, base[1] + j, base[2] + k]
                    new_v += weight * gv
                    new_c += (4.0 * inv_dx * inv_dx * weight) * wp.outer(gv, dpos)
        xn = x[p] + dt * new_v
        if wp.static(collider):
            # particle-level safety net: a particle that still ends inside the collider (a fast
            # impact on a feature thinner than the stencil) is put back on the surface and loses
            # its inward normal velocity (Coulomb friction on the rest). At rest the grid rule
            # holds particles ~0.7 dx off the surface, so this rarely acts.
            q = (xn - origin) * inv_dx
            b = wp.vec3i(int(q[0]), int(q[1]), int(q[2]))
            t = q - wp.vec3(float(b[0]), float(b[1]), float(b[2]))
            d = float(0.0)
            nn = wp.vec3(0.0)
            inside = b[0] >= 0 and b[1] >= 0 and b[2] >= 0 and b[0] + 1 < node_sdf.shape[0] \
                and b[1] + 1 < node_sdf.shape[1] and b[2] + 1 < node_sdf.shape[2]
            for a in range(wp.where(inside, 2, 0)):
                for bb in range(2):
                    for cc in range(2):
                        wa = wp.where(a == 1, t[0], 1.0 - t[0])
                        wb = wp.where(bb == 1, t[1], 1.0 - t[1])
                        we = wp.where(cc == 1, t[2], 1.0 - t[2])
                        d += wa * wb * we * node_sdf[b[0] + a, b[1] + bb, b[2] + cc]
                        nn += wa * wb * we * node_n[b[0] + a, b[1] + bb, b[2] + cc]
            if d < 0.0 and wp.length_sq(nn) > 1.0e-12:
                nn = wp.normalize(nn)
                xn = xn - d * nn
                vn = wp.dot(new_v, nn)
                if vn < 0.0:
                    vt_new = coulomb_tangent(new_v, nn, vn, friction)
                    wp.atomic_add(ledger, 0, mass[p] * (vt_new - new_v))
                    new_v = vt_new
        v[p] = new_v
        c[p] = new_c
        xc = wp.min(wp.max(xn, lo_clamp), hi_clamp)
        if wp.length_sq(xc - xn) > 0.0:
            wp.atomic_add(escaped, 0, 1)
        x[p] = xc
        step = wp.identity(n=3, dtype=float) + dt * new_c
        fe = step * f[p]
        if wp.static(plastic):
            f_total[p] = step * f_total[p]
            fe = wp.static(return_mapping)(fe, mu[p], yield_stress[p], model[p])
        f[p] = fe

    return p2g, p2g_sources, p2g_runs, grid_update, g2p


_KERNELS: dict = {}


_ENERGY: dict = {}


def elastic_energy_kernel(models: frozenset):
    """A kernel adding sum_p V_p psi(F_p) (J, float64) over the particles, for the given models."""
    if models not in _ENERGY:
        psi = energy_of(sorted((MATERIALS[name] for name in models), key=lambda m: m.id))

        @wp.kernel(module="unique", module_options={"enable_backward": False})
        def total(f: wp.array(dtype=wp.mat33), vol: wp.array(dtype=float), mu: wp.array(dtype=float),
                  lam: wp.array(dtype=float), model: wp.array(dtype=int), out: wp.array(dtype=wp.float64)):
            p = wp.tid()
            wp.atomic_add(out, 0, wp.float64(vol[p] * wp.static(psi)(f[p], mu[p], lam[p], model[p])))

        _ENERGY[models] = total
    return _ENERGY[models]


def mpm_kernels(models: frozenset, collider: bool, viscous: bool = False, vector_atomics: bool = VECTOR_ATOMICS,
                clamped: bool = False):
    key = (models, collider, viscous, vector_atomics, clamped)
    if key not in _KERNELS:
        _KERNELS[key] = _make_kernels(models, collider, viscous, vector_atomics, clamped)
    return _KERNELS[key]


@dataclass
class Collider:
    """A static collider as seen by MPM: signed distance and outward normal at grid nodes."""

    kind: str  # "static_mesh" or "ground_plane"
    node_sdf: np.ndarray
    node_normal: np.ndarray


@wp.kernel
def _check_mpm(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), f: wp.array(dtype=wp.mat33),
               escaped: wp.array(dtype=int), out: wp.array(dtype=int)):
    # out[0]: particles with a non-finite x, v or F; out[1]: the others with det(F) <= 0 (in
    # float64: an inverted element is a sign, not a round-off); out[2]: grid-boundary escapes
    i = wp.tid()
    m = f[i]
    ok = True
    for r in range(3):
        ok = ok and wp.isfinite(x[i][r]) and wp.isfinite(v[i][r])
        for k in range(3):
            ok = ok and wp.isfinite(m[r, k])
    if not ok:
        wp.atomic_add(out, 0, 1)
    else:
        d0 = wp.float64(m[0, 0]) * (wp.float64(m[1, 1]) * wp.float64(m[2, 2]) - wp.float64(m[1, 2]) * wp.float64(m[2, 1]))
        d1 = wp.float64(m[0, 1]) * (wp.float64(m[1, 0]) * wp.float64(m[2, 2]) - wp.float64(m[1, 2]) * wp.float64(m[2, 0]))
        d2 = wp.float64(m[0, 2]) * (wp.float64(m[1, 0]) * wp.float64(m[2, 1]) - wp.float64(m[1, 1]) * wp.float64(m[2, 0]))
        if d0 - d1 + d2 <= wp.float64(0.0):
            wp.atomic_add(out, 1, 1)
    if i == 0:
        out[2] = escaped[0]


@dataclass(frozen=True, kw_only=True)
class MPMConfig:
    """An MPMSolver's grid and transfer (the materials are per asset, raf/solvers/mpm_materials.py)."""

    dx: float  # m, the grid spacing
    transfer: P2GTransfer | None = None  # how P2G accumulates; None: GPU_TRANSFER on CUDA, atomic on the CPU
    run: int = RUN  # particles per thread of the runs P2G
    vector_atomics: bool = VECTOR_ATOMICS  # one 16-byte reduction per node where the card has it
    clamps: tuple = ()  # ((lower, upper), ...): boxes whose grid nodes are held at rest (scene.clamps), m

    def __post_init__(self):
        if self.transfer is not None:
            object.__setattr__(self, "transfer", P2GTransfer(self.transfer))  # ValueError names a wrong one
        if self.dx <= 0:
            raise ValueError(f"MPMConfig: dx must be > 0 ({self})")


class MPMSolver(Solver):
    """Owns the MPM particle and grid arrays of one scene on one device."""

    name = SolverName.MPM
    body_coupling = "body_sdf_impulse_mpm"
    owns_grid = True

    @classmethod
    def from_scene(cls, scene) -> "MPMSolver | None":
        """Every MPM particle of the scene (3DGS, box and mesh assets), with the static collider's
        signed distance and normal cached at the grid nodes."""
        ps, sc = scene.particles, scene.cfg.scene
        idx = ps.by_solver(cls.name)
        if not len(idx):
            return None
        collider = None
        if scene.collider_world is not None:
            nodes = cls.node_positions(sc.domain_lower, sc.domain_upper, scene.dx)
            flat = nodes.reshape(-1, 3)
            sdf, nrm, _ = scene.collider_world.query(flat, max_dist=float(np.ptp(flat, 0).max() * 2))
            collider = Collider(scene.collider_kind, sdf.reshape(nodes.shape[:3]), nrm.reshape(nodes.shape))
        assets = [a for a in ps.assets if a.solver == cls.name]
        mat_index = np.searchsorted([ps.assets.index(a) for a in assets], ps.asset_id[idx])
        mpm = cls(ps.x[idx], ps.v[idx], ps.mass[idx], ps.volume[idx], [a.material for a in assets], mat_index,
                  config=MPMConfig(dx=scene.dx, clamps=tuple((tuple(c.lower), tuple(c.upper)) for c in sc.clamps)),
                  domain=Domain(lower=sc.domain_lower, upper=sc.domain_upper),
                  gravity=scene.gravity, device=scene.device, contact=sc.contact, collider=collider)
        mpm.scene_index = idx
        # on CUDA the arrays are sorted by cell once a step, so that every pass reads them
        # coalesced; the CPU gains nothing from it
        mpm.reorder_every = 1 if wp.get_device(scene.device).is_cuda else 0
        scene.log(f"[kernel] mpm: {mpm.n} particles, grid {mpm.shape} at dx = {scene.dx} m, models {sorted(mpm.models)}, "
                  f"collider {scene.collider_kind or 'none'}")
        return mpm

    def __init__(self, x, v, mass, volume, materials, material_index, *, config: MPMConfig, domain: Domain, gravity,
                 device: str, contact, collider: Collider | None = None):
        """``materials``: the distinct materials; ``material_index[p]``: which one particle p has.
        ``contact``: the static collider's restitution, friction and softness (``scene.contact``);
        ``collider``: its signed distance at the grid nodes, or None."""
        dx, transfer = config.dx, config.transfer
        domain_lower, domain_upper = domain.lower, domain.upper
        self.config = config
        self.device = device
        self.dx = float(dx)
        self.inv_dx = 1.0 / self.dx
        self.origin = np.asarray(domain_lower, np.float64)
        self.shape = tuple(int(round((u - l) / dx)) + 1 for l, u in zip(domain_lower, domain_upper))
        self.gravity = np.asarray(gravity, np.float64)
        self.contact = contact
        self.collider = collider
        n = len(x)
        self.n = n
        self.models = frozenset(m.model for m in materials)
        self.plastic = any(MATERIALS[name].plastic() for name in self.models)
        mi = np.asarray(material_index, np.int64)
        mu = np.array([m.mu for m in materials])[mi]
        lam = np.array([m.lam for m in materials])[mi]
        ys = np.array([m.yield_stress for m in materials])[mi]
        self.viscous = any(m.viscosity > 0 for m in materials)
        eta = np.array([m.viscosity for m in materials])[mi]
        mid = np.array([MATERIALS[m.model].id for m in materials], np.int32)[mi]
        dev = device
        f32 = lambda a: np.ascontiguousarray(a, np.float32)
        self.x = wp.array(f32(x), dtype=wp.vec3, device=dev)
        self.v = wp.array(f32(v), dtype=wp.vec3, device=dev)
        self.C = wp.zeros(n, dtype=wp.mat33, device=dev)
        eye = np.tile(np.eye(3, dtype=np.float32), (n, 1, 1))
        self.F = wp.array(eye, dtype=wp.mat33, device=dev)
        # total deformation for visuals only where plasticity makes it differ from F_elastic
        self.F_total = wp.array(eye, dtype=wp.mat33, device=dev) if self.plastic else wp.zeros(1, dtype=wp.mat33, device=dev)
        self.mass = wp.array(f32(mass), dtype=float, device=dev)
        self.vol = wp.array(f32(volume), dtype=float, device=dev)
        self.mu = wp.array(f32(mu), dtype=float, device=dev)
        self.lam = wp.array(f32(lam), dtype=float, device=dev)
        self.model = wp.array(mid, dtype=int, device=dev)
        self.yield_stress = wp.array(f32(ys), dtype=float, device=dev)
        self.visc = wp.array(f32(eta), dtype=float, device=dev) if self.viscous else wp.zeros(1, dtype=float, device=dev)
        self.grid = wp.zeros(self.shape, dtype=wp.vec4, device=dev)  # P2G's (m v, m) per node
        self.grid_m = wp.zeros(self.shape, dtype=float, device=dev)  # node mass, set by the grid update
        self.grid_v = wp.zeros(self.shape, dtype=wp.vec3, device=dev)
        if collider is not None:
            self.node_sdf = wp.array(f32(collider.node_sdf), dtype=float, device=dev)
            self.node_n = wp.array(f32(collider.node_normal), dtype=wp.vec3, device=dev)
        else:
            self.node_sdf = wp.zeros((1, 1, 1), dtype=float, device=dev)
            self.node_n = wp.zeros((1, 1, 1), dtype=wp.vec3, device=dev)
        self.ledger = wp.zeros(len(LEDGER_SLOTS), dtype=wp.vec3, device=dev)  # this substep
        self.ledger_total = wp.zeros(len(LEDGER_SLOTS), dtype=wp.vec3d, device=dev)  # the run
        self.escaped = wp.zeros(1, dtype=int, device=dev)
        # clamps: boxes (lower, upper corners) whose grid nodes are held at rest
        clamps = np.asarray(config.clamps, np.float32).reshape(-1, 2, 3)
        self.clamped = len(clamps) > 0
        self.clamp_lo = wp.array(clamps[:, 0] if self.clamped else np.zeros((1, 3), np.float32), dtype=wp.vec3, device=dev)
        self.clamp_hi = wp.array(clamps[:, 1] if self.clamped else np.zeros((1, 3), np.float32), dtype=wp.vec3, device=dev)
        self.p2g, self.p2g_sources, self.p2g_runs, self.grid_update, self.g2p = mpm_kernels(
            self.models, collider is not None, self.viscous, bool(config.vector_atomics), self.clamped)
        if transfer is None:
            transfer = GPU_TRANSFER if wp.get_device(dev).is_cuda else P2GTransfer.ATOMIC
        self.transfer = transfer if n else P2GTransfer.ATOMIC
        self.run = max(1, int(config.run))
        if self.transfer == P2GTransfer.RUNS:
            self.src_x = wp.zeros(n, dtype=wp.vec3, device=dev)
            self.src_mv = wp.zeros(n, dtype=wp.vec4, device=dev)
            self.src_affine = wp.zeros(n, dtype=wp.mat33, device=dev)
        # the particle arrays may be reordered in memory (reorder()): ids[slot] is the particle's
        # index as built (what the rest of RAF calls it), slot[id] where it is now
        self.ids = wp.array(np.arange(n, dtype=np.int32), dtype=int, device=dev)
        self.slot = wp.array(np.arange(n, dtype=np.int32), dtype=int, device=dev)
        self.reordered = False
        self._sorter = None
        self._scratch = {}  # reorder()'s temporary array per element type
        self.total_mass = float(np.sum(np.asarray(mass, np.float64)))
        self.wave_speed = max(m.wave_speed for m in materials)
        # explicit viscosity is stable for dt < rho dx^2 / (6 eta) (3D diffusion, nu = eta / rho)
        self.viscous_dt = min((m.density * self.dx**2 / (6.0 * m.viscosity) for m in materials if m.viscosity > 0),
                              default=np.inf)
        # particles are kept where their whole stencil lies inside the wall band
        self.lo_clamp = self.origin + (WALL_CELLS - 1) * self.dx
        self.hi_clamp = self.origin + (np.asarray(self.shape) - WALL_CELLS) * self.dx

    # ---- grid geometry -------------------------------------------------------------------
    @staticmethod
    def node_positions(domain_lower, domain_upper, dx: float) -> np.ndarray:
        shape = tuple(int(round((u - l) / dx)) + 1 for l, u in zip(domain_lower, domain_upper))
        idx = np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), -1)
        return np.asarray(domain_lower, np.float64) + idx * dx

    def body_reach(self, half_thickness: np.ndarray) -> np.ndarray:
        """How far each moving body may go in one substep, over cfl: a cell, whatever its thickness
        (bodies act on grid nodes, which see them no finer; measured: a 6 mm paddle moving 8.3 mm a
        substep left a layer of particles behind it, 7.5 mm did not, tests/test_fast_colliders.py)."""
        return np.full_like(half_thickness, self.dx)

    def stable_dt(self, cfl: float, vmax: float) -> float:
        return min(cfl * self.dx / (self.wave_speed + vmax), self.viscous_dt)

    @property
    def effects(self) -> list[str]:
        return ((["plasticity"] if self.plastic else []) + (["viscosity"] if self.viscous else [])
                + (["clamps"] if self.clamped else []))

    @property
    def friction_effect(self) -> bool:  # the collider's friction acts at the grid nodes
        return float(self.contact.friction) > 0 and self.collider is not None

    @property
    def restitution_effect(self) -> bool:
        return float(self.contact.restitution) > 0

    # ---- stepping ----------------------------------------------------------------------
    def stage(self, dt: float, t0: float, phases) -> None:
        """The substep with the couplings' grid phases: ``after_grid`` between the grid update
        and G2P (moving colliders at the nodes, exchanges with other solvers), ``after_g2p``."""
        self.substep(dt, after_grid=lambda: phases.after_grid(self), after_g2p=lambda: phases.after_g2p(self))
        phases.after_solver(self, dt, t0)

    def stored_energy(self) -> float:
        """Elastic energy sum_p V_p psi(F_p) (J) of the elastic part of F, reduced on the device."""
        out = self._scalar_f64()
        if self.n:
            wp.launch(elastic_energy_kernel(self.models), dim=self.n,
                      inputs=[self.F, self.vol, self.mu, self.lam, self.model, out], device=self.device)
        return float(out.numpy()[0])

    def check_state(self, step: int, time: float) -> None:
        if self.n == 0:
            return
        bad, inverted, escaped = self._count(_check_mpm, [self.x, self.v, self.F, self.escaped], self.n, 3)[:3]
        if bad:
            raise SimulationBlowUp(self.name, step, time, f"{bad} of {self.n} particles have non-finite state")
        if inverted:
            raise SimulationBlowUp(self.name, step, time, f"{inverted} particles have det(F) <= 0 (inverted elements)")
        if escaped:
            raise SimulationBlowUp(self.name, step, time,
                                   f"particles reached the grid boundary {escaped} times (they would leave the grid); "
                                   "enlarge scene.domain_lower/upper")

    def substep(self, dt: float, after_grid=None, after_g2p=None) -> None:
        """One substep; ``after_grid()`` (couplings, moving colliders) runs between the grid update
        and G2P, ``after_g2p()`` (particle-level safety nets) after it."""
        self.transfer_to_grid(dt)
        self.update_grid(dt)
        if after_grid is not None:
            after_grid()
        self.transfer_to_particles(dt)
        if after_g2p is not None:
            after_g2p()
        wp.launch(fold_ledger, dim=len(LEDGER_SLOTS), inputs=[self.ledger, self.ledger_total], device=self.device)

    # the three phases of a substep, apart so that benchmarks can time each (scripts/bench_mpm.py)
    def transfer_to_grid(self, dt: float) -> None:
        """P2G with the chosen variant (TRANSFERS)."""
        dev = self.device
        o = wp.vec3(*self.origin.astype(np.float32))
        particles = [self.x, self.v, self.C, self.F, self.mass, self.vol, self.mu, self.lam, self.model, self.visc,
                     o, self.inv_dx, dt]
        if self.transfer == P2GTransfer.RUNS:
            self.grid.zero_()
            wp.launch(self.p2g_sources, dim=self.n, inputs=particles + [
                wp.vec3i(*self.shape), self.src_x, self.src_mv, self.src_affine], device=dev)
            wp.launch(self.p2g_runs, dim=((self.n + self.run - 1) // self.run, 3),
                      inputs=[self.src_x, self.src_mv, self.src_affine, self.n, self.run, o, self.inv_dx, self.grid],
                      device=dev)
        else:
            self.grid.zero_()
            if self.n:
                wp.launch(self.p2g, dim=self.n, inputs=particles + [self.grid], device=dev)

    def update_grid(self, dt: float) -> None:
        """Node velocities from (m v, m), gravity, the static collider and the domain walls."""
        c = self.contact
        soft = c.softness_dx * self.dx
        band = 2.0 * soft  # beyond 2 eps, w < e^-2: the blend is cut off there
        wp.launch(self.grid_update, dim=self.shape,
                  inputs=[self.grid, self.grid_m, self.grid_v, wp.vec3(*self.gravity.astype(np.float32)), dt,
                          self.node_sdf, self.node_n, float(c.restitution), float(c.friction), soft, band,
                          wp.vec3(*self.origin.astype(np.float32)), float(self.dx), self.clamp_lo, self.clamp_hi,
                          self.ledger],
                  device=self.device)

    def transfer_to_particles(self, dt: float) -> None:
        """G2P: velocity, affine C, deformation gradient (with plasticity) and position."""
        o = wp.vec3(*self.origin.astype(np.float32))
        wp.launch(self.g2p, dim=self.n, inputs=[self.x, self.v, self.C, self.F, self.F_total, self.mu, self.yield_stress,
                                                self.model, self.mass, o, self.inv_dx, dt, self.grid_v,
                                                self.node_sdf, self.node_n, float(self.contact.friction),
                                                wp.vec3(*self.lo_clamp.astype(np.float32)),
                                                wp.vec3(*self.hi_clamp.astype(np.float32)), self.escaped, self.ledger],
                  device=self.device)

    def reorder(self) -> None:
        """Sort the particle arrays in memory by base cell, so that memory order is spatial
        order and every pass reads them coalesced; ``ids``/``slot`` keep track of who is where.
        The physics does not depend on the order (only float rounding of the sums does)."""
        if self.n == 0:
            return
        dev = self.device
        if self._sorter is None:  # one bin per base cell
            self._sorter = BlockBins(self.n, self.shape, 1, dev, first=0)
        s = self._sorter
        s.update(self.x, wp.vec3(*self.origin.astype(np.float32)), self.inv_dx)
        arrays = [self.x, self.v, self.C, self.F, self.mass, self.vol, self.mu, self.lam, self.model,
                  self.yield_stress, self.ids] + ([self.F_total] if self.plastic else []) \
            + ([self.visc] if self.viscous else [])
        permute_in_place(arrays, s.order, self.n, self._scratch, dev)
        wp.launch(invert, dim=self.n, inputs=[self.ids, self.slot], device=dev)
        self.reordered = True

    # ---- narrow interface for the kernel, recoupling and metrics ---------------------------
    def visual_F(self) -> wp.array:
        """Deformation gradient that maps material to world (total F, = F_elastic without plasticity)."""
        return self.F_total if self.plastic else self.F

    def ledger_numpy(self) -> dict:
        led = self.ledger_total.numpy().astype(np.float64)
        return {k: led[i] for k, i in LEDGER_SLOTS.items() if k != "clamps" or self.clamped}
