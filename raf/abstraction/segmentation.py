"""Splitting a scene capture into dynamic objects and the static world (paper Sec. 3.1).

A static source of kind ``gaussians`` may list ``split`` selections. Each selection takes a
set of the capture's Gaussians out as one object; a dynamic asset with
``source: capture:<static name>`` and the selection's name becomes that object. What is left
is the static world. Every Gaussian goes to exactly one side (an object selected twice is an
error), so selected + remaining = original.

Selections (world coordinates, after the static source's transform):
  box        Gaussians whose mean lies in [lower, upper]
  ellipsoid  means with sum(((x - center) / radii)^2) <= 1
  labels     a per-Gaussian integer array beside the capture (``<capture>.labels.npy`` unless
             ``labels`` names the file), as a segmentation tool writes it; ``label`` lists the
             values that make up the object
  component  the connected component of the opacity field d(x) > threshold (on a grid of
             spacing dx, with the cells the shell encloses filled) around the ``seed`` point. An object resting on the ground is joined to
             it by the contact, so the occupied cells are first eroded by ``erode_cells`` (which
             cuts bridges thinner than that), the seed's component is taken, and it is grown
             back by the same number of cells inside the un-eroded occupancy; ``within``
             (lower, upper) optionally bounds the component. Gaussians are assigned by the cell
             of their mean, then the rim the erosion cut off rejoins by a majority vote of each
             Gaussian's nearest neighbours (it only grows).

Closing the static world where an object stood (our choice; the paper restores the scene with
an inpainting model, which RAF does not ship): a capture never saw under or behind the object,
so the static remainder has a hole there. The removed region R (the object's occupied cells,
dilated by ``close_margin_cells``) is closed on the opacity grid before the iso-surface is taken:
 - under: over the columns of R's footprint (along gravity, -z), the height of the static
   surface (the top of its largest connected piece, so floaters do not count) is interpolated
   from the static columns around the footprint (harmonic fill: Jacobi iterations of the 2D
   Laplace equation), and each column gets a patch close_margin_cells + 1 cells thick just
   below that height, which joins the captured surface around it;
 - behind: inside R, the static occupancy is also closed morphologically (dilation then
   erosion by ``close_margin_cells``), which bridges holes in walls behind the object;
 - static pieces inside R that are not joined to the largest static piece are dropped: they are
   the object's rim Gaussians that the selection missed.
The objects' own cells are not emptied: a captured support's iso-surface lies up to a cell above
its Gaussians, so emptying them would leave the object in a mould of itself, a cell deep (the
garden's bear then slid 2.5 cm instead of 18 cm down the lawn). The object starts up to a cell
inside the support instead; the initial-overlap check then stops the build, or with
``scene.resolve_overlap`` (the shipped captured scenes) lifts the object onto the surface
(raf/abstraction/overlap.py).
Footprint Gaussians (the static Gaussians within ``footprint_radius`` of the object's, e.g. the
contact shadow baked into the ground) can be kept in or dropped from the static scene's
rendering (``keep_footprint``); the collision mesh never depends on that choice.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from raf.abstraction.opacity_field import GridSpec, opacity_field, solid_cells
from raf.assets.gaussians import GaussianData
from raf.config import SELECT_KINDS
from raf.errors import AssetError, ConfigError
from raf.kinds import SelectKind


def labels_path(capture_path: str | Path, labels: str = "") -> Path:
    """The label array of a capture: ``labels`` if given, else ``<capture stem>.labels.npy`` beside it."""
    from raf.config import resolve_path

    if labels:
        return resolve_path(labels)
    p = resolve_path(capture_path)
    return p.with_name(p.name.split(".")[0] + ".labels.npy")


def _component(g: GaussianData, sel, device: str, where: str) -> np.ndarray:
    dx = float(sel.dx)
    lo, hi = g.means.min(0), g.means.max(0)
    grid = GridSpec.around(lo, hi, dx, pad_cells=2)
    # a capture is a shell of surface Gaussians: fill what it encloses, so that the object has a
    # solid core that survives the erosion and holds the seed
    occ = solid_cells(opacity_field(g.means, g.covariances(), g.opacities, grid, device) > sel.threshold)
    if sel.within:
        c = grid.centres()
        w_lo, w_hi = np.asarray(sel.within[0]), np.asarray(sel.within[1])
        occ &= np.all((c >= w_lo) & (c <= w_hi), axis=-1)
    seed = np.floor((np.asarray(sel.seed, np.float64) - grid.origin) / dx).astype(int)
    if np.any(seed < 0) or np.any(seed >= grid.shape):
        raise ConfigError(f"{where}.seed: {list(sel.seed)} lies outside the capture ({lo} .. {hi})")
    st = ndimage.generate_binary_structure(3, 3)
    core = ndimage.binary_erosion(occ, st, iterations=sel.erode_cells) if sel.erode_cells > 0 else occ
    lab, _ = ndimage.label(core, st)
    # the seed's cell, or the nearest cell of the eroded occupancy within 3 cells of it
    r = 3
    sl = tuple(slice(max(s - r, 0), s + r + 1) for s in seed)
    window = lab[sl]
    if not window.any():
        raise ConfigError(f"{where}.seed: no occupied cell (d > {sel.threshold}, eroded by {sel.erode_cells}) within "
                          f"{r} cells of {list(sel.seed)}; move the seed into the object or lower erode_cells")
    idx = np.argwhere(window > 0)
    off = np.array([s.start for s in sl])
    nearest = idx[np.argmin(np.linalg.norm(idx + off - seed, axis=1))] + off
    comp = lab == lab[tuple(nearest)]
    if sel.erode_cells > 0:  # grow back inside the occupancy (reconstruction by dilation)
        comp = ndimage.binary_dilation(comp, st, iterations=sel.erode_cells, mask=occ)
    cell = np.clip(np.floor((g.means - grid.origin) / dx).astype(int), 0, np.asarray(grid.shape) - 1)
    sel_mask = comp[cell[:, 0], cell[:, 1], cell[:, 2]]
    return _grow_by_neighbours(g.means.astype(np.float64), sel_mask, rounds=10)


def _grow_by_neighbours(x: np.ndarray, mask: np.ndarray, rounds: int, k: int = 8) -> np.ndarray:
    """Give the erosion's lost rim back: a Gaussian joins when most of its k nearest Gaussians
    are in (repeated ``rounds`` times; it only grows). At a contact the support's surface under
    the object was never captured, so the object's lowest Gaussians have mostly object
    neighbours and rejoin, while the support's Gaussians have mostly support neighbours."""
    _, nb = cKDTree(x).query(x, k=k + 1, workers=-1)  # all cores: 4.3 s on one for 1M
    nb = nb[:, 1:]
    for _ in range(rounds):
        grown = mask | (mask[nb].sum(1) > k // 2)
        if (grown == mask).all():
            break
        mask = grown
    return mask


def select(g: GaussianData, sel, capture_path: str, device: str, where: str) -> np.ndarray:
    """Boolean mask of the Gaussians the selection ``sel`` takes out of capture ``g``."""
    x = g.means.astype(np.float64)
    if sel.kind == SelectKind.BOX:
        return np.all((x >= np.asarray(sel.lower)) & (x <= np.asarray(sel.upper)), axis=1)
    if sel.kind == SelectKind.ELLIPSOID:
        radii = np.asarray(sel.radii, np.float64)
        if np.any(radii <= 0):
            raise ConfigError(f"{where}.radii: {list(sel.radii)}; need three radii > 0")
        return (((x - np.asarray(sel.center)) / radii) ** 2).sum(1) <= 1.0
    if sel.kind == SelectKind.LABELS:
        path = labels_path(capture_path, sel.labels)
        if not path.is_file():
            raise AssetError(f"{where}.labels: label file {path} not found (one integer per Gaussian, .npy)")
        lab = np.load(path, allow_pickle=False)
        if lab.ndim != 1 or len(lab) != len(g) or not np.issubdtype(lab.dtype, np.integer):
            raise AssetError(f"{path}: expected a 1-D integer array of {len(g)} labels (one per Gaussian of the "
                             f"capture), got dtype {lab.dtype} and shape {lab.shape}")
        return np.isin(lab, np.asarray(sel.label, lab.dtype))
    if sel.kind == SelectKind.COMPONENT:
        return _component(g, sel, device, where)
    raise ConfigError(f"{where}.kind: unknown selection '{sel.kind}'; expected one of {list(SELECT_KINDS)}")


@dataclass
class SplitCapture:
    """One capture after splitting: the objects' Gaussians, the static rest, and what is needed
    to close the static world where the objects stood."""

    objects: dict  # name -> GaussianData
    rest: GaussianData
    removed: GaussianData  # all objects' Gaussians (the region to close)
    footprint: np.ndarray  # (len(rest),) bool: rest Gaussians within footprint_radius of an object

    @property
    def counts(self) -> dict:
        """Gaussians per part (the objects, then "static")."""
        return {**{n: len(o) for n, o in self.objects.items()}, "static": len(self.rest)}

    def render_rest(self, keep_footprint: bool) -> GaussianData:
        return self.rest if keep_footprint else self.rest.subset(np.flatnonzero(~self.footprint))


def split_capture(g: GaussianData, selections: dict, capture_path: str, footprint_radius: float, device: str,
                  where: str) -> SplitCapture:
    taken = np.zeros(len(g), np.int32)
    masks = {}
    for name, sel in selections.items():
        m = select(g, sel, capture_path, device, f"{where}.split.{name}")
        if not m.any():
            raise ConfigError(f"{where}.split.{name}: the {sel.kind} selection takes no Gaussian of the capture")
        taken += m
        masks[name] = m
    if np.any(taken > 1):
        raise ConfigError(f"{where}.split: {int((taken > 1).sum())} Gaussians are selected by more than one object; "
                          "selections must not overlap")
    rest_mask = taken == 0
    if not rest_mask.any():
        raise ConfigError(f"{where}.split: the selections take every Gaussian; nothing is left for the static world")
    rest = g.subset(np.flatnonzero(rest_mask))
    removed = g.subset(np.flatnonzero(~rest_mask))
    near = cKDTree(removed.means.astype(np.float64)).query(rest.means.astype(np.float64), k=1,
                                                            distance_upper_bound=footprint_radius, workers=-1)[0]
    objects = {name: g.subset(np.flatnonzero(m)) for name, m in masks.items()}
    return SplitCapture(objects, rest, removed, np.isfinite(near))


def _harmonic_fill(height: np.ndarray, known: np.ndarray, region: np.ndarray, iterations: int = 500) -> np.ndarray:
    """Fill ``height`` inside ``region`` by Jacobi iterations of the 2D Laplace equation, the
    ``known`` cells fixed (a membrane stretched over the ring around the hole)."""
    h = np.where(known, height, height[known].mean() if known.any() else 0.0)
    for _ in range(iterations):
        p = np.pad(h, 1, mode="edge")
        avg = 0.25 * (p[:-2, 1:-1] + p[2:, 1:-1] + p[1:-1, :-2] + p[1:-1, 2:])
        h = np.where(region & ~known, avg, h)
    return h


def close_removed_region(occ: np.ndarray, grid: GridSpec, obj: np.ndarray, margin_cells: int) -> np.ndarray:
    """Occupancy ``occ`` of the static rest with the region under and behind the removed
    objects (their solid occupancy ``obj`` on the same grid) closed, see the module docstring."""
    st = ndimage.generate_binary_structure(3, 3)
    region = ndimage.binary_dilation(obj, st, iterations=margin_cells)
    out = occ.copy()
    # behind: morphological closing of the static occupancy, applied only inside the region
    closed = ndimage.binary_closing(np.pad(occ, margin_cells), st, iterations=margin_cells)
    closed = closed[tuple(slice(margin_cells, -margin_cells) for _ in range(3))]
    out |= closed & region
    # under: per footprint column, a patch of the surrounding surface's interpolated height
    foot = region.any(axis=2)
    ring = ndimage.binary_dilation(foot, iterations=2) & ~foot
    nz = occ.shape[2]
    # the surface is the top of the largest static piece outside the region (floaters ignored)
    lab, n = ndimage.label(occ & ~region, st)
    if n == 0:
        return _drop_leftovers(out, region, st)
    main = lab == (np.argmax(np.bincount(lab.ravel())[1:]) + 1)
    has = main.any(axis=2)
    top = np.where(has, nz - 1 - np.argmax(main[:, :, ::-1], axis=2), -1)
    known = ring & has  # a ring column counts only where it has a surface (not the capture's open edge)
    if known.any():
        h = np.round(_harmonic_fill(top.astype(np.float64), ~foot & has, foot)).astype(int)
        # the patch lies under the object: never above the object's lowest cell in the column
        low = np.where(obj.any(axis=2), np.argmax(obj, axis=2) - 1, nz)
        h = np.minimum(h, low)
        kk = np.arange(nz)[None, None, :]
        # margin_cells + 1 thick, so it overlaps the captured sheet around it and stays off the
        # grid's edge (the iso-surface must close)
        out |= foot[:, :, None] & (kk <= h[:, :, None]) & (kk >= np.maximum(h - margin_cells - 1, 1)[:, :, None])
    return _drop_leftovers(out, region, st)


def _drop_leftovers(occ: np.ndarray, region: np.ndarray, st) -> np.ndarray:
    """Pieces of static occupancy inside the removed region that are not joined to the largest
    static piece: Gaussians of the object the selection missed (a selection is never perfect
    at the object's rim). They would be static lumps inside the object."""
    lab, n = ndimage.label(occ, st)
    if n <= 1:
        return occ
    main = np.argmax(np.bincount(lab.ravel())[1:]) + 1
    stray = np.setdiff1d(np.unique(lab[region]), [0, main])
    return occ & ~np.isin(lab, stray)
