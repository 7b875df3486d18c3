"""Shared test helpers: Hydra composition of RAF configs and tiny CPU scenes.

Warp caches compiled kernels on disk, so every kernel variant compiles once per machine;
test scenes keep to a few thousand particles so the suite stays within minutes on 2 cores.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import warp as wp

wp.config.quiet = True

ROOT = Path(__file__).resolve().parent.parent
CONF = ROOT / "conf"
SHARED_DONUT = ROOT.parent / "shared" / "assets" / "donut" / "donut.ply"


def compose(overrides=()):
    from hydra import compose as hcompose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from raf.config import register_configs

    register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return hcompose(config_name="config", overrides=list(overrides))


@pytest.fixture
def compose_cfg():
    return compose


@pytest.fixture
def real_donut():
    if not SHARED_DONUT.is_file():
        pytest.skip(f"real 3DGS donut not present at {SHARED_DONUT} (it lives in ../shared, outside the project)")
    return SHARED_DONUT
