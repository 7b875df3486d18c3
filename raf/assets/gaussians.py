"""3D Gaussian Splatting assets: the in-memory layout and the INRIA ``.ply`` reader/writer.

The INRIA layout (graphdeco-inria/gaussian-splatting) stores one ``vertex`` element with
fields, by name: ``x y z`` [``nx ny nz``] ``f_dc_0..2`` ``f_rest_0..3K-1`` ``opacity``
``scale_0..2`` ``rot_0..3``. Scales are stored as log, opacity as logit, the rotation as an
un-normalised quaternion in w, x, y, z order; ``f_rest`` is channel-major (all K
coefficients of red, then green, then blue) with K = (degree + 1)^2 - 1.

:class:`GaussianData` keeps the stored (pre-activation) values exactly as read, so that
writing then reading is bit-exact; activated values are properties.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from raf.errors import AssetError
from raf.io.atomic import atomic_path

SH_C0 = 0.28209479177387814  # Y_0^0 = 1 / (2 sqrt(pi))
_REST_COUNT_TO_DEGREE = {0: 0, 9: 1, 24: 2, 45: 3}  # f_rest fields in the file
_K_TO_DEGREE = {0: 0, 3: 1, 8: 2, 15: 3}  # coefficients per colour channel


def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-np.asarray(x, np.float64)))


def logit(p, eps: float = 1e-7):
    """Inverse of the sigmoid, with p clamped to [eps, 1 - eps] (opacity 0 or 1 stays finite)."""
    p = np.clip(np.asarray(p, np.float64), eps, 1.0 - eps)
    return np.log(p / (1.0 - p))


@dataclass
class GaussianData:
    """A set of N Gaussians, stored values as in the INRIA file (float32).

    means (N,3) m; log_scales (N,3); quats_wxyz (N,4) as stored (not normalised);
    opacity_logit (N,); sh_dc (N,3); sh_rest (N,K,3) with K = (degree+1)^2 - 1;
    normals (N,3) or None; extra: any other per-Gaussian float32 property of the file, by name
    (a label, a feature), carried unchanged to every frame so a frame has its input's schema.
    """

    means: np.ndarray
    log_scales: np.ndarray
    quats_wxyz: np.ndarray
    opacity_logit: np.ndarray
    sh_dc: np.ndarray
    sh_rest: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3), np.float32))
    normals: np.ndarray | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        n = len(self.means)
        self.means = np.ascontiguousarray(self.means, np.float32).reshape(n, 3)
        self.log_scales = np.ascontiguousarray(self.log_scales, np.float32).reshape(n, 3)
        self.quats_wxyz = np.ascontiguousarray(self.quats_wxyz, np.float32).reshape(n, 4)
        self.opacity_logit = np.ascontiguousarray(self.opacity_logit, np.float32).reshape(n)
        self.sh_dc = np.ascontiguousarray(self.sh_dc, np.float32).reshape(n, 3)
        if self.sh_rest.size == 0:
            self.sh_rest = np.zeros((n, 0, 3), np.float32)
        # with no Gaussians the coefficient count cannot be inferred from the size: keep the given one
        k = self.sh_rest.shape[1] if self.sh_rest.ndim == 3 else (-1 if n else 0)
        self.sh_rest = np.ascontiguousarray(self.sh_rest, np.float32).reshape(n, k, 3)
        if self.sh_rest.shape[1] not in _K_TO_DEGREE:
            raise ValueError(f"sh_rest must hold 0, 3, 8 or 15 coefficients per channel, got {self.sh_rest.shape[1]}")
        if self.normals is not None:
            self.normals = np.ascontiguousarray(self.normals, np.float32).reshape(n, 3)
        self.extra = {k: np.ascontiguousarray(v, np.float32).reshape(n) for k, v in (self.extra or {}).items()}

    # ---- construction from activated values -------------------------------------------
    @classmethod
    def from_activated(cls, means, scales, quats_wxyz, opacities, sh_dc, sh_rest=None, normals=None):
        n = len(means)
        return cls(
            means=means,
            log_scales=np.log(np.maximum(np.asarray(scales, np.float64), 1e-12)),
            quats_wxyz=quats_wxyz,
            opacity_logit=logit(opacities),
            sh_dc=sh_dc,
            sh_rest=np.zeros((n, 0, 3), np.float32) if sh_rest is None else sh_rest,
            normals=normals,
        )

    # ---- activated views ------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.means)

    @property
    def sh_degree(self) -> int:
        return _K_TO_DEGREE[self.sh_rest.shape[1]]

    @property
    def scales(self) -> np.ndarray:
        return np.exp(self.log_scales.astype(np.float64))

    @property
    def opacities(self) -> np.ndarray:
        return sigmoid(self.opacity_logit)

    @property
    def rotations_wxyz(self) -> np.ndarray:
        q = self.quats_wxyz.astype(np.float64)
        return q / np.linalg.norm(q, axis=1, keepdims=True)

    @property
    def colors(self) -> np.ndarray:
        """View-independent RGB in [0,1] from the DC coefficient (what 3DGS viewers show head-on)."""
        return np.clip(0.5 + SH_C0 * self.sh_dc.astype(np.float64), 0.0, 1.0)

    def activated_f32(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(scales, unit quaternions wxyz, opacities) in float32, what the frame writers store:
        the float64 views above would cost each writer a copy more per frame."""
        q = self.quats_wxyz / np.linalg.norm(self.quats_wxyz, axis=1, keepdims=True)
        return np.exp(self.log_scales), q, 1.0 / (1.0 + np.exp(-self.opacity_logit))

    def covariances(self) -> np.ndarray:
        """Sigma = R S S^T R^T per Gaussian, (N,3,3) float64."""
        return covariance_from_scale_rotation(self.scales, self.rotations_wxyz)

    @classmethod
    def concatenate(cls, parts: list["GaussianData"]) -> "GaussianData":
        """One set from several (SH degrees padded to the highest with zero coefficients)."""
        k = max(p.sh_rest.shape[1] if p.sh_rest.size else 0 for p in parts)

        def rest(p):
            r = p.sh_rest.reshape(len(p), -1, 3) if p.sh_rest.size else np.zeros((len(p), 0, 3), np.float32)
            return np.concatenate([r, np.zeros((len(p), k - r.shape[1], 3), np.float32)], axis=1)

        normals = None if any(p.normals is None for p in parts) else np.concatenate([p.normals for p in parts])
        shared = set.intersection(*(set(p.extra) for p in parts)) if parts else set()  # kept where all have it
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                     ("means", "log_scales", "quats_wxyz", "opacity_logit", "sh_dc")),
                   np.concatenate([rest(p) for p in parts]), normals,
                   {k: np.concatenate([p.extra[k] for p in parts]) for k in sorted(shared)})

    def subset(self, idx) -> "GaussianData":
        return GaussianData(
            self.means[idx], self.log_scales[idx], self.quats_wxyz[idx], self.opacity_logit[idx],
            self.sh_dc[idx], self.sh_rest[idx], None if self.normals is None else self.normals[idx],
            {k: v[idx] for k, v in self.extra.items()},
        )


