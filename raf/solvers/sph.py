"""Weakly compressible SPH (paper supplement S4.4) with boundary particles, in Warp.

Kernel: cubic spline of support radius h (Monaghan 1992), h = 2 s for particle spacing s,
about 33 neighbours in 3D. Per step of size dt (symplectic Euler):

  rho_i = sum_j m_j W_ij + sum_b Psi_b W_ib                           (fluid + boundary)
  p_i   = max(0, B ((rho_i/rho_0)^7 - 1)),  B = rho_0 c^2 / 7             (Tait, gamma = 7)
  a_i   = g - sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2) grad W_ij - sum_b Psi_b (p_i/rho_i^2) grad W_ib
          + 2 (d+2) mu sum_j m_j/(rho_i rho_j) (v_ij . x_ij)/(|x_ij|^2 + 0.01 h^2) grad W_ij   [viscosity]
          - (gamma_s / m_i) sum_j m_j x_ij W_ij                                                  [cohesion]
  v_i  += dt a_i,   x_i += dt v_i

Choices where the paper leaves room: negative pressures are clamped to zero (no tensile
instability at the free surface); the viscosity is the paper's Laplacian-style pairwise term with
Monaghan's 2(d+2) factor so that mu is the physical dynamic viscosity, written symmetrically so
it conserves momentum; boundaries are dummy particles (Adami et al. 2012, in Akinci et al.'s
force form): the points of the fluid's own lattice inside M_static down to one kernel support
h, each of "mass" Psi_b = rho_0 s^3, so that next to a wall the fluid sees the density of a full
neighbourhood, feels the wall through the pressure term and cannot leak through it; their
reaction m_i a_i(boundary) dt is the impulse on the static world, added to the ledger. On top,
a particle within s/2 of the collider (M_static through wp.Mesh queries, or the ablation's plane)
and moving inward gets the SDF impulse rule of supplement S6.1 (restitution, Coulomb friction),
and one that ended inside is put back onto the surface (``wall_reset``), both variants. Lifting
a particle within s/4 of a wall to s/2, as WCSPH did, put potential energy in from nothing every
substep one rested there: under DFSPH a dam break of 30 particles across gained 4.5 % within
0.08 s, and under WCSPH the same dam break, whose first fluid layer the domain lattice puts
0.3 mm from the walls, blew up in its first step. Without any reset, the pressure of two dummy
layers alone let a falling viscous sauce be pushed through a thin plate in our tests. Neighbour
search uses wp.HashGrid sized to the domain divided by h (no wrap-around). Speed of sound: 10x
the largest expected speed unless given, so density errors stay ~1 %.
Viscosity (``SPHConfig.viscous_term``): the paper's term or Morris et al.'s. Walls
(``SPHConfig.wall``, scene.contact.fluid_wall): with a viscous fluid every boundary particle takes
part in the viscous term as a fluid neighbour of i's density with a dummy velocity from v~_b,
the Shepard average of the fluid around it (``_wall_velocity``): v~_b itself at a free-slip wall
(the fluid continued without shear), 2 v_wall - v~_b at a no-slip one (Adami et al. 2012); the
domain box's own walls (``symmetry``) are free-slip under either model. Viscosity and cohesion
are compiled in only when the scene sets them (wp.static). The
neighbour loops compare squared distances first: most candidates of the 27 hash cells lie beyond
h and need no square root.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from raf.abstraction.lattices import boundary_particles
from raf.geometry import StaticWorld
from raf.kinds import FluidWall, SolverName, SPHVariant, ViscousTerm
from raf.solvers.base import BodyRule, Solver
from raf.solvers.binning import permute_in_place
from raf.solvers.neighbours import BOUNDARY_LIST, FLUID_LIST, Boundary, boundary_grids, in_body_frame, neighbour_sum
from raf.solvers.smoothing import cubic_grad, cubic_w, morris_viscosity, paper_viscosity
from raf.solvers.fluids import Emitting, fluid_inputs
from raf.solvers.common import collider_distance, contact_blend, coulomb_tangent, fold_ledger
from raf.solvers.options import Domain, Walls

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile

SPH_LEDGER = {"static_collider": 0, "domain_walls": 1}
# DFSPH's divergence solve leaves out particles with fewer neighbours (fluid and boundary within h,
# about 33 in the bulk at h = 2 s): their alpha is 1e4 times the bulk's, and two droplets closing in
# 18 mm apart were thrown back at full speed. SPlisHSPlasH's rule and number for 3D
DF_MIN_NEIGHBOURS = 20


@wp.struct
class _Bodies:
    """The moving bodies' boundary particles as the passes see them: which body each belongs to
    (-1: static), and where the reaction on each body is summed."""

    bbody: wp.array(dtype=int)
    pos: wp.array(dtype=wp.vec3)
    impulse: wp.array(dtype=wp.vec3)
    moment: wp.array(dtype=wp.vec3)
    vel: wp.array(dtype=wp.vec3)  # each boundary particle's velocity (its body's at that point)
    work: wp.array(dtype=float)


@wp.func
def _bodies(bbody: wp.array(dtype=int), pos: wp.array(dtype=wp.vec3), impulse: wp.array(dtype=wp.vec3),
            moment: wp.array(dtype=wp.vec3), vel: wp.array(dtype=wp.vec3), work: wp.array(dtype=float)) -> _Bodies:
    s = _Bodies()
    s.bbody = bbody
    s.pos = pos
    s.impulse = impulse
    s.moment = moment
    s.vel = vel
    s.work = work
    return s


@wp.func
def _react(bd: _Bodies, b: int, xb: wp.vec3, j: wp.vec3):
    """The impulse ``j`` a moving body's boundary particle b (at xb) gave the fluid: its reaction,
    the moment about the body's origin and its work (the particle's velocity . j) go to the body."""
    k = bd.bbody[b]
    if k >= 0:
        wp.atomic_add(bd.impulse, k, j)
        wp.atomic_add(bd.moment, k, wp.cross(xb - bd.pos[k], j))
        wp.atomic_add(bd.work, k, wp.dot(bd.vel[b], j))


@wp.struct
class _ForceArgs:
    v: wp.array(dtype=wp.vec3)
    rho: wp.array(dtype=float)
    p: wp.array(dtype=float)
    psi: wp.array(dtype=float)
    xb: wp.array(dtype=wp.vec3)
    vw: wp.array(dtype=wp.vec3)  # viscous fluids: each boundary particle's dummy velocity (_wall_velocity)
    m: float
    h: float
    mu: float
    tension: float
    dt: float
    bodies: _Bodies


@wp.struct
class _ForceAcc:
    a: wp.vec3  # a_i
    ab: wp.vec3  # its part from the static boundary (the ledger's)
    vi: wp.vec3
    ri: float
    pi_: float  # p_i / rho_i^2


@wp.func
def _boundary_density(i: int, xi: wp.vec3, b: int, xb: wp.array(dtype=wp.vec3), psi: wp.array(dtype=float), h: float,
                      listed: int, bnbr: wp.array2d(dtype=int), d: float, cb: int, near: wp.array(dtype=int), mark: int):
    """Boundary particle b's share of particle i's density d, and its place in i's list (cb so far);
    with ``mark``, b is marked as near the fluid (``near``: only those need a no-slip dummy velocity)."""
    r2 = wp.length_sq(xi - xb[b])
    if r2 < h * h:
        d += psi[b] * cubic_w(wp.sqrt(r2), h)
        if mark != 0:
            near[b] = 1  # every thread writes the same value: the order does not matter
        if listed != 0:
            if cb < bnbr.shape[0]:
                bnbr[cb, i] = b
            cb += 1
    return d, cb


@wp.kernel
def _wall_velocity(xb: wp.array(dtype=wp.vec3), vb: wp.array(dtype=wp.vec3), reflect: wp.array(dtype=float),
                   near: wp.array(dtype=int), x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), fgrid: wp.uint64,
                   h: float, vw: wp.array(dtype=wp.vec3)):
    """Boundary particle b's dummy velocity for the viscous term, from v~_b, the fluid's Shepard
    average around it: at a no-slip wall (``reflect``) 2 v_wall - v~_b (Adami et al. 2012), so that
    the wall's velocity lies halfway between the fluid's and the dummy's, on the wall; at a
    free-slip wall or a symmetry plane v~_b itself, the fluid continued without shear. Only the
    particles the density pass marked ``near`` a fluid particle: no other is any fluid particle's
    neighbour."""
    b = wp.tid()
    if near[b] == 0:
        return
    xw = xb[b]
    sw = float(0.0)
    sv = wp.vec3(0.0)
    for j in wp.hash_grid_query(fgrid, xw, h):
        r2 = wp.length_sq(xw - x[j])
        if r2 < h * h:
            w = cubic_w(wp.sqrt(r2), h)
            sw += w
            sv += w * v[j]
    avg = sv / wp.max(sw, 1.0e-20)
    vw[b] = wp.where(sw > 0.0, wp.where(reflect[b] > 0.0, 2.0 * vb[b] - avg, avg), vb[b])


def _make_kernels(viscous: bool, cohesive: bool, morris: bool):
    viscosity = morris_viscosity if morris else paper_viscosity  # the viscous term (ViscousTerm)

    @wp.func
    def fluid_term(xij: wp.vec3, r: float, vi: wp.vec3, vj: wp.vec3, ri: float, rj: float, pi_: float, pj: float,
                   m: float, h: float, mu: float, tension: float) -> wp.vec3:
        """What fluid neighbour j (at x_i - x_ij, within h, j != i) adds to a_i."""
        gw = cubic_grad(xij, r, h)
        a = -m * (pi_ + pj / (rj * rj)) * gw
        if wp.static(viscous):
            a += viscosity(xij, r, vi - vj, ri, rj, m, h, mu, gw)
        if wp.static(cohesive):
            a -= tension * xij * cubic_w(r, h)  # F_i/m_i = -(gamma/m_i) sum m_j x_ij W_ij, equal masses
        return a

    @wp.func
    def force_fluid(acc: _ForceAcc, j: int, xij: wp.vec3, r: float, fa: _ForceArgs) -> _ForceAcc:
        acc.a = acc.a + fluid_term(xij, r, acc.vi, fa.v[j], acc.ri, fa.rho[j], acc.pi_, fa.p[j], fa.m, fa.h, fa.mu,
                                   fa.tension)
        return acc

    @wp.func
    def force_boundary(acc: _ForceAcc, b: int, xib: wp.vec3, r: float, fa: _ForceArgs) -> _ForceAcc:
        """Boundary particle b's pressure force (and at a no-slip wall its viscous one) on particle
        i; a moving body's takes the reaction."""
        gw = cubic_grad(xib, r, fa.h)
        f = -fa.psi[b] * acc.pi_ * gw
        if wp.static(viscous):  # the dummy as a fluid neighbour of i's density
            f += viscosity(xib, r, acc.vi - fa.vw[b], acc.ri, acc.ri, fa.psi[b], fa.h, fa.mu, gw)
        _react(fa.bodies, b, fa.xb[b], fa.m * fa.dt * f)
        if fa.bodies.bbody[b] < 0:
            acc.ab = acc.ab + f
        acc.a = acc.a + f
        return acc

    force_sum = neighbour_sum(force_fluid, force_boundary)

    @wp.kernel(module="unique", module_options={"enable_backward": False})
    def density(x: wp.array(dtype=wp.vec3), fgrid: wp.uint64, xb: wp.array(dtype=wp.vec3), bd: Boundary,
                psi: wp.array(dtype=float), m: float, h: float, rho0: float, stiff: float,
                rho: wp.array(dtype=float), p: wp.array(dtype=float), near: wp.array(dtype=int), listed: int,
                nbr: wp.array2d(dtype=int), nbr_count: wp.array(dtype=int),
                bnbr: wp.array2d(dtype=int), bnbr_count: wp.array(dtype=int)):
        """Density and Tait pressure; with ``listed``, also each particle's neighbours within h
        (fluid without itself, boundary) in nbr[:, i], bnbr[:, i], in the hash grid's order, and
        their counts (past the lists' size: the count only, and the force pass queries again);
        with no-slip walls, the boundary particles within h of a fluid particle marked ``near``."""
        # threads in the hash grid's cell order: a warp's particles are neighbours and share
        # their neighbours' cache lines
        i = wp.hash_grid_point_id(fgrid, wp.tid())
        xi = x[i]
        d = float(0.0)
        c = int(0)
        for j in wp.hash_grid_query(fgrid, xi, h):
            r2 = wp.length_sq(xi - x[j])
            if r2 < h * h:  # W = 0 beyond h: most candidates of the 27 cells need no sqrt
                d += m * cubic_w(wp.sqrt(r2), h)
                if listed != 0 and j != i:
                    if c < nbr.shape[0]:
                        nbr[c, i] = j
                    c += 1
        cb = int(0)
        for b in wp.hash_grid_query(bd.grid, xi, h):
            d, cb = _boundary_density(i, xi, b, xb, psi, h, listed, bnbr, d, cb, near, wp.static(int(viscous)))
        for k in range(bd.bodies):  # moving bodies' boundary particles, found in their own frames
            for q in wp.hash_grid_query(bd.local, in_body_frame(bd, k, xi), h, k):
                d, cb = _boundary_density(i, xi, bd.first + q, xb, psi, h, listed, bnbr, d, cb, near,
                                          wp.static(int(viscous)))
        if listed != 0:
            nbr_count[i] = c
            bnbr_count[i] = cb
        rho[i] = d
        r = d / rho0
        p[i] = wp.max(0.0, stiff * (r * r * r * r * r * r * r - 1.0))

    @wp.kernel(module="unique", module_options={"enable_backward": False})
    def forces(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), fgrid: wp.uint64,
               xb: wp.array(dtype=wp.vec3), bd: Boundary, psi: wp.array(dtype=float),
               rho: wp.array(dtype=float), p: wp.array(dtype=float), m: float, h: float,
               mu: float, tension: float, gravity: wp.vec3, dt: float, vw: wp.array(dtype=wp.vec3),
               a_out: wp.array(dtype=wp.vec3), ledger: wp.array(dtype=wp.vec3), bbody: wp.array(dtype=int),
               body_pos: wp.array(dtype=wp.vec3), body_impulse: wp.array(dtype=wp.vec3),
               body_moment: wp.array(dtype=wp.vec3), body_vel: wp.array(dtype=wp.vec3),
               body_work: wp.array(dtype=float), listed: int,
               nbr: wp.array2d(dtype=int), nbr_count: wp.array(dtype=int),
               bnbr: wp.array2d(dtype=int), bnbr_count: wp.array(dtype=int)):
        """a_i: gravity, pressure, viscosity (with no-slip walls' part) and cohesion, from the density pass's neighbour lists
        (``listed``, where they hold every neighbour) or the hash grids. Both visit the neighbours
        in the same order, so they give the same float sums."""
        i = wp.hash_grid_point_id(fgrid, wp.tid())  # threads in cell order, as in density
        acc = _ForceAcc()
        acc.vi = v[i]
        acc.ri = rho[i]
        acc.pi_ = p[i] / (acc.ri * acc.ri)
        acc.a = gravity
        acc.ab = wp.vec3(0.0)
        fa = _ForceArgs()
        fa.v = v
        fa.rho = rho
        fa.p = p
        fa.psi = psi
        fa.xb = xb
        fa.vw = vw
        fa.m = m
        fa.h = h
        fa.mu = mu
        fa.tension = tension
        fa.dt = dt
        fa.bodies = _bodies(bbody, body_pos, body_impulse, body_moment, body_vel, body_work)
        acc = force_sum(i, x[i], x, fgrid, xb, bd, h, listed, nbr, nbr_count, bnbr, bnbr_count, acc, fa)
        a_out[i] = acc.a
        if wp.length_sq(acc.ab) > 0.0:  # one shared address: an unconditional add serialises every thread
            wp.atomic_add(ledger, 0, m * dt * acc.ab)

    return density, forces


