"""raf.app opens the output sinks before it imports the solvers, so that the sink processes import
rerun-sdk and usd-core while the run's own process imports Warp and Newton (raf/io/sinks.py).
That only holds while the modules raf.app imports first stay light."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("warp", "newton", "scipy", "trimesh", "rerun", "pxr")


def test_the_app_and_the_sinks_module_import_no_solver_or_sink_library():
    code = ("import sys, json, raf.app, raf.io.sinks; "
            f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_a_bad_scene_through_the_app_leaves_no_output_file(tmp_path):
    # the app opens the sinks (child processes that create the recording's partial file) before
    # the world is built; a scene that would leave the grid is found while building, and the run
    # directory keeps only Hydra's own records
    run = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "raf.app", f"hydra.run.dir={run}", "scene=block_drop", "accuracy=draft",
                           "scene.dynamic.block.transform.position=[0.0,0.0,0.33]"],
                          cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 1
    assert "outside the grid interior" in proc.stderr
    assert sorted(p.name for p in run.iterdir()) == [".hydra", "app.log"]
