"""``raf-sim``: the Hydra entry point. claim the run directory -> check -> open the sinks -> build
-> run -> score -> write.

Every failure ends the same way: one line on the console, the error in ``app.log`` (with its
traceback when it is not a RafError, or with ``debug=true``), a non-zero exit status, and the
run directory as the failure rules of raf/runner.py leave it. A signal stops the run at the next
frame boundary (raf/interrupts.py) and exits with 130 (SIGINT) or 143 (SIGTERM).
"""

from __future__ import annotations

import importlib.util
import logging
import sys
import traceback
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from raf.config import apply_added, check_config, register_configs, rewrite_added
from raf.errors import ConfigError, MissingExtraError, RafError, RunInterrupted, SimulationBlowUp
from raf.interrupts import EXIT_CODES, StopRequest
from raf.io.run_dir import CHECKPOINT_DIR, HYDRA_DIR, claim, write_hydra_files
from raf.io.sinks import drop_sinks, open_sinks

CONF_DIR = str(Path(__file__).resolve().parent.parent / "conf")
# hydra/launcher=<name> -> the plugin module it needs and the extra that installs it
LAUNCHER_PLUGINS = {"local_parallel": "hydra_plugins.hydra_joblib_launcher", "slurm": "hydra_plugins.hydra_submitit_launcher",
                    "ray": "hydra_plugins.hydra_ray_launcher"}

register_configs()
_stop = StopRequest()


def _fail(exc: BaseException, run_dir: Path | None, debug: bool) -> None:
    """Log ``exc`` (a traceback in app.log unless it is a RafError) and print one line."""
    log = logging.getLogger("raf")
    if isinstance(exc, RafError):
        log.error(f"{type(exc).__name__}: {exc}" + ("\n" + traceback.format_exc() if debug else ""))
        print(f"raf-sim: error: {exc}", file=sys.stderr)
    else:  # a bug or an unforeseen fault: the traceback goes to app.log, one line to the console
        log.error(f"internal error {type(exc).__name__}: {exc}\n{traceback.format_exc()}")
        print(f"raf-sim: internal error: {type(exc).__name__}: {exc} (traceback in "
              f"{run_dir / 'app.log' if run_dir else 'app.log'})", file=sys.stderr)
    if debug:
        traceback.print_exc()
    if run_dir is not None:
        print(f"raf-sim: partial outputs (if any) are in {run_dir}", file=sys.stderr)


