"""Stage 3: affine deformations map Gaussians exactly; SH rotation is exact."""

import numpy as np
import pytest
import warp as wp

from raf.abstraction.particles import bind_gaussians
from raf.assets.gaussians import covariance_from_scale_rotation, quat_wxyz_to_matrix, scale_rotation_from_covariance
from raf.assets.synthetic import sphere
from raf.recoupling.gaussians import GaussianRecoupler
from raf.recoupling.sh import eval_sh, rotate_sh


def _affine_setup(a_mat, b, degree=None):
    g = sphere(seed=3)
    rng = np.random.default_rng(0)
    if degree is not None:  # random SH of that degree, to check their rotation on the device
        g.sh_rest = rng.normal(size=(len(g.means), (degree + 1) ** 2 - 1, 3)).astype(np.float32)
    xp = rng.uniform(-0.06, 0.06, size=(400, 3))
    cache = bind_gaussians(g, xp, 0, 8, 0.01, "nearest", 0.005)
    rc = GaussianRecoupler(cache, xp, "cpu")
    x_now = xp @ a_mat.T + b
    f = np.tile(a_mat, (len(xp), 1, 1))
    # the solver may keep its particles in another memory order (MPMSolver.reorder): particle k
    # sits at slot[k]; the recoupled Gaussians must not depend on it
    slot = rng.permutation(len(xp)).astype(np.int32)
    xs, fs = np.empty_like(x_now), np.empty_like(f)
    xs[slot], fs[slot] = x_now, f
    d = rc.deform(wp.array(xs.astype(np.float32), dtype=wp.vec3), wp.array(fs.astype(np.float32), dtype=wp.mat33),
                  wp.array(slot, dtype=int))
    return g, cache, d.centres, d.cov, d.rotations, d


def test_known_affine_F_maps_gaussians_exactly():
    # a stretch + shear + rotation, and a translation
    a_mat = np.array([[1.3, 0.2, 0.0], [-0.1, 0.8, 0.3], [0.05, 0.0, 1.1]])
    b = np.array([0.1, -0.2, 0.3])
    g, cache, centres, cov, rot, _ = _affine_setup(a_mat, b)
    want_c = g.means.astype(np.float64) @ a_mat.T + b
    want_cov = a_mat @ cache.cov_rest @ a_mat.T
    # float32 kernel arithmetic on values of order 0.1 m and 1e-5 m^2: relative 1e-5 is float precision
    assert np.allclose(centres, want_c, atol=2e-6)
    assert np.allclose(cov, want_cov, rtol=1e-4, atol=1e-12)
    # the rotation used for SH is polar(A), a proper rotation
    u, _, vt = np.linalg.svd(a_mat)
    assert np.allclose(rot, u @ vt, atol=1e-5)


def test_rest_state_is_reproduced():
    g, cache, centres, cov, rot, _ = _affine_setup(np.eye(3), np.zeros(3))
    assert np.allclose(centres, g.means, atol=1e-7)
    assert np.allclose(cov, cache.cov_rest, rtol=1e-5, atol=1e-14)
    assert np.allclose(rot, np.eye(3), atol=1e-6)


A_SHEAR = np.array([[1.3, 0.2, 0.0], [-0.1, 0.8, 0.3], [0.05, 0.0, 1.1]])


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_device_sh_rotation_matches_the_host_rule(degree):
    """The recoupler rotates SH on the device with the host's least-squares rule; float32 against
    float64 on coefficients of order 1: agreement to 1e-5."""
    g, cache, centres, cov, rot, d = _affine_setup(A_SHEAR, np.zeros(3), degree)
    want = rotate_sh(g.sh_rest.astype(np.float64), rot.astype(np.float64))
    assert d.sh_rest.shape == g.sh_rest.shape
    assert np.abs(d.sh_rest - want).max() < 1e-5
    assert np.abs(d.sh_rest - g.sh_rest).max() > 0.1  # it did rotate them


