"""Stage 1 for dynamic assets: the unified particle set and the visual cache.

Every dynamic asset becomes a contiguous slice of one :class:`ParticleSet` (host arrays in
SI units, uploaded by the solver that owns them) plus, for 3DGS assets, a
:class:`GaussianCache` holding what recoupling needs: the rest Gaussians, their rest
covariances, and a binding of every Gaussian to the particles that drive it.

Binding (our choice where the paper leaves room): Gaussian j is driven by its K nearest
particles k at rest, with normalised weights w_jk ~ 1/(|X_j - X_k|^2 + (dx/2)^2), through
the first-order expansion of the deformation map about each particle (supplement S3):
    x'_j = sum_k w_jk (x'_k + F'_k (X_j - X_k)),     F'_j = sum_k w_jk F'_k.
It is exact for any affine motion, reproduces the rest state, drives every Gaussian
(none dropped, none frozen) and decouples the Gaussian count from the simulation
resolution, which the accuracy preset sets through dx.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from raf.abstraction.opacity_field import GridSpec, opacity_field, solid_cells
from raf.abstraction.sampling import poisson_disk_in_cells
from raf.assets.gaussians import GaussianData, quat_wxyz_to_matrix
from raf.errors import AssetError


@dataclass
class Material:
    model: str
    density: float
    E: float
    nu: float
    yield_stress: float = 0.0
    viscosity: float = 0.0
    surface_tension: float = 0.0
    speed_of_sound: float = 0.0

    @property
    def mu(self) -> float:
        return self.E / (2.0 * (1.0 + self.nu))

    @property
    def lam(self) -> float:
        return self.E * self.nu / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu))

    @property
    def wave_speed(self) -> float:
        """P-wave speed sqrt((lambda + 2 mu) / rho), the fastest elastic signal (CFL)."""
        return float(np.sqrt((self.lam + 2.0 * self.mu) / self.density))


@dataclass
class GaussianCache:
    """Visual cache of one 3DGS asset (Gaussians already in world coordinates at rest)."""

    gaussians: GaussianData
    cov_rest: np.ndarray  # (G,3,3)
    bind_idx: np.ndarray  # (G,K) global particle indices
    bind_w: np.ndarray  # (G,K) weights summing to 1
    particle_cov_rest: np.ndarray  # (N_asset,3,3): nearest Gaussian's or isotropic


@dataclass
class AssetParticles:
    name: str
    kind: str
    solver: str
    material: Material
    start: int
    count: int
    spacing: float  # (V_p)^(1/3), m
    cache: GaussianCache | None = None
    ghosts: int = 0  # the last ``ghosts`` particles of the asset are ghost particles

    @property
    def real(self) -> slice:
        """The asset's particles without its ghosts (what outputs show)."""
        return slice(self.start, self.start + self.count - self.ghosts)

    @property
    def slice(self) -> slice:
        return slice(self.start, self.start + self.count)


@dataclass
class ParticleSet:
    """Structure of arrays over all dynamic particles (host side, float64 until upload)."""

    x: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    v: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    mass: np.ndarray = field(default_factory=lambda: np.zeros(0))
    volume: np.ndarray = field(default_factory=lambda: np.zeros(0))
    asset_id: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    ghost: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # physics only, never shown or exported
    assets: list[AssetParticles] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.x)

    def add(self, name, kind, solver, material: Material, x, v0, volume_total, cache_fn=None,
            ghosts: np.ndarray | None = None) -> AssetParticles:
        """``ghosts``: positions of ghost particles (density homogenisation); they share the
        asset's volume and mass with its particles and follow them in the arrays."""
        n_real = len(x)
        ng = 0 if ghosts is None else len(ghosts)
        if ng:
            x = np.concatenate([x, ghosts])
        n = len(x)
        vol = np.full(n, volume_total / n)
        start = len(self)
        a = AssetParticles(name, kind, solver, material, start, n, float(vol[0] ** (1 / 3)), ghosts=ng)
        self.ghost = np.concatenate([self.ghost, np.arange(n) >= n_real])
        self.x = np.concatenate([self.x, x])
        self.v = np.concatenate([self.v, np.tile(np.asarray(v0, np.float64), (n, 1))])
        self.volume = np.concatenate([self.volume, vol])
        self.mass = np.concatenate([self.mass, vol * material.density])
        self.asset_id = np.concatenate([self.asset_id, np.full(n, len(self.assets), np.int32)])
        self.assets.append(a)
        if cache_fn is not None:
            a.cache = cache_fn(a)
        return a

    def by_solver(self, solver: str) -> np.ndarray:
        return np.concatenate([np.arange(a.start, a.start + a.count) for a in self.assets if a.solver == solver] or [np.zeros(0, int)])


def interior_cells(gaussians: GaussianData, dx: float, threshold: float, fill: bool, device: str):
    """Occupied cells (d > threshold), plus cells they enclose when ``fill``.

    Returns (mask, grid, field) where ``field`` is d with enclosed cells lifted above the
    threshold, so that "inside" is also defined between cell centres (see below)."""
    lo = gaussians.means.min(0)
    hi = gaussians.means.max(0)
    grid = GridSpec.around(lo, hi, dx, pad_cells=3)
    d = opacity_field(gaussians.means, gaussians.covariances(), gaussians.opacities, grid, device)
    mask = d > threshold
    if fill:
        # a 3DGS capture is a shell of surface Gaussians: fill what the shell encloses
        solid = solid_cells(mask)
        d = np.where(solid & ~mask, d + 2.0 * threshold, d)
        mask = solid
    return mask, grid, d


