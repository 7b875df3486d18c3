"""Other 3DGS file formats: antimatter15 ``.splat``, PlayCanvas ``.compressed.ply``, Niantic ``.spz``.

All readers return :class:`GaussianData` in the INRIA/PLY convention (log scales, logit
opacity, wxyz quaternion, SH DC and rest coefficients, the PLY's "RDF" axes), so every format
goes through the same abstraction path. :func:`read_gaussians` chooses the reader by content
(magic bytes and header), not by file name.

Layouts (facts of the public formats):
- ``.splat``: 32 bytes per splat, little-endian: position 3 x float32, linear scale 3 x float32,
  RGBA 4 x uint8 (rgb = 0.5 + C0 f_dc, a = sigmoid(opacity)), quaternion 4 x uint8 in
  w, x, y, z order encoded as q * 128 + 128. No SH beyond DC.
- ``.compressed.ply``: element ``chunk`` (per 256 splats: min/max of position and of log
  scale, optionally of colour) and element ``vertex`` with four uint32 per splat: position
  11-10-11 bits and log scale 11-10-11 bits as fractions of the chunk range; rotation as the
  index of the largest |component| (2 bits, in rot_0..rot_3 order) plus the other three
  components in 10 bits each, mapped from [-1/sqrt2, 1/sqrt2]; colour RGBA 8-8-8-8 (rgb as
  fractions of the chunk colour range, or of [0, 1]; a = sigmoid(opacity)). Optional element
  ``sh`` holds f_rest_* as uint8, value = (n - 0.5) * 8 with n = (b + 0.5) / 256 (0 -> 0, 255 -> 1).
- ``.spz``: v2/v3 a gzip stream with a 16-byte header (magic 0x5053474e, version, count, SH
  degree, fractional bits, flags, reserved); v4 a 32-byte plaintext header (+ stream count and
  table-of-contents offset), a table of (compressed, uncompressed) sizes and one zstd stream per
  attribute. The attributes, in order: positions (24-bit signed fixed point), alphas
  (uint8 sigmoid), colours (uint8, f_dc * 0.15 * 255 + 127.5), log scales (uint8,
  (s + 10) * 16), rotations (v2: x, y, z as uint8 with w >= 0; v3: largest-index + smallest
  three in 2 + 3 x 10 bits, xyzw order), SH (uint8, (b - 128) / 128, channel fastest).
  SPZ stores right-up-back axes; we convert to the PLY convention (y and z negated, i.e. a
  half turn about x), SH included, as the reference tools do.
"""

from __future__ import annotations

import gzip
import os
import zlib
from pathlib import Path

import numpy as np

from raf.assets.gaussians import SH_C0, GaussianData, logit, read_gaussian_ply, validate_gaussians, write_gaussian_ply
from raf.errors import AssetError
from raf.io.atomic import atomic_path

SPLAT_BYTES = 32
SPZ_MAGIC = 0x5053474E


def _byte_logit(p):
    # 8-bit alphas: 0 and 255 clamp at 1e-6, well inside one byte step (1/255)
    return logit(p, eps=1e-6)


# ---- .splat ------------------------------------------------------------------------------

_SPLAT_DTYPE = np.dtype([("pos", "<f4", 3), ("scale", "<f4", 3), ("rgba", "u1", 4), ("rot", "u1", 4)])


def read_splat(path: str | os.PathLike) -> GaussianData:
    path = Path(path)
    data = path.read_bytes()
    if len(data) == 0 or len(data) % SPLAT_BYTES:
        raise AssetError(f"{path}: not a .splat file: {len(data)} bytes is not a positive multiple of {SPLAT_BYTES}")
    rec = np.frombuffer(data, dtype=_SPLAT_DTYPE)
    scale = rec["scale"].astype(np.float64)
    if not np.isfinite(rec["pos"]).all() or not np.isfinite(scale).all() or (scale <= 0).any():
        raise AssetError(f"{path}: damaged .splat: non-finite positions or non-positive scales "
                         f"(is it a .splat file at all?)")
    q = rec["rot"].astype(np.float64) / 128.0 - 1.0
    if (np.linalg.norm(q, axis=1) < 1e-6).any():
        raise AssetError(f"{path}: damaged .splat: zero-norm rotation quaternions")
    rgba = rec["rgba"].astype(np.float64) / 255.0
    g = GaussianData(rec["pos"], np.log(scale), q, _byte_logit(rgba[:, 3]), (rgba[:, :3] - 0.5) / SH_C0)
    validate_gaussians(g, str(path))
    return g


