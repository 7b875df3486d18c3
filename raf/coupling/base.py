"""The coupling contract: what joins solvers (or solvers and bodies), decided once at build.

A coupling says whether a scene needs it (``applies``, from the solvers the scene built and its
ablation), is built from them (``from_solvers``), and acts in phases of each substep, as
Genesis's simulator does (``preprocess -> substep_pre_coupling -> couple -> substep_post_coupling``):

  begin_step(t, dt, n_sub)      host, once a step, before its substeps
  begin_substep(t0, dt)         device, before the first solver
  after_grid(solver)            device, inside a grid solver's substep, between grid update and G2P
  after_g2p(solver)             device, inside a grid solver's substep, after G2P
  after_solver(solver, dt, t0)  device, after each solver's substep
  end_substep()                 device, after the last solver

Within a phase, couplings run by ``order`` (lower first). Radii, bands and tolerances come from
the solvers a coupling joins (raf/solvers/base.py), never from literals here.
"""

from __future__ import annotations

import importlib
from typing import ClassVar

COUPLING_CLASSES = {  # in the order their names are listed in metrics.json's couplings
    "grid_exchange": "raf.coupling.grid_exchange:GridExchange",
    "body_contact": "raf.coupling.body_contact:BodyContact",
    "cloth_contact": "raf.coupling.cloth_contact:ClothContact",
}
HOOKS = ("begin_step", "begin_substep", "after_grid", "after_g2p", "after_solver", "end_substep")


def coupling_class(name: str):
    module, cls = COUPLING_CLASSES[name].split(":")
    return getattr(importlib.import_module(module), cls)


class Coupling:
    """One coupling of the unified kernel; subclasses override the phases they act in."""

    name: ClassVar[str]
    order: ClassVar[int] = 0  # position within a phase
    graph_safe = True  # whether its device phases may be captured in a substep graph

    @classmethod
    def applies(cls, solvers: dict, scene) -> bool:
        raise NotImplementedError

    @classmethod
    def from_solvers(cls, solvers: dict, scene) -> "Coupling":
        raise NotImplementedError

    @property
    def labels(self) -> list[str]:
        """Its entries in metrics.json's ``couplings``."""
        return [self.name]

    def report(self) -> dict:
        """What it adds to the trajectory's meta at the end of a run."""
        return {}

    def ledger_numpy(self) -> dict:
        """External impulses (N s) it applied so far, by source (most couplings are internal: none)."""
        return {}

    def begin_step(self, t: float, dt: float, n_sub: int) -> None: ...

    def begin_substep(self, t0: float, dt: float) -> None: ...

    def after_grid(self, solver) -> None: ...

    def after_g2p(self, solver) -> None: ...

    def after_solver(self, solver, dt: float, t0: float) -> None: ...

    def end_substep(self) -> None: ...


class Phases:
    """The couplings of a World called phase by phase; a phase no coupling overrides costs one
    empty loop."""

    def __init__(self, couplings: list[Coupling]):
        ranked = sorted(couplings, key=lambda c: c.order)
        self._hooks = {h: [getattr(c, h) for c in ranked if getattr(type(c), h) is not getattr(Coupling, h)]
                       for h in HOOKS}

    def acts_in(self, hook: str) -> bool:
        return bool(self._hooks[hook])

    def begin_step(self, t: float, dt: float, n_sub: int) -> None:
        for f in self._hooks["begin_step"]:
            f(t, dt, n_sub)

    def begin_substep(self, t0: float, dt: float) -> None:
        for f in self._hooks["begin_substep"]:
            f(t0, dt)

    def after_grid(self, solver) -> None:
        for f in self._hooks["after_grid"]:
            f(solver)

    def after_g2p(self, solver) -> None:
        for f in self._hooks["after_g2p"]:
            f(solver)

    def after_solver(self, solver, dt: float, t0: float) -> None:
        for f in self._hooks["after_solver"]:
            f(solver, dt, t0)

    def end_substep(self) -> None:
        for f in self._hooks["end_substep"]:
            f()


def build_couplings(solvers: dict, scene) -> dict:
    """Every registered coupling the scene's solvers and ablation call for, by name."""
    out = {}
    for name in COUPLING_CLASSES:
        cls = coupling_class(name)
        if cls.applies(solvers, scene):
            out[name] = cls.from_solvers(solvers, scene)
    return out