_KERNELS: dict = {}


def _make_integrate(collider: int):
    """collider: 0 none, 1 M_static (wp.Mesh), 2 the ideal plane z = plane_z."""

    @wp.kernel(module="unique", module_options={"enable_backward": False})
    def integrate(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), a: wp.array(dtype=wp.vec3), dt: float,
                  m: float, lo: wp.vec3, hi: wp.vec3, mesh: wp.uint64, plane_z: float, band: float,
                  restitution: float, friction: float, softness: float, reach: float,
                  reset_below: float, reset_to: float, ledger: wp.array(dtype=wp.vec3)):
        i = wp.tid()
        vi = v[i] + dt * a[i]
        xi = x[i] + dt * vi
        if wp.static(collider > 0):
            # SDF impulse (supplement S6.1, v_r = 0) for a particle inside or within ``band`` of
            # the collider and moving inward; one that ended inside is put back on the surface
            d, n, cp = collider_distance(wp.static(collider), mesh, plane_z, xi, reach)
            if d < band:
                vn = wp.dot(vi, n)
                before = vi
                if vn < 0.0:
                    vi = contact_blend(coulomb_tangent(vi, n, vn, friction) - restitution * vn * n, vi, d, softness)
                if d < reset_below:  # SPHSolver.wall_reset: how close a particle may come, and where it goes back to
                    xi = cp + reset_to * n
                if vn < 0.0:
                    wp.atomic_add(ledger, 0, m * (vi - before))
        # domain walls: a particle reaching the box is put back and loses its outward velocity
        before = vi
        for k in range(3):
            if xi[k] < lo[k]:
                xi[k] = lo[k]
                vi[k] = wp.max(vi[k], 0.0)
            if xi[k] > hi[k]:
                xi[k] = hi[k]
                vi[k] = wp.min(vi[k], 0.0)
        if wp.length_sq(vi - before) > 0.0:
            wp.atomic_add(ledger, 1, m * (vi - before))
        v[i] = vi
        x[i] = xi

    return integrate