# ---- rotation helpers (wxyz is the only quaternion order used inside RAF) ------------------

def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def matrix_to_quat_wxyz(r: np.ndarray) -> np.ndarray:
    """Proper rotation matrices (...,3,3) to unit quaternions (w >= 0), Shepperd's method."""
    r = np.asarray(r, np.float64)
    m = r.reshape(-1, 3, 3)
    q = np.empty((len(m), 4))
    tr = np.trace(m, axis1=1, axis2=2)
    diag = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], 1)
    case = np.where(tr > diag.max(1), 3, diag.argmax(1))
    for c in range(4):
        s = case == c
        if not s.any():
            continue
        a = m[s]
        if c == 3:
            t = np.sqrt(np.maximum(1.0 + np.trace(a, axis1=1, axis2=2), 1e-300)) * 2
            q[s] = np.stack([0.25 * t, (a[:, 2, 1] - a[:, 1, 2]) / t, (a[:, 0, 2] - a[:, 2, 0]) / t, (a[:, 1, 0] - a[:, 0, 1]) / t], 1)
        else:
            i, j, k = c, (c + 1) % 3, (c + 2) % 3
            t = np.sqrt(np.maximum(1.0 + a[:, i, i] - a[:, j, j] - a[:, k, k], 1e-300)) * 2
            out = np.empty((len(a), 4))
            out[:, 0] = (a[:, k, j] - a[:, j, k]) / t
            out[:, 1 + i] = 0.25 * t
            out[:, 1 + j] = (a[:, j, i] + a[:, i, j]) / t
            out[:, 1 + k] = (a[:, k, i] + a[:, i, k]) / t
            q[s] = out
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(r.shape[:-2] + (4,))


