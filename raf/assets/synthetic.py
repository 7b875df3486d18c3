"""Synthetic 3DGS assets made from meshes, so RAF ships its default scene without outside files.

A trained 3DGS capture is mostly flat, opaque Gaussians on the surface plus a few larger,
fainter ones inside. :func:`gaussians_from_mesh` imitates that: surface Gaussians are
flattened along the surface normal (thin axis = local z, rotated onto the normal),
interior Gaussians are isotropic and faint, colours come from a per-asset paint function,
and a small random view-dependent part (SH degree >= 1) exercises SH rotation.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import trimesh

from raf.assets.gaussians import SH_C0, GaussianData, matrix_to_quat_wxyz, quat_wxyz_to_matrix


def _frames_from_normals(n: np.ndarray) -> np.ndarray:
    """Rotation matrices whose third column is the unit normal n."""
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    t1 = np.cross(helper, n)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2, n], axis=2)


def gaussians_from_mesh(
    mesh: trimesh.Trimesh,
    n_surface: int,
    n_interior: int,
    paint: Callable[[np.ndarray, np.ndarray], np.ndarray],
    sh_degree: int = 1,
    seed: int = 0,
) -> GaussianData:
    """Gaussians on and inside a watertight mesh. ``paint(points, normals) -> rgb in [0,1]``."""
    rng = np.random.default_rng(seed)
    surf, face = trimesh.sample.sample_surface(mesh, n_surface, seed=seed)
    normals = mesh.face_normals[face]
    s = 1.3 * np.sqrt(mesh.area / (np.pi * n_surface))  # discs of this radius cover the surface
    scales = np.column_stack([np.full(n_surface, s), np.full(n_surface, s), np.full(n_surface, 0.15 * s)])
    scales *= rng.uniform(0.8, 1.2, size=(n_surface, 1))
    rot = _frames_from_normals(normals)
    opac = rng.uniform(0.85, 0.99, n_surface)

    inner = np.zeros((0, 3))
    if n_interior > 0:
        lo, hi = mesh.bounds
        cand = rng.uniform(lo, hi, size=(n_interior * 4, 3))
        from raf.geometry import StaticWorld  # wp.Mesh sign query: no rtree needed

        inside = StaticWorld(mesh, "cpu").query(cand)[0] < 0
        inner = cand[inside][:n_interior]
    ni = len(inner)
    si = (mesh.volume / max(ni, 1)) ** (1 / 3) * 0.6
    means = np.concatenate([surf, inner])
    all_scales = np.concatenate([scales, np.full((ni, 3), si)])
    quats = np.concatenate([matrix_to_quat_wxyz(rot), np.tile([1.0, 0, 0, 0], (ni, 1))])
    opacities = np.concatenate([opac, rng.uniform(0.2, 0.4, ni)])
    all_normals = np.concatenate([normals, np.zeros((ni, 3))])
    rgb = np.clip(paint(means, all_normals), 0.0, 1.0)
    sh_dc = (rgb - 0.5) / SH_C0
    k = (sh_degree + 1) ** 2 - 1
    sh_rest = rng.normal(scale=0.05, size=(len(means), k, 3))
    return GaussianData.from_activated(means, all_scales, quats, opacities, sh_dc, sh_rest)


def donut(seed: int = 0, n_surface: int = 12000, n_interior: int = 1500) -> GaussianData:
    """A glazed donut: torus of outer diameter 0.20 m and height 0.06 m (about the size of the
    real capture in ../shared/assets/donut), dough below, pink icing with sprinkles on top.
    Its lowest point is at z = 0, centred on the z axis."""
    mesh = trimesh.creation.torus(major_radius=0.07, minor_radius=0.03, major_sections=64, minor_sections=32)
    mesh.apply_translation([0, 0, 0.03])
    rng = np.random.default_rng(seed + 1)

    def paint(p, n):
        dough = np.array([0.78, 0.55, 0.30])
        icing = np.array([0.93, 0.45, 0.62])
        top = (p[:, 2] > 0.036) & (n[:, 2] > -0.2)
        c = np.where(top[:, None], icing, dough) * rng.uniform(0.9, 1.05, (len(p), 1))
        sprinkle = top & (rng.random(len(p)) < 0.04)
        palette = np.array([[1, 1, 1], [0.2, 0.6, 1.0], [1.0, 0.9, 0.2], [0.3, 0.9, 0.4]])
        c[sprinkle] = palette[rng.integers(0, 4, sprinkle.sum())]
        return c

    return gaussians_from_mesh(mesh, n_surface, n_interior, paint, sh_degree=1, seed=seed)


def sphere(seed: int = 0, radius: float = 0.05, n_surface: int = 3000, n_interior: int = 400) -> GaussianData:
    """A grey ball of the given radius centred at the origin (small test asset)."""
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    return gaussians_from_mesh(mesh, n_surface, n_interior, lambda p, n: np.full((len(p), 3), 0.6), sh_degree=1, seed=seed)


def tabletop(seed: int = 0, n_surface: int = 60000) -> GaussianData:
    """A 'captured' wooden slab 0.6 x 0.6 x 0.04 m with its top at z = 0, as a static-world capture."""
    mesh = trimesh.creation.box(extents=[0.6, 0.6, 0.04])
    mesh.apply_translation([0, 0, -0.02])
    return gaussians_from_mesh(mesh, n_surface, 0, lambda p, n: np.tile([0.55, 0.38, 0.22], (len(p), 1)), sh_degree=0, seed=seed)


def basket(seed: int = 0, n_surface: int = 80000) -> GaussianData:
    """A 'captured' wicker basket: the shipped bowl (assets/meshes/bowl.obj) scaled 1.4x, rim radius
    0.14 m, 0.112 m tall, 17 mm walls, its foot at z = 0; surface Gaussians only, as a capture has."""
    from raf.assets.meshes import read_mesh
    from raf.config import PROJECT_ROOT

    mesh = read_mesh(PROJECT_ROOT / "assets" / "meshes" / "bowl.obj")
    mesh.apply_scale(1.4)

    def paint(p, n):
        # a woven look: light and dark straw in bands around and up the basket
        ang = np.arctan2(p[:, 1], p[:, 0])
        weave = (np.sin(24 * ang) * np.sin(160 * p[:, 2]) > 0)[:, None]
        return np.where(weave, [0.78, 0.62, 0.36], [0.58, 0.42, 0.22])

    return gaussians_from_mesh(mesh, n_surface, 0, paint, sh_degree=0, seed=seed)


def _warp_asset(name: str) -> trimesh.Trimesh:
    """A mesh of warp-lang's examples/assets (USD, read with usd-core)."""
    from pathlib import Path

    import warp as wp

    from raf.assets.meshes import read_mesh

    return read_mesh(Path(wp.__file__).parent / "examples" / "assets" / name)