def write_splat(path: str | os.PathLike, g: GaussianData) -> None:
    """antimatter15 layout; SH beyond DC cannot be stored and is dropped (documented)."""
    rec = np.empty(len(g), dtype=_SPLAT_DTYPE)
    rec["pos"] = g.means
    rec["scale"] = g.scales.astype(np.float32)
    rgba = np.concatenate([np.clip(0.5 + SH_C0 * g.sh_dc.astype(np.float64), 0, 1), g.opacities[:, None]], 1)
    rec["rgba"] = np.clip(np.round(rgba * 255), 0, 255).astype(np.uint8)
    rec["rot"] = np.clip(np.round(g.rotations_wxyz * 128 + 128), 0, 255).astype(np.uint8)
    with atomic_path(path) as tmp:
        tmp.write_bytes(rec.tobytes())


# ---- .compressed.ply --------------------------------------------------------------------------

def _unorm(v: np.ndarray, shift: int, bits: int) -> np.ndarray:
    return ((v >> np.uint32(shift)) & np.uint32((1 << bits) - 1)).astype(np.float64) / ((1 << bits) - 1)


def read_compressed_ply(path: str | os.PathLike, ply=None) -> GaussianData:
    from plyfile import PlyData

    path = Path(path)
    if ply is None:
        try:
            ply = PlyData.read(str(path))
        except Exception as exc:
            raise AssetError(f"{path}: unreadable or truncated PLY ({type(exc).__name__}: {exc})") from exc
    names = [e.name for e in ply.elements]
    chunk, vert = ply["chunk"].data, ply["vertex"].data
    n = len(vert)
    need_v = ["packed_position", "packed_rotation", "packed_scale", "packed_color"]
    need_c = [f"{a}_{b}" for a in ("min", "max") for b in ("x", "y", "z")] + \
             [f"{a}_scale_{b}" for a in ("min", "max") for b in ("x", "y", "z")]
    missing = [k for k in need_v if k not in vert.dtype.names] + [k for k in need_c if k not in chunk.dtype.names]
    if missing:
        raise AssetError(f"{path}: not a PlayCanvas compressed ply: missing properties {missing}")
    if len(chunk) != (n + 255) // 256:
        raise AssetError(f"{path}: damaged compressed ply: {len(chunk)} chunks for {n} splats (need {(n + 255) // 256})")
    ci = np.arange(n) // 256

    def lerp(lo, hi, t):
        return chunk[lo][ci].astype(np.float64) * (1 - t) + chunk[hi][ci].astype(np.float64) * t

    pos, rot, scl, col = (np.asarray(vert[k], np.uint32) for k in need_v)
    means = np.stack([lerp("min_x", "max_x", _unorm(pos, 21, 11)), lerp("min_y", "max_y", _unorm(pos, 11, 10)),
                      lerp("min_z", "max_z", _unorm(pos, 0, 11))], 1)
    log_scales = np.stack([lerp("min_scale_x", "max_scale_x", _unorm(scl, 21, 11)),
                           lerp("min_scale_y", "max_scale_y", _unorm(scl, 11, 10)),
                           lerp("min_scale_z", "max_scale_z", _unorm(scl, 0, 11))], 1)
    norm = np.sqrt(2.0)  # components in [-1/sqrt2, 1/sqrt2] are stored as unorm10 of (c * sqrt2 + 1) / 2
    abc = np.stack([(_unorm(rot, s, 10) - 0.5) * norm for s in (20, 10, 0)], 1)
    largest = (rot >> np.uint32(30)).astype(int)
    m = np.sqrt(np.maximum(0.0, 1.0 - (abc**2).sum(1)))
    q = np.empty((n, 4))
    for which in range(4):
        s = largest == which
        others = [i for i in range(4) if i != which]
        q[np.ix_(s, [which])] = m[s, None]
        q[np.ix_(s, others)] = abc[s]
    rgba = np.stack([_unorm(col, s, 8) for s in (24, 16, 8, 0)], 1)
    if "min_r" in chunk.dtype.names:
        rgb = np.stack([lerp(f"min_{c}", f"max_{c}", rgba[:, i]) for i, c in enumerate("rgb")], 1)
    else:
        rgb = rgba[:, :3]
    sh_rest = np.zeros((n, 0, 3))
    if "sh" in names:
        sh = ply["sh"].data
        cols = sorted((k for k in sh.dtype.names if k.startswith("f_rest_")), key=lambda s: int(s[7:]))
        if len(cols) not in (9, 24, 45) or len(sh) != n:
            raise AssetError(f"{path}: damaged compressed ply: 'sh' element has {len(cols)} columns, {len(sh)} rows")
        b = np.stack([np.asarray(sh[c], np.float64) for c in cols], 1)
        nrm = np.where(b == 0, 0.0, np.where(b == 255, 1.0, (b + 0.5) / 256))
        k = len(cols) // 3
        sh_rest = ((nrm - 0.5) * 8).reshape(n, 3, k).transpose(0, 2, 1)  # channel-major as in INRIA
    g = GaussianData(means, log_scales, q, _byte_logit(rgba[:, 3]), (rgb - 0.5) / SH_C0, sh_rest)
    validate_gaussians(g, str(path))
    return g


