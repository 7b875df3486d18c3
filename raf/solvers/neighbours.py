"""The neighbour search of the particle fluids (SPH and PBF): wp.HashGrid queries within the
support radius h, optional per-particle neighbour lists, and the one neighbour loop every pass
after the list-building pass runs (``neighbour_sum``).

Boundary particles are found in two grids built once (``Boundary``): the static ones in the
world frame, and those of moving bodies each in its body's frame, grouped by body, queried at
the particle's position in that frame. No boundary grid is rebuilt as bodies move, so a substep
rebuilds one grid only, the fluid's: a CUDA graph replays a captured HashGrid build with the
descriptor of whichever grid the host built last (raf/engine/world.py, ``graphs_allowed``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile


# Each particle's neighbours within h are kept in lists (by SPH's density pass, by PBF's
# find_neighbours) for the passes after it, which then read about 33 neighbours instead of the
# ~216 candidates of 27 cells. A particle with more than a list holds (a compressed corner) is flagged by its count and
# queries the hash grid again, so no neighbour is ever dropped. Sizes: 33 fluid neighbours in the
# bulk at h = 2 s, up to ~25 boundary particles next to a flat wall.
FLUID_LIST = 48
BOUNDARY_LIST = 32


@wp.struct
class Boundary:
    """Where a fluid's boundary particles ``xb`` are found: the static ones (the first
    ``first``) in ``grid``, in the world frame; those of moving bodies in ``local``, each body's
    in its own frame (group k: body k, index m: xb[first + m]), with the bodies' poses ``rot``
    (body to world) and ``pos`` (its origin) as the colliders hold them this substep."""

    grid: wp.uint64
    local: wp.uint64
    bodies: int  # moving bodies with boundary particles in ``local`` (0: none)
    first: int
    rot: wp.array(dtype=wp.mat33)
    pos: wp.array(dtype=wp.vec3)


def boundary_grids(xb: np.ndarray, body: np.ndarray, colliders, h: float, dims, device) -> tuple[Boundary, list]:
    """A Boundary over boundary points ``xb`` (n, 3), the static ones first, in the world frame,
    then the moving ones in their body's frame (``body``: each point's body, -1 where static), the
    bodies posed by ``colliders`` (BodyColliders, or None without moving bodies), with its grids
    built once; also the grids, which must outlive it."""
    moving = body >= 0
    far = np.full((1, 3), 1e6, np.float32)  # an empty grid's stand-in, beyond every query

    def grid(points, groups=None):
        g = wp.HashGrid(*dims, device=device)
        pts = points.astype(np.float32) if len(points) else far
        if groups is not None:
            groups = wp.array(groups.astype(np.int32) if len(points) else np.full(1, -1, np.int32), dtype=wp.int32,
                              device=device)
        g.build(wp.array(pts, dtype=wp.vec3, device=device), h, groups=groups)
        return g

    static, local = grid(xb[~moving]), grid(xb[moving], body[moving])
    bd = Boundary()
    bd.grid, bd.local = static.id, local.id
    bd.bodies = colliders.n if colliders is not None and moving.any() else 0
    bd.first = int((~moving).sum())
    bd.rot = colliders.rot if colliders is not None else wp.zeros(1, dtype=wp.mat33, device=device)
    bd.pos = colliders.pos if colliders is not None else wp.zeros(1, dtype=wp.vec3, device=device)
    return bd, [static, local]


@wp.func
def _listed(listed: int, count: wp.array(dtype=int), i: int, capacity: int) -> int:
    """How many neighbours of particle i its list holds, or -1 where the grid must be queried
    (no lists, or more neighbours than the list holds)."""
    c = int(-1)
    if listed != 0:
        c = count[i]
        if c > capacity:
            c = -1
    return c


@wp.func
def in_body_frame(bd: Boundary, k: int, x: wp.vec3) -> wp.vec3:
    """World point x in moving body k's frame (where ``bd.local`` holds its boundary particles)."""
    return wp.mul(wp.transpose(bd.rot[k]), x - bd.pos[k])


