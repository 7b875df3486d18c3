"""What every particle solver's constructor takes beside its own configuration: the box it lives
in and the static collider its particles meet. Each solver's own options are a frozen,
keyword-only dataclass in its module (``SPHConfig``, ``PBFConfig``, ``PBDConfig``, ``MPMConfig``,
``RigidConfig``), so that a call names every value and a wrong category fails at build.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raf.geometry import collider_kwargs
from raf.solvers.common import collider_args


@dataclass(frozen=True, kw_only=True)
class Domain:
    """The simulation box (m): particles stay within [lower, upper]."""

    lower: tuple
    upper: tuple

    def __post_init__(self):
        lo, hi = np.asarray(self.lower, np.float64), np.asarray(self.upper, np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo):
            raise ValueError(f"Domain: lower {self.lower} and upper {self.upper} must be 3-vectors with upper > lower")
        object.__setattr__(self, "lower", tuple(map(float, lo)))
        object.__setattr__(self, "upper", tuple(map(float, hi)))


@dataclass(frozen=True, kw_only=True)
class Walls:
    """The static collider as a particle solver meets it: M_static's wp.Mesh (``mesh_id``), the
    ablation's ground plane (``plane_z``) or neither, with the contact's restitution and Coulomb
    friction and the soft-contact blend length ``softness`` (m; 0: the full impulse)."""

    mesh_id: int | None = None
    plane_z: float | None = None
    restitution: float = 0.0
    friction: float = 0.0
    softness: float = 0.0

    @classmethod
    def of(cls, collider, contact=None, softness: float = 0.0) -> "Walls":
        """From the scene's collider (a StaticWorld, a GroundPlane or None) and ``scene.contact``."""
        return cls(**collider_kwargs(collider), restitution=float(getattr(contact, "restitution", 0.0)),
                   friction=float(getattr(contact, "friction", 0.0)), softness=float(softness))

    def args(self):
        """(kind, mesh, plane_z) of ``collider_distance`` (raf/solvers/common.py)."""
        return collider_args(self.mesh_id, self.plane_z)
