"""Hydra callbacks of RAF.

``MultirunTable`` keeps one table per multirun, ``<sweep dir>/summary.csv`` and ``summary.md``:
after every job (in the process that ran it, so also under parallel launchers) it re-reads every
job of the sweep (raf/experiments/sweep.py) and rewrites both files atomically, so a partly
finished sweep is readable at any time and concurrent jobs cannot leave a torn table. Each job
is one row, by job number: its status (stopped and interrupted jobs with their cause), a column
per swept key, and every scalar metric (raf.experiments.sweep.METRICS; the CSV in SI units
under the metrics.json keys, the Markdown in the units of its headers). summary.md opens with
the sweep's progress and an estimate of the time left.
"""

from __future__ import annotations

import logging
from pathlib import Path

from hydra.experimental.callback import Callback

from raf.experiments.sweep import job_row, load_jobs, readable, swept_keys, sweep_size


def rows(jobs, swept: list[str]) -> list[dict]:
    """One dict per job: job, status, then raf.experiments.sweep.job_row's columns, cause, dir."""
    return [{"job": j.number if j.number >= 0 else j.dir.name, "status": j.status, **job_row(j, swept),
             "cause": j.cause, "dir": str(j.dir)} for j in jobs]


def progress(jobs, total: int | None) -> str:
    """One line: how many jobs finished, how they ended, and the time left at the mean wall time
    of the finished ones (one job at a time; a parallel launcher divides it)."""
    done = [j for j in jobs if j.metrics is not None or j.failure is not None]
    n_stop = sum(j.failure is not None for j in jobs)
    n_int = sum(j.status.startswith("interrupted") for j in jobs)
    walls = [j.value("timing.wall_s") for j in done if j.value("timing.wall_s") is not None]
    parts = [f"{len(done)} of {total if total is not None else '?'} jobs finished",
             f"{len(done) - n_stop - n_int} complete, {n_stop} stopped, {n_int} interrupted"]
    if total is not None and walls and len(done) < total:
        left = (total - len(done)) * sum(walls) / len(walls)
        parts.append(f"about {left / 60:.1f} min left at {sum(walls) / len(walls):.1f} s a job, one at a time")
    return "; ".join(parts)


def write_summary(sweep_dir: Path):
    """Rewrite the sweep's summary from the jobs present now; returns (table, progress line)."""
    import pandas as pd

    from raf.io.atomic import atomic_path

    sweep_dir = Path(sweep_dir)
    jobs = load_jobs([sweep_dir]) if sweep_dir.is_dir() else []
    swept = swept_keys(jobs)
    table = pd.DataFrame(rows(jobs, swept))
    line = progress(jobs, sweep_size(sweep_dir))
    shown = readable(table.drop(columns=["dir"])) if len(table) else table
    md = [f"# Sweep {sweep_dir.name}", "", line, "", f"Swept: {', '.join(f'`{k}`' for k in swept) or 'nothing'}.", "",
          shown.to_markdown(index=False, floatfmt=".4g") if len(shown) else "(no job has finished yet)", ""]
    for name, text in (("summary.csv", table.to_csv(index=False)), ("summary.md", "\n".join(md))):
        with atomic_path(sweep_dir / name) as tmp:
            tmp.write_text(text + "\n")
    return table, line


class MultirunTable(Callback):
    def on_job_end(self, config, job_return, **kwargs) -> None:
        from hydra.core.hydra_config import HydraConfig

        hc = HydraConfig.get()
        if hc.mode is None or str(hc.mode) != "RunMode.MULTIRUN":
            return
        _, line = write_summary(Path(hc.sweep.dir))
        logging.getLogger("raf").info(f"sweep {hc.sweep.dir}: {line}")
