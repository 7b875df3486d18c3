"""Which solvers RAF has: name -> class, imported only when a scene uses it (Newton is heavy, and
raf.config, which reads the names, must stay free of Warp). The order is the paper's default
substep order (rigid/articulated -> MPM -> SPH -> PBD, PBF) and the order solvers are built in.

Adding a solver: a module with a :class:`raf.solvers.base.Solver` subclass, one line here, and its
name in the config schema's asset kinds (raf/config.py); docs/extending.md has the steps.
"""

from __future__ import annotations

import importlib

SOLVER_CLASSES = {
    "rigid": "raf.bodies.rigid:RigidBodies",  # Newton's rigid bodies and articulations
    "mpm": "raf.solvers.mpm:MPMSolver",
    "sph": "raf.solvers.sph:SPHSolver",
    "pbd": "raf.solvers.pbd:PBDSolver",  # XPBD cloth and soft bodies
    "pbf": "raf.solvers.pbf:PBFSolver",  # position-based fluids, the PBD family's liquid
}


def solver_class(name: str):
    """The class registered as ``name``."""
    module, cls = SOLVER_CLASSES[name].split(":")
    return getattr(importlib.import_module(module), cls)
