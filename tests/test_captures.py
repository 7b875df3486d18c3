"""Splitting a scene capture into dynamic objects and a closed static world."""

import numpy as np
import pytest
from omegaconf import open_dict
from scipy.spatial import Delaunay

from raf.abstraction.segmentation import split_capture
from raf.abstraction.static_world import extract_mesh_from_gaussians
from raf.geometry import StaticWorld
from raf.assets.gaussians import write_gaussian_ply
from raf.assets.synthetic import GARDEN_LABELS, garden_capture, garden_ground_z
from raf.config import SelectConfig
from raf.errors import AssetError, ConfigError

BEAR = GARDEN_LABELS["bear"]


@pytest.fixture(scope="module")
def garden():
    return garden_capture(0)


def rows(g):
    """Each Gaussian as one row of all its stored values (to compare sets of Gaussians)."""
    return np.concatenate([g.means, g.log_scales, g.quats_wxyz, g.opacity_logit[:, None], g.sh_dc,
                           g.sh_rest.reshape(len(g), -1)], axis=1)


def sorted_rows(g):
    r = rows(g)
    return r[np.lexsort(r.T[::-1])]


def selections(tmp_path, g, labels):
    path = tmp_path / "garden.ply"
    write_gaussian_ply(path, g)
    np.save(tmp_path / "garden.labels.npy", labels)
    return str(path), {
        "box": SelectConfig(kind="box", lower=[-0.42, -0.08, 0.03], upper=[-0.18, 0.08, 0.2]),
        "ellipsoid": SelectConfig(kind="ellipsoid", center=[-0.3, 0.0, 0.11], radii=[0.12, 0.07, 0.08]),
        "labels": SelectConfig(kind="labels", label=[BEAR]),
        "component": SelectConfig(kind="component", seed=[-0.3, 0.0, 0.12], threshold=0.3, dx=0.01, erode_cells=1),
    }


@pytest.mark.parametrize("kind", ["box", "ellipsoid", "labels", "component"])
def test_split_conserves_gaussians(tmp_path, garden, kind):
    """selected + remaining = original, none duplicated and none lost, for every selection kind."""
    g, labels = garden
    path, sel = selections(tmp_path, g, labels)
    sp = split_capture(g, {"bear": sel[kind]}, path, 0.01, "cpu", "scene.static.garden")
    assert len(sp.objects["bear"]) + len(sp.rest) == len(g) and len(sp.objects["bear"]) > 0
    from raf.assets.gaussians import GaussianData

    both = GaussianData.concatenate([sp.objects["bear"], sp.rest])
    assert np.array_equal(sorted_rows(both), sorted_rows(g))  # the same multiset of Gaussians
    assert len(np.unique(rows(g), axis=0)) == len(g)  # (so equal multisets mean nothing duplicated)


def test_label_selection_is_exact_and_component_finds_the_bear(tmp_path, garden):
    g, labels = garden
    path, sel = selections(tmp_path, g, labels)
    lab = split_capture(g, {"bear": sel["labels"]}, path, 0.01, "cpu", "x").objects["bear"]
    assert np.array_equal(sorted_rows(lab), sorted_rows(g.subset(np.flatnonzero(labels == BEAR))))
    # the automatic component selection: measured 94.3 % of the bear's Gaussians (the rest lie in
    # its feet, within 2 cm of the lawn, where erosion cut the contact) and 99 of the other 72k
    comp = split_capture(g, {"bear": sel["component"]}, path, 0.01, "cpu", "x").objects["bear"]
    got = np.isin(rows(g).view([("", rows(g).dtype)] * rows(g).shape[1]).ravel(),
                  rows(comp).view([("", rows(comp).dtype)] * rows(comp).shape[1]).ravel())
    assert (got & (labels == BEAR)).sum() >= 0.90 * (labels == BEAR).sum()
    assert (got & (labels != BEAR)).sum() <= 0.005 * (labels != BEAR).sum()


