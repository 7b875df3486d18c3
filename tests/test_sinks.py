"""raf.app opens the output sinks before it imports the solvers, so that the sink processes import
rerun-sdk and usd-core while the run's own process imports Warp and Newton (raf/io/sinks.py).
That only holds while the modules raf.app imports first stay light."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("warp", "newton", "scipy", "trimesh", "rerun", "pxr")


def test_the_app_and_the_sinks_module_import_no_solver_or_sink_library():
    code = ("import sys, json, raf.app, raf.io.sinks; "
            f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_checking_any_shipped_scene_imports_no_solver_or_sink_library():
    # raf-sim runs check_config before it opens the sinks: importing Warp and trimesh there (the
    # device check, the synthetic assets' registry) held the sinks back 1.5 s on this CPU
    # (a scene that reads the real donut from ../shared stops at that file where it is absent)
    scenes = sorted(p.stem for p in (ROOT / "conf" / "scene").glob("*.yaml"))
    code = f"""
import sys, json
from raf.config import check_config, compose
from raf.errors import ConfigError
checked = []
for s in {scenes!r}:
    try:
        check_config(compose(["scene=" + s, "device=cuda:0"]))
        checked.append(s)
    except ConfigError as exc:
        if "../shared" not in str(exc):
            raise
print(json.dumps({{"checked": checked, "heavy": [m for m in {HEAVY!r} if m in sys.modules]}}))
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(res["checked"]) >= 8 and res["heavy"] == []


def test_the_synthetic_asset_names_the_check_knows_are_the_assets_there_are():
    from raf.assets.synthetic import SYNTHETIC
    from raf.config import SYNTHETIC_ASSETS

    assert sorted(SYNTHETIC) == sorted(SYNTHETIC_ASSETS)


def test_a_device_the_machine_lacks_through_the_app_leaves_no_output_file(tmp_path):
    # the device is checked after the sinks are opened (it needs Warp); they are discarded
    run = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "raf.app", f"hydra.run.dir={run}", "scene=block_drop", "accuracy=draft",
                           "device=cuda:7"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 1
    assert "device: 'cuda:7' is not available on this machine" in proc.stderr
    assert sorted(p.name for p in run.iterdir()) == [".hydra", "app.log"]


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


PROBE = '''
import json, sys
from pathlib import Path

class Probe:
    def __init__(self, path):
        self.path = Path(path)

    def close(self):
        found = {}
        for mod in ("pandas", "json"):
            try:
                __import__(mod)
                found[mod] = True
            except ImportError:
                found[mod] = False
        import numpy as np, pyarrow as pa
        arr = pa.array(np.arange(3, dtype=np.float32))  # what makes pyarrow look for pandas
        found["pyarrow_values"] = arr.to_pylist()
        self.path.write_text(json.dumps(found))
'''


def test_a_sink_process_treats_the_modules_it_is_told_of_as_not_installed(tmp_path, monkeypatch):
    # the Rerun child is told pandas is not there (raf/io/sinks.py, CHILD_UNIMPORTABLE), so that
    # pyarrow's first conversion does not import it; pyarrow must still convert arrays
    pytest.importorskip("pandas", reason="pandas is a dependency of the reports; without it there is nothing to block")
    from raf.io.sink_process import SinkProcess
    from raf.io.sinks import CHILD_UNIMPORTABLE

    (tmp_path / "probe_sink.py").write_text(PROBE)
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    out = tmp_path / "found.json"
    probe = SinkProcess("probe_sink:Probe", out, name="probe", unimportable=CHILD_UNIMPORTABLE["logging"])
    probe.close()
    assert json.loads(out.read_text()) == {"pandas": False, "json": True, "pyarrow_values": [0.0, 1.0, 2.0]}
    probe = SinkProcess("probe_sink:Probe", out, name="probe")  # told nothing: pandas imports as usual
    probe.close()
    assert json.loads(out.read_text())["pandas"] is True
