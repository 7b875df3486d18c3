#!/usr/bin/env python3
"""Compile a scene's CUDA kernels ahead of time, on a machine without a GPU.

    python scripts/precompile.py scene=robot_arm_cube accuracy=high --arch 90
    WARP_CACHE_PATH=/shared/warp python scripts/precompile.py scene=fruits_in_basket --arch 80 90

Why: Warp compiles each kernel module the first time a device loads it and keeps the binary in
its kernel cache. On a cluster every fresh GPU node pays that again unless the cache is shared.
This script runs the scene for two frames on the CPU (which loads every module the run uses),
compiles each of those modules for the given architectures with NVRTC, and files the binaries
where Warp's kernel cache looks for them. A GPU run with the same Warp version, the same source
and the same ``WARP_CACHE_PATH`` then finds the modules that hash the same on a CUDA device (a
module it does not find it compiles as usual, so a stale cache costs time, never correctness).

Run it with the same Python, Warp and Newton as the GPU jobs. Which modules hash the same: RAF's
own and Newton's fixed-name ones (XPBD, BVH, collide, broad phase). Not Newton's narrow phase:
Newton builds it differently for a CUDA device (block sizes, tile sizes, split GJK/MPR kernels:
``device.is_cuda`` in newton/_src/geometry/narrow_phase.py), so a CPU run generates other
modules than a GPU run loads. Measured for robot_arm_cube at high on an H100 host, this script
run there in the same environment: 285 s of NVRTC compiling, of which the first GPU run found 16
modules (about 58 s) in the cache and still compiled six narrow-phase modules itself (195 s); the
CPU-built twins of those (about 200 s, the two largest about 100 s each) no GPU run loads. For
scenes with Newton bodies, one short run on a GPU node (two frames, outputs off) with the same
``WARP_CACHE_PATH`` fills the cache for the jobs of a sweep. (Those seconds are from modules that
still carried adjoint code; RAF now builds its own and Newton's modules forward only, which cut
robot_arm_cube's cold compile on the CPU by a third: raf/bodies/forward_only.py.)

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
