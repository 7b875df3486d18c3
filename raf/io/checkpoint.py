"""Checkpoints of a running simulation, and resuming from them.

What a checkpoint holds is found, not listed: :func:`state_of` walks the World's object graph
(every RAF and Newton object it reaches, their dicts, lists and tuples) and collects each Warp
array, NumPy array, random generator and plain scalar by its attribute path. Listing each solver's
fields by hand would have to be kept up to date with every solver and coupling; a walk cannot
forget one.

Only what the run changed is written. The World is built again from the same config before a
checkpoint is loaded, and building is deterministic (the seed fixes every random choice), so a
value still equal to its value just after the build needs no saving: the rebuilt World has it.
This also keeps device pointers out of a checkpoint: a Warp mesh id, or an array of them, is set
at build and never changes, so it is never saved, and the rebuilt World keeps its own.

A checkpoint is a folder ``checkpoint/`` of the run directory with ``state.npz`` (the changed
values), ``runner.json`` (the frame counter and what the frame loop carries), the trajectory so
far and the recording's and USD stage's copies up to it; it is written beside the old one and
swapped in by renames, so a kill at any moment leaves either the old or the new checkpoint whole
(:func:`recover` puts the old one back if the kill fell between the two renames).
"""

from __future__ import annotations

import inspect
import json
import os
import shutil
from pathlib import Path

import numpy as np
import warp as wp

from raf.errors import RafError
from raf.io.run_dir import CHECKPOINT_DIR as DIR
STATE = "state.npz"
RUNNER = "runner.json"
FORMAT = 1

# attributes never walked: the config, timers, cached graphs, output helpers and geometry that
# the build makes and no step changes (its arrays stay as built)
SKIP = frozenset({"cfg", "timer", "_graphs", "log", "phases", "_f64", "_counts", "captures", "static_mesh", "mesh", "template", "recouplers",
                  "skins", "cloth_faces"})
SCALARS = (bool, int, float, str, type(None))


class CheckpointError(RafError):
    """A checkpoint is missing, damaged or does not match the run it is loaded into."""


def _walk(obj, path: str, out: dict, seen: set) -> None:
    if isinstance(obj, wp.array):
        out[path] = obj
        return
    if isinstance(obj, (np.ndarray, np.random.Generator)) or isinstance(obj, SCALARS) or isinstance(obj, np.generic):
        out[path] = obj
        return
    if id(obj) in seen:
        return
    seen.add(id(obj))
    if isinstance(obj, dict):
        for k, v in obj.items():
            if isinstance(k, (str, int)) and str(k) not in SKIP:
                # a StrEnum key (a solver's name) as its plain string, which the path's reader parses
                key = str(k) if isinstance(k, str) else k
                _walk(v, f"{path}[{key!r}]", out, seen)
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _walk(v, f"{path}[{i}]", out, seen)
    else:
        mod = type(obj).__module__ or ""
        if not (mod.startswith("raf.") or mod.startswith("newton")) or not hasattr(obj, "__dict__"):
            return
        for k, v in vars(obj).items():
            if k in SKIP or inspect.isroutine(v) or isinstance(v, type):  # not a callable object (a coupling)
                continue
            _walk(v, f"{path}.{k}", out, seen)


def leaves(world) -> dict:
    """Every value of ``world`` a checkpoint may hold, by attribute path (in a fixed order)."""
    out: dict = {}
    _walk(world, "world", out, set())
    return out


def _value(v):
    """A host copy of a leaf, comparable and storable."""
    if isinstance(v, wp.array):
        return v.numpy().copy() if v.ptr is not None or v.size == 0 else None
    if isinstance(v, np.random.Generator):
        return json.dumps(v.bit_generator.state, default=int)
    if isinstance(v, np.ndarray):
        return v.copy()
    if isinstance(v, np.generic):  # kept with its type: float32 arithmetic differs from float64's
        return {"np": v.dtype.str, "v": v.item()}
    return v


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape
                and a.dtype == b.dtype and a.tobytes() == b.tobytes())
    return type(a) is type(b) and a == b


class Baseline:
    """The World's values just after its build: what a checkpoint leaves out."""

    def __init__(self, world):
        self.values = {k: _value(v) for k, v in leaves(world).items()}


def changed_state(world, baseline: Baseline) -> tuple[dict, dict, dict]:
    """(arrays, scalars, created) of ``world`` that differ from ``baseline``, by path. ``created``
    names the Warp dtype of each array that did not exist at the build (a solver allocates some
    on its first step), so that :func:`restore` can make it."""
    arrays, scalars, created = {}, {}, {}
    for k, v in leaves(world).items():
        val = _value(v)
        if k in baseline.values and _same(val, baseline.values[k]):
            continue
        if isinstance(val, np.ndarray):
            arrays[k] = val
            if k not in baseline.values and isinstance(v, wp.array):
                created[k] = v.dtype.__name__
        elif isinstance(v, np.random.Generator):
            scalars[k] = {"rng": val}
        elif val is None and isinstance(v, wp.array):
            continue  # an array without storage: nothing to keep
        else:
            scalars[k] = val
    return arrays, scalars, created