def statue(seed: int = 0, n_surface: int = 80000) -> GaussianData:
    """A 'captured' stone statue: the Stanford bunny that warp-lang ships (examples/assets/bunny.usd)
    scaled to 0.30 m tall, centred on the z axis, standing at z = 0; surface Gaussians only."""
    mesh = _warp_asset("bunny.usd")
    lo, hi = mesh.bounds
    mesh.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    mesh.apply_scale(0.30 / (hi[2] - lo[2]))
    rng = np.random.default_rng(seed + 2)

    def paint(p, n):  # weathered marble: grey with darker streaks and a little noise
        streak = 0.08 * np.sin(90 * p[:, 0] + 40 * p[:, 2])[:, None]
        return np.clip(np.array([0.74, 0.73, 0.70]) + streak + rng.normal(0, 0.02, (len(p), 1)), 0, 1)

    return gaussians_from_mesh(mesh, n_surface, 0, paint, sh_degree=1, seed=seed)


GARDEN_SLOPE_DEG = 12.0  # the garden's ground falls along +x at this angle
GARDEN_BEAR_AT = (-0.30, 0.0)  # where the bear stands (x, y), m
GARDEN_LABELS = {"ground": 0, "rocks": 1, "bear": 2, "floaters": 3}


def garden_ground_z(x, y):
    """Height of the garden's ground: a 12 degree slope falling along +x with gentle bumps."""
    return -np.tan(np.radians(GARDEN_SLOPE_DEG)) * x + 0.003 * np.sin(9.0 * x) * np.cos(7.0 * y)


