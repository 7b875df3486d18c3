"""What a validation case returns, and the registry ``raf-validate`` runs.

A case is a function of the size (``ci``: the tests' small version; ``full``: the suite's) that
returns one or more Checks: a measured value, the reference it is compared with, the tolerance
and whether it holds, and optionally a curve against its reference for the case's plot."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

SIZES = ("ci", "full")


@dataclass
class Curve:
    """A measured curve and its reference, for a case's plot (SI units, labels in words)."""

    x_label: str
    y_label: str
    series: dict  # label -> (x list, y list): RAF's runs
    reference: tuple | None = None  # (label, x list, y list)
    band: tuple | None = None  # (lower list, upper list) around the reference: the tolerance


@dataclass
class Check:
    case: str
    solver: str
    quantity: str
    reference: str  # what the value is compared with, and where it comes from
    value: float
    expected: float | None  # the reference's value (None where the check is a bound)
    error: float  # the measure the tolerance applies to (relative unless ``unit`` says otherwise)
    tolerance: float
    unit: str = "relative"  # of error and tolerance: "relative" or an SI unit
    resolution: str = ""
    # m: the length the case refines (particle spacing, grid dx, vertex spacing); None where it
    # has none (the rigid cases). Checks of one case, solver, quantity and ``series`` (what stays
    # fixed while the spacing changes: a preset, a tolerance) form one convergence line.
    spacing: float | None = None
    series: str = ""
    wall_s: float = 0.0
    note: str = ""
    curve: Curve | None = field(default=None, repr=False)

    @property
    def holds(self) -> bool:
        return bool(abs(self.error) <= self.tolerance)


CASES: dict[str, Callable[[str], list[Check]]] = {}

_DEVICE = ["cpu"]


def use_device(name: str) -> None:
    """Build every following case on ``name`` (raf-validate --device; "cpu" or "cuda:N")."""
    _DEVICE[0] = str(name)


def device() -> str:
    """The device the cases build on."""
    return _DEVICE[0]


def case(name: str):
    """Register a case under ``name`` (what ``raf-validate cases=`` lists)."""

    def register(fn):
        CASES[name] = fn
        return fn

    return register


def quiet(*_):
    """The build log of a case's World, not shown: raf-validate prints one line per check."""


class Stopwatch:
    """Wall time of a case's run, for its checks' ``wall_s``."""

    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.s = time.perf_counter() - self.t0
        return False


def fit_damped_cosine(t, z, decay0: float = 0.0) -> tuple:
    """(z_eq, a, g, w, phi) of z(t) = z_eq + a exp(-g t) cos(w t + phi) fitted to a record (scipy's
    least squares), started from its mean, its first value, ``decay0`` and the angular frequency
    its mean-crossings give."""
    import numpy as np
    from scipy.optimize import curve_fit

    t, z = np.asarray(t), np.asarray(z)

    def model(t, z_eq, a, g, w, phi):
        return z_eq + a * np.exp(-g * t) * np.cos(w * t + phi)

    crossings = np.flatnonzero(np.diff(np.sign(z - z.mean())))
    w0 = np.pi / max(np.diff(t[crossings]).mean(), 1e-3) if len(crossings) > 1 else 2 * np.pi / max(t[-1], 1e-3)
    p, _ = curve_fit(model, t, z, p0=[z.mean(), z[0] - z.mean(), decay0, w0, 0.0], maxfev=20000)
    return tuple(float(v) for v in p)
