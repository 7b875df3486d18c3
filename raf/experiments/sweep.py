"""The jobs of a sweep as data: what each job overrode, how it ended, and its scalar metrics.

A job is a run directory: ``.hydra/overrides.yaml`` (what it was started with), and then one of
``metrics.json`` (complete, or interrupted with ``interrupted.json``), ``failure.json`` (stopped:
a blow-up or a fault, with solver, step and cause) or neither (still running, or killed). The
swept keys are the overridden keys whose values differ between the jobs; everything a report or
summary says about "what changed" comes from them.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

# keys that say where and how a job wrote, not what it simulated
_NOT_SWEPT = re.compile(r"^(hydra|output|resume|overwrite|debug)(\.|$)")

# every scalar metric a summary or report shows: dotted key in metrics.json -> (words, unit, scale)
METRICS = {
    "timing.wall_s": ("wall time", "s", 1.0),
    "timing.wall_s_per_sim_s": ("wall time per simulated second", "s/s", 1.0),
    "timing.substeps": ("substeps", "", 1.0),
    "particles": ("particles", "", 1.0),
    "penetration.max_m": ("deepest particle in M_static", "mm", 1e3),
    "penetration.fraction": ("particles in M_static, largest share", "%", 100.0),
    "penetration.visible_gaussians.max_m": ("deepest visible Gaussian in M_static", "mm", 1e3),
    "inter_body_max": ("inter-body penetration, largest pair", "%", 100.0),
    "momentum.relative_error": ("momentum balance error", "", 1.0),
    "covariance.relative_error_mean": ("covariance consistency error, mean", "", 1.0),
    "covariance.spd_fraction": ("SPD covariances", "%", 100.0),
    "energy.max_rise_fraction": ("largest energy rise", "%", 100.0),
    "energy.max_rise_net_fraction": ("largest energy rise beyond the bodies' work", "%", 100.0),
    "chamfer_mean_m": ("trajectory error, Chamfer mean", "mm", 1e3),
    "com_max_m": ("centre-of-mass error, largest", "mm", 1e3),
}


REFERENCE_METRICS = ("chamfer_mean_m", "com_max_m")  # against a reference run: only an accuracy report has them
RUN_METRICS = [k for k in METRICS if k not in REFERENCE_METRICS]  # what each run's metrics.json gives


def label(key: str) -> str:
    """A metric's axis or column label in words with its unit."""
    words, unit, _ = METRICS.get(key, (key, "", 1.0))
    return f"{words} ({unit})" if unit else words


def scaled(key: str, value):
    """A metric's value in the unit of its label."""
    return None if value is None else value * METRICS.get(key, ("", "", 1.0))[2]


@dataclass
class Job:
    dir: Path
    number: int  # Hydra's job number (the directory's leading digits), -1 if none
    overrides: dict = field(default_factory=dict)  # key -> value, as given on the command line
    metrics: dict | None = None
    failure: dict | None = None

    @property
    def status(self) -> str:
        if self.failure is not None:
            return "stopped"
        if self.metrics is None:
            return "running or killed"
        if not self.metrics.get("complete", True):
            return f"interrupted ({(self.metrics.get('interrupted') or {}).get('signal', '?')})"
        return "complete"

    @property
    def cause(self) -> str:
        """Why it did not complete, in one line ('' if it did)."""
        if self.failure is not None:
            f = self.failure
            return f"{f.get('solver', '?')} at step {f.get('step', '?')} (t = {f.get('time_s', float('nan')):.4g} s): " \
                   f"{f.get('detail', f.get('error', ''))}"
        if self.metrics is None:
            return "no metrics.json or failure.json (still running, or killed)"
        i = self.metrics.get("interrupted")
        return f"signal {i.get('signal')} after frame {i.get('step')}" if i else ""

    @cached_property
    def _saved_config(self):
        path = self.dir / ".hydra" / "config.yaml"
        if not path.is_file():
            return None
        from omegaconf import OmegaConf

        return OmegaConf.load(path)

    def saved(self, key: str):
        """A value of the config the job saved (.hydra/config.yaml, read once), by dotted key; None
        if absent (how a job that stopped before writing metrics says its scene, ablation and preset)."""
        from omegaconf import OmegaConf

        cfg = self._saved_config
        return None if cfg is None else OmegaConf.select(cfg, key, default=None)

    def value(self, key: str):
        """A scalar metric by dotted key (None where the job has none)."""
        if self.metrics is None:
            return None
        if key == "inter_body_max":
            pairs = (self.metrics.get("penetration") or {}).get("inter_body") or {}
            return max(pairs.values()) if pairs else None
        d = self.metrics
        for part in key.split("."):
            if not isinstance(d, dict) or part not in d:
                return None
            d = d[part]
        return d if isinstance(d, (int, float)) and not isinstance(d, bool) else None


