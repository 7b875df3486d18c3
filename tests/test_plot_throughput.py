"""scripts/plot_throughput.py reads the benchmark tables that bench_mpm.py and bench_sph.py print."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
from plot_throughput import plot, read_tables  # noqa: E402

TABLES = """# Results

## MPM on a card

| device | transfer | order | particles | grid | ms / substep | particle-substeps / s | memory B / particle |
|---|---|---|---|---|---|---|---|
| NVIDIA H200 | runs (8) | sorted | 1061208 | 68x68x72 | 0.862 | 1.23e+09 | 207 |

| device | transfer | order | particles | binning ms | P2G ms | grid ms | G2P ms |
|---|---|---|---|---|---|---|---|
| NVIDIA H200 | runs (8) | sorted | 1061208 | 0.000 | 0.810 | 0.050 | 0.106 |

## SPH on the CPU

| device | code | particles | neighbours | dt (s) | ms / step | particle-steps / s |
|---|---|---|---|---|---|---|
| CPU (CPU, single-threaded Warp) | RAF WCSPH (sorted) | 4096 | 34 | 4.27e-04 | 10.244 | 4e+05 |
| CPU (CPU, single-threaded Warp) | RAF DFSPH (7.8 + 10.3 iterations) | 4096 | 34 | 4.27e-03 | 169.585 | 2.42e+04 |

| scene | particles | wall s |
|---|---|---|
| gs_drop | 5986 MPM (13500 Gaussians) | 8.56 |
"""


def test_reads_benchmark_rows_and_skips_other_tables(tmp_path):
    f = tmp_path / "r.md"
    f.write_text(TABLES)
    rows = read_tables(f)
    # the phases table (no throughput), the DFSPH row (10x longer steps) and the scene table
    # (particles not an integer) are not benchmark rows
    assert [(r["solver"], r["variant"], r["particles"], r["throughput"]) for r in rows] == [
        ("mpm", "runs (8) sorted", 1061208, 1.23e9), ("sph", "RAF WCSPH (sorted)", 4096, 4e5)]
    assert rows[0]["source"] == "r.md: MPM on a card" and rows[1]["device"].startswith("CPU")
    out = tmp_path / "t.png"
    plot(rows, out)
    assert out.stat().st_size > 10_000
