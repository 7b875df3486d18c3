"""scripts/bench_outputs_onoff.py: the outputs' extra is each variant's mean wall time less the mean
of the runs with every output off, and its share is taken of the latter."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import pytest  # noqa: E402
from bench_outputs_onoff import OFF, per_frame, summary  # noqa: E402


def row(variant, wall, **stages):
    return {"variant": variant, "wall_s": wall, "process_s": wall + 2.0, "stages_s": stages}


def test_extra_and_share_over_the_off_runs():
    rows = [row("on", 2.0, logging=0.5), row("off", 1.0), row("on", 4.0, logging=1.5), row("off", 1.5)]
    table = summary(rows, ["on", "off"]).splitlines()
    on = [c.strip() for c in table[2].strip("|").split("|")]
    off = [c.strip() for c in table[3].strip("|").split("|")]
    # on: mean 3.0 s; off: mean 1.25 s; extra 1.75 s = 140 % of off; logging mean 1.0 s, 0 when off
    assert on[:7] == ["on", "2", "3.000", "2.000-4.000", "+1.750", "140.0 %", "5.00"]
    assert on[7] == "1.000" and off[7] == "0.000"
    assert off[4:6] == ["", ""]


def test_off_turns_every_output_off():
    from raf.config import compose

    cfg = compose(["scene=gs_drop", *OFF])
    assert not any(v for k, v in cfg.output.items() if k in ("rerun", "usd") or k.startswith("export_"))


def test_per_frame_and_fixed_seconds_are_a_line_through_each_variant():
    # off: 0.5 s fixed + 10 ms a frame; on: 1.5 s fixed + 12 ms a frame, so the outputs cost
    # 2 ms a frame, 20 % of off's frame, and 1 s once; exact data, so the fit is exact
    rows = [{"variant": v, "steps": n, "wall_s": fixed + ms * 1e-3 * n}
            for v, fixed, ms in (("on", 1.5, 12.0), ("off", 0.5, 10.0)) for n in (30, 90, 90)]
    table = per_frame(rows, ["on", "off"]).splitlines()
    on = [c.strip() for c in table[2].strip("|").split("|")]
    off = [c.strip() for c in table[3].strip("|").split("|")]
    assert on == ["on", "12.00 ± 0.00", "1.500", "+2.00 ± 0.00", "20.0 ± 0.0 %"]
    assert off == ["off", "10.00 ± 0.00", "0.500", "", ""]


def test_the_slope_error_follows_the_scatter_of_the_runs():
    # runs at 0 and 2 frames, 1 s -/+ 0.1 s at each: slope 0, residuals 0.1 s each; the
    # textbook standard error of the slope is sqrt(s^2 / sum((x - mean x)^2)) with
    # s^2 = 4 * 0.01 / (4 - 2) = 0.02 and sum((x - 1)^2) = 4, i.e. sqrt(0.005)
    from bench_outputs_onoff import line_fit

    slope, fixed, se = line_fit([0, 0, 2, 2], [0.9, 1.1, 0.9, 1.1])
    assert abs(slope) < 1e-12 and abs(fixed - 1.0) < 1e-12
    assert abs(se - 0.005 ** 0.5) < 1e-12


def test_per_frame_needs_two_frame_counts():
    rows = [{"variant": v, "steps": 30, "wall_s": 1.0} for v in ("on", "off")]
    with pytest.raises(ValueError, match="two frame counts"):
        per_frame(rows, ["on", "off"])
