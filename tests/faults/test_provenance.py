"""Every run says what made it (raf/provenance.py): provenance.json, metrics.json and the
recording's properties, checked against git, the installed packages and the clock."""

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd

from raf.experiments.report import mixed_provenance_warning
from raf.experiments.sweep import commit_of, device_of
from raf.runner import run_scene

ROOT = Path(__file__).resolve().parents[2]


def test_a_run_records_its_commit_versions_machine_and_times(compose_cfg, tmp_path):
    import numpy
    import warp

    cfg = compose_cfg(["scene=block_drop", "accuracy=draft", "scene.duration=0.05", "output.usd=false", "seed=3"])
    m = run_scene(cfg, tmp_path, log=lambda *_: None)
    prov = json.loads((tmp_path / "provenance.json").read_text())
    assert m["provenance"] == prov  # the same record in metrics.json
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:  # a git checkout: the commit is HEAD's
        assert prov["raf"]["commit"] == head.stdout.strip() and isinstance(prov["raf"]["dirty"], bool)
    assert prov["versions"]["warp"] == warp.__version__ and prov["versions"]["numpy"] == numpy.__version__
    assert prov["versions"]["python"] == ".".join(map(str, sys.version_info[:3]))
    assert all(prov["versions"][k] for k in ("newton", "rerun", "hydra", "usd-core"))
    assert prov["seed"] == 3 and prov["device"] == "cpu" and prov["gpu"] is None
    assert prov["host"] and prov["cpu"] and prov["os"] and prov["command"]
    assert prov["start_utc"] < prov["end_utc"]  # ISO 8601 in UTC: text order is time order
    # the recording carries it as properties
    rrd = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "print", "--verbose",
                          str(tmp_path / "recording.rrd")], capture_output=True, text=True, timeout=120)
    assert rrd.returncode == 0 and "/__properties/provenance" in rrd.stdout
    assert all(f"provenance@{k}" in rrd.stdout for k in ("raf.commit", "raf.dirty", "versions.warp", "gpu", "seed"))


def test_report_names_each_rows_commit_and_warns_when_they_differ():
    a = {"device": "cpu", "provenance": {"raf": {"commit": "0123456789abcdef", "dirty": False}, "gpu": None}}
    b = {"device": "cuda:0", "provenance": {"raf": {"commit": "fedcba9876543210", "dirty": True},
                                            "gpu": {"name": "NVIDIA H100 80GB HBM3"}}}
    assert commit_of(a) == "0123456789" and commit_of(b) == "fedcba9876+dirty" and commit_of({"device": "cpu"}) == "?"
    assert device_of(b) == "cuda:0 (NVIDIA H100 80GB HBM3)"
    same = pd.DataFrame({"commit": [commit_of(a)] * 2, "device": [device_of(a)] * 2})
    assert mixed_provenance_warning(same) == []
    mixed = pd.DataFrame({"commit": [commit_of(a), commit_of(b)], "device": [device_of(a), device_of(b)]})
    warn = mixed_provenance_warning(mixed)
    assert any("2 RAF commits" in w for w in warn) and any("2 devices" in w for w in warn)