def covariance_factor(scales: np.ndarray, quats_wxyz: np.ndarray) -> np.ndarray:
    """M = R S with Sigma = M M^T (the rotation's columns scaled)."""
    return quat_wxyz_to_matrix(quats_wxyz) * np.asarray(scales, np.float64)[..., None, :]


def covariance_from_scale_rotation(scales: np.ndarray, quats_wxyz: np.ndarray) -> np.ndarray:
    rs = covariance_factor(scales, quats_wxyz)
    return rs @ np.swapaxes(rs, -1, -2)


def scale_rotation_from_covariance(cov: np.ndarray, min_scale: float = 1e-9):
    """Eigen-decompose SPD covariances into (linear scales, wxyz quaternions)."""
    cov = np.asarray(cov, np.float64)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    w, v = np.linalg.eigh(cov)
    det = np.linalg.det(v)
    v[..., :, 2] *= np.where(det < 0, -1.0, 1.0)[..., None]  # proper rotation
    scales = np.sqrt(np.maximum(w, min_scale * min_scale))
    return scales, matrix_to_quat_wxyz(v)


# ---- INRIA .ply I/O -------------------------------------------------------------------------

_REQUIRED = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
             "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]


def read_gaussian_ply(path: str | os.PathLike) -> GaussianData:
    """Read a 3DGS .ply (INRIA layout). Raises :class:`AssetError` naming the file and problem."""
    from plyfile import PlyData

    path = Path(path)
    if not path.is_file():
        raise AssetError(f"{path}: 3DGS .ply not found")
    with open(path, "rb") as fh:
        head = fh.read(3)
    if head != b"ply":
        raise AssetError(f"{path}: not a PLY file (it does not start with the 'ply' magic line)")
    try:
        ply = PlyData.read(str(path))
    except Exception as exc:  # plyfile raises several types for broken headers and short data
        raise AssetError(f"{path}: unreadable or truncated PLY ({type(exc).__name__}: {exc})") from exc
    if "vertex" not in [e.name for e in ply.elements]:
        raise AssetError(f"{path}: not a 3DGS ply: it has no 'vertex' element")
    vert = ply["vertex"]
    names = [p.name for p in vert.properties]
    missing = [n for n in _REQUIRED if n not in names]
    if missing:
        raise AssetError(f"{path}: not a 3DGS ply: vertex element lacks fields {missing} "
                         f"(expected INRIA layout x,y,z,f_dc_*,opacity,scale_*,rot_*)")
    data = vert.data
    if len(data) != vert.count:
        raise AssetError(f"{path}: truncated: header declares {vert.count} vertices, file holds {len(data)}")
    rest_names = sorted((n for n in names if n.startswith("f_rest_")), key=lambda s: int(s[7:]))
    if len(rest_names) not in _REST_COUNT_TO_DEGREE:
        raise AssetError(f"{path}: {len(rest_names)} f_rest fields; expected 0, 9, 24 or 45 (SH degree 0-3)")
    if rest_names != [f"f_rest_{i}" for i in range(len(rest_names))]:
        raise AssetError(f"{path}: f_rest fields are not numbered 0..{len(rest_names) - 1}")

    def col(*ns):
        return np.stack([np.asarray(data[n], np.float32) for n in ns], axis=1)

    n = vert.count
    k = len(rest_names) // 3
    sh_rest = col(*rest_names).reshape(n, 3, k).transpose(0, 2, 1) if k else np.zeros((n, 0, 3), np.float32)
    normals = col("nx", "ny", "nz") if all(c in names for c in ("nx", "ny", "nz")) else None
    known = set(_REQUIRED) | set(rest_names) | {"nx", "ny", "nz"}
    extra = {p.name: np.asarray(data[p.name], np.float32) for p in vert.properties
             if p.name not in known and p.val_dtype in ("f4", "float32", "float")}
    g = GaussianData(
        means=col("x", "y", "z"),
        log_scales=col("scale_0", "scale_1", "scale_2"),
        quats_wxyz=col("rot_0", "rot_1", "rot_2", "rot_3"),
        opacity_logit=np.asarray(data["opacity"], np.float32),
        sh_dc=col("f_dc_0", "f_dc_1", "f_dc_2"),
        sh_rest=sh_rest,
        normals=normals,
        extra=extra,
    )
    validate_gaussians(g, str(path))
    return g


