"""``raf-sim``: the Hydra entry point. compose -> check -> open the sinks -> build -> run -> score -> write."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig

from raf.config import check_config, register_configs
from raf.errors import RafError, SimulationBlowUp
from raf.io.sinks import drop_sinks, open_sinks

CONF_DIR = str(Path(__file__).resolve().parent.parent / "conf")

register_configs()


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="config")
def _main(cfg) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    log = logging.getLogger("raf").info  # Hydra sends it to the console and to the run's app.log
    log(f"scene={cfg.scene.name} ablation={cfg.ablation.name} accuracy={cfg.accuracy.name} device={cfg.device}")
    try:
        check_config(cfg)  # bad input: an error before any sink is opened
        # the sink processes import rerun-sdk / usd-core and open their files while this process
        # imports the solvers (raf.runner: Warp, Newton, SciPy), checks the device (Warp's CUDA
        # start-up) and builds the world; an error there discards what the sinks began
        sink_seconds: dict[str, float] = {}
        sinks = open_sinks(cfg, run_dir, sink_seconds)
        try:
            from raf.runner import run_scene
        except BaseException:
            drop_sinks(sinks, discard=True)
            raise
        m = run_scene(cfg, run_dir, log=log, sinks=sinks, sink_seconds=sink_seconds)
    except RafError as exc:
        logging.getLogger("raf").error(f"{type(exc).__name__}: {exc}")
        print(f"raf-sim: error: {exc}", file=sys.stderr)
        print(f"raf-sim: partial outputs (if any) are in {run_dir}", file=sys.stderr)
        if str(HydraConfig.get().mode) == "RunMode.MULTIRUN" and isinstance(exc, SimulationBlowUp):
            return  # a sweep goes on past a job that blew up (failure.json says how); raf-report maps it
        sys.exit(1)
    t = m["timing"]
    log(f"done: {t['steps']} steps, {t['substeps']} substeps, {t['wall_s']:.1f} s wall "
          f"({t['wall_s_per_sim_s']:.1f} s per simulated s)")
    log(f"penetration max {m['penetration']['max_m']:.2e} m, momentum error {m['momentum']['relative_error']:.2e}, "
          f"covariance error mean {m['covariance']['relative_error_mean']:.3f}")
    print(f"[raf] outputs in {run_dir}:")
    for name in ("recording.rrd", "frames/", "trajectory.npz", "metrics.json"):
        print(f"        {run_dir / name}")
    print(f"[raf] view: rerun {run_dir / 'recording.rrd'}    score: raf-score {run_dir}")


def main() -> None:
    _main()


if __name__ == "__main__":
    main()