_INTEGRATE: dict = {}


# ---- DFSPH (Bender & Koschier 2015/2017): divergence-free and constant-density solves ----------

# The neighbour lists of the density pass (``listed``): a DFSPH substep moves no particle until it
# integrates, so every pass of it (alpha, each iteration's rate and apply, the forces) reads the
# same lists instead of querying the grids again; a particle whose list overflowed queries them.
# Lists and queries visit the neighbours in the same order: the sums are the same floats.

@wp.struct
class _DfArgs:
    """The fields DFSPH's passes read per neighbour."""

    v: wp.array(dtype=wp.vec3)
    vb: wp.array(dtype=wp.vec3)
    rho: wp.array(dtype=float)
    kappa: wp.array(dtype=float)
    psi: wp.array(dtype=float)
    xb: wp.array(dtype=wp.vec3)
    m: float
    h: float
    dt: float
    bodies: _Bodies


@wp.struct
class _AlphaAcc:
    g: wp.vec3  # sum_j m grad W_ij + sum_b psi grad W_ib
    s2: float  # sum_j |m grad W_ij|^2 + sum_b |psi grad W_ib|^2
    c: int  # neighbours within h


@wp.func
def _alpha_fluid(acc: _AlphaAcc, j: int, xij: wp.vec3, r: float, da: _DfArgs) -> _AlphaAcc:
    gw = da.m * cubic_grad(xij, r, da.h)
    acc.g = acc.g + gw
    acc.s2 = acc.s2 + wp.dot(gw, gw)
    acc.c = acc.c + 1
    return acc


@wp.func
def _alpha_boundary(acc: _AlphaAcc, b: int, xib: wp.vec3, r: float, da: _DfArgs) -> _AlphaAcc:
    gb = da.psi[b] * cubic_grad(xib, r, da.h)
    acc.g = acc.g + gb
    acc.s2 = acc.s2 + wp.dot(gb, gb)
    acc.c = acc.c + 1
    return acc