def test_file_scales_and_quaternions_give_the_recoupled_covariance():
    """What is written (log scales, wxyz quaternions, from the SVD of F R0 S0 on the device) must
    describe F Sigma_rest F^T: relative 1e-4 is float32 precision on squared scales."""
    g, cache, centres, cov, rot, d = _affine_setup(A_SHEAR, np.zeros(3))
    back = covariance_from_scale_rotation(np.exp(d.log_scales.astype(np.float64)), d.quats_wxyz.astype(np.float64))
    want = A_SHEAR @ cache.cov_rest @ A_SHEAR.T
    scale = np.abs(want).max(axis=(1, 2), keepdims=True)
    assert np.abs(back - want).max(axis=(1, 2)).max() / scale.min() < 1e-4
    assert (d.quats_wxyz[:, 0] >= 0).all() and np.allclose(np.linalg.norm(d.quats_wxyz, axis=1), 1, atol=1e-5)


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_rotated_sh_in_rotated_direction_equals_original(degree):
    rng = np.random.default_rng(degree)
    n, k = 64, (degree + 1) ** 2 - 1
    r = quat_wxyz_to_matrix(rng.normal(size=(n, 4)))
    dc, rest = rng.normal(size=(n, 3)), rng.normal(size=(n, k, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rd = np.einsum("nij,nj->ni", r, d)
    assert np.allclose(eval_sh(dc, rotate_sh(rest, r), rd), eval_sh(dc, rest, d), atol=1e-10)


def test_sh_rotation_composes_and_identity_is_noop():
    rng = np.random.default_rng(7)
    rest = rng.normal(size=(10, 15, 3))
    r1 = quat_wxyz_to_matrix(rng.normal(size=(10, 4)))
    r2 = quat_wxyz_to_matrix(rng.normal(size=(10, 4)))
    assert np.allclose(rotate_sh(rest, np.tile(np.eye(3), (10, 1, 1))), rest, atol=1e-12)
    assert np.allclose(rotate_sh(rotate_sh(rest, r1), r2), rotate_sh(rest, r2 @ r1), atol=1e-10)


def test_covariance_scale_rotation_round_trip():
    rng = np.random.default_rng(1)
    s = np.exp(rng.normal(-4, 1, (100, 3)))
    q = rng.normal(size=(100, 4))
    cov = covariance_from_scale_rotation(s, q)
    s2, q2 = scale_rotation_from_covariance(cov)
    assert np.allclose(covariance_from_scale_rotation(s2, q2), cov, rtol=1e-9, atol=1e-18)


@pytest.mark.parametrize("shape", ["needle", "disc"])
@pytest.mark.parametrize("motion", ["rotation", "shear", "stretch"])
def test_thin_gaussians_keep_their_thin_axes(shape, motion):
    """Needles and discs of aspect 1e4 (1 cm by 1 um): the exported scales and rotation, recoupled
    in float32, against float64's SVD of M = F R0 S0. Scales within 1e-5 (float32 is 6e-8; the
    SVD's own error is a few ulps); and the whitened covariance Sigma_true^(-1/2) Sigma_got
    Sigma_true^(-1/2), which a wrong thin axis (scale or direction) moves far from I, within 1e-2
    of I (measured: up to 7.5e-3, what float32 quaternions resolve of a 1e4 aspect ratio). (On the
    unscaled M, svd3 returned the needle's thin scales 100 % wrong.)"""
    from raf.assets.gaussians import GaussianData, covariance_factor

    rng = np.random.default_rng(4)
    n = 500
    scales = {"needle": [1e-2, 1e-6, 1e-6], "disc": [1e-2, 1e-2, 1e-6]}[shape]
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    g = GaussianData.from_activated(rng.uniform(-0.05, 0.05, (n, 3)), np.tile(scales, (n, 1)), q, np.full(n, 0.9),
                                    np.zeros((n, 3)))
    c, s = np.cos(0.7), np.sin(0.7)
    a_mat = {"rotation": np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), "shear": A_SHEAR,
             "stretch": np.diag([1.5, 0.7, 1.0])}[motion]
    xp = rng.uniform(-0.06, 0.06, size=(400, 3))
    rc = GaussianRecoupler(bind_gaussians(g, xp, 0, 8, 0.01, "nearest", 0.005), xp, "cpu")
    d = rc.deform(wp.array((xp @ a_mat.T).astype(np.float32), dtype=wp.vec3),
                  wp.array(np.tile(a_mat, (len(xp), 1, 1)).astype(np.float32), dtype=wp.mat33),
                  wp.array(np.arange(len(xp), dtype=np.int32), dtype=int))
    m = a_mat[None] @ covariance_factor(np.exp(g.log_scales.astype(np.float64)), g.quats_wxyz.astype(np.float64))
    want = np.linalg.svd(m, compute_uv=False)
    got = np.sort(np.exp(d.log_scales.astype(np.float64)), axis=1)[:, ::-1]
    assert np.abs(got / want - 1).max() < 1e-5
    sig_true = m @ np.swapaxes(m, 1, 2)
    sig_got = covariance_from_scale_rotation(np.exp(d.log_scales.astype(np.float64)), d.quats_wxyz.astype(np.float64))
    w, v = np.linalg.eigh(sig_true)
    inv_half = v @ (np.eye(3)[None] / np.sqrt(w)[:, None, :]) @ np.swapaxes(v, 1, 2)
    white = inv_half @ sig_got @ inv_half
    err = np.abs(np.linalg.eigvalsh(white) - 1).max()
    assert err < 1e-2, err


def test_sh_basis_is_the_standard_real_basis():
    """RAF's basis against an independent one: scipy's complex spherical harmonics (Condon-Shortley
    phase) made real, Y_lm = sqrt(2) Re Y_l^m (m > 0), sqrt(2) Im Y_l^|m| (m < 0), Y_l^0 (m = 0),
    ordered m = -l..l within each degree: the basis and order of the 3DGS renderers' eval_sh. A
    constant with a flipped sign or a wrong factor fails here (orthonormality alone would not see a
    sign)."""
    from scipy.special import sph_harm_y

    from raf.recoupling.sh import sh_basis

    rng = np.random.default_rng(7)
    d = rng.normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    polar, azimuth = np.arccos(d[:, 2]), np.arctan2(d[:, 1], d[:, 0])
    ref = []
    for l in range(4):
        for m in range(-l, l + 1):
            y = sph_harm_y(l, abs(m), polar, azimuth)
            ref.append(np.sqrt(2) * y.real if m > 0 else np.sqrt(2) * y.imag if m < 0 else y.real)
    assert np.allclose(sh_basis(d, 3), np.stack(ref, 1), atol=1e-12)
