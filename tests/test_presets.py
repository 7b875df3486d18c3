"""The accuracy presets set every accuracy knob, and each knob can still be overridden."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from raf.config import AccuracyConfig

ROOT = Path(__file__).resolve().parent.parent
PRESETS = ["draft", "default", "high", "reference"]


@pytest.mark.parametrize("name", PRESETS)
def test_preset_sets_every_knob(name):
    knobs = {f.name for f in dataclasses.fields(AccuracyConfig)}
    preset = yaml.safe_load((ROOT / "conf" / "accuracy" / f"{name}.yaml").read_text())
    assert set(preset) == knobs, f"{name}: missing {sorted(knobs - set(preset))}, unknown {sorted(set(preset) - knobs)}"


def test_presets_get_finer_and_knobs_override(compose_cfg):
    acc = [compose_cfg([f"accuracy={n}"]).accuracy for n in PRESETS]
    assert all(a.dx > b.dx and a.cfl >= b.cfl for a, b in zip(acc, acc[1:]))
    assert all(a.pbd_max_dt >= b.pbd_max_dt and a.coupling_iterations <= b.coupling_iterations for a, b in zip(acc, acc[1:]))
    cfg = compose_cfg(["accuracy=high", "accuracy.dx=0.007", "accuracy.sph_variant=wcsph"])
    assert cfg.accuracy.dx == 0.007 and cfg.accuracy.sph_variant == "wcsph" and cfg.accuracy.name == "high"
