#!/usr/bin/env python3
"""One command for the solver benchmarks on whatever this machine has.

    python scripts/bench.py                  # cuda:0 if there is a GPU, else the CPU
    python scripts/bench.py --device cpu --quick

Runs scripts/bench_mpm.py (every P2G variant, shuffled and sorted by cell, with the phases) and
scripts/bench_sph.py (WCSPH, DFSPH, Warp's example) at particle counts that suit the device, and
prints their tables: device, particles, grid, ms per (sub)step, throughput, memory per particle
(GPU), least DRAM traffic and its fraction of the card's peak bandwidth.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from raf.solvers.mpm import TRANSFERS

HERE = Path(__file__).resolve().parent


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default=None, help="cpu or cuda:N (default: cuda:0 when a GPU is present)")
    ap.add_argument("--quick", action="store_true", help="smaller counts and shorter timings")
    args = ap.parse_args()
    device = args.device
    if device is None:
        import warp as wp

        wp.config.quiet = True
        wp.init()
        device = "cuda:0" if wp.get_cuda_device_count() else "cpu"
    gpu = device.startswith("cuda")
    mpm_counts = ([262144, 1048576] if args.quick else [262144, 1048576, 4194304, 8388608]) if gpu else \
        ([4096, 32768] if args.quick else [4096, 32768, 262144])
    sph_counts = ([65536, 262144] if args.quick else [65536, 262144, 1048576]) if gpu else \
        ([4096] if args.quick else [4096, 32768])
    seconds = "0.5" if args.quick else "1.5"
    for script, counts, extra in (("bench_mpm.py", mpm_counts, ["--transfer", *TRANSFERS, "--order", "shuffled",
                                                                 "sorted", "--phases"]),
                                  ("bench_sph.py", sph_counts, [])):
        print(f"\n## {script} on {device}\n", flush=True)
        subprocess.run([sys.executable, str(HERE / script), "--device", device, "--seconds", seconds, "--counts",
                        *map(str, counts), *extra], check=True)


if __name__ == "__main__":
    main()
