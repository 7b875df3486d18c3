"""The validation suite's small versions (raf-validate --size ci; the full size writes
results/validation/, docs/validation.md)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from raf.validation import sph
from raf.validation.cloth import catenary_sag, hanging_strip
from raf.validation.floating import bottom_track, floating_box, floating_box_world
from raf.validation.mpm import bar_mode, cantilever
from raf.validation.suite import main


def test_dfsph_collapse_gains_no_mechanical_energy():
    """A free-surface collapse can only lose mechanical energy (kinetic + m g z): the shipped
    dam_break scene at 30 particles across, DFSPH at the default preset's tolerance 5e-4, through
    the foot's first run-out (0.08 s, where the energy rose before). Bound 0.5 % for time stepping
    and the solver tolerance; measured 0.0 %. With the WCSPH wall rule (a particle within s/4 of
    a wall lifted to s/2) it rose 4.2 % here (4.5 % at tolerance 1e-3, 4.2 % at 1e-4)."""
    r = sph.dam_break(30, "dfsph", 5e-4, 0.08)
    assert sph.energy_rise(r) <= 0.005, sph.energy_rise(r)
    assert r["energy"][-1] < r["energy"][0]  # and it did lose some: the collapse is under way
    assert r["front"][-1] > 1.1  # the foot ran out (x / L; Koshizuka-Oka: 1.11 at T = 0.38, t = 0.033 s)


def test_wcsph_collapse_gains_no_mechanical_energy():
    """The same collapse under WCSPH, 30 particles across, 0.05 s: the domain lattice puts the
    column's first layer 0.3 mm from the tank's walls. Lifting particles within s/4 of a wall to
    s/2 (WCSPH's old wall rule) blew it up in the first step; putting back only those that ended
    inside, it loses energy (measured: no rise). Bound 0.5 %, as for DFSPH."""
    r = sph.dam_break(30, "wcsph", 1e-3, 0.05)
    assert r["blow_up"] is None, r["blow_up"]
    assert sph.energy_rise(r) <= 0.005, sph.energy_rise(r)
    assert r["energy"][-1] < r["energy"][0]


def test_bar_axial_period_is_two_lengths_over_the_bar_wave_speed():
    """The first axial mode of a free 0.3 m elastic bar (E = 100 kPa, nu = 0, rho = 1000 kg/m^3)
    has period 2 L / sqrt(E / rho) = 60 ms (continuum elasticity; nu = 0 so no lateral inertia).
    At dx = 20 mm the MPM period is 3.5 % long (2.0 % at 10 mm, 1.3 % at 5 mm: it converges);
    bound 5 %. Half the stress would lengthen it by 41 %."""
    r = bar_mode(0.3, 0.06, 0.02)
    assert r["period"] == pytest.approx(r["expected"], rel=0.05)


def test_a_clamped_beam_sags_and_swings_as_euler_bernoulli_says():
    """A 0.8 m beam, 0.08 m square (L/h = 10), clamped at one end and released under gravity:
    Euler-Bernoulli gives a static tip deflection q L^4 / 8 E I = 15.7 mm (2 % of L) and a first
    bending frequency (1.8751^2 / 2 pi) sqrt(E I / rho A L^4) = 4.90 Hz (Timoshenko's shear term
    adds 0.8 % to the deflection here). MPM with 4 cells through the thickness: -2.0 % and
    +2.7 %; bound 5 % each (the issue's floor for MPM beams). Half the stress doubles the
    deflection; a clamp that holds only the normal velocity lets the beam fall."""
    r = cantilever(0.8, 0.08, 0.02, 5.9e7, periods=1.5)
    assert r["deflection"] == pytest.approx(r["expected"], rel=0.05)
    assert r["frequency"] == pytest.approx(r["expected_frequency"], rel=0.05)
    # momentum: what the clamp takes is in the ledger (the beam's momentum is gravity's impulse
    # plus the clamp's, to float32 rounding), and the clamp carries the weight upward
    assert r["momentum_residual"] < 1e-4
    assert r["clamp_impulse"][2] > 0


def test_a_strip_between_two_supports_hangs_as_a_catenary():
    """A 0.30 m strip pinned along two lines 0.24 m apart, released from a V, swings about the
    catenary of its length: S = 2 a sinh(D / 2a), sag = a (cosh(D / 2a) - 1) = 79.6 mm (an
    inextensible flexible sheet's equilibrium, whatever gravity). Default accuracy, 10 mm
    vertices: the mean sag over the last 1.5 s is within 0.2 % of it, bound 2 %; the largest
    edge strain 0.3 %, bound 2 % (tests/test_cloth.py's). Rest lengths 2 % long sag 5.9 % deeper;
    a correction that moves one end of an edge by half blows the sheet up."""
    r = hanging_strip()
    _, sag = catenary_sag(0.30, 0.24)
    assert r["pinned"] == r["pins_expected"] == 14
    assert r["mean_sag"] == pytest.approx(sag, rel=0.02)
    assert r["strain"] < 0.02


@pytest.mark.slow
def test_a_box_half_as_dense_as_water_floats_at_half_its_height():
    """Archimedes: a rigid box of 500 kg/m^3, 8 cm tall, dropped into a slab of WCSPH water
    (10 mm particles), heaves about a draft of (rho_b / rho_f) H = 40 mm, measured against the
    water level its displaced volume sets. Fitted over its first 0.8 s (one heave period after
    the first trough) the draft is 5.7 % short; fitted over 2 s (results/validation/) it is
    1.2 mm deep at 10 mm particles and 2.0 mm at 5 mm (+3.0 %, +5.0 %). Bound 10 %.
    The buoyancy is the fluid's pressure on the body's boundary particles: with half of it passed
    to the body the test fails (scripts/mutants.py, sph_body_reaction_halved)."""
    r = floating_box(0.01, duration=0.8)
    assert r["measured_draft"] == pytest.approx(r["draft"], rel=0.10)
    assert r["heave"] < 0.01  # it is settling, not bouncing


def test_a_box_floats_in_dfsph_water_too():
    """The same box in DFSPH water, through its first plunge (0.4 s). Where it nears the slab's
    side walls, 2 mm gaps hold fluid particles with 1 to 3 fluid neighbours and 25 to 31 boundary
    ones; with the boundary left out of the Jacobi diagonal (alpha) their step was up to 26 times
    the bulk's, and at 0.25 s one was thrown at 85 m/s and the box out of the tank. Its bottom
    starts 1 mm above the 100 mm water and plunges to 58 mm, heaving about Archimedes' 72 mm;
    bounds: it never rises above its start, nor sinks past 45 mm. The draft is checked over 2 s
    in results/validation/ (+5.7 %)."""
    _, z, _ = bottom_track(floating_box_world(0.01, duration=0.4, variant="dfsph"))
    assert np.all(z <= z[0] + 1e-4), z.max()
    assert z.min() > 0.045, z.min()
    assert z[-1] < 0.08  # it went in


def test_raf_validate_writes_the_table_and_plots(tmp_path):
    from raf.validation.suite import COLUMNS, _LATER_COLUMNS

    # a table written before its later columns existed: its other cases' rows stay
    old = [c for c in COLUMNS if c not in _LATER_COLUMNS]
    with open(tmp_path / "validation.csv", "w", newline="") as f:
        w = csv.DictWriter(f, old)
        w.writeheader()
        w.writerow(dict.fromkeys(old, "") | {"case": "kept_case", "quantity": "kept", "device": "CPU (x)",
                                              "error": "+1.00%", "tolerance": "5.00%", "value": "1"})
    rc = main(["--cases", "rigid_contact", "--size", "ci", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "validation.csv")))
    assert [r["quantity"] for r in rows if r["case"] == "kept_case"] == ["kept"]
    rows = [r for r in rows if r["case"] == "rigid_contact"]
    assert {r["quantity"] for r in rows} == {"bounce apex heights (first three)", "sliding distance"}
    assert all(r["holds"] == "yes" and r["device"].startswith("CPU") and r["commit"] for r in rows)
    assert rc == 0
    assert (tmp_path / "rigid_contact.png").stat().st_size > 0 and (tmp_path / "rigid_contact.svg").is_file()
    md = (tmp_path / "validation.md").read_text()
    assert "Coulomb: v0^2 / (2 mu g)" in md and "raf-validate --size ci" in md


def test_raf_validate_rejects_an_unknown_case(capsys):
    with pytest.raises(SystemExit):
        main(["--cases", "no_such_case"])
    assert "unknown case" in capsys.readouterr().err


def test_the_table_names_the_rows_no_gpu_has_measured(tmp_path):
    from raf.validation.suite import COLUMNS, write_table

    def row(case, resolution, device):
        return dict.fromkeys(COLUMNS, "") | {"case": case, "resolution": resolution, "device": device}

    table = [row("a", "fine", "CPU (x)"), row("a", "fine", "NVIDIA H200"), row("b", "coarse", "CPU (x)")]
    write_table(tmp_path, table, "full")
    last = (tmp_path / "validation.md").read_text().strip().splitlines()[-1]
    assert last.startswith("Not measured on a GPU: b (coarse).") and "--cases b`" in last


def test_the_observed_order_is_the_slope_of_the_error_in_log_log():
    from raf.validation.suite import observed_order

    h = [0.02, 0.01, 0.005]
    # errors exactly C h^p: the fit returns p
    assert observed_order(h, [3.0 * x ** 2 for x in h]) == pytest.approx(2.0, abs=1e-9)
    assert observed_order(h, [-0.5 * x for x in h]) == pytest.approx(1.0, abs=1e-9)
    # a line that crosses its reference, or meets a bound exactly, has no order
    assert math.isnan(observed_order(h, [0.01, -0.002, 0.001]))
    assert math.isnan(observed_order(h, [0.01, 0.0, 0.001]))


def test_the_table_ends_with_the_convergence_of_each_series(tmp_path):
    from raf.validation.suite import COLUMNS, convergence, plot_convergence, write_table

    def row(**kw):
        return dict.fromkeys(COLUMNS, "") | {"device": "CPU (x)", "solver": "sph", "quantity": "q",
                                             "tolerance": "5.00%"} | kw

    table = [row(case="a", spacing_m="0.02", error="+4.00%"), row(case="a", spacing_m=0.01, error="+1.00%"),
             row(case="a", spacing_m="0.01", series="other", error="+1.00%"),  # one spacing: no line
             row(case="b", error="+1.00%")]  # no spacing (a rigid case): none either
    lines = convergence(table)
    assert len(lines) == 1 and lines[0]["spacing"] == [0.02, 0.01]
    assert lines[0]["error"] == pytest.approx([0.04, 0.01]) and lines[0]["order"] == pytest.approx(2.0)
    write_table(tmp_path, table, "full")
    md = (tmp_path / "validation.md").read_text()
    assert "## Convergence" in md and "| a | sph | q |  | CPU (x) | 20, 10 | +4.00%, +1.00% | 2.00 |" in md
    assert plot_convergence(tmp_path, table) == ["convergence.png", "convergence.svg"]
    assert (tmp_path / "convergence.png").stat().st_size > 0