def validate_gaussians(g: GaussianData, where: str) -> None:
    if len(g) == 0:
        raise AssetError(f"{where}: holds no Gaussians")
    for name in ("means", "log_scales", "quats_wxyz", "opacity_logit", "sh_dc", "sh_rest"):
        arr = getattr(g, name)
        bad = ~np.isfinite(arr.reshape(len(g), -1)).all(axis=1)
        if bad.any():
            raise AssetError(f"{where}: {int(bad.sum())} Gaussians have NaN/Inf in '{name}' "
                             f"(first at index {int(np.flatnonzero(bad)[0])})")
    qn = np.linalg.norm(g.quats_wxyz.astype(np.float64), axis=1)
    bad = qn < 1e-12
    if bad.any():
        raise AssetError(f"{where}: {int(bad.sum())} Gaussians have a zero-norm rotation quaternion "
                         f"(first at index {int(np.flatnonzero(bad)[0])})")


def write_gaussian_ply(path: str | os.PathLike, g: GaussianData) -> None:
    """Write the INRIA layout, binary little-endian, atomically (temp file then rename)."""
    from plyfile import PlyData, PlyElement

    n, k = len(g), g.sh_rest.shape[1]
    names = ["x", "y", "z"]
    if g.normals is not None:
        names += ["nx", "ny", "nz"]
    names += ["f_dc_0", "f_dc_1", "f_dc_2"] + [f"f_rest_{i}" for i in range(3 * k)]
    names += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3", *g.extra]
    cols = [g.means]
    if g.normals is not None:
        cols.append(g.normals)
    cols += [g.sh_dc, g.sh_rest.transpose(0, 2, 1).reshape(n, 3 * k), g.opacity_logit[:, None],
             g.log_scales, g.quats_wxyz, *(v[:, None] for v in g.extra.values())]
    flat = np.concatenate([np.asarray(c, "<f4").reshape(n, int(np.prod(np.shape(c)[1:]))) for c in cols], axis=1)
    # every property is a float32, so the rows of ``flat`` already are the records: view, not copy
    rec = flat.view(np.dtype([(nm, "<f4") for nm in names])).reshape(n)
    with atomic_path(path) as tmp:
        PlyData([PlyElement.describe(rec, "vertex")], text=False, byte_order="<").write(str(tmp))


def euler_xyz_deg_to_matrix(angles_deg) -> np.ndarray:
    """Extrinsic rotations about x, then y, then z (R = Rz Ry Rx)."""
    ax, ay, az = np.radians(np.asarray(angles_deg, np.float64))
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def transform_gaussians(g: GaussianData, rotation: np.ndarray, translation, scale: float = 1.0) -> GaussianData:
    """x -> s R x + t applied to every Gaussian: centres, orientations, scales and SH."""
    from raf.recoupling.sh import rotate_sh

    rotation = np.asarray(rotation, np.float64)
    if np.allclose(rotation, np.eye(3)) and scale == 1.0 and not np.any(translation):
        return g
    means = scale * g.means.astype(np.float64) @ rotation.T + np.asarray(translation, np.float64)
    rots = rotation[None] @ quat_wxyz_to_matrix(g.quats_wxyz)
    n = len(g)
    sh_rest = rotate_sh(g.sh_rest, np.broadcast_to(rotation, (n, 3, 3))) if g.sh_rest.shape[1] else g.sh_rest
    normals = None if g.normals is None else g.normals.astype(np.float64) @ rotation.T
    return GaussianData(means, g.log_scales + np.float32(np.log(scale)), matrix_to_quat_wxyz(rots),
                        g.opacity_logit, g.sh_dc, sh_rest, normals, g.extra)