# ---- .spz ---------------------------------------------------------------------------------

def _spz_streams(path: Path, data: bytes):
    """Header fields and the six attribute byte streams of an .spz file (v2/v3 gzip, v4 zstd)."""
    if data[:2] == b"\x1f\x8b":  # versions 1-3: one gzip stream, 16-byte header then the arrays
        try:
            raw = gzip.decompress(data)
        except (OSError, EOFError, zlib.error) as exc:
            raise AssetError(f"{path}: damaged .spz: gzip stream is broken ({exc})") from exc
        head, body = raw[:16], raw[16:]
        if len(head) < 16:
            raise AssetError(f"{path}: damaged .spz: shorter than its 16-byte header")
    else:  # version 4: 32-byte plaintext header, table of contents, one zstd stream per attribute
        head = data[:32]
        if len(head) < 32:
            raise AssetError(f"{path}: damaged .spz: shorter than its 32-byte header")
    magic, version, n = (int(v) for v in np.frombuffer(head[:12], "<u4"))
    deg, frac, flags = head[12], head[13], head[14]
    if magic != SPZ_MAGIC:
        raise AssetError(f"{path}: not an .spz file (magic {magic:#x}, expected {SPZ_MAGIC:#x})")
    if version not in (2, 3, 4):
        raise AssetError(f"{path}: .spz version {version} is not supported (2, 3 and 4 are)")
    if deg > 3:
        raise AssetError(f"{path}: .spz SH degree {deg} (RAF handles 0-3)")
    k = {0: 0, 1: 3, 2: 8, 3: 15}[deg]
    sizes = [n * 9, n, n * 3, n * 3, n * (4 if version >= 3 else 3), n * k * 3]
    if version <= 3:
        if flags & 0x2:
            raise AssetError(f"{path}: .spz v{version} with extension records is not supported")
        if len(body) < sum(sizes):
            raise AssetError(f"{path}: truncated .spz: {len(body)} payload bytes, {sum(sizes)} expected for {n} splats")
        offsets = np.cumsum([0] + sizes)
        streams = [body[offsets[i]:offsets[i + 1]] for i in range(6)]
    else:
        import zstandard

        n_streams = head[15]
        toc = int(np.frombuffer(head[16:20], "<u4")[0])  # extension records (if any) sit before it: skipped
        if n_streams != 6 or len(data) < toc + 16 * n_streams:
            raise AssetError(f"{path}: damaged .spz v4: {n_streams} streams, table of contents at {toc} "
                             f"in a {len(data)}-byte file")
        table = np.frombuffer(data, "<u8", 2 * n_streams, toc).reshape(n_streams, 2)
        pos, streams = toc + 16 * n_streams, []
        dec = zstandard.ZstdDecompressor()
        for (csize, usize), want in zip(table, sizes):
            chunk = data[pos:pos + int(csize)]
            if len(chunk) < csize or usize != want:
                raise AssetError(f"{path}: truncated or inconsistent .spz v4 stream ({len(chunk)}/{csize} bytes, "
                                 f"{usize} uncompressed, {want} expected for {n} splats)")
            try:
                streams.append(dec.decompress(chunk, max_output_size=int(usize)) if usize else b"")
            except zstandard.ZstdError as exc:
                raise AssetError(f"{path}: damaged .spz v4: {exc}") from exc
            pos += int(csize)
    return version, n, k, int(frac), [np.frombuffer(b, np.uint8) for b in streams]