@wp.struct
class _RateAcc:
    d: float  # D rho / Dt
    vi: wp.vec3


@wp.func
def _rate_fluid(acc: _RateAcc, j: int, xij: wp.vec3, r: float, da: _DfArgs) -> _RateAcc:
    acc.d = acc.d + da.m * wp.dot(acc.vi - da.v[j], cubic_grad(xij, r, da.h))
    return acc


@wp.func
def _rate_boundary(acc: _RateAcc, b: int, xib: wp.vec3, r: float, da: _DfArgs) -> _RateAcc:
    acc.d = acc.d + da.psi[b] * wp.dot(acc.vi - da.vb[b], cubic_grad(xib, r, da.h))
    return acc


@wp.struct
class _ApplyAcc:
    dv: wp.vec3
    db: wp.vec3  # its part from the static boundary (the ledger's)
    ki: float  # kappa_i / rho_i


@wp.func
def _apply_fluid(acc: _ApplyAcc, j: int, xij: wp.vec3, r: float, da: _DfArgs) -> _ApplyAcc:
    acc.dv = acc.dv - da.dt * da.m * (acc.ki + da.kappa[j] / da.rho[j]) * cubic_grad(xij, r, da.h)
    return acc


@wp.func
def _apply_boundary(acc: _ApplyAcc, b: int, xib: wp.vec3, r: float, da: _DfArgs) -> _ApplyAcc:
    """Boundary particle b's pressure velocity change on particle i; a moving body's takes the reaction."""
    dvb = -da.dt * da.psi[b] * acc.ki * cubic_grad(xib, r, da.h)
    _react(da.bodies, b, da.xb[b], da.m * dvb)
    if da.bodies.bbody[b] < 0:
        acc.db = acc.db + dvb
    acc.dv = acc.dv + dvb
    return acc


_alpha_sum = neighbour_sum(_alpha_fluid, _alpha_boundary)
_rate_sum = neighbour_sum(_rate_fluid, _rate_boundary)
_apply_sum = neighbour_sum(_apply_fluid, _apply_boundary)


@wp.kernel
def _df_alpha(x: wp.array(dtype=wp.vec3), fgrid: wp.uint64, xb: wp.array(dtype=wp.vec3), bd: Boundary,
              psi: wp.array(dtype=float), m: float, h: float, rho: wp.array(dtype=float), alpha: wp.array(dtype=float),
              count: wp.array(dtype=int), listed: int, nbr: wp.array2d(dtype=int), nbr_count: wp.array(dtype=int),
              bnbr: wp.array2d(dtype=int), bnbr_count: wp.array(dtype=int)):
    # alpha_i = rho_i / (|sum_j m grad W_ij + sum_b psi grad W_ib|^2 + sum_j |m grad W_ij|^2
    #                    + sum_b |psi grad W_ib|^2): the Jacobi step of both solves. The last sum
    # (Bender & Koschier leave it out: a wall does not move) changes no converged kappa, only how
    # far one iteration goes: a particle squeezed into a gap between two boundaries, with 1-3
    # fluid neighbours and 25-31 boundary ones, got 26 times the bulk's step and was thrown out
    # at 85 m/s (a box floating in DFSPH water, docs/solvers/sph.md). count_i: fluid and boundary
    # neighbours within h (the divergence solve skips sparse particles)
    i = wp.hash_grid_point_id(fgrid, wp.tid())  # threads in cell order, as in the kernels above
    acc = _AlphaAcc()
    acc.g = wp.vec3(0.0)
    acc.s2 = float(0.0)
    acc.c = int(0)
    da = _DfArgs()
    da.psi = psi
    da.m = m
    da.h = h
    acc = _alpha_sum(i, x[i], x, fgrid, xb, bd, h, listed, nbr, nbr_count, bnbr, bnbr_count, acc, da)
    count[i] = acc.c
    d = wp.dot(acc.g, acc.g) + acc.s2
    alpha[i] = wp.where(d > 1.0e-9, rho[i] / d, 0.0)


@wp.kernel
def _df_rate(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), fgrid: wp.uint64, xb: wp.array(dtype=wp.vec3),
             bd: Boundary, psi: wp.array(dtype=float), m: float, h: float, vb: wp.array(dtype=wp.vec3),
             out: wp.array(dtype=float), listed: int, nbr: wp.array2d(dtype=int), nbr_count: wp.array(dtype=int),
             bnbr: wp.array2d(dtype=int), bnbr_count: wp.array(dtype=int)):
    # D rho / Dt = sum_j m (v_i - v_j) . grad W_ij + sum_b psi (v_i - v_b) . grad W_ib
    i = wp.hash_grid_point_id(fgrid, wp.tid())  # threads in cell order
    acc = _RateAcc()
    acc.d = float(0.0)
    acc.vi = v[i]
    da = _DfArgs()
    da.v = v
    da.vb = vb
    da.psi = psi
    da.m = m
    da.h = h
    acc = _rate_sum(i, x[i], x, fgrid, xb, bd, h, listed, nbr, nbr_count, bnbr, bnbr_count, acc, da)
    out[i] = acc.d


@wp.kernel
def _df_kappa(rate: wp.array(dtype=float), rho: wp.array(dtype=float), alpha: wp.array(dtype=float), rho0: float,
              dt: float, density_solve: int, count: wp.array(dtype=int), min_count: int,
              kappa: wp.array(dtype=float), err: wp.array(dtype=float)):
    i = wp.tid()
    if density_solve == 1:
        e = wp.max(rho[i] + dt * rate[i] - rho0, 0.0)  # predicted compression only
        kappa[i] = e / (dt * dt) * alpha[i]
        err[i] = e / rho0
    else:
        e = wp.max(rate[i], 0.0)  # compressive density change only
        if count[i] < min_count:  # too few neighbours for a meaningful divergence (a splash droplet)
            e = 0.0
        kappa[i] = e / dt * alpha[i]
        err[i] = e * dt / rho0


