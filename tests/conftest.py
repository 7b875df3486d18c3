"""Shared test helpers: Hydra composition of RAF configs and tiny CPU scenes.

Warp caches compiled kernels on disk, so every kernel variant compiles once per machine;
test scenes keep to a few thousand particles so the suite stays within minutes on 2 cores.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import warp as wp

from raf.config import compose

wp.config.quiet = True

ROOT = Path(__file__).resolve().parent.parent
SHARED_DONUT = ROOT.parent / "shared" / "assets" / "donut" / "donut.ply"


@pytest.fixture
def compose_cfg():
    return compose


@pytest.fixture
def real_donut():
    if not SHARED_DONUT.is_file():
        pytest.skip(f"real 3DGS donut not present at {SHARED_DONUT} (it lives in ../shared, outside the project)")
    return SHARED_DONUT