def read_spz(path: str | os.PathLike) -> GaussianData:
    from raf.recoupling.sh import rotate_sh

    path = Path(path)
    version, n, k, frac, (p, a, c, s, r, sh) = _spz_streams(path, path.read_bytes())
    p = p.reshape(n * 3, 3).astype(np.int32)
    fixed = p[:, 0] | (p[:, 1] << 8) | (p[:, 2] << 16)
    fixed = np.where(fixed & 0x800000, fixed - (1 << 24), fixed)
    means = (fixed.astype(np.float64) / (1 << frac)).reshape(n, 3)
    opacity_logit = _byte_logit(a.astype(np.float64) / 255.0)
    sh_dc = (c.reshape(n, 3).astype(np.float64) / 255.0 - 0.5) / 0.15
    log_scales = s.reshape(n, 3).astype(np.float64) / 16.0 - 10.0
    if version >= 3:
        comp = r.reshape(n, 4).astype(np.uint32)
        comp = comp[:, 0] | (comp[:, 1] << 8) | (comp[:, 2] << 16) | (comp[:, 3] << 24)
        largest = (comp >> 30).astype(int)
        xyzw = np.zeros((n, 4))
        rest = comp.copy()
        for i in range(3, -1, -1):  # the last stored component sits in the lowest bits
            use = largest != i
            mag = (rest & 0x1FF).astype(np.float64) / 511.0 * np.sqrt(0.5)
            neg = ((rest >> 9) & 1).astype(bool)
            xyzw[use, i] = np.where(neg, -mag, mag)[use]
            rest = np.where(use, rest >> 10, rest)
        xyzw[np.arange(n), largest] = np.sqrt(np.maximum(0.0, 1.0 - (xyzw**2).sum(1)))
    else:
        xyz = r.reshape(n, 3).astype(np.float64) / 127.5 - 1.0
        xyzw = np.concatenate([xyz, np.sqrt(np.maximum(0.0, 1 - (xyz**2).sum(1)))[:, None]], 1)
    sh_rest = (sh.reshape(n, k, 3).astype(np.float64) - 128.0) / 128.0 if k else np.zeros((n, 0, 3))
    # right-up-back (SPZ) -> the PLY convention: a half turn about x
    flip = np.diag([1.0, -1.0, -1.0])
    means = means @ flip
    q = np.stack([xyzw[:, 3], xyzw[:, 0], -xyzw[:, 1], -xyzw[:, 2]], 1)
    if k:
        sh_rest = rotate_sh(sh_rest, np.broadcast_to(flip, (n, 3, 3)))
    g = GaussianData(means, log_scales, q, opacity_logit, sh_dc, sh_rest)
    validate_gaussians(g, str(path))
    return g


# ---- one reader, chosen by content --------------------------------------------------------------

def sniff_gaussian_format(path: str | os.PathLike) -> str:
    """'ply', 'compressed_ply', 'spz' or 'splat', from the file's first bytes (not its name)."""
    path = Path(path)
    if not path.is_file():
        raise AssetError(f"{path}: 3DGS file not found")
    with open(path, "rb") as fh:
        head = fh.read(4096)
    if head.startswith(b"ply"):
        header = head.split(b"end_header")[0]
        if b"element chunk" in header and b"packed_position" in header:
            return "compressed_ply"
        return "ply"
    if head[:2] == b"\x1f\x8b" or head[:4] == b"NGSP":  # legacy gzip .spz, or .spz v4
        return "spz"
    size = path.stat().st_size
    if size and size % SPLAT_BYTES == 0:
        return "splat"
    raise AssetError(f"{path}: not a 3DGS file RAF can read (INRIA .ply, .compressed.ply, .spz or .splat); "
                     f"it starts with {head[:8]!r} and has {size} bytes")


READERS = {"ply": read_gaussian_ply, "compressed_ply": read_compressed_ply, "spz": read_spz, "splat": read_splat}
WRITERS = {"ply": write_gaussian_ply, "splat": write_splat}


def read_gaussians(path: str | os.PathLike) -> GaussianData:
    """Any supported 3DGS file, recognised by content."""
    return READERS[sniff_gaussian_format(path)](path)
