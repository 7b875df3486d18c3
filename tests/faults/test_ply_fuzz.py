"""Mutated copies of a real 3DGS .ply (the donut in ../shared): truncations, flipped header
fields, wrong counts and random bytes. Each must give a clear AssetError naming the file, or load
as valid Gaussians (finite, with unit-normable rotations), never another exception or a hang."""

import re
import time
from pathlib import Path

import numpy as np
import pytest

from raf.assets.splat_formats import read_gaussians
from raf.errors import AssetError

SECONDS = 20.0  # per mutant; the whole real file reads in well under a second here


def header_end(data: bytes) -> int:
    return data.index(b"end_header\n") + len(b"end_header\n")


def mutants(data: bytes) -> list[tuple[str, bytes]]:
    rng = np.random.default_rng(2026)
    h = header_end(data)
    head = data[:h].decode()
    out = []
    for f in (0.0, 0.001, 0.3, 0.5, 0.99):  # truncated in the header
        out.append((f"truncated at {f:.3f} of the header", data[: int(f * h)]))
    for f in (0.0, 1e-6, 0.25, 0.5, 0.999999):  # truncated in the records
        out.append((f"truncated at {f} of the records", data[: h + int(f * (len(data) - h))]))
    out.append(("last byte missing", data[:-1]))
    out.append(("one byte too many", data + b"\x00"))
    n = int(re.search(r"element vertex (\d+)", head).group(1))
    for new in (n + 1, n - 1, 0, 1, 10**9, -5):
        out.append((f"vertex count {new}", head.replace(f"element vertex {n}", f"element vertex {new}").encode() + data[h:]))
    swaps = [("element vertex", "element face"), ("property float x", "property double x"),
             ("property float x", "property uchar x"), ("property float x", "property float q"),
             ("property float opacity\n", ""), ("property float rot_0\n", "property float rot_0\nproperty float rot_0\n"),
             ("binary_little_endian", "binary_big_endian"), ("binary_little_endian", "ascii"),
             ("format binary_little_endian 1.0", "format binary_little_endian 9.9"), ("end_header", "end_headr"),
             ("ply\n", "plx\n"), ("property float f_rest_0\n", ""), ("property float scale_0", "property list uchar float scale_0"),
             ("element vertex", "comment\nelement vertex"), ("property float y", "property int y")]
    for a, b in swaps:
        if a in head:
            out.append((f"header: {a.strip()!r} -> {b.strip()!r}", head.replace(a, b, 1).encode() + data[h:]))
    for k in range(6):  # random bytes over part of the header
        buf = bytearray(data)
        i = int(rng.integers(0, h - 8))
        buf[i: i + 8] = rng.integers(0, 256, 8, dtype=np.uint8).tobytes()
        out.append((f"random header bytes at {i}", bytes(buf)))
    for k in range(12):  # random bytes in the records: NaN, Inf and garbage values
        buf = bytearray(data)
        i = h + 4 * int(rng.integers(0, (len(data) - h) // 4 - 64))
        span = int(rng.integers(4, 256))
        buf[i: i + span] = rng.integers(0, 256, span, dtype=np.uint8).tobytes()
        out.append((f"random record bytes at {i}+{span}", bytes(buf)))
    for k, val in enumerate((np.float32(np.nan), np.float32(np.inf), np.float32(0.0))):
        buf = bytearray(data)  # the first record's first property (x), then its rot_0..3 set to val
        buf[h: h + 4] = val.tobytes()
        out.append((f"first x = {val}", bytes(buf)))
    out.append(("empty file", b""))
    out.append(("header only", data[:h]))
    out.append(("random file", rng.integers(0, 256, 4096, dtype=np.uint8).tobytes()))
    out.append(("text", b"hello, this is not a ply\n" * 40))
    return out


def test_mutated_real_ply_files_fail_cleanly_or_load(real_donut, tmp_path):
    data = Path(real_donut).read_bytes()
    cases = mutants(data)
    assert len(cases) >= 50
    path = tmp_path / "mutant.ply"
    outcomes = {"AssetError": 0, "loaded": 0}
    for what, blob in cases:
        path.write_bytes(blob)
        t0 = time.perf_counter()
        try:
            g = read_gaussians(path)
        except AssetError as exc:
            assert str(path) in str(exc), (what, exc)  # the message names the file
            outcomes["AssetError"] += 1
        except Exception as exc:  # noqa: BLE001 - exactly what must not happen
            pytest.fail(f"{what}: {type(exc).__name__}: {exc}")
        else:
            assert len(g) > 0 and np.isfinite(g.means).all() and np.isfinite(g.log_scales).all(), what
            assert (np.linalg.norm(g.quats_wxyz, axis=1) > 0).all(), what
            outcomes["loaded"] += 1
        assert time.perf_counter() - t0 < SECONDS, f"{what}: took {time.perf_counter() - t0:.1f} s"
    # most damage is caught; a few mutants stay valid files (random values in the records that are
    # finite, a trailing byte): they load. Counted in docs/reliability.md.
    assert outcomes["AssetError"] >= 35, outcomes