@wp.kernel
def _df_apply(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), fgrid: wp.uint64, xb: wp.array(dtype=wp.vec3),
              bd: Boundary, psi: wp.array(dtype=float), m: float, h: float, rho: wp.array(dtype=float),
              kappa: wp.array(dtype=float), dt: float, ledger: wp.array(dtype=wp.vec3), bbody: wp.array(dtype=int),
              body_pos: wp.array(dtype=wp.vec3), body_impulse: wp.array(dtype=wp.vec3),
              body_moment: wp.array(dtype=wp.vec3), body_vel: wp.array(dtype=wp.vec3),
               body_work: wp.array(dtype=float), listed: int, nbr: wp.array2d(dtype=int),
              nbr_count: wp.array(dtype=int), bnbr: wp.array2d(dtype=int), bnbr_count: wp.array(dtype=int)):
    # threads in the hash grid's cell order: a warp's particles are neighbours and share
    # their neighbours' cache lines (the arrays themselves stay in particle order)
    i = wp.hash_grid_point_id(fgrid, wp.tid())
    acc = _ApplyAcc()
    acc.dv = wp.vec3(0.0)
    acc.db = wp.vec3(0.0)
    acc.ki = kappa[i] / rho[i]
    da = _DfArgs()
    da.rho = rho
    da.kappa = kappa
    da.psi = psi
    da.xb = xb
    da.m = m
    da.h = h
    da.dt = dt
    da.bodies = _bodies(bbody, body_pos, body_impulse, body_moment, body_vel, body_work)
    acc = _apply_sum(i, x[i], x, fgrid, xb, bd, h, listed, nbr, nbr_count, bnbr, bnbr_count, acc, da)
    v[i] = v[i] + acc.dv
    if wp.length_sq(acc.db) > 0.0:
        wp.atomic_add(ledger, 0, m * acc.db)


@wp.kernel
def _df_accumulate(kappa: wp.array(dtype=float), total: wp.array(dtype=float)):
    i = wp.tid()
    total[i] = total[i] + kappa[i]


@wp.kernel
def _df_halve(total: wp.array(dtype=float), warm: wp.array(dtype=float)):
    # the warm start of this solve, and the start of its own sum
    i = wp.tid()
    w = 0.5 * total[i]
    warm[i] = w
    total[i] = w


@wp.kernel
def _move_boundary(local: wp.array(dtype=wp.vec3), body: wp.array(dtype=int), rot: wp.array(dtype=wp.mat33),
                   pos: wp.array(dtype=wp.vec3), vlin: wp.array(dtype=wp.vec3), wang: wp.array(dtype=wp.vec3),
                   first: int, xb: wp.array(dtype=wp.vec3), vb: wp.array(dtype=wp.vec3)):
    # boundary particles of moving bodies: x_b = R x_local + p, v_b = v + w x (x_b - p)
    k = wp.tid()
    b = body[first + k]
    xw = rot[b] * local[k] + pos[b]
    xb[first + k] = xw
    vb[first + k] = vlin[b] + wp.cross(wang[b], xw - pos[b])


@wp.kernel
def _grid_order(fgrid: wp.uint64, order: wp.array(dtype=int)):
    """order[t]: the particle at sorted position t of the hash grid (its cell order)."""
    t = wp.tid()
    order[t] = wp.hash_grid_point_id(fgrid, t)


@wp.kernel
def _kick(v: wp.array(dtype=wp.vec3), a: wp.array(dtype=wp.vec3), dt: float):
    i = wp.tid()
    v[i] = v[i] + dt * a[i]
    a[i] = wp.vec3(0.0)


@dataclass(frozen=True, kw_only=True)
class SPHConfig:
    """An SPHSolver's fluid and method (SI units)."""

    spacing: float  # m, the particle spacing s (h = 2 s)
    density: float  # kg/m^3, the rest density rho0
    speed_of_sound: float  # m/s, WCSPH's Tait stiffness rho0 c^2 / 7 (and its time-step bound)
    viscosity: float = 0.0  # Pa s, dynamic (Morris's term); 0: not compiled in
    surface_tension: float = 0.0  # 1/s^2, the pairwise cohesion coefficient; 0: not compiled in
    variant: SPHVariant = SPHVariant.WCSPH
    wall: FluidWall = FluidWall.FREE_SLIP  # how the viscosity meets the boundary particles (module docstring)
    viscous_term: ViscousTerm = ViscousTerm.PAPER  # the viscosity's discrete term (docs/solvers/sph.md)
    tolerance: float = 1.0e-4  # DFSPH: the mean relative density error its solves stop at
    # m/s, the fastest flow the scene expects (free fall over its height, what moves at the start):
    # DFSPH's CFL never assumes a slower fluid, so water at rest steps as the flow it is about to
    # become allows (stable_dt); 0: the current speed alone
    expected_speed: float = 0.0
    max_iterations: int = 100  # DFSPH: per solve
    # the passes after the density pass (WCSPH's forces; DFSPH's alpha, solves and forces) read the
    # neighbours it found instead of querying the grids again
    neighbour_lists: bool = True

    def __post_init__(self):
        object.__setattr__(self, "variant", SPHVariant(self.variant))  # ValueError names a wrong one
        object.__setattr__(self, "wall", FluidWall(self.wall))
        object.__setattr__(self, "viscous_term", ViscousTerm(self.viscous_term))
        if self.spacing <= 0 or self.density <= 0 or self.speed_of_sound <= 0 or self.expected_speed < 0:
            raise ValueError(f"SPHConfig: spacing, density and speed_of_sound must be > 0, expected_speed >= 0 ({self})")


