"""Stage 1 for 3DGS assets: Poisson-disk particles, volumes, masses, and the Gaussian binding."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from raf.abstraction.particles import bind_gaussians, interior_cells, particles_from_gaussians
from raf.abstraction.sampling import poisson_disk_in_cells
from raf.assets.synthetic import donut, sphere


def test_poisson_disk_min_distance_and_inside():
    rng = np.random.default_rng(0)
    mask = rng.random((12, 10, 8)) < 0.6
    dx, r = 0.01, 0.005
    x = poisson_disk_in_cells(mask, [0.1, 0.2, 0.3], dx, r, seed=1)
    d, _ = cKDTree(x).query(x, k=2)
    assert d[:, 1].min() >= r * (1 - 1e-5)  # float32 candidates
    cell = np.floor((x - [0.1, 0.2, 0.3]) / dx + 1e-6).astype(int)
    assert mask[tuple(cell.T)].all()
    # near saturation: random sequential addition of spheres of diameter r reaches about
    # 0.38 packing fraction (Torquato 2006), i.e. ~5.8 per dx^3 at r = dx/2; 8 trials get > 4
    assert len(x) / mask.sum() > 4.0


@pytest.mark.parametrize("asset,true_v", [
    (lambda: sphere(radius=0.05, n_surface=6000, n_interior=800), 4 / 3 * np.pi * 0.05**3),
    (donut, 2 * np.pi**2 * 0.07 * 0.03**2),  # torus: 2 pi^2 R r^2
])
def test_volume_converges_with_dx(asset, true_v):
    """V_total approaches the asset's true (mesh) volume as dx shrinks; measured -9 % / -5 %
    at dx = 1 cm / 5 mm for both, so 15 % and 8 % leave room for sampling noise."""
    g = asset()
    errs = []
    for dx in (0.01, 0.005):
        _, vtot, _ = particles_from_gaussians(g, dx, 0.5 * dx, 0.3, True, 0, "cpu", "test")
        errs.append(abs(vtot - true_v) / true_v)
    assert errs[1] < errs[0]
    assert errs[0] < 0.15 and errs[1] < 0.08


def test_cell_rule_alone_overestimates_the_volume():
    """Why the surface-side refinement exists: the paper's cell count alone is +50 % here."""
    g = donut()
    mask, _, _ = interior_cells(g, 0.01, 0.3, True, "cpu")
    assert mask.sum() * 0.01**3 > 1.3 * 2 * np.pi**2 * 0.07 * 0.03**2


def test_particle_volume_mass_and_binding():
    g = donut(n_surface=4000, n_interior=500)
    dx = 0.015
    x, vtot, _ = particles_from_gaussians(g, dx, 0.5 * dx, 0.3, True, 0, "cpu", "test")
    n = len(x)
    # V_total = interior cells * dx^3, times the fraction of samples kept behind the surface
    mask, _, _ = interior_cells(g, dx, 0.3, True, "cpu")
    assert 0.3 * mask.sum() * dx**3 < vtot <= mask.sum() * dx**3
    # same particle density as the cell rule: N / V_total equals samples per interior volume
    # (Poisson-disk at r = dx/2 packs about 5 per dx^3)
    assert 4.0 < n / (vtot / dx**3) < 6.5
    cache = bind_gaussians(g, x, 0, 8, dx, "nearest", (vtot / n) ** (1 / 3))
    # every Gaussian is bound to particles with weights that sum to one: none dropped
    assert cache.bind_idx.shape == (len(g), 8)
    assert np.allclose(cache.bind_w.sum(1), 1.0, atol=1e-6)
    assert cache.bind_idx.min() >= 0 and cache.bind_idx.max() < n
    # particles' rest covariance comes from the nearest Gaussian
    _, gi = cKDTree(g.means).query(x[:5])
    assert np.allclose(cache.particle_cov_rest[:5], g.covariances()[gi])


def test_gaussian_count_independent_of_simulation_resolution():
    g = donut(n_surface=4000, n_interior=500)
    counts = []
    for dx in (0.02, 0.012):
        x, _, _ = particles_from_gaussians(g, dx, 0.5 * dx, 0.3, True, 0, "cpu", "test")
        cache = bind_gaussians(g, x, 0, 8, dx, "nearest", dx)
        counts.append((len(x), len(cache.bind_idx)))
    assert counts[0][0] < counts[1][0]  # resolution sets the particle count ...
    assert counts[0][1] == counts[1][1] == len(g)  # ... never the Gaussian count
