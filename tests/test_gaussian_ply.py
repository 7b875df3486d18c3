"""3DGS .ply reader/writer: exact round trips and clear errors for malformed files."""

import numpy as np
import pytest

from raf.assets.gaussians import GaussianData, read_gaussian_ply, write_gaussian_ply
from raf.errors import AssetError

FIELDS = ["means", "log_scales", "quats_wxyz", "opacity_logit", "sh_dc", "sh_rest"]


def random_gaussians(n=200, degree=2, normals=False, seed=0):
    rng = np.random.default_rng(seed)
    k = (degree + 1) ** 2 - 1
    return GaussianData(rng.normal(size=(n, 3)), rng.normal(-4, 1, (n, 3)), rng.normal(size=(n, 4)),
                        rng.normal(size=n), rng.normal(size=(n, 3)), rng.normal(size=(n, k, 3)),
                        rng.normal(size=(n, 3)) if normals else None)


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
@pytest.mark.parametrize("normals", [False, True])
def test_round_trip_is_exact(tmp_path, degree, normals):
    g = random_gaussians(degree=degree, normals=normals)
    p = tmp_path / "g.ply"
    write_gaussian_ply(p, g)
    h = read_gaussian_ply(p)
    assert h.sh_degree == degree
    for f in FIELDS:
        assert np.array_equal(getattr(g, f), getattr(h, f)), f
    assert (h.normals is None) == (not normals)
    # activations: exp scale, sigmoid opacity, normalised quaternion
    assert np.allclose(h.scales, np.exp(g.log_scales.astype(np.float64)))
    assert np.all((h.opacities > 0) & (h.opacities < 1))
    assert np.allclose(np.linalg.norm(h.rotations_wxyz, axis=1), 1.0)


def test_f_rest_is_channel_major(tmp_path):
    """INRIA stores f_rest as all coefficients of R, then G, then B."""
    from plyfile import PlyData

    g = random_gaussians(n=3, degree=1)
    p = tmp_path / "g.ply"
    write_gaussian_ply(p, g)
    v = PlyData.read(str(p))["vertex"]
    assert np.float32(v["f_rest_0"][1]) == g.sh_rest[1, 0, 0]
    assert np.float32(v["f_rest_1"][1]) == g.sh_rest[1, 1, 0]
    assert np.float32(v["f_rest_3"][1]) == g.sh_rest[1, 0, 1]


def _write(tmp_path, g, name="bad.ply"):
    p = tmp_path / name
    write_gaussian_ply(p, g)
    return p


def test_not_a_ply(tmp_path):
    p = tmp_path / "notes.ply"
    p.write_text("hello, I am not a point cloud\n")
    with pytest.raises(AssetError, match=r"notes\.ply.*not a PLY"):
        read_gaussian_ply(p)


def test_ply_without_gaussian_fields(tmp_path):
    import trimesh

    p = tmp_path / "mesh.ply"
    trimesh.creation.box().export(str(p))
    with pytest.raises(AssetError, match=r"mesh\.ply.*not a 3DGS ply.*lacks fields"):
        read_gaussian_ply(p)


def test_truncated(tmp_path):
    p = _write(tmp_path, random_gaussians(n=100))
    data = p.read_bytes()
    p.write_bytes(data[: len(data) - 500])
    with pytest.raises(AssetError, match=r"bad\.ply.*(truncated|unreadable)"):
        read_gaussian_ply(p)


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite(tmp_path, value):
    g = random_gaussians()
    g.means[17, 1] = value
    with pytest.raises(AssetError, match=r"bad\.ply.*NaN/Inf in 'means'.*index 17"):
        read_gaussian_ply(_write(tmp_path, g))


def test_zero_norm_quaternion(tmp_path):
    g = random_gaussians()
    g.quats_wxyz[5] = 0.0
    with pytest.raises(AssetError, match=r"bad\.ply.*zero-norm rotation quaternion.*index 5"):
        read_gaussian_ply(_write(tmp_path, g))


def test_missing_file(tmp_path):
    with pytest.raises(AssetError, match="not found"):
        read_gaussian_ply(tmp_path / "nope.ply")


def test_failed_write_leaves_no_file(tmp_path):
    g = random_gaussians()
    g.sh_rest = np.zeros((len(g) + 1, 3, 3), np.float32)  # inconsistent: the writer fails
    with pytest.raises(Exception):
        write_gaussian_ply(tmp_path / "out.ply", g)
    assert list(tmp_path.iterdir()) == []


def test_real_donut_reads(real_donut):
    g = read_gaussian_ply(real_donut)
    assert len(g) == 45624 and g.sh_degree == 0
    assert np.all(np.isfinite(g.covariances()))
