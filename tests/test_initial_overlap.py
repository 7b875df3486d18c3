"""Assets that start inside the static world or inside each other are found at build
(raf/abstraction/overlap.py): a ConfigError with the depth and the offset that clears it, or,
with scene.resolve_overlap, the asset moved by that offset."""

import re

import numpy as np
import pytest
from omegaconf import OmegaConf, open_dict

from raf.config import DynamicAssetConfig, TransformConfig
from raf.errors import ConfigError
from raf.engine.build import build_world

TOL = 0.002  # scene.overlap_tolerance's default, m


def deepest(world, name: str) -> float:
    """How deep (m) an asset's particles reach into the collider, measured here from the collider's SDF."""
    a = next(a for a in world.particles.assets if a.name == name)
    sdf, _, _ = world.collider_world.query(world.particles.x[a.slice], max_dist=1.0)
    return float(-sdf.min())


def test_an_asset_started_inside_the_table_is_an_error_with_the_clearing_offset(compose_cfg):
    # gs_drop's plate top is at z = 0.3115 m; the donut's lowest point is its origin: placed at
    # z = 0.295 its bottom is 16.5 mm inside the plate
    cfg = compose_cfg(["accuracy=draft", "scene.dynamic.donut.transform.position=[0,0,0.295]"])
    with pytest.raises(ConfigError) as ei:
        build_world(cfg, log=lambda *_: None)
    msg = str(ei.value)
    assert re.match(r"scene.dynamic.donut: starts inside M_static: (particles|visible Gaussian centres) up to ", msg)
    depth_mm = float(re.search(r"up to ([0-9.]+) mm deep", msg).group(1))
    offset = [float(v) for v in re.search(r"moving it by \[([^\]]+)\] m", msg).group(1).split(",")]
    # the bottom is 16.5 mm in; its Gaussians and the particles under the sampled surface lie a
    # little above or below that
    assert 10.0 < depth_mm < 20.0 and offset[0] == offset[1] == 0.0 and offset[2] > depth_mm * 1e-3 - TOL
    # the offset it names does clear it: moved by it, the donut builds and is at most TOL deep
    moved = compose_cfg(["accuracy=draft", f"scene.dynamic.donut.transform.position=[0,0,{0.295 + offset[2]}]"])
    w = build_world(moved, log=lambda *_: None)
    assert deepest(w, "donut") <= TOL + 1e-6


def test_resolve_overlap_moves_the_asset_out_and_says_so(compose_cfg):
    cfg = compose_cfg(["accuracy=draft", "scene.dynamic.donut.transform.position=[0,0,0.295]", "scene.resolve_overlap=true"])
    said = []
    w = build_world(cfg, log=said.append)
    assert any("donut: started inside M_static" in s and "scene.resolve_overlap" in s for s in said)
    assert deepest(w, "donut") <= TOL + 1e-6
    # the Gaussians moved with their particles: the visual cache still sits on them
    a = w.particles.assets[0]
    g = a.cache.gaussians.means
    assert abs(float(np.median(g[:, 2])) - float(np.median(w.particles.x[a.real][:, 2]))) < 0.01


def test_two_assets_that_overlap_are_an_error(compose_cfg):
    cfg = compose_cfg(["scene=block_drop", "accuracy=draft"])
    with open_dict(cfg.scene.dynamic):
        cfg.scene.dynamic["block2"] = OmegaConf.structured(DynamicAssetConfig(
            kind="box", size=[0.05, 0.05, 0.05], transform=TransformConfig(position=[0.03, 0.0, 0.15])))
    with pytest.raises(ConfigError, match=r"scene.dynamic.block2: starts inside M_static or another asset: particles up "
                                          r"to [0-9.]+ mm deep"):
        build_world(cfg, log=lambda *_: None)
    cfg.scene.dynamic.block2.transform.position = [0.0, 0.0, 0.23]  # 1 cm above the block's top: clear
    build_world(cfg, log=lambda *_: None)


@pytest.mark.slow
# every shipped scene with particle assets (fruits_in_basket and robot_arm_cube have none)
@pytest.mark.parametrize("scene", ["gs_drop", "block_drop", "sauce_on_donut", "fluid_in_bowl", "stir_in_bowl",
                                   "cloth_on_statue", "bear_in_garden", "donut_split"])
def test_shipped_scenes_start_with_no_overlap(compose_cfg, scene):
    from tests.conftest import SHARED_DONUT

    if scene == "donut_split" and not SHARED_DONUT.is_file():
        pytest.skip(f"real 3DGS donut not present at {SHARED_DONUT}")
    w = build_world(compose_cfg([f"scene={scene}", "accuracy=draft"]), log=lambda *_: None)
    for a in w.particles.assets:
        if a.name not in w.nozzles and w.collider_world is not None:
            assert deepest(w, a.name) <= TOL + 1e-6, a.name
