"""A small subset of the physics mutants (scripts/mutants.py, the full table in results/mutants.md):
each one-line bug is applied to a copy of the checkout and the tests meant to catch it must fail.
These two are the quick ones (about 10 s each); the script runs all of them."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _mutants():
    spec = importlib.util.spec_from_file_location("raf_mutants", ROOT / "scripts" / "mutants.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", ["rigid_body_takes_static_restitution", "mpm_viscosity_on_rotation"])
def test_mutant_is_killed(name):
    result, _, tail = _mutants().run_mutant(name, timeout=600)
    assert result == "killed", f"{name}: {result} ({tail})"