def garden_capture(seed: int = 0, density: float = 1.0) -> tuple[GaussianData, np.ndarray]:
    """A 'captured' garden and its per-Gaussian labels (GARDEN_LABELS): a 1.2 x 0.6 m sloped lawn,
    a bed of rocks at its foot (warp-lang's examples/assets/rocks.usd, 0.30 m across) and a bear
    (warp-lang's bear.usd, 0.20 m long, 0.11 m tall) standing on the slope at GARDEN_BEAR_AT, facing
    downhill. Made to look like a capture rather than clean meshes: surface Gaussians only, none
    where the camera could not see (the lawn under the bear and the rocks below the lawn), normal
    jitter of 1 mm, colour noise, and faint floaters in the air. ``density`` multiplies every
    part's Gaussian count (92k at 1; about 1M at 11, for the large-capture benchmark)."""
    rng = np.random.default_rng(seed + 7)
    # the lawn: a height-field sheet, seen from above only
    nx, ny = 121, 61
    gx, gy = np.meshgrid(np.linspace(-0.6, 0.6, nx), np.linspace(-0.3, 0.3, ny), indexing="ij")
    verts = np.column_stack([gx.ravel(), gy.ravel(), garden_ground_z(gx, gy).ravel()])
    ids = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = ids[:-1, :-1].ravel(), ids[1:, :-1].ravel(), ids[1:, 1:].ravel(), ids[:-1, 1:].ravel()
    lawn = trimesh.Trimesh(verts, np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])]), process=False)

    def grass(p, n):
        tone = 0.08 * np.sin(40 * p[:, 0]) * np.cos(33 * p[:, 1])
        return np.clip(np.array([0.28, 0.52, 0.20]) + tone[:, None] + rng.normal(0, 0.04, (len(p), 3)), 0, 1)

    ground = gaussians_from_mesh(lawn, int(60000 * density), 0, grass, sh_degree=1, seed=seed)
    # the rocks: placed at the foot of the slope, sunk so that their base lies below the lawn
    rocks_mesh = _warp_asset("rocks.usd")
    rocks_mesh.apply_scale(0.008)
    lo, hi = rocks_mesh.bounds
    rocks_mesh.apply_translation([0.42 - (lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, garden_ground_z(0.57, 0.0) - lo[2]])
    rocks = gaussians_from_mesh(rocks_mesh, int(30000 * density), 0, lambda p, n: np.clip(
        np.array([0.52, 0.50, 0.47]) + rng.normal(0, 0.05, (len(p), 1)), 0, 1), sh_degree=1, seed=seed + 1)
    rocks = rocks.subset(np.flatnonzero(rocks.means[:, 2] > garden_ground_z(rocks.means[:, 0], rocks.means[:, 1])))
    # the bear: turned to face downhill (+x), tilted onto the slope, its feet on the lawn
    bear_mesh = _warp_asset("bear.usd")
    bear_mesh.apply_scale(0.02)
    lo, hi = bear_mesh.bounds
    bear_mesh.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    bear_mesh.apply_transform(trimesh.transformations.rotation_matrix(np.radians(-90.0), [0, 0, 1]))
    bear_mesh.apply_transform(trimesh.transformations.rotation_matrix(np.radians(GARDEN_SLOPE_DEG), [0, 1, 0]))
    bx, by = GARDEN_BEAR_AT
    # rest the lowest foot on the lawn (the bumps are 3 mm: sample the lawn under the feet)
    v = bear_mesh.vertices
    lift = np.max(garden_ground_z(v[:, 0] + bx, v[:, 1] + by) - v[:, 2])
    bear_mesh.apply_translation([bx, by, lift + 0.001])

    def fur(p, n):
        return np.clip(np.array([0.45, 0.30, 0.17]) + rng.normal(0, 0.04, (len(p), 1)), 0, 1)

    bear = gaussians_from_mesh(bear_mesh, int(20000 * density), 0, fur, sh_degree=1, seed=seed + 2)
    # the camera never saw the lawn under the bear: drop the lawn Gaussians inside its footprint
    from scipy.spatial import Delaunay

    foot = Delaunay(bear_mesh.vertices[:, :2])
    ground = ground.subset(np.flatnonzero(foot.find_simplex(ground.means[:, :2]) < 0))
    # capture noise: surface Gaussians jittered along their normals by about 1 mm
    parts = [ground, rocks, bear]
    for p in parts:
        rot = quat_wxyz_to_matrix(p.rotations_wxyz)
        p.means[:] = p.means + (rot[:, :, 2] * rng.normal(0, 0.001, (len(p), 1))).astype(np.float32)
    # floaters: faint, large Gaussians in the air above the garden
    nf = int(1500 * density)
    fx = rng.uniform([-0.6, -0.3, 0.0], [0.6, 0.3, 0.25], (nf, 3))
    fx[:, 2] += garden_ground_z(fx[:, 0], fx[:, 1]) + 0.02
    floaters = GaussianData.from_activated(fx, rng.uniform(0.004, 0.012, (nf, 3)), np.tile([1.0, 0, 0, 0], (nf, 1)),
                                           rng.uniform(0.02, 0.12, nf), (rng.uniform(0.3, 0.8, (nf, 3)) - 0.5) / SH_C0,
                                           np.zeros((nf, 3, 3)))
    parts.append(floaters)
    labels = np.concatenate([np.full(len(p), GARDEN_LABELS[k], np.int32)
                             for p, k in zip(parts, ["ground", "rocks", "bear", "floaters"])])
    return GaussianData.concatenate(parts), labels


def garden(seed: int = 0) -> GaussianData:
    return garden_capture(seed)[0]


SYNTHETIC: dict[str, Callable[..., GaussianData]] = {"donut": donut, "sphere": sphere, "tabletop": tabletop,
                                                      "basket": basket, "statue": statue, "garden": garden}


def load_gaussian_source(source: str, seed: int = 0) -> GaussianData:
    """``synthetic:<name>`` or a path to a 3DGS file (.ply, .compressed.ply, .spz, .splat; by content).
    Several sources joined by ``+`` are one capture holding all of them (e.g. an object capture
    placed on a captured table: ``donut.ply+synthetic:tabletop``)."""
    if "+" in source:
        return GaussianData.concatenate([load_gaussian_source(s, seed) for s in source.split("+")])
    if source.startswith("synthetic:"):
        return SYNTHETIC[source.split(":", 1)[1]](seed=seed)
    from raf.assets.splat_formats import read_gaussians
    from raf.config import resolve_path

    return read_gaussians(resolve_path(source))
