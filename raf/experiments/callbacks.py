"""Hydra callbacks of RAF.

``MultirunTable`` keeps one table per multirun, ``<sweep dir>/summary.csv`` and ``summary.md``:
after every job (in the process that ran it, so also under parallel launchers) it re-reads the
``metrics.json`` of every finished job of the sweep and rewrites both files atomically, so a
partly finished sweep is readable at any time and concurrent jobs cannot leave a torn table.
"""

from __future__ import annotations

import json
from pathlib import Path

from hydra.experimental.callback import Callback

COLUMNS = ["job", "status", "commit", "scene", "ablation", "accuracy", "device", "wall_s", "wall_s_per_sim_s", "substeps",
           "penetration_max_m", "penetration_fraction", "momentum_error", "covariance_error_mean", "particles", "dir"]


def row(run_dir: Path, m: dict) -> dict:
    t = m.get("timing", {})
    from raf.experiments.report import commit_of

    status = "complete" if m.get("complete", True) else f"interrupted ({(m.get('interrupted') or {}).get('signal')})"
    return {"job": run_dir.name, "status": status, "commit": commit_of(m), "scene": m.get("scene"), "ablation": m.get("ablation"), "accuracy": m.get("accuracy"),
            "device": m.get("device"), "wall_s": t.get("wall_s"), "wall_s_per_sim_s": t.get("wall_s_per_sim_s"),
            "substeps": t.get("substeps"), "penetration_max_m": m["penetration"]["max_m"],
            "penetration_fraction": m["penetration"]["fraction"], "momentum_error": m["momentum"]["relative_error"],
            "covariance_error_mean": m["covariance"]["relative_error_mean"], "particles": m.get("particles"),
            "dir": str(run_dir)}


def write_summary(sweep_dir: Path):
    """Rewrite the sweep's summary from the metrics.json files present now; returns the table."""
    import pandas as pd

    from raf.io.atomic import atomic_path

    sweep_dir = Path(sweep_dir)
    rows = []
    for mpath in sorted(sweep_dir.glob("*/metrics.json")):
        try:
            rows.append(row(mpath.parent, json.loads(mpath.read_text())))
        except (json.JSONDecodeError, KeyError):
            continue  # a job writing its file right now, or one from an older RAF
    table = pd.DataFrame(rows, columns=COLUMNS)
    for name, text in (("summary.csv", table.to_csv(index=False)), ("summary.md", table.to_markdown(index=False))):
        with atomic_path(sweep_dir / name) as tmp:
            tmp.write_text(text + "\n")
    return table


class MultirunTable(Callback):
    def on_job_end(self, config, job_return, **kwargs) -> None:
        from hydra.core.hydra_config import HydraConfig

        hc = HydraConfig.get()
        if hc.mode is None or str(hc.mode) != "RunMode.MULTIRUN":
            return
        write_summary(Path(hc.sweep.dir))