def _inside_surface(g: GaussianData, mask: np.ndarray, grid: GridSpec, x: np.ndarray) -> np.ndarray | None:
    """For each sample, whether it lies behind the captured surface: on the inner side of the
    plane of its nearest flat Gaussian (normal = axis of the smallest scale, oriented along
    the outward gradient of the smoothed solid mask). None if the asset has no flat Gaussians."""
    scales = g.scales
    srt = np.sort(scales, axis=1)
    flat = (srt[:, 0] < 0.5 * srt[:, 1]) & (g.opacities > 0.2)
    if not flat.any():
        return None
    fi = np.flatnonzero(flat)
    rot = quat_wxyz_to_matrix(g.quats_wxyz[fi])
    normal = rot[np.arange(len(fi)), :, np.argmin(scales[fi], axis=1)]
    smooth = ndimage.gaussian_filter(mask.astype(np.float64), 1.0)
    grad = np.stack(np.gradient(smooth, grid.dx), axis=-1)
    gc = np.clip(np.floor((g.means[fi] - grid.origin) / grid.dx).astype(int), 0, np.asarray(mask.shape) - 1)
    outward = -grad[gc[:, 0], gc[:, 1], gc[:, 2]]
    normal *= np.where(np.sum(normal * outward, axis=1) < 0, -1.0, 1.0)[:, None]
    _, nearest = cKDTree(g.means[fi]).query(x, k=1)
    return np.sum((x - g.means[fi][nearest]) * normal[nearest], axis=1) < 0.0


def particles_from_gaussians(gaussians: GaussianData, dx: float, r_min: float, threshold: float,
                             fill: bool, seed: int, device: str, where: str, ghost_spacing: float = 0.0):
    """Poisson-disk particles in the asset's interior cells; returns (x, V_total, ghosts).

    ``ghost_spacing`` > 0 (density homogenisation, paper supplement): ghost particles fill the
    same interior as a second Poisson-disk set of that spacing, minus those closer than half
    of it to a particle, so particles and ghosts together reach the interacting solver's
    density. ``ghosts`` is None without them.

    Refinement (our choice): the iso-surface of the summed, anti-aliased Gaussians lies up to
    about one cell outside a captured surface, and a cell counts whole when its centre is in,
    so the paper's cell rule overestimates the volume at coarse dx (+50 % for the synthetic
    donut at dx = 1 cm). Samples are therefore kept only behind the surface, i.e. on the
    inner side of their nearest flat (surface) Gaussian, and V_total = (interior cells) dx^3
    times the kept fraction, so V_p = V_total / N and the particle density stay those of
    the cell rule. The volume then converges from below (-9 % at 1 cm, -5 % at 5 mm; see
    tests/test_abstraction.py)."""
    mask, grid, d = interior_cells(gaussians, dx, threshold, fill, device)
    n_cells = int(mask.sum())
    if n_cells == 0:
        raise AssetError(f"{where}: no grid cell of spacing {dx} m has opacity above the threshold "
                         f"{threshold} (max d(x) = {d.max():.3g}); lower opacity_threshold or dx")
    x = poisson_disk_in_cells(mask, grid.origin, dx, r_min, seed=seed)
    keep = _inside_surface(gaussians, mask, grid, x)
    if keep is None:  # no surface Gaussians (a volumetric asset): the cell rule alone
        keep = np.ones(len(x), bool)
    if not keep.any():
        raise AssetError(f"{where}: no particle sample lies behind the asset's surface Gaussians at dx={dx}")
    x, vtot = x[keep], n_cells * dx**3 * keep.mean()
    ghosts = None
    if ghost_spacing > 0:
        xg = poisson_disk_in_cells(mask, grid.origin, dx, ghost_spacing, seed=seed + 1000)
        inside = _inside_surface(gaussians, mask, grid, xg)
        xg = xg if inside is None else xg[inside]
        far = cKDTree(x).query(xg, k=1)[0] >= 0.5 * ghost_spacing
        ghosts = xg[far]
    return x, vtot, ghosts


def particles_in_box(size, dx: float, r_min: float, seed: int):
    """Poisson-disk particles filling an axis-aligned box centred at the origin."""
    size = np.asarray(size, np.float64)
    shape = tuple(int(s) for s in np.maximum(np.round(size / dx), 1))
    mask = np.ones(shape, bool)
    origin = -0.5 * np.asarray(shape) * dx
    x = poisson_disk_in_cells(mask, origin, dx, r_min, seed=seed)
    return x, float(np.prod(shape) * dx**3)


def bind_gaussians(gaussians: GaussianData, particle_x: np.ndarray, particle_offset: int, k: int,
                   dx: float, rest_covariance: str, spacing: float) -> GaussianCache:
    tree = cKDTree(particle_x)
    k = min(k, len(particle_x))
    dist, idx = tree.query(gaussians.means.astype(np.float64), k=k, workers=-1)
    dist, idx = dist.reshape(len(gaussians), k), idx.reshape(len(gaussians), k)
    w = 1.0 / (dist**2 + (0.5 * dx) ** 2)
    w /= w.sum(1, keepdims=True)
    cov = gaussians.covariances()
    if rest_covariance == "nearest":
        _, gi = cKDTree(gaussians.means.astype(np.float64)).query(particle_x, k=1)
        pcov = cov[gi]
    else:
        r_p = (3.0 / (4.0 * np.pi)) ** (1 / 3) * spacing  # radius of a sphere of volume V_p
        pcov = np.tile(np.eye(3) * r_p**2, (len(particle_x), 1, 1))
    return GaussianCache(gaussians, cov, (idx + particle_offset).astype(np.int32), w.astype(np.float32), pcov)
