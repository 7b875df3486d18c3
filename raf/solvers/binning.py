"""Spatial binning of particles into blocks of grid cells (a counting sort).

Binning lists particle indices block by block (``order``); it moves no particle data.
``MPMSolver.reorder`` bins by single cells and moves the arrays themselves in that order
(``permute_in_place``, through ``gather``).

Counting sort: count per block (the atomic's return value is the particle's rank inside its
block), exclusive scan of the counts, scatter into ``order``. Within a block the order
depends on the atomics' timing on the GPU; the transfers are sums, so only float rounding
depends on it.
"""

from __future__ import annotations

from typing import Any

import warp as wp

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile


@wp.func
def block_of(x: wp.vec3, origin: wp.vec3, inv_dx: float, block: int, first: int, nbx: int, nby: int,
             nbz: int) -> wp.vec3i:
    """Block of the particle's quadratic B-spline base cell; block b holds base cells
    [first + b*block, first + (b+1)*block) along each axis (clamped at the grid's ends)."""
    q = (x - origin) * inv_dx
    bx = wp.clamp((int(q[0] - 0.5) - first) // block, 0, nbx - 1)
    by = wp.clamp((int(q[1] - 0.5) - first) // block, 0, nby - 1)
    bz = wp.clamp((int(q[2] - 0.5) - first) // block, 0, nbz - 1)
    return wp.vec3i(bx, by, bz)


@wp.kernel
def _count(x: wp.array(dtype=wp.vec3), origin: wp.vec3, inv_dx: float, block: int, first: int, nbx: int, nby: int,
           nbz: int, count: wp.array(dtype=int), key: wp.array(dtype=int), rank: wp.array(dtype=int)):
    p = wp.tid()
    b = block_of(x[p], origin, inv_dx, block, first, nbx, nby, nbz)
    kk = (b[0] * nby + b[1]) * nbz + b[2]
    key[p] = kk
    rank[p] = wp.atomic_add(count, kk, 1)


@wp.kernel
def _scatter(key: wp.array(dtype=int), rank: wp.array(dtype=int), start: wp.array(dtype=int),
             order: wp.array(dtype=int)):
    p = wp.tid()
    order[start[key[p]] + rank[p]] = p


class BlockBins:
    """``order``, ``start`` and ``count`` of ``n`` particles in blocks of ``block``^3 cells of a
    grid of node ``shape``, the first block starting at base cell ``first``; ``update(x)``
    rebins them. ``block=1, first=0``: one bin per base cell."""

    def __init__(self, n: int, shape, block: int, device: str, first: int = 1):
        self.block = int(block)
        self.first = int(first)
        self.nb = tuple((int(s) + self.block - 1) // self.block for s in shape)
        self.n_blocks = self.nb[0] * self.nb[1] * self.nb[2]
        self.n = n
        self.device = device
        self.count = wp.zeros(self.n_blocks, dtype=int, device=device)
        self.start = wp.zeros(self.n_blocks, dtype=int, device=device)
        self.key = wp.zeros(max(n, 1), dtype=int, device=device)
        self.rank = wp.zeros(max(n, 1), dtype=int, device=device)
        self.order = wp.zeros(max(n, 1), dtype=int, device=device)

    def update(self, x: wp.array, origin: wp.vec3, inv_dx: float) -> None:
        dev = self.device
        self.count.zero_()
        wp.launch(_count, dim=self.n, inputs=[x, origin, inv_dx, self.block, self.first, *self.nb, self.count, self.key,
                                              self.rank],
                  device=dev)
        wp.utils.array_scan(self.count, self.start, inclusive=False)
        wp.launch(_scatter, dim=self.n, inputs=[self.key, self.rank, self.start, self.order], device=dev)


@wp.kernel
def gather(src: wp.array(dtype=Any), order: wp.array(dtype=int), dst: wp.array(dtype=Any)):
    """dst[t] = src[order[t]] (any element type)."""
    t = wp.tid()
    dst[t] = src[order[t]]


def permute_in_place(arrays, order: wp.array, n: int, scratch: dict, device) -> None:
    """a[:n] = a[order[:n]] for each array, in place (graphs and couplings hold these arrays),
    through one reused temporary per element type in ``scratch``."""
    for a in arrays:
        if a.dtype not in scratch:
            scratch[a.dtype] = wp.empty_like(a)
        tmp = scratch[a.dtype]
        wp.launch(gather, dim=n, inputs=[a, order, tmp], device=device)
        wp.copy(a, tmp, count=n)


@wp.kernel
def invert(order: wp.array(dtype=int), inverse: wp.array(dtype=int)):
    t = wp.tid()
    inverse[order[t]] = t
