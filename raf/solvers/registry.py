"""Which solvers RAF has: name -> class, imported only when a scene uses it (Newton is heavy, and
raf.config, which reads the names, must stay free of Warp). The order is the paper's default
substep order (rigid/articulated -> MPM -> SPH -> PBD, PBF) and the order solvers are built in.

Adding a solver: a module with a :class:`raf.solvers.base.Solver` subclass, one line here, and its
name in raf/kinds.py's ``SolverName`` and the config schema's asset kinds (raf/config.py); docs/extending.md has the steps.
"""

from __future__ import annotations

import importlib

from raf.kinds import SolverName

SOLVER_CLASSES = {
    SolverName.RIGID: "raf.bodies.rigid:RigidBodies",  # Newton's rigid bodies and articulations
    SolverName.MPM: "raf.solvers.mpm:MPMSolver",
    SolverName.SPH: "raf.solvers.sph:SPHSolver",
    SolverName.PBD: "raf.solvers.pbd:PBDSolver",  # XPBD cloth and soft bodies
    SolverName.PBF: "raf.solvers.pbf:PBFSolver",  # position-based fluids, the PBD family's liquid
}


def solver_class(name: str):
    """The class registered as ``name``."""
    module, cls = SOLVER_CLASSES[name].split(":")
    return getattr(importlib.import_module(module), cls)