def neighbour_sum(fluid_task, boundary_task):
    """The one neighbour loop of every SPH pass after the density pass (Genesis's
    ``for_all_neighbors(..., task)``): a ``wp.func`` that folds particle i's fluid neighbours
    within h (itself left out) and then its boundary neighbours within h into an accumulator,
    ``acc = fluid_task(acc, j, x_ij, r, args)`` and ``acc = boundary_task(acc, b, x_ib, r, args)``,
    with ``args`` the pass's fields (a ``wp.struct``). The neighbours come from the density pass's
    lists where they hold them all (``listed``), else from the hash grids; both visit them in the
    same order, so they give the same float sums."""

    @wp.func
    def visit_boundary(acc: Any, b: int, xi: wp.vec3, xb: wp.array(dtype=wp.vec3), h: float, args: Any):
        xib = xi - xb[b]
        r2 = wp.length_sq(xib)
        if r2 < h * h:
            acc = wp.static(boundary_task)(acc, b, xib, wp.sqrt(r2), args)
        return acc

    @wp.func
    def loop(i: int, xi: wp.vec3, x: wp.array(dtype=wp.vec3), fgrid: wp.uint64, xb: wp.array(dtype=wp.vec3),
             bd: Boundary, h: float, listed: int, nbr: wp.array2d(dtype=int), nbr_count: wp.array(dtype=int),
             bnbr: wp.array2d(dtype=int), bnbr_count: wp.array(dtype=int), acc: Any, args: Any):
        c = _listed(listed, nbr_count, i, nbr.shape[0])
        if c >= 0:
            for k in range(c):
                j = nbr[k, i]
                xij = xi - x[j]
                acc = wp.static(fluid_task)(acc, j, xij, wp.sqrt(wp.length_sq(xij)), args)
        else:
            for j in wp.hash_grid_query(fgrid, xi, h):
                if j != i:
                    xij = xi - x[j]
                    r2 = wp.length_sq(xij)
                    if r2 < h * h:
                        acc = wp.static(fluid_task)(acc, j, xij, wp.sqrt(r2), args)
        cb = _listed(listed, bnbr_count, i, bnbr.shape[0])
        if cb >= 0:
            for k in range(cb):
                b = bnbr[k, i]
                xib = xi - xb[b]
                acc = wp.static(boundary_task)(acc, b, xib, wp.sqrt(wp.length_sq(xib)), args)
        else:
            for b in wp.hash_grid_query(bd.grid, xi, h):
                acc = visit_boundary(acc, b, xi, xb, h, args)
            for k in range(bd.bodies):
                for q in wp.hash_grid_query(bd.local, in_body_frame(bd, k, xi), h, k):
                    acc = visit_boundary(acc, bd.first + q, xi, xb, h, args)
        return acc

    return loop


@wp.func
def _list_boundary(i: int, xi: wp.vec3, b: int, xb: wp.array(dtype=wp.vec3), h: float, bnbr: wp.array2d(dtype=int),
                   cb: int) -> int:
    """Boundary particle b into particle i's list if within h; the count so far, plus it."""
    if wp.length_sq(xi - xb[b]) < h * h:
        if cb < bnbr.shape[0]:
            bnbr[cb, i] = b
        cb += 1
    return cb


@wp.kernel
def find_neighbours(x: wp.array(dtype=wp.vec3), fgrid: wp.uint64, xb: wp.array(dtype=wp.vec3), bd: Boundary,
                    h: float, nbr: wp.array2d(dtype=int), nbr_count: wp.array(dtype=int),
                    bnbr: wp.array2d(dtype=int), bnbr_count: wp.array(dtype=int)):
    """Each particle's fluid neighbours within h (itself left out) and boundary neighbours within
    h, in the hash grid's order, into the lists (past their size: the count only, and
    ``neighbour_sum`` queries the grids for that particle)."""
    i = wp.hash_grid_point_id(fgrid, wp.tid())
    xi = x[i]
    c = int(0)
    for j in wp.hash_grid_query(fgrid, xi, h):
        if j != i and wp.length_sq(xi - x[j]) < h * h:
            if c < nbr.shape[0]:
                nbr[c, i] = j
            c += 1
    cb = int(0)
    for b in wp.hash_grid_query(bd.grid, xi, h):
        cb = _list_boundary(i, xi, b, xb, h, bnbr, cb)
    for k in range(bd.bodies):
        for q in wp.hash_grid_query(bd.local, in_body_frame(bd, k, xi), h, k):
            cb = _list_boundary(i, xi, bd.first + q, xb, h, bnbr, cb)
    nbr_count[i] = c
    bnbr_count[i] = cb