def _resumed_config(cfg, run_dir: Path):
    """The config of the run being resumed (its own .hydra/config.yaml), checked against the schema."""
    from raf.config import RafConfig

    saved = run_dir / HYDRA_DIR / "config.yaml"
    if not saved.is_file():
        raise ConfigError(f"resume={run_dir}: no {saved}; is it a raf-sim run directory?")
    extra = [o for o in HydraConfig.get().overrides.task if not str(o).split("=", 1)[0].lstrip("+~") in
             ("resume", "debug", "hydra.run.dir") and not str(o).startswith("hydra")]
    if extra:
        raise ConfigError(f"resume={run_dir}: a resumed run keeps the config it was started with; drop {extra}")
    if (run_dir / "metrics.json").is_file() and not (run_dir / "interrupted.json").is_file():
        raise ConfigError(f"resume={run_dir}: the run finished (metrics.json, no interrupted.json); nothing to resume")
    merged = apply_added(OmegaConf.merge(OmegaConf.structured(RafConfig), OmegaConf.load(saved)))
    merged.resume = str(cfg.resume)
    merged.debug = bool(cfg.debug)
    return merged


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="config")
def _main(cfg) -> None:
    from raf import provenance

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    log = logging.getLogger("raf").info  # Hydra sends it to the console and to the run's app.log
    resume = bool(cfg.resume)
    try:
        owner = claim(run_dir, overwrite=bool(cfg.overwrite), resume=resume)
    except RafError as exc:  # another run's directory: nothing of it is touched
        _fail(exc, None, bool(cfg.debug))
        sys.exit(1)
    try:
        if resume:
            cfg = _resumed_config(cfg, run_dir)
            from raf.io.checkpoint import recover

            recover(run_dir)
            for stale in ("metrics.json", "interrupted.json", "failure.json"):
                (run_dir / stale).unlink(missing_ok=True)
        else:
            cfg = apply_added(cfg)  # scene entries added whole on the command line (raf/config.py)
            hc = HydraConfig.get()
            write_hydra_files(run_dir, cfg, OmegaConf.create({"hydra": OmegaConf.to_container(hc)}), hc.overrides.task)
        log(f"scene={cfg.scene.name} ablation={cfg.ablation.name} accuracy={cfg.accuracy.name} device={cfg.device}"
            + (f" (resuming {run_dir})" if resume else ""))
        prov = provenance.collect(cfg)
        check_config(cfg)  # bad input: an error before any sink is opened
        # the sink processes import rerun-sdk / usd-core and open their files while this process
        # imports the solvers (raf.runner: Warp, Newton, SciPy), checks the device (Warp's CUDA
        # start-up) and builds the world; an error there discards what the sinks began
        sink_seconds: dict[str, float] = {}
        sinks = open_sinks(cfg, run_dir, sink_seconds, resume_from=run_dir / CHECKPOINT_DIR if resume else None)
        try:
            from raf.runner import run_scene
        except BaseException:
            drop_sinks(sinks, discard=True)
            raise
        m = run_scene(cfg, run_dir, log=log, sinks=sinks, sink_seconds=sink_seconds, stop=_stop, resume=resume, prov=prov)
    except RunInterrupted as exc:
        logging.getLogger("raf").warning(f"RunInterrupted: {exc}")
        has_ckpt = (run_dir / CHECKPOINT_DIR / "runner.json").is_file()
        print(f"raf-sim: {exc}; " + (f"continue it with: raf-sim resume={run_dir}" if has_ckpt else
                                      "it wrote no checkpoint (output.checkpoint_every=N makes runs resumable)"),
              file=sys.stderr)
        sys.exit(EXIT_CODES.get(exc.signal_name, 1))
    except Exception as exc:
        _fail(exc, run_dir, bool(cfg.debug))
        if str(HydraConfig.get().mode) == "RunMode.MULTIRUN" and isinstance(exc, SimulationBlowUp):
            return  # a sweep goes on past a job that blew up (failure.json says how); raf-report maps it
        sys.exit(1)
    finally:
        owner.release()
    t = m["timing"]
    log(f"done: {t['steps']} steps, {t['substeps']} substeps, {t['wall_s']:.1f} s wall "
        f"({t['wall_s_per_sim_s']:.1f} s per simulated s)")
    log(f"penetration max {m['penetration']['max_m']:.2e} m, momentum error {m['momentum']['relative_error']:.2e}, "
        f"covariance error mean {m['covariance']['relative_error_mean']:.3f}")
    print(f"[raf] outputs in {run_dir}:")
    for name in ("recording.rrd", "frames/", "trajectory.npz", "metrics.json"):
        print(f"        {run_dir / name}")
    print(f"[raf] view: rerun {run_dir / 'recording.rrd'}    score: raf-score {run_dir}")


def check_launcher(argv: list[str]) -> None:
    """A launcher whose Hydra plugin is not installed: a MissingExtraError naming the extra."""
    for a in argv:
        if a.startswith("hydra/launcher="):
            name = a.split("=", 1)[1]
            mod = LAUNCHER_PLUGINS.get(name)
            if mod is not None and importlib.util.find_spec(mod) is None:
                raise MissingExtraError(f"hydra/launcher={name} needs {mod.split('.')[-1].replace('_', '-')}, which the "
                                        "'cluster' extra installs (pip install -e '.[cluster]')")


def main() -> None:
    try:
        check_launcher(sys.argv[1:])
    except RafError as exc:
        print(f"raf-sim: error: {exc}", file=sys.stderr)
        sys.exit(1)
    sys.argv[1:] = rewrite_added(sys.argv[1:])  # +scene.static.NAME={...} (raf/config.py)
    with _stop:  # from the start: a Ctrl-C during start-up stops the run after its first frame
        _main()


if __name__ == "__main__":
    main()
