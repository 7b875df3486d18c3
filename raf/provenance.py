"""What made a run: RAF's version and commit, the libraries, the machine, the device, the command.

Written to ``provenance.json`` when a run starts (its ``end_utc`` when it ends) and copied into
``metrics.json`` and the recording's properties, so a number in a paper can be traced to the
code, libraries and card that produced it. Nothing here imports Warp or starts CUDA: the GPU's
name, driver and compute capability are read by :func:`device_info` once Warp is up.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import socket
import subprocess
import sys
from importlib import metadata
from pathlib import Path

PACKAGES = {"raf": "raf", "python": None, "warp": "warp-lang", "newton": "newton", "rerun": "rerun-sdk",
            "numpy": "numpy", "hydra": "hydra-core", "usd-core": "usd-core", "trimesh": "trimesh", "scipy": "scipy"}
CHECKOUT = Path(__file__).resolve().parent.parent


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def _version(dist: str | None) -> str | None:
    if dist is None:
        return platform.python_version()
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def git_state(root: Path = CHECKOUT) -> dict:
    """The checkout's commit and whether its tracked files differ from it; nulls outside a git checkout."""
    def git(*args):
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)

    try:
        head = git("rev-parse", "HEAD")
        if head.returncode:
            return {"commit": None, "dirty": None}
        dirty = git("status", "--porcelain", "--untracked-files=no")
        return {"commit": head.stdout.strip(), "dirty": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def cpu_model() -> str:
    """The host CPU's model name (Linux's /proc/cpuinfo; elsewhere what ``platform`` knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def collect(cfg) -> dict:
    """Provenance of a run of ``cfg`` that starts now (the device's details come later)."""
    return {
        "raf": {"version": _version("raf"), **git_state()},
        "versions": {k: _version(d) for k, d in PACKAGES.items() if k != "raf"},
        "os": f"{platform.system()} {platform.release()}", "platform": platform.platform(),
        "host": socket.gethostname(), "cpu": cpu_model(), "cpu_count": os.cpu_count(),
        "command": [Path(sys.argv[0]).name, *sys.argv[1:]], "cwd": os.getcwd(),
        "seed": int(cfg.seed), "device": str(cfg.device), "gpu": None,
        "start_utc": utc_now(), "end_utc": None,
    }


def device_info(device: str) -> dict | None:
    """The CUDA device's name, driver and compute capability (None on the CPU); needs Warp initialised."""
    if not str(device).startswith("cuda"):
        return None
    import warp as wp

    d = wp.get_device(device)
    drv = wp.get_cuda_driver_version()  # (major, minor) of the CUDA driver
    return {"name": d.name, "compute_capability": f"{d.arch // 10}.{d.arch % 10}",
            "cuda_driver": ".".join(map(str, drv)) if drv else None,
            "memory_bytes": int(getattr(d, "total_memory", 0) or 0)}
