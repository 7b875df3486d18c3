#!/usr/bin/env python3
"""What writing one output frame costs, per sink, for a set of Gaussians.

    python scripts/bench_outputs.py                      # the shared donut capture, SH degree 3
    python scripts/bench_outputs.py --gaussians 200000 --sh-degree 0

Times each per-frame writer of a run on this machine's CPU (they run on the host whatever device
the solvers use): the 3DGS .ply and .splat files, the USD stage's time samples, the Rerun splats,
and the activated views they are built from. In a run those writers work in the sink processes
(raf/io/sink_process.py); what the run's own process pays per frame and sink is the last row,
pickling the frame's Gaussians for the pipe. The Gaussians are the shared donut capture
(../shared/assets/donut/donut.ply) when it is there, else a synthetic set; the SH coefficients
beyond DC are filled with random values of the chosen degree, as a recoupled frame carries them.
Each row is the mean of ``--frames`` writes after one untimed write.
"""

from __future__ import annotations

import argparse
import pickle
import tempfile
import time
from pathlib import Path

import numpy as np

DONUT = Path(__file__).resolve().parents[2] / "shared" / "assets" / "donut" / "donut.ply"


def gaussians(n: int | None, degree: int):
    from raf.assets.gaussians import GaussianData, read_gaussian_ply

    rng = np.random.default_rng(0)
    if n is None and DONUT.is_file():
        g = read_gaussian_ply(DONUT)
        means, log_scales, quats, logit, dc = g.means, g.log_scales, g.quats_wxyz, g.opacity_logit, g.sh_dc
        n = len(g)
    else:
        n = n or 45624
        means = rng.normal(0.0, 0.05, (n, 3))
        log_scales = rng.normal(-6.0, 0.5, (n, 3))
        quats = rng.normal(0.0, 1.0, (n, 4))
        logit = rng.normal(0.0, 2.0, n)
        dc = rng.normal(0.0, 1.0, (n, 3))
    rest = 0.1 * rng.standard_normal((n, (degree + 1) ** 2 - 1, 3)).astype(np.float32)
    return GaussianData(means, log_scales, quats, logit, dc, rest)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gaussians", type=int, default=None, help="synthetic set of this size instead of the donut")
    ap.add_argument("--sh-degree", type=int, default=3, choices=[0, 1, 2, 3])
    ap.add_argument("--frames", type=int, default=10)
    args = ap.parse_args()

    from raf.assets.gaussians import write_gaussian_ply
    from raf.assets.splat_formats import write_splat
    from raf.io.usd_export import UsdSceneWriter
    from raf.logging.recording import Recorder

    g = gaussians(args.gaussians, args.sh_degree)
    d = Path(tempfile.mkdtemp())
    usd = UsdSceneWriter(d / "scene.usdc", 30.0)
    rec = Recorder(d / "recording.rrd", "bench_outputs", ["a"])
    frame = [0]

    def each_frame(write):  # a new file or time sample per frame, as in a run
        def call():
            frame[0] += 1
            write(frame[0])
        return call

    rows = [
        ("3DGS .ply", each_frame(lambda k: write_gaussian_ply(d / f"g_{k:05d}.ply", g))),
        (".splat", each_frame(lambda k: write_splat(d / f"g_{k:05d}.splat", g))),
        ("USD time samples", each_frame(lambda k: usd.gaussians("asset", k, g))),
        ("Rerun splats", lambda: rec.splats("asset", g)),
        ("pickled for a sink process", lambda: pickle.dumps(("splats", ("asset", g), {}), protocol=pickle.HIGHEST_PROTOCOL)),
    ]
    print(f"{len(g)} Gaussians, SH degree {g.sh_degree}, {args.frames} frames each")
    print("| writer | ms / frame |")
    print("|---|---|")
    total = 0.0
    for name, call in rows:
        call()
        t0 = time.perf_counter()
        for _ in range(args.frames):
            call()
        ms = (time.perf_counter() - t0) / args.frames * 1e3
        total += ms
        print(f"| {name} | {ms:.1f} |", flush=True)
        if name == "Rerun splats":
            print(f"| sum of the sinks | {total:.1f} |")
    rec.close()
    usd.close()


if __name__ == "__main__":
    main()
