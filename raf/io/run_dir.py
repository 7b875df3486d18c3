"""Run directories: named so that launches cannot collide, owned by one process at a time.

The default name (conf/config.yaml) is ``<UTC date>_<time>-<ms>-<4 hex>_<ablation>_<accuracy>``:
milliseconds and a random suffix, so runs started in the same second get different names, and
the accuracy part names the preset plus every ``accuracy.*`` override (``default-dx0.02``), so a
run with changed knobs does not claim a preset's name.

Whatever the name, :func:`claim` makes ownership atomic: it creates ``.raf-lock`` with O_EXCL,
which only one process can do; the lock holds the owner's pid and host and goes when the run
ends. A directory that already holds a run's outputs is refused unless the run is to overwrite
it (its outputs are removed first) or to resume it. Hydra's own files (``.hydra/``) are written
by RAF after the claim (``hydra.output_subdir`` is null), so a refused launch cannot overwrite
another run's config.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import secrets
import shutil
import socket
from pathlib import Path

from raf.errors import RunDirError

LOCK = ".raf-lock"
HYDRA_DIR = ".hydra"
CHECKPOINT_DIR = "checkpoint"  # raf/io/checkpoint.py writes it; named here, where nothing imports Warp
# what a run leaves in its directory; any of these means the directory holds a run
OUTPUTS = ("metrics.json", "failure.json", "interrupted.json", "trajectory.npz", "provenance.json", "recording.rrd",
           ".recording.rrd.partial", "scene.usdc", "static_mesh.ply", "frames", "bodies", "static", CHECKPOINT_DIR)

_STAMP: dict = {}


def stamp(_key: str = "") -> str:
    """The launch's time stamp (UTC, milliseconds) and a random suffix; the same for every call in
    one process and key, so a sweep's directory is one."""
    if _key not in _STAMP:
        now = _dt.datetime.now(_dt.timezone.utc)
        _STAMP[_key] = f"{now:%Y-%m-%d_%H-%M-%S}-{now.microsecond // 1000:03d}-{secrets.token_hex(2)}"
    return _STAMP[_key]


def accuracy_tag(preset: str, overrides) -> str:
    """``preset`` with every ``accuracy.<knob>=<value>`` override of the command line appended."""
    parts = [str(preset)]
    for o in overrides or ():
        key, sep, val = str(o).lstrip("+~").partition("=")
        if sep and key.startswith("accuracy.") and key != "accuracy.name":
            parts.append(key.split(".", 1)[1] + "".join(c if c.isalnum() or c in ".-" else "_" for c in val))
    return "-".join(parts)


def recording_id(scene: str, ablation: str, accuracy: str, run_dir) -> str:
    """The Rerun recording id of a run: it names the run, so the recordings of a multirun can be
    told apart in one viewer, and files logged later for the run (raf-render's images) join it."""
    return f"{scene} | {ablation} | {accuracy} | {Path(run_dir).name}"


def run_dir_or_resume(resume: str, default: str) -> str:
    """The run directory: the one being resumed, else the default name."""
    return str(resume) if resume else default


def register_resolvers() -> None:
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("raf_stamp"):
        OmegaConf.register_new_resolver("raf_stamp", stamp)
        OmegaConf.register_new_resolver("raf_accuracy_tag", accuracy_tag)
        OmegaConf.register_new_resolver("raf_run_dir", run_dir_or_resume)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def held_runs(run_dir: Path) -> list[str]:
    """The outputs of a run already in ``run_dir``."""
    return sorted(n for n in OUTPUTS if (Path(run_dir) / n).exists())


class Claim:
    """Ownership of a run directory; :meth:`release` when the run ends."""

    def __init__(self, run_dir: Path):
        self.run_dir = Path(run_dir)
        self.lock = self.run_dir / LOCK

    def release(self) -> None:
        try:
            if json.loads(self.lock.read_text()).get("pid") == os.getpid():
                self.lock.unlink()
        except (OSError, ValueError):
            pass


def _take_lock(lock: Path) -> bool:
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w") as fh:
        json.dump({"pid": os.getpid(), "host": socket.gethostname()}, fh)
    return True


def claim(run_dir: Path, *, overwrite: bool = False, resume: bool = False) -> Claim:
    """Own ``run_dir`` for this process or raise RunDirError. Another live process's lock is always
    refused; a lock left by a process that died (same host) is taken over. Outputs of an earlier run
    are refused unless ``overwrite`` (they are removed) or ``resume`` (they are kept)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    lock = run_dir / LOCK
    if not _take_lock(lock):
        try:
            owner = json.loads(lock.read_text())
        except (OSError, ValueError):
            owner = {}
        same_host = owner.get("host") == socket.gethostname()
        if owner and (not same_host or _alive(int(owner.get("pid", -1)))):
            raise RunDirError(f"{run_dir}: another RAF process (pid {owner.get('pid')} on {owner.get('host')}) is "
                              "running in this directory; pick another hydra.run.dir")
        lock.unlink(missing_ok=True)  # its owner is gone (killed): the directory is free again
        if not _take_lock(lock):
            raise RunDirError(f"{run_dir}: another RAF process took this directory at the same moment")
    held = held_runs(run_dir)
    if held and not (overwrite or resume):
        Claim(run_dir).release()
        raise RunDirError(f"{run_dir}: already holds a run ({', '.join(held)}); pass overwrite=true to replace it, "
                          f"resume={run_dir} to continue it, or choose another hydra.run.dir")
    if held and overwrite and not resume:
        for name in held:
            p = run_dir / name
            shutil.rmtree(p) if p.is_dir() else p.unlink()
    return Claim(run_dir)


def write_hydra_files(run_dir: Path, task_cfg, hydra_cfg, overrides, *, name: str = "config.yaml") -> None:
    """What Hydra writes to ``.hydra/`` (config, hydra, overrides), written after the claim."""
    from omegaconf import OmegaConf

    from raf.io.atomic import atomic_path

    folder = Path(run_dir) / HYDRA_DIR
    for fname, obj in ((name, task_cfg), ("hydra.yaml", hydra_cfg), ("overrides.yaml", overrides)):
        with atomic_path(folder / fname) as tmp:
            OmegaConf.save(obj, tmp)