def commit_of(m: dict) -> str:
    """A run's RAF commit (short), ``+dirty`` when its checkout had changes; ``?`` if unknown."""
    raf = (m.get("provenance") or {}).get("raf") or {}
    c = raf.get("commit")
    return "?" if not c else c[:10] + ("+dirty" if raf.get("dirty") else "")


def device_of(m: dict) -> str:
    """The device a run used, with the GPU's name where it had one."""
    gpu = (m.get("provenance") or {}).get("gpu")
    return f"{m['device']} ({gpu['name']})" if gpu else str(m["device"])


def job_row(j: Job, swept: list[str]) -> dict:
    """What a summary or report says of one job: its swept values, scene, ablation and preset
    (from the saved config where it wrote no metrics), device, commit and every run metric (SI)."""
    m = j.metrics or {}
    return {**{k: j.overrides.get(k) for k in swept},
            **{k: m[k] if k in m else j.saved(f"{k}.name") for k in ("scene", "ablation", "accuracy")},
            "device": device_of(m) if m else None, "commit": commit_of(m) if m else None,
            **{k: j.value(k) for k in RUN_METRICS}}


def readable(table):
    """A table of job rows for reading: metrics in the units of their labels, columns named in
    words, and the metrics no job has left out."""
    t = table.copy()
    keys = [k for k in METRICS if k in t]
    for k in keys:
        t[k] = [scaled(k, v) for v in t[k]]
    return t.rename(columns={k: label(k) for k in keys}).dropna(axis=1, how="all")


def _overrides(run: Path) -> dict:
    path = run / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return {}
    from omegaconf import OmegaConf

    out = {}
    for item in OmegaConf.load(path):
        k, _, v = str(item).partition("=")
        out[k.lstrip("+~")] = v
    return out


def _number(run: Path) -> int:
    m = re.match(r"(\d+)", run.name)
    return int(m.group(1)) if m else -1


def load_jobs(paths) -> list[Job]:
    """Every job under the given sweep or run directories, sorted by job number."""
    dirs = []
    for p in map(Path, paths):
        if (p / ".hydra").is_dir() or (p / "metrics.json").is_file() or (p / "failure.json").is_file():
            dirs.append(p)
        else:
            dirs += sorted(q for q in p.iterdir() if q.is_dir() and ((q / ".hydra").is_dir() or (q / "metrics.json").is_file()
                                                                     or (q / "failure.json").is_file()))
    jobs = []
    for d in dirs:
        read = lambda name: json.loads((d / name).read_text()) if (d / name).is_file() else None
        try:
            metrics = read("metrics.json")
        except json.JSONDecodeError:  # being written right now
            metrics = None
        jobs.append(Job(d, _number(d), _overrides(d), metrics, read("failure.json") if metrics is None else None))
    return sorted(jobs, key=lambda j: (j.number, j.dir.name))


def swept_keys(jobs: list[Job]) -> list[str]:
    """The overridden keys whose values differ between the jobs, in command-line order."""
    known = [j for j in jobs if j.overrides]  # a job that left no overrides.yaml says nothing here
    keys: list[str] = []
    for j in known:
        keys += [k for k in j.overrides if k not in keys and not _NOT_SWEPT.match(k)]
    return [k for k in keys if len({j.overrides.get(k) for j in known}) > 1]


def numeric(values) -> bool:
    try:
        [float(v) for v in values]
        return True
    except (TypeError, ValueError):
        return False


def sweep_size(sweep_dir: Path) -> int | None:
    """How many jobs the sweep launches, from its multirun.yaml: the comma lists of the sweeper's
    params (an experiment's) and of the command line's overrides, which win for the same key
    (Hydra's basic sweeper: the product of their lengths); None when it cannot tell (ranges,
    globs, sweeps over lists, or no multirun.yaml)."""
    path = Path(sweep_dir) / "multirun.yaml"
    if not path.is_file():
        return None
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(path).hydra
    lists = {str(k): str(v) for k, v in (OmegaConf.select(cfg, "sweeper.params", default=None) or {}).items()}
    for item in cfg.overrides.task:
        k, _, v = str(item).partition("=")
        lists[k.lstrip("+~")] = v
    n = 1
    for v in lists.values():
        if re.search(r"(range|interval|glob|choice)\(", v):
            return None
        if v.strip().startswith(("[", "{")):
            if re.search(r"[\]}]\s*,", v):  # a sweep over lists or dicts: not counted here
                return None
        elif "," in v:
            n *= len(v.split(","))
    return n