def _warp_dtype(name: str):
    dtype = getattr(wp, name, None) or getattr(wp.types, name, None)
    if dtype is None:
        raise CheckpointError(f"checkpoint: Warp dtype {name} unknown to this Warp")
    return dtype


def _parent(world, path: str):
    """The object and final key (attribute name or item key) of a leaf path."""
    import ast
    import re

    parts = re.findall(r"\.(\w+)|\[([^\]]+)\]", path[len("world"):])
    obj = world
    for i, (attr, item) in enumerate(parts):
        last = i == len(parts) - 1
        key = attr if attr else ast.literal_eval(item)
        if last:
            return obj, key, bool(attr)
        obj = getattr(obj, key) if attr else obj[key]
    raise CheckpointError(f"checkpoint: bad path {path}")


def restore(world, arrays: dict, scalars: dict, created: dict | None = None) -> None:
    """Put a checkpoint's values back into a freshly built ``world`` (the same config)."""
    live = leaves(world)
    created = created or {}
    for k, val in arrays.items():
        if k not in live and k in created:  # allocated after the build: made again here
            obj, key, is_attr = _parent(world, k)
            arr = wp.array(val, dtype=_warp_dtype(created[k]), device=world.device)
            setattr(obj, key, arr) if is_attr else obj.__setitem__(key, arr)
            continue
        if k not in live:
            raise CheckpointError(f"checkpoint: {k} is not in the rebuilt world (was the config changed?)")
        dst = live[k]
        if isinstance(dst, wp.array):
            if dst.numpy().shape != val.shape:
                raise CheckpointError(f"checkpoint: {k} has shape {val.shape}, the rebuilt world {dst.numpy().shape}")
            dst.assign(val)  # in place: captured graphs and views keep pointing at it
        elif isinstance(dst, np.ndarray) and dst.shape == val.shape and dst.dtype == val.dtype:
            dst[...] = val
        else:
            obj, key, is_attr = _parent(world, k)
            setattr(obj, key, val) if is_attr else obj.__setitem__(key, val)
    for k, val in scalars.items():
        if isinstance(val, dict) and "rng" in val:
            if k not in live:
                raise CheckpointError(f"checkpoint: {k} is not in the rebuilt world (was the config changed?)")
            live[k].bit_generator.state = json.loads(val["rng"])
            continue
        if isinstance(val, dict) and "np" in val:
            val = np.dtype(val["np"]).type(val["v"])
        obj, key, is_attr = _parent(world, k)
        setattr(obj, key, val) if is_attr else obj.__setitem__(key, val)


def save(run_dir: Path, world, baseline: Baseline, runner_state: dict, write_trajectory) -> Path:
    """Write ``run_dir/checkpoint`` atomically: the world's changed state, ``runner_state``
    (JSON-able) and the trajectory so far (``write_trajectory(folder)`` writes it)."""
    run_dir = Path(run_dir)
    final = run_dir / DIR
    tmp = run_dir / f".{DIR}.tmp-{os.getpid()}"
    old = run_dir / f".{DIR}.old-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        arrays, scalars, created = changed_state(world, baseline)
        with open(tmp / STATE, "wb") as fh:
            np.savez(fh, **{f"a{i}": a for i, a in enumerate(arrays.values())})
        write_trajectory(tmp)
        doc = {"format": FORMAT, "runner": runner_state, "array_paths": list(arrays), "scalars": scalars,
               "created": created}
        (tmp / RUNNER).write_text(json.dumps(doc, indent=1, default=_json_default))
        for f in tmp.iterdir():  # on disk before the swap, so a crash cannot leave a torn checkpoint
            with open(f, "rb") as fh:
                os.fsync(fh.fileno())
        if final.exists():
            os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old.exists() and not final.exists():
            os.replace(old, final)
        raise
    return final


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"checkpoint: cannot store {type(o).__name__}")


def recover(run_dir: Path) -> None:
    """A checkpoint swap killed between its two renames left only the old folder aside: put it back."""
    run_dir = Path(run_dir)
    if not (run_dir / DIR).exists():
        old = sorted(run_dir.glob(f".{DIR}.old-*"), key=lambda p: p.stat().st_mtime)
        if old:
            os.replace(old[-1], run_dir / DIR)


def load(run_dir: Path) -> tuple[dict, dict, dict, dict]:
    """(arrays, scalars, created, runner_state) of ``run_dir/checkpoint``; CheckpointError if absent or damaged."""
    recover(run_dir)
    folder = Path(run_dir) / DIR
    if not (folder / RUNNER).is_file() or not (folder / STATE).is_file():
        raise CheckpointError(f"{folder}: no checkpoint (run with output.checkpoint_every=N to write one)")
    try:
        doc = json.loads((folder / RUNNER).read_text())
        with np.load(folder / STATE, allow_pickle=False) as d:
            arrays = {p: d[f"a{i}"] for i, p in enumerate(doc["array_paths"])}
    except (OSError, ValueError, KeyError) as exc:
        raise CheckpointError(f"{folder}: damaged checkpoint ({type(exc).__name__}: {exc})") from exc
    if doc.get("format") != FORMAT:
        raise CheckpointError(f"{folder}: checkpoint format {doc.get('format')}, this RAF reads {FORMAT}")
    return arrays, doc["scalars"], doc.get("created", {}), doc["runner"]
