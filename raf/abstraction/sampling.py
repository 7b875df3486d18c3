"""Poisson-disk sampling inside a set of occupied grid cells.

Dart throwing (random sequential addition) on a background grid of cell size r/sqrt(3),
so a background cell holds at most one sample and a candidate is tested against the
5x5x5 block of cells around it. Candidates are ``trials`` uniform points per background
cell whose centre lies in an occupied cell, shuffled, then accepted greedily by one
compiled Warp thread on the CPU (the loop is inherently sequential and takes well under a
second for the 1e5-1e6 candidates of an asset; the result is then uploaded to whatever
device simulates). Every pair of samples ends at least r apart; with 8 trials the result
is close to saturation (about 5 samples per dx^3 at r = 0.5 dx).
"""

from __future__ import annotations

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile


@wp.kernel
def _dart_throw(
    cand: wp.array(dtype=wp.vec3),
    lo: wp.vec3,
    c: float,
    r2: float,
    owner: wp.array3d(dtype=int),
    samples: wp.array(dtype=wp.vec3),
    count: wp.array(dtype=int),
):
    n = int(0)
    for s in range(cand.shape[0]):
        p = cand[s]
        q = (p - lo) / c
        i = int(wp.floor(q[0])) + 2
        j = int(wp.floor(q[1])) + 2
        k = int(wp.floor(q[2])) + 2
        ok = bool(owner[i, j, k] < 0)
        # the 5x5x5 block around it, the inner 3x3x3 first, left at the first sample closer than r:
        # most candidates of a filling grid are rejected, and walking the whole block for each
        # was most of the time (the samples are the same, only found sooner)
        for ring in range(1, 3):
            a = int(i - ring)
            while ok and a <= i + ring:
                b = int(j - ring)
                while ok and b <= j + ring:
                    e = int(k - ring)
                    while ok and e <= k + ring:
                        inner = wp.abs(a - i) < ring and wp.abs(b - j) < ring and wp.abs(e - k) < ring
                        if not inner:  # the first ring's cells are not looked at twice
                            o = owner[a, b, e]
                            if o >= 0:
                                if wp.length_sq(samples[o] - p) < r2:
                                    ok = False
                        e += 1
                    b += 1
                a += 1
        if ok:
            owner[i, j, k] = n
            samples[n] = p
            n += 1
    count[0] = n


def poisson_disk_in_cells(mask: np.ndarray, origin, dx: float, r: float, seed: int = 0, trials: int = 8) -> np.ndarray:
    """Samples (N,3) inside the cells where ``mask`` is True (cell-centred grid at ``origin``)."""
    rng = np.random.default_rng(seed)
    origin = np.asarray(origin, np.float64)
    occ = np.argwhere(mask)
    if len(occ) == 0:
        return np.zeros((0, 3))
    lo = origin + occ.min(0) * dx
    hi = origin + (occ.max(0) + 1) * dx
    c = r / np.sqrt(3.0)
    shape = np.ceil((hi - lo) / c).astype(int)
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1).reshape(-1, 3)
    cell = np.floor((lo + (ijk + 0.5) * c - origin) / dx).astype(int)
    inside = np.all((cell >= 0) & (cell < mask.shape), axis=1)
    keep = np.zeros(len(ijk), bool)
    keep[inside] = mask[tuple(cell[inside].T)]
    ijk = ijk[keep]
    cand = lo + (np.repeat(ijk, trials, axis=0) + rng.random((len(ijk) * trials, 3))) * c
    cc = np.floor((cand - origin) / dx).astype(int)
    ok = np.all((cc >= 0) & (cc < mask.shape), axis=1)
    ok[ok] = mask[tuple(cc[ok].T)]
    cand = cand[ok]
    cand = cand[rng.permutation(len(cand))]
    # float32 rounding could move a candidate across a background cell edge: keep a margin
    cand = np.clip(cand, lo, lo + shape * c * (1 - 1e-6))
    dev = "cpu"
    owner = wp.full(tuple(int(n) + 4 for n in shape), -1, dtype=int, device=dev)
    samples = wp.zeros(len(cand), dtype=wp.vec3, device=dev)
    count = wp.zeros(1, dtype=int, device=dev)
    wp.launch(_dart_throw, dim=1, inputs=[wp.array(cand.astype(np.float32), dtype=wp.vec3, device=dev),
                                          wp.vec3(*lo.astype(np.float32)), float(c), float(r * r), owner, samples, count], device=dev)
    return samples.numpy()[: int(count.numpy()[0])].astype(np.float64)