class SPHSolver(Emitting, Solver):
    """Owns the fluid particles of a scene (one fluid material) on one device."""

    name = SolverName.SPH
    body_coupling = "body_sdf_impulse_sph"
    exchanges_on_grid = True

    @classmethod
    def from_scene(cls, scene) -> "SPHSolver | None":
        """Every fluid particle of the scene (those of nozzles last, in emission order), the dummy
        boundary particles of the collider (and of the domain box for DFSPH) on the fluid's lattice,
        the collider's SDF impulse and the accuracy preset's variant."""
        cfg = scene.cfg
        sc, acc = cfg.scene, cfg.accuracy
        # DFSPH needs the box's walls as a boundary too
        f = fluid_inputs(scene, cls.name, acc.sph_spacing_dx * scene.dx, domain_walls=acc.sph_variant == SPHVariant.DFSPH)
        if f is None:
            return None
        idx = f.idx
        mat = f.material
        c = mat.speed_of_sound or 10.0 * f.v_fast
        config = SPHConfig(spacing=f.spacing, density=mat.density, speed_of_sound=c, viscosity=mat.viscosity,
                           surface_tension=mat.surface_tension, variant=acc.sph_variant, wall=sc.contact.fluid_wall,
                           viscous_term=acc.sph_viscosity_term, tolerance=acc.sph_tolerance, expected_speed=f.v_fast)
        walls = Walls.of(scene.collider_world, sc.contact, sc.contact.fluid_softness_dx * scene.dx)
        sph = cls(f.x, f.v, f.boundary, config=config, domain=Domain(lower=f.lo, upper=f.hi), gravity=scene.gravity,
                  device=scene.device, walls=walls, emission=f.emission, symmetry=f.symmetry)
        sph.scene_index = idx
        sph.reorder_every = 1 if wp.get_device(scene.device).is_cuda else 0  # sorted by hash cell, as MPM
        scene.log(f"[kernel] sph ({sph.variant.upper()}): {sph.n} particles at spacing {f.spacing * 1e3:.2f} mm, "
                  f"h = {sph.h * 1e3:.2f} mm, c = {c:.3g} m/s, {sph.n_boundary} boundary particles, "
                  f"{config.wall.replace('_', '-')} walls")
        return sph

    def __init__(self, x, v, boundary_x: np.ndarray, *, config: SPHConfig, domain: Domain, gravity, device: str,
                 walls: Walls = Walls(), emission=None, symmetry: np.ndarray | None = None):
        """``x``, ``v``: the fluid particles; ``boundary_x``: the dummy boundary particles, of which
        those where ``symmetry`` is True (the domain box's) are free-slip under either wall model.
        ``walls``: M_static (a wp.Mesh) or the ablation's plane adds the SDF impulse against that
        collider on top of the boundary particles, with its restitution, friction and blend length
        (0: the full impulse within the band). ``emission`` (an EmissionSchedule) says when the last
        ``emission.total`` particles of ``x`` enter; until then they are inactive (not simulated, at
        rest)."""
        spacing, rho0, viscosity, surface_tension = config.spacing, config.density, config.viscosity, config.surface_tension
        domain_lower, domain_upper = domain.lower, domain.upper
        self.config = config
        self.device = device
        self.n = len(x)  # capacity: every particle this solver will ever simulate
        self.s = float(spacing)
        self.h = 2.0 * self.s
        # M_static is searched within 2 h of a particle (the SDF impulse's reach): a particle moves
        # less than h a substep (CFL), and the boundary particles fill the first h inside the walls
        self.reach = 2.0 * self.h
        self.rho0 = float(rho0)
        self.m = self.rho0 * self.s**3
        self._init_emission(emission)
        self.mass = wp.full(self.n, self.m, dtype=float, device=device)  # per particle, for the couplings
        self.mu = float(viscosity)
        self.tension = float(surface_tension)
        self.c = float(config.speed_of_sound)
        self.stiff = self.rho0 * self.c**2 / 7.0
        self.gravity = np.asarray(gravity, np.float64)
        self.lo = np.asarray(domain_lower, np.float64) + 0.5 * self.s
        self.hi = np.asarray(domain_upper, np.float64) - 0.5 * self.s
        f32 = lambda a: np.ascontiguousarray(a, np.float32)
        dev = device
        self.x = wp.array(f32(x), dtype=wp.vec3, device=dev)
        self.v = wp.array(f32(v), dtype=wp.vec3, device=dev)
        self.a = wp.zeros(self.n, dtype=wp.vec3, device=dev)
        self.rho = wp.zeros(self.n, dtype=float, device=dev)
        self.p = wp.zeros(self.n, dtype=float, device=dev)
        dims = [max(1, int(math.ceil((u - l) / self.h))) for l, u in zip(domain_lower, domain_upper)]
        self.grid = wp.HashGrid(*dims, device=dev)  # sized to the domain / h: no wrap-around
        # buffers for every particle a nozzle will emit, allocated now: a build inside a captured
        # substep graph (World._substep_graphs) must not reallocate them as the fluid grows
        self.grid.reserve(self.n)
        self._dims = dims
        self.n_static_boundary = len(boundary_x)
        self.bodies = None
        # kernel args without bodies: positions, impulses, moments, velocities and work
        self._no_bodies = [wp.zeros(1, dtype=wp.vec3, device=dev) for _ in range(4)] + [wp.zeros(1, dtype=float, device=dev)]
        # a viscous fluid's boundary particles carry dummy velocities (_wall_velocity), set each
        # substep; no-slip walls need a viscosity to act through
        self.no_slip = config.wall == FluidWall.NO_SLIP and self.mu > 0
        walled = np.ones(len(boundary_x), bool) if symmetry is None else ~np.asarray(symmetry, bool)
        self._set_boundary(np.asarray(boundary_x, np.float64).reshape(-1, 3), np.full(len(boundary_x), -1, np.int32),
                           walled)
        self.ledger = wp.zeros(len(SPH_LEDGER), dtype=wp.vec3, device=dev)
        self.ledger_total = wp.zeros(len(SPH_LEDGER), dtype=wp.vec3d, device=dev)
        self.variant = config.variant
        self.tolerance = float(config.tolerance)  # DFSPH: mean relative density error (and its rate x dt)
        self.max_iterations = int(config.max_iterations)
        self.iterations = {"divergence": 0, "density": 0, "steps": 0}
        if self.variant == SPHVariant.DFSPH:
            self._allocate_dfsph()
        # memory order: ids[k] is the particle (of the initial order) in slot k; reorder() sorts the
        # active slots by hash cell so that neighbour reads are coalesced
        self.ids = wp.array(np.arange(self.n, dtype=np.int32), dtype=int, device=dev)
        self.reordered = False
        self._order = None
        self._scratch: dict = {}
        self.collider, self.mesh_id, self.plane_z = walls.args()
        self.restitution = walls.restitution
        self.friction = walls.friction
        self.softness = walls.softness
        # (reset below, reset to) of the wall rule, m: onto the surface once inside (module docstring)
        self.wall_reset = (0.0, 0.0)
        # moving bodies: the SDF impulse within s/2, and the same wall rule
        self.body_rule = BodyRule(0.5 * self.s, *self.wall_reset, self.softness)
        if self.collider not in _INTEGRATE:
            _INTEGRATE[self.collider] = _make_integrate(self.collider)
        self.k_integrate = _INTEGRATE[self.collider]
        key = (self.mu > 0, self.tension > 0, config.viscous_term == ViscousTerm.MORRIS)
        if key not in _KERNELS:
            _KERNELS[key] = _make_kernels(*key)
        self.k_density, self.k_forces = _KERNELS[key]
        # neighbour lists (FLUID_LIST, BOUNDARY_LIST) for every particle a nozzle will emit, so that
        # a captured substep never reallocates them; WCSPH's force pass and every DFSPH pass read them
        self.listed = bool(config.neighbour_lists)
        k_f, k_b = (FLUID_LIST, BOUNDARY_LIST) if self.listed else (1, 1)
        rows = self.n if self.listed else 1
        self.nbr = wp.zeros((k_f, rows), dtype=int, device=dev)
        self.nbr_count = wp.zeros(rows, dtype=int, device=dev)
        self.bnbr = wp.zeros((k_b, rows), dtype=int, device=dev)
        self.bnbr_count = wp.zeros(rows, dtype=int, device=dev)

    def _allocate_dfsph(self) -> None:
        """DFSPH's per-particle factors, solver state and warm start."""
        dev = self.device
        self.alpha = wp.zeros(self.n, dtype=float, device=dev)
        self.rate = wp.zeros(self.n, dtype=float, device=dev)
        self.kappa = wp.zeros(self.n, dtype=float, device=dev)
        self.err = wp.zeros(self.n, dtype=float, device=dev)
        self.err_sum = wp.zeros(1, dtype=float, device=dev)
        self.zero_p = wp.zeros(self.n, dtype=float, device=dev)
        self.kappa_div = wp.zeros(self.n, dtype=float, device=dev)  # summed kappa of the last solves
        self.kappa_den = wp.zeros(self.n, dtype=float, device=dev)
        self.kappa_warm = wp.zeros(self.n, dtype=float, device=dev)
        self.count = wp.zeros(self.n, dtype=int, device=dev)  # neighbours within h

    def _set_boundary(self, xb: np.ndarray, body: np.ndarray, walled: np.ndarray) -> None:
        """Boundary particles ``xb`` (``body``: each one's moving body, -1 static; ``walled``: a wall
        of the scene, no-slip under that wall model, rather than a symmetry plane)."""
        dev = self.device
        nb = len(xb)
        self.n_boundary = nb
        pad = (lambda a, fill: a if nb else np.full((1,) + a.shape[1:], fill, a.dtype))
        self.xb = wp.array(pad(xb.astype(np.float32), 1e6), dtype=wp.vec3, device=dev)
        self.vb = wp.zeros(max(nb, 1), dtype=wp.vec3, device=dev)
        self.walled = np.asarray(walled, bool)
        self.reflect = wp.array(pad((self.walled & self.no_slip).astype(np.float32), 0.0), dtype=float, device=dev)
        self.vw = wp.zeros(max(nb, 1), dtype=wp.vec3, device=dev)
        self.near = wp.zeros(max(nb, 1), dtype=int, device=dev)  # no-slip: marked by the density pass
        self.bbody = wp.array(pad(body.astype(np.int32), -1), dtype=int, device=dev)
        self.psi = wp.full(max(nb, 1), self.m if nb else 0.0, dtype=float, device=dev)
        self.boundary, self._boundary_grids = boundary_grids(xb, body, self.bodies, self.h, self._dims, dev)

    @property
    def graph_safe(self) -> bool:  # DFSPH's solves read their error on the host
        return self.variant != SPHVariant.DFSPH

    hash_grids_rebuilt = 1  # the fluid's (the boundary's are built once: raf/solvers/neighbours.py)

    def attach_bodies(self, bodies, masses: np.ndarray) -> str:
        """Moving colliders (BodyColliders) with boundary particles in each body's frame, on a
        lattice of the fluid spacing to 2 s deep: they join the static ones, move with their body
        every substep, and what they exert on the fluid is summed into the body's impulse and
        moment instead of the static ledger."""
        local = []
        for b in bodies.bodies:
            lo_b, hi_b = b.mesh.bounds[0] - self.s, b.mesh.bounds[1] + self.s
            local.append(boundary_particles(StaticWorld(b.mesh, self.device), lo_b, hi_b, self.s, 2 * self.s))
        self.attach_body_particles(bodies, local)
        return f"[kernel] sph: {sum(map(len, local))} boundary particles on bodies"

    def attach_body_particles(self, bodies, local_points: list[np.ndarray]) -> None:
        """``bodies`` with the given boundary particles in each body's frame."""
        self.bodies = bodies
        xs = np.asarray(self.xb.numpy()[:self.n_static_boundary], np.float64)
        local = np.concatenate(local_points) if local_points else np.zeros((0, 3))
        ids = np.concatenate([np.full(len(p), i, np.int32) for i, p in enumerate(local_points)] or [np.zeros(0, np.int32)])
        self._set_boundary(np.concatenate([xs, local]), np.concatenate([np.full(len(xs), -1, np.int32), ids]),
                           np.concatenate([self.walled[:self.n_static_boundary], np.ones(len(local), bool)]))
        self.local_boundary = wp.array(local.astype(np.float32), dtype=wp.vec3, device=self.device)
        self.n_moving_boundary = len(local)

    def _wall_velocities(self) -> None:
        """A viscous fluid: the dummy velocities of the boundary particles near it, from the fluid
        around each now (after the density pass, which marks them)."""
        if self.mu > 0 and self.n_boundary:
            wp.launch(_wall_velocity, dim=self.n_boundary, inputs=[self.xb, self.vb, self.reflect, self.near, self.x,
                                                                   self.v, self.grid.id, self.h, self.vw], device=self.device)

    def _body_arrays(self):
        if self.bodies is None:
            return self._no_bodies
        return [self.bodies.pos, self.bodies.impulse, self.bodies.moment, self.vb, self.bodies.work]

    def _update_boundary(self) -> None:
        if self.bodies is None or self.n_moving_boundary == 0:
            return
        b = self.bodies
        wp.launch(_move_boundary, dim=self.n_moving_boundary,
                  inputs=[self.local_boundary, self.bbody, b.rot, b.pos, b.vlin, b.wang, self.n_static_boundary,
                          self.xb, self.vb], device=self.device)

    @property
    def effects(self) -> list[str]:
        return [e for e, on in (("viscosity", self.mu > 0), ("surface_tension", self.tension > 0),
                                ("boundary_particles", self.n_boundary > 0), ("no_slip_walls", self.no_slip),
                                ("sdf_impulse", self.collider > 0),
                                ("emitter", self.emission is not None)) if on] + [self.variant]

    def body_reach(self, half_thickness: np.ndarray) -> np.ndarray:
        """How far each moving body may go in one substep, over cfl: s/2, the collider band, plus
        half its thinnest wall (a particle it overruns by less is still nearest the face it came
        through)."""
        return 0.5 * self.s + half_thickness

    def stable_dt(self, cfl: float, vmax: float) -> float:
        if self.variant == SPHVariant.DFSPH:
            # its solves enforce incompressibility: no sound speed in its CFL, but the speed the
            # scene expects rather than the current one alone: from rest (vmax ~ g dt) the steps
            # grew to the frame's, and a resting column 80 particles deep blew up within 0.05 s
            # (docs/solvers/sph.md, "Time step")
            dt = cfl * self.h / (max(vmax, self.config.expected_speed) + 1e-3)
        else:
            dt = cfl * self.h / (self.c + vmax)
        if self.mu > 0:
            # explicit viscosity: dt < 0.125 l^2 rho / mu with l the smoothing length (Morris et al.
            # 1997), half the support h here; with h itself a Taylor-Green vortex of 30 particles
            # across blew up at the bound (tests/test_sph.py)
            dt = min(dt, 0.125 * (0.5 * self.h) ** 2 * self.rho0 / self.mu)
        return dt

    def _solve(self, dt: float, density_solve: bool) -> int:
        """Jacobi-style DFSPH iterations until the mean error is below the tolerance."""
        dev = self.device
        args = [self.x, self.v, self.grid.id, self.xb, self.boundary, self.psi, self.m, self.h]
        # warm start (Bender & Koschier 2017): apply half of last step's summed kappa first; kappa
        # is a pressure over density, so it carries over between steps of different size
        acc = self.kappa_div if not density_solve else self.kappa_den
        wp.launch(_df_halve, dim=self.n_active, inputs=[acc, self.kappa_warm], device=dev)
        self._apply(dt, self.kappa_warm)
        for it in range(1, self.max_iterations + 1):
            wp.launch(_df_rate, dim=self.n_active, inputs=args + [self.vb, self.rate] + self._lists(), device=dev)
            wp.launch(_df_kappa, dim=self.n_active, inputs=[self.rate, self.rho, self.alpha, self.rho0, dt, int(density_solve),
                                                      self.count, DF_MIN_NEIGHBOURS, self.kappa, self.err], device=dev)
            if self._mean_error() < self.tolerance and (it > 1 or not density_solve):
                return it
            self._apply(dt, self.kappa)
            wp.launch(_df_accumulate, dim=self.n_active, inputs=[self.kappa, acc], device=dev)
        return self.max_iterations

    def _mean_error(self) -> float:
        """The mean of ``err`` over the active particles, reduced on the device: the host reads
        4 bytes an iteration instead of the whole array (4 MB at 1M particles)."""
        wp.utils.array_sum(self.err, out=self.err_sum, value_count=self.n_active)
        return float(self.err_sum.numpy()[0]) / self.n_active

    def _lists(self) -> list:
        """The neighbour-list arguments of the density and force kernels (unused unless listed)."""
        return [int(self.listed), self.nbr, self.nbr_count, self.bnbr, self.bnbr_count]

    def _apply(self, dt: float, kappa) -> None:
        wp.launch(_df_apply, dim=self.n_active,
                  inputs=[self.x, self.v, self.grid.id, self.xb, self.boundary, self.psi, self.m, self.h, self.rho, kappa,
                          dt, self.ledger, self.bbody] + self._body_arrays() + self._lists(), device=self.device)

    def _density_pass(self) -> None:
        """Boundary and fluid grid for the particles where they are now, then densities (and
        WCSPH's pressures), the neighbour lists and, with a viscosity, the boundary particles near
        the fluid."""
        self._update_boundary()
        self.grid.build(self.x[:self.n_active], self.h)
        if self.mu > 0:
            self.near.zero_()  # the density pass marks those near the fluid now
        wp.launch(self.k_density, dim=self.n_active, inputs=[self.x, self.grid.id, self.xb, self.boundary, self.psi, self.m,
                                                       self.h, self.rho0, self.stiff, self.rho, self.p, self.near]
                  + self._lists(), device=self.device)

    def _forces(self, dt: float, p) -> None:
        """a: gravity, the pressure ``p`` (DFSPH: zero, its solves hold it), viscosity with the walls'
        dummy velocities, and cohesion."""
        self._wall_velocities()
        wp.launch(self.k_forces, dim=self.n_active,
                  inputs=[self.x, self.v, self.grid.id, self.xb, self.boundary, self.psi, self.rho, p, self.m,
                          self.h, self.mu, self.tension, wp.vec3(*self.gravity.astype(np.float32)), dt, self.vw,
                          self.a, self.ledger, self.bbody] + self._body_arrays() + self._lists(), device=self.device)

    def _integrate(self, dt: float) -> None:
        """v += dt a, x += dt v, then the SDF impulse and the domain walls; the ledger folded."""
        wp.launch(self.k_integrate, dim=self.n_active,
                  inputs=[self.x, self.v, self.a, dt, self.m, wp.vec3(*self.lo.astype(np.float32)),
                          wp.vec3(*self.hi.astype(np.float32)), self.mesh_id, self.plane_z, 0.5 * self.s,
                          self.restitution, self.friction, self.softness, self.reach] + list(self.wall_reset) + [self.ledger],
                  device=self.device)
        wp.launch(fold_ledger, dim=len(SPH_LEDGER), inputs=[self.ledger, self.ledger_total], device=self.device)

    def _substep_dfsph(self, dt: float) -> None:
        self._density_pass()
        wp.launch(_df_alpha, dim=self.n_active, inputs=[self.x, self.grid.id, self.xb, self.boundary, self.psi, self.m, self.h,
                                                  self.rho, self.alpha, self.count] + self._lists(), device=self.device)
        self.iterations["divergence"] += self._solve(dt, density_solve=False)
        # non-pressure accelerations (gravity, viscosity, cohesion): the WCSPH force kernel with p = 0
        self._forces(dt, self.zero_p)
        wp.launch(_kick, dim=self.n_active, inputs=[self.v, self.a, dt], device=self.device)
        self.iterations["density"] += self._solve(dt, density_solve=True)
        self.iterations["steps"] += 1
        self._integrate(dt)

    def substep(self, dt: float) -> None:
        if self.n_active == 0:
            return
        if self.variant == SPHVariant.DFSPH:
            return self._substep_dfsph(dt)
        self._density_pass()
        self._forces(dt, self.p)
        self._integrate(dt)

    def reorder(self) -> None:
        """Sort the active particles in memory by hash-grid cell (the order the neighbour kernels
        already run their threads in), so that a warp's neighbour reads fall on a few cache lines
        instead of all over the arrays; ``ids`` keeps track of who is where. What persists between
        substeps moves with its particle (x, v, DFSPH's warm-start kappa); the rest is recomputed
        each substep. The inactive tail (particles a nozzle has not emitted) keeps its place. The
        physics does not depend on the order, only the float rounding of the neighbour sums does."""
        n = self.n_active
        if n == 0:
            return
        dev = self.device
        if self._order is None:
            self._order = wp.empty(self.n, dtype=int, device=dev)
        self.grid.build(self.x[:n], self.h)
        wp.launch(_grid_order, dim=n, inputs=[self.grid.id, self._order], device=dev)
        arrays = [self.x, self.v, self.ids] + ([self.kappa_div, self.kappa_den] if self.variant == SPHVariant.DFSPH else [])
        permute_in_place(arrays, self._order, n, self._scratch, dev)
        self.reordered = True

    def ledger_numpy(self) -> dict:
        led = self.ledger_total.numpy().astype(np.float64)
        return {k: led[i] for k, i in SPH_LEDGER.items()} | self.emission_ledger()
