#!/usr/bin/env python3
"""Compile a scene's CUDA kernels ahead of time, on a machine without a GPU.

    python scripts/precompile.py scene=robot_arm_cube accuracy=high --arch 90
    WARP_CACHE_PATH=/shared/warp python scripts/precompile.py scene=fruits_in_basket --arch 80 90

Why: Warp compiles each kernel module the first time a device loads it and keeps the binary in
its kernel cache. Newton's collision and XPBD modules are large: compiling them for sm_90 with
NVRTC takes about 250 s of one CPU core (robot_arm_cube, measured on this project's 2-core CI
machine), against a few seconds of simulation. On a cluster every fresh GPU node pays that again
unless the cache is shared. This script runs the scene for two frames on the CPU (which loads
every module the run uses; RAF's and most of Newton's hash the same on a CUDA device), compiles each
of those modules for the given architectures with NVRTC, and files the binaries where Warp's
kernel cache looks for them. A GPU run with the same Warp version, the same source and the same
``WARP_CACHE_PATH`` then finds them and compiles nothing (a module it does not find it compiles
as usual, so a stale cache costs time, never correctness).

Run it with the same Python, Warp and Newton as the GPU jobs. What it cannot cover: Newton builds
its narrow phase differently for a CUDA device (block sizes, tile sizes, split GJK/MPR kernels:
``device.is_cuda`` in newton/_src/geometry/narrow_phase.py), so the modules it generates in a CPU
run are other modules than a GPU run loads. On an H100, with this script run on the same machine
in the same environment, robot_arm_cube's first GPU run still compiled six such modules (195 s,
two of them about 95 s each); the fixed-name modules (Newton's XPBD, articulation, BVH, broad
phase; RAF's own) were found in the cache. For those six, one short run on a GPU node (two frames,
outputs off) with the same ``WARP_CACHE_PATH`` fills the cache for the jobs of a sweep.

The cache layout (``<kernel_cache_dir>/<module id>/<module id>.sm<arch>.cubin`` and ``.meta``) is
Warp 1.x's; after filing, the script checks that each module's folder holds a binary for every
arch asked for. Warp's log on the GPU (``wp.config.quiet = False``) says "(cached)" for each one
it found.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import warp as wp


_BINARY_SUFFIX = re.compile(r"(\.sm\d+[a-z]?\.(cubin|ptx)|\.meta)$")


def loaded_modules() -> list:
    """Every Warp module with a loaded executable (the ones a run used)."""
    from warp._src.context import user_modules  # Warp exposes no public registry of modules

    return [m for m in user_modules.values() if m.execs]


def file_into_cache(staging: Path, cache: Path) -> int:
    """Move ``wp_<name>_<hash>.<suffix>`` files into ``cache/wp_<name>_<hash>/``, Warp's layout."""
    moved = 0
    for f in sorted(staging.iterdir()):
        if f.suffix not in (".cubin", ".ptx", ".meta"):
            continue  # the generated .cu source is not needed to load
        ident = _BINARY_SUFFIX.sub("", f.name)  # module names hold dots: strip the known suffix only
        (cache / ident).mkdir(parents=True, exist_ok=True)
        shutil.move(str(f), cache / ident / f.name)
        moved += 1
    return moved


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("overrides", nargs="*", help="Hydra overrides, as for raf-sim (device is forced to cpu)")
    ap.add_argument("--arch", type=int, nargs="+", default=[90], help="CUDA compute capabilities, e.g. 80 90")
    ap.add_argument("--ptx", action="store_true", help="PTX instead of cubin (for a driver older than Warp's NVRTC)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help="modules compiled at once (NVRTC runs outside the GIL; default: one per core)")
    args = ap.parse_args()

    from omegaconf import open_dict

    from raf.config import compose
    from raf.runner import run_scene

    wp.config.quiet = True
    wp.init()
    cfg = compose(list(args.overrides) + ["device=cpu"])
    with open_dict(cfg):
        cfg.scene.duration = 2.0 / float(cfg.scene.fps)  # two frames load every module a run uses
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        run_scene(cfg, Path(tmp) / "run", log=lambda *a: None)
    print(f"ran {cfg.scene.name} ({cfg.accuracy.name}) for two frames on the CPU in {time.perf_counter() - t0:.1f} s")

    compile_into_cache(loaded_modules(), args.arch, Path(wp.config.kernel_cache_dir), args.ptx, args.jobs)


def compile_into_cache(mods: list, archs: list[int], cache: Path, ptx: bool = False, jobs: int = 1) -> None:
    """Compile ``mods`` for ``archs`` with NVRTC and file the binaries in the kernel cache ``cache``.

    ``jobs`` modules compile at once on threads: NVRTC is called through ctypes, which releases the
    GIL, and a scene's time is dominated by two or three large modules (Newton's narrow phase), so
    on a many-core login node the wall time approaches that of the largest module."""
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as staging:

        def build(m) -> tuple[float, str]:
            t0 = time.perf_counter()
            wp.compile_aot_module(m, arch=archs, module_dir=staging, use_ptx=ptx)
            return time.perf_counter() - t0, m.name

        total = 0.0
        with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
            for dt, name in pool.map(build, mods):
                total += dt
                print(f"  {dt:7.1f} s  {name}")
        n = file_into_cache(Path(staging), cache)
    wall = time.perf_counter() - t_start
    kind = "ptx" if ptx else "cubin"
    missing = [f"{m.name} sm{a}" for m in mods for a in archs
               if not list((cache / m.get_module_identifier()).glob(f"*.sm{a}*.{kind}"))]
    if missing:
        raise SystemExit(f"not filed in {cache}: {', '.join(missing)}")
    print(f"{len(mods)} modules for sm {', '.join(map(str, archs))}: {total:.1f} s of compiling in {wall:.1f} s "
          f"of wall time ({jobs} at once); {n} files into {cache}")


if __name__ == "__main__":
    main()
