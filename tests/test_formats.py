"""3DGS formats beyond INRIA .ply: .splat, .compressed.ply, .spz; one reader chosen by content.

The cross-tool tests convert with PlayCanvas splat-transform (npm; .ci/run installs it into
.tools/) and read back with our readers, so our layouts are checked against a tool we did not
write. Tolerances are the formats' quantisation steps (stated per check).
"""

import gzip
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from raf.assets.gaussians import GaussianData, read_gaussian_ply, write_gaussian_ply
from raf.assets.splat_formats import read_gaussians, read_splat, sniff_gaussian_format, write_splat
from raf.assets.synthetic import donut
from raf.errors import AssetError

ROOT = Path(__file__).resolve().parent.parent
SPLAT_TRANSFORM = os.environ.get("RAF_SPLAT_TRANSFORM") or str(ROOT / ".tools" / "node_modules" / ".bin" / "splat-transform")


@pytest.fixture(scope="module")
def asset():
    return donut(n_surface=3000, n_interior=200)  # SH degree 1


def test_splat_write_read(tmp_path, asset):
    p = tmp_path / "a.splat"
    write_splat(p, asset)
    assert p.stat().st_size == 32 * len(asset)
    g = read_splat(p)
    assert np.array_equal(g.means, asset.means)  # float32 in the file
    assert np.allclose(g.scales, asset.scales, rtol=1e-6)
    # quaternion bytes are q*128+128: a component step of 1/128, so the rotation agrees to ~1e-2
    assert np.all(np.abs((g.rotations_wxyz * asset.rotations_wxyz).sum(1)) > 1 - 1e-3)
    assert np.abs(g.colors - asset.colors).max() <= 0.5 / 255 + 1e-9  # rgb bytes
    assert np.abs(g.opacities - asset.opacities).max() <= 0.5 / 255 + 1e-6


def test_reader_is_chosen_by_content_not_name(tmp_path, asset):
    ply_named_splat = tmp_path / "really_a_ply.splat"
    write_gaussian_ply(ply_named_splat, asset)
    splat_named_ply = tmp_path / "really_a_splat.ply"
    write_splat(splat_named_ply, asset)
    assert sniff_gaussian_format(ply_named_splat) == "ply"
    assert sniff_gaussian_format(splat_named_ply) == "splat"
    assert read_gaussians(ply_named_splat).sh_degree == 1
    assert len(read_gaussians(splat_named_ply)) == len(asset)


@pytest.mark.parametrize("content,match", [
    (b"\x00" * 33, r"not a 3DGS file RAF can read"),
    (b"\x1f\x8b\x08\x00garbage", r"damaged \.spz: gzip stream is broken"),
    (gzip.compress(b"XXXX" + b"\x00" * 60), r"not an \.spz file \(magic"),
    (b"NGSP\x04\x00\x00\x00\x10\x00\x00\x00", r"damaged \.spz: shorter than its 32-byte header"),
])
def test_damaged_files_name_the_file_and_the_problem(tmp_path, content, match):
    p = tmp_path / "bad.bin"
    p.write_bytes(content)
    with pytest.raises(AssetError, match=r"bad\.bin.*" + match):
        read_gaussians(p)


def test_truncated_spz_v3(tmp_path):
    # a valid v3 header for 10 splats but a payload for fewer
    head = np.array([0x5053474E, 3, 10], "<u4").tobytes() + bytes([0, 12, 0, 0])
    p = tmp_path / "short.spz"
    p.write_bytes(gzip.compress(head + b"\x00" * 50))
    with pytest.raises(AssetError, match=r"short\.spz: truncated \.spz"):
        read_gaussians(p)


def test_splat_with_zero_scales_is_rejected(tmp_path, asset):
    p = tmp_path / "z.splat"
    write_splat(p, asset)
    raw = bytearray(p.read_bytes())
    raw[12:16] = np.float32(0).tobytes()
    p.write_bytes(bytes(raw))
    with pytest.raises(AssetError, match=r"z\.splat: damaged \.splat"):
        read_splat(p)


# ---- against PlayCanvas splat-transform --------------------------------------------------------

def _splat_transform(*args):
    if not Path(SPLAT_TRANSFORM).exists():
        pytest.skip(f"splat-transform not installed at {SPLAT_TRANSFORM} (.ci/run installs it with npm)")
    r = subprocess.run([SPLAT_TRANSFORM, "-w", *map(str, args)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


def _matched(ref: GaussianData, g: GaussianData) -> GaussianData:
    """The tools may reorder splats: pair each read splat with the nearest reference splat."""
    _, j = cKDTree(ref.means).query(g.means)
    return ref.subset(j)


# (format, p99 tolerances: position m, log scale, colour, opacity, SH) from each format's steps:
# compressed: 11/10-bit positions in a chunk box of ~5 cm -> ~5e-5 m; 8-bit SH over [-4, 4] -> 1/64;
# spz: 12 fractional bits -> 1.2e-4 m; log scale step 1/16 -> 0.031; colour step C0/(0.15*255) -> 0.0074;
# degree-1 SH on 5 bits -> step 1/16, half-step 0.031
CASES = [("compressed.ply", 2e-4, 2e-3, 4e-3, 4e-3, 0.02),
         ("spz", 2.5e-4, 0.032, 8e-3, 4e-3, 0.04)]


@pytest.mark.slow
@pytest.mark.parametrize("ext,tp,ts,tc,to,tsh", CASES)
def test_our_ply_through_splat_transform(tmp_path, asset, ext, tp, ts, tc, to, tsh):
    src = tmp_path / "ours.ply"
    write_gaussian_ply(src, asset)
    out = tmp_path / f"conv.{ext}"
    _splat_transform(src, out)
    g = read_gaussians(out)
    assert len(g) == len(asset)
    r = _matched(asset, g)
    p99 = lambda a: float(np.percentile(np.abs(a), 99))
    assert p99(g.means - r.means) < tp
    assert p99(g.log_scales - r.log_scales) < ts
    assert p99(g.colors - r.colors) < tc
    assert p99(g.opacities - r.opacities) < to
    assert g.sh_degree == 1 and p99(g.sh_rest - r.sh_rest) < tsh
    # SH signs survive the format's axis convention (a wrong flip would anti-correlate some bands)
    for k in range(3):
        assert np.corrcoef(g.sh_rest[:, k].ravel(), r.sh_rest[:, k].ravel())[0, 1] > 0.8
    # rotations agree (q and -q are the same rotation)
    assert np.percentile(np.abs((g.rotations_wxyz * r.rotations_wxyz).sum(1)), 1) > 0.999
    # and back: splat-transform turns its own file into an INRIA ply with the same splats
    back = tmp_path / "back.ply"
    _splat_transform(out, back)
    b = read_gaussian_ply(back)
    assert len(b) == len(asset)
    assert p99(b.means - _matched(asset, b).means) < tp


@pytest.mark.slow
def test_our_splat_through_splat_transform(tmp_path, asset):
    src = tmp_path / "ours.splat"
    write_splat(src, asset)
    back = tmp_path / "back.ply"
    _splat_transform(src, back)
    b = read_gaussian_ply(back)
    assert len(b) == len(asset)
    assert np.abs(b.means - _matched(asset, b).means).max() < 1e-6  # float32 positions both ways
    assert np.allclose(b.scales, _matched(asset, b).scales, rtol=1e-5)
