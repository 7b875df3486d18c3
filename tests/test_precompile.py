"""scripts/precompile.py files CUDA binaries where Warp's kernel cache looks for them, so a GPU job
that finds them compiles nothing (NVRTC compiles for sm_90 without a GPU)."""

import sys
from pathlib import Path

import pytest
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
from precompile import compile_into_cache  # noqa: E402


@pytest.fixture
def nvrtc_sm90():
    wp.init()
    from warp._src.context import runtime  # which archs this Warp's NVRTC can build

    if 90 not in (runtime.nvrtc_supported_archs or ()):
        pytest.skip("this Warp has no NVRTC that builds sm_90")


def assert_filed(cache: Path, m) -> None:
    """The names Warp itself computes when a CUDA device loads ``m`` (Module.load)."""
    folder = cache / m.get_module_identifier()
    assert (folder / m._get_compile_output_name(None, output_arch=90, use_ptx=False)).is_file()
    assert (folder / m._get_meta_name()).is_file()


def test_binaries_land_where_warp_looks_for_them(tmp_path, nvrtc_sm90):
    import raf.solvers.common  # noqa: F401  (a small module whose name holds dots, as Newton's do)

    m = wp.get_module("raf.solvers.common")
    compile_into_cache([m], [90], tmp_path)
    assert_filed(tmp_path, m)
    assert [p.name for p in tmp_path.iterdir()] == [m.get_module_identifier()]  # nothing filed anywhere else


def test_modules_compiled_side_by_side_each_land_in_their_own_folder(tmp_path, nvrtc_sm90):
    """--jobs compiles modules on threads into one staging folder: each module's binary and meta
    must still be filed under its own identifier, none lost and none mixed up."""
    import raf.abstraction.opacity_field  # noqa: F401
    import raf.solvers.common  # noqa: F401

    mods = [wp.get_module("raf.solvers.common"), wp.get_module("raf.abstraction.opacity_field")]
    compile_into_cache(mods, [90], tmp_path, jobs=2)
    for m in mods:
        assert_filed(tmp_path, m)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(m.get_module_identifier() for m in mods)
