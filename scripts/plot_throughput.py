#!/usr/bin/env python3
"""Plot throughput against particle count from the benchmark tables committed in results/.

    python scripts/plot_throughput.py                      # the default files -> results/performance/throughput.png
    python scripts/plot_throughput.py my_run.md --out my.png

Reads every markdown table that has a ``device`` column, an integer ``particles`` column and a
throughput column (``particle-substeps / s`` for MLS-MPM, ``particle-steps / s`` for SPH), as
``scripts/bench_mpm.py`` and ``scripts/bench_sph.py`` print them. A series is one (section
heading, device, variant) with the variant from the ``transfer``/``order`` or ``code`` columns,
so rows of different tables and cards are never joined into one line. DFSPH rows are left out
(their step is 10x WCSPH's, so per-step throughput does not compare). The throughput targets are
drawn as dotted lines. Rows are plotted as measured; nothing is interpolated or estimated.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_FILES = ["results/mpm_step.md", "results/sph_step.md", "results/performance/README.md",
                 "results/performance/cpu_bench.md"]
FLOORS = {"mpm": 2e9, "sph": 5e8}  # targets: MPM particle-substeps/s at >= 1M, SPH particle-steps/s at 1M
THROUGHPUT = {"particle-substeps / s": "mpm", "particle-steps / s": "sph"}


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def read_tables(path: Path) -> list[dict]:
    """Rows of the benchmark tables in one markdown file, each with its section heading."""
    rows, header, heading = [], None, ""
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            heading, header = line.lstrip("#").strip(), None
            continue
        if not line.startswith("|"):
            header = None
            continue
        cells = _cells(line)
        if header is None:
            header = cells
            continue
        if set("".join(cells)) <= set("-: "):  # the separator row
            continue
        row = dict(zip(header, cells))
        key = next((k for k in row if k in THROUGHPUT), None)
        if key is None or "device" not in row or not re.fullmatch(r"\d+", row.get("particles", "")):
            continue
        variant = row.get("code") or " ".join(v for v in (row.get("transfer"), row.get("order")) if v)
        if "DFSPH" in variant:  # a step 10x longer than WCSPH's: not comparable per step (its tables say so)
            continue
        rows.append({"solver": THROUGHPUT[key], "source": f"{path.name}: {heading}", "device": row["device"],
                     "variant": variant, "particles": int(row["particles"]), "throughput": float(row[key])})
    return rows


def plot(rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams["axes.prop_cycle"] = plt.cycler(color=plt.get_cmap("tab20").colors)  # more series than tab10
    fig, axes = plt.subplots(1, 2, figsize=(16, 10))
    for ax, solver, title in zip(axes, ("mpm", "sph"), ("MLS-MPM substep", "SPH step")):
        series: dict = {}
        for r in rows:
            if r["solver"] == solver:
                series.setdefault((r["source"], r["device"], r["variant"]), []).append(r)
        for (source, device, variant), rs in sorted(series.items()):
            rs = sorted(rs, key=lambda r: r["particles"])
            cpu = device.startswith("CPU")
            label = f"{device} | {variant} | {source[:60]}"
            ax.plot([r["particles"] for r in rs], [r["throughput"] for r in rs], marker="o", ms=4,
                    ls="--" if cpu else "-", lw=1, label=label)
        ax.axhline(FLOORS[solver], color="k", ls=":", lw=1.5, label=f"target {FLOORS[solver]:.0e}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("particles")
        ax.set_ylabel("particle-substeps / s" if solver == "mpm" else "particle-steps / s")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6.5, loc="upper left", bbox_to_anchor=(0.0, -0.1))  # below: the CPU curves lie low
    fig.suptitle("Throughput against particle count, as measured (each line: one table on one device)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=150)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="*", default=DEFAULT_FILES, help="markdown files with benchmark tables")
    ap.add_argument("--out", default="results/performance/throughput.png")
    args = ap.parse_args()
    rows = []
    for f in args.files:
        p = Path(f) if Path(f).is_absolute() else ROOT / f
        if not p.is_file():
            raise SystemExit(f"plot_throughput: {p}: no such file")
        rows += read_tables(p)
    if not rows:
        raise SystemExit("plot_throughput: no benchmark rows (device, particles, throughput) in " + ", ".join(args.files))
    out = Path(args.out) if Path(args.out).is_absolute() else ROOT / args.out
    plot(rows, out)
    print(f"{len(rows)} rows -> {out}")


if __name__ == "__main__":
    main()