def test_closed_static_mesh_is_watertight_and_covers_the_removed_region(garden):
    """Probe vertical lines through the bear's footprint: with the closure every line meets the
    static mesh within 3 cm of the true lawn; without it the lawn has a hole there (the capture
    never saw under the bear), and the probes find it."""
    g, labels = garden
    sel = SelectConfig(kind="labels", label=[BEAR])
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        write_gaussian_ply(Path(d) / "garden.ply", g)
        np.save(Path(d) / "garden.labels.npy", labels)
        sp = split_capture(g, {"bear": sel}, str(Path(d) / "garden.ply"), 0.01, "cpu", "x")
    bear = sp.objects["bear"].means
    foot = Delaunay(bear[:, :2])
    xy = np.random.default_rng(0).uniform(bear[:, :2].min(0), bear[:, :2].max(0), (600, 2))
    xy = xy[foot.find_simplex(xy) >= 0]
    zs = np.arange(0.03, -0.05, -0.002)
    lawn = garden_ground_z(xy[:, 0], xy[:, 1])
    pts = np.concatenate([np.column_stack([xy, lawn + z]) for z in zs])
    covered = {}
    for closed in (False, True):
        mesh = extract_mesh_from_gaussians(sp.rest, 0.01, 0.15, "cpu", "x", sp.removed if closed else None)
        assert mesh.is_watertight
        sdf = StaticWorld(mesh, "cpu").query(pts, max_dist=1.0)[0].reshape(len(zs), len(xy))
        covered[closed] = (sdf < 0).any(0).mean()
        if closed:
            # the bear starts at most a cell (1 cm) inside: the lawn's iso-surface lies up to a
            # cell above its Gaussians (measured: 8.5 mm at most, 0.3 % of its Gaussians past 5 mm)
            d = StaticWorld(mesh, "cpu").query(bear, max_dist=1.0)[0]
            assert d.min() > -0.01 and (d < -0.005).mean() < 0.01
    assert covered[True] == 1.0
    assert covered[False] < 0.9  # measured 0.70 with the label selection's exact split


def test_footprint_is_kept_or_dropped_from_the_static_rendering(compose_cfg):
    from raf.engine.build import build_world

    w = {}
    for keep in (False, True):
        cfg = compose_cfg(["scene=bear_in_garden", "accuracy=draft", f"scene.static.garden.keep_footprint={keep}"])
        w[keep] = build_world(cfg, log=lambda *_: None)
    sp = w[True].captures["garden"]
    n_foot = int(sp.footprint.sum())
    assert n_foot > 100  # the lawn around the bear's feet
    assert len(w[True].static_renderings()["garden"]) == len(sp.rest)
    assert len(w[False].static_renderings()["garden"]) == len(sp.rest) - n_foot
    # the collision mesh does not depend on the rendering choice
    assert np.allclose(w[True].static_mesh.bounds, w[False].static_mesh.bounds)
    assert len(w[True].static_mesh.faces) == len(w[False].static_mesh.faces)


def test_bad_selections_are_named(tmp_path, garden, compose_cfg):
    g, labels = garden
    path = tmp_path / "garden.ply"
    write_gaussian_ply(path, g)
    np.save(tmp_path / "garden.labels.npy", labels[:-5])
    with pytest.raises(AssetError, match=r"garden.labels.npy: expected a 1-D integer array of 92155"):
        split_capture(g, {"bear": SelectConfig(kind="labels", label=[BEAR])}, str(path), 0.01, "cpu", "s")
    with pytest.raises(ConfigError, match=r"s.split.bear.seed: .* lies outside the capture"):
        split_capture(g, {"bear": SelectConfig(kind="component", seed=[5.0, 0, 0])}, str(path), 0.01, "cpu", "s")
    with pytest.raises(ConfigError, match="more than one object"):
        split_capture(g, {"a": SelectConfig(kind="box", lower=[-1, -1, -1], upper=[0, 1, 1]),
                          "b": SelectConfig(kind="box", lower=[-0.1, -1, -1], upper=[1, 1, 1])}, str(path), 0.01, "cpu", "s")
    from raf.config import validate

    cfg = compose_cfg(["scene=bear_in_garden", "accuracy=draft", "scene.static.garden.split.bear.kind=lasso"])
    with pytest.raises(ConfigError, match=r"scene.static.garden.split.bear.kind: unknown selection 'lasso'"):
        validate(cfg)
    cfg = compose_cfg(["scene=bear_in_garden", "accuracy=draft", "scene.dynamic.bear.transform.position=[0,0,1]"])
    with pytest.raises(ConfigError, match=r"scene.dynamic.bear.transform: an object split out of a capture"):
        validate(cfg)
    cfg = compose_cfg(["scene=bear_in_garden", "accuracy=draft"])
    with open_dict(cfg):
        cfg.scene.dynamic.bear.source = "capture:nowhere"
    with pytest.raises(ConfigError, match=r"scene.dynamic.bear.source: 'capture:nowhere' needs a static gaussians"):
        validate(cfg)
