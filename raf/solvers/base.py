"""The solver contract: what the World asks of every solver, and nothing more.

A solver is built from the scene's Stage-1 products (``from_scene``: its assets' particles, the
collider, the bodies), says how large a substep it can take (``stable_dt`` of the fastest speed
``max_speed`` reports, a reduction on the device), advances one substep inside the couplings'
phases (``stage``), keeps a ledger of the external impulses it applied, names its effects, checks
its own state for blow-up on the device, and writes its particles back in scene order when a
frame is written. Everything else (the CFL rule over all solvers, substep graphs, the ledger sum,
the frame loop) is the World's and the same for every solver; the World holds no solver-specific
branch. The model is Newton's ``SolverBase.step`` and its Model/State split; the substep phases
follow Genesis's simulator (docs/architecture.md, docs/extending.md).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import warp as wp

from raf.errors import SimulationBlowUp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def _max_speed_sq(v: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.float64)):
    # |v|^2 in float64 from float32 components: exact products, summed x, y, z in order, so the
    # result is the host's (v.astype(float64) ** 2).sum(1).max() to the bit
    i = wp.tid()
    a = wp.float64(v[i][0])
    b = wp.float64(v[i][1])
    c = wp.float64(v[i][2])
    wp.atomic_max(out, 0, a * a + b * b + c * c)


@wp.func
def _finite3(a: wp.vec3) -> bool:
    return wp.isfinite(a[0]) and wp.isfinite(a[1]) and wp.isfinite(a[2])


@wp.kernel
def _count_nonfinite(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), out: wp.array(dtype=int)):
    i = wp.tid()
    if not (_finite3(x[i]) and _finite3(v[i])):
        wp.atomic_add(out, 0, 1)


@dataclass(frozen=True)
class BodyRule:
    """How a solver's particles meet moving bodies after its substep (raf/coupling/body_contact.py):
    the SDF impulse within ``band`` of a body's surface, and a particle closer than ``reset_below``
    (or inside) put back at ``reset_to`` from it; ``softness`` blends the impulse over that length."""

    band: float
    reset_below: float
    reset_to: float
    softness: float = 0.0


class Solver(ABC):
    """One solver of the unified kernel. Subclasses set ``name`` (its key in
    raf/solvers/registry.py and in ``scene.solver_order``) and implement ``from_scene``,
    ``stable_dt`` and ``substep`` (or ``stage``, when a substep needs its start time); the rest has
    defaults for a particle solver with arrays ``x``, ``v`` (wp.vec3) and ``mass``."""

    name: ClassVar[str]
    # True when a substep depends on nothing the host changes between substeps, so that the
    # World may capture it once as a graph and replay it (DFSPH reads its solver error on the host)
    graph_safe: ClassVar[bool] = True
    # wp.HashGrids this solver rebuilds every substep. A CUDA graph replays a HashGrid build with
    # the descriptor of whichever grid the host built last (Warp stages it in one static host
    # struct and the graph records its address), so a World replays CUDA graphs only where a
    # substep rebuilds one grid at most (World.graphs_allowed)
    hash_grids_rebuilt: int = 0
    # steps between spatial sorts of the particle arrays (0: never); the builder sets it
    reorder_every: int = 0
    reordered: bool = False  # whether ``ids`` maps slots to the particles' build order
    # ParticleSet indices of this solver's particles, in its slot order (empty: no particles)
    scene_index: np.ndarray = np.zeros(0, np.int64)
    body_rule: BodyRule | None = None  # None: its particles do not meet bodies after its substep
    body_coupling: str = ""  # its name in metrics.json's couplings when it meets bodies
    exchanges_on_grid: ClassVar[bool] = False  # its particles take part in an MPM grid exchange
    owns_grid: ClassVar[bool] = False  # it has the Eulerian grid such an exchange runs on
    # the radius at which its particles touch other assets' particles (raf/coupling/cloth_contact.py)
    contact_radius: float = 0.0
    x = v = mass = None  # particle state (wp.vec3 arrays and per-particle masses); None: no particles
    n = 0
    total_mass = 0.0  # kg of simulated particles (gravity's share of the ledger)

    @classmethod
    @abstractmethod
    def from_scene(cls, scene) -> "Solver | None":
        """This solver for ``scene`` (raf/engine/scene.py), or None when no asset uses it."""

    @abstractmethod
    def stable_dt(self, cfl: float, vmax: float) -> float:
        """The largest stable substep (s) when nothing of this solver moves faster than ``vmax``."""

    def substep(self, dt: float) -> None:
        """Advance one substep of ``dt`` s."""
        raise NotImplementedError(f"{type(self).__name__} implements stage(), not substep()")

    # ---- what the World calls ------------------------------------------------------------
    def stage(self, dt: float, t0: float, phases) -> None:
        """This solver's part of a substep starting at ``t0``: its substep, then the couplings'
        ``after_solver`` phase (raf/coupling/base.py). Solvers with inner phases (MPM's grid)
        override it to open them."""
        self.substep(dt)
        phases.after_solver(self, dt, t0)

    def max_speed(self, t: float, t_next: float) -> float:
        """A bound on how fast anything of this solver moves within [t, t_next] before gravity's
        share (m/s): its particles' fastest now, reduced on the device (the host reads 8 bytes),
        and whatever an inflow will add."""
        out = self._scalar_f64()
        n = len(self.v) if self.v is not None else 0
        if n:
            wp.launch(_max_speed_sq, dim=n, inputs=[self.v, out], device=self.device)
        return max(float(np.sqrt(out.numpy()[0])), self.inflow_speed)

    @property
    def inflow_speed(self) -> float:
        """Fastest speed of particles still to enter (nozzles), m/s."""
        return 0.0

    @property
    def n_active(self) -> int:
        """Particles simulated now, the first ``n_active`` slots (a nozzle's wait until emitted)."""
        return self.__dict__.get("_n_active", self.n)

    @n_active.setter
    def n_active(self, count: int) -> None:
        self._n_active = count

    @property
    def effects(self) -> list[str]:
        """The physical effects this solver adds to the scene (metrics.json ``effects``)."""
        return []

    @property
    def friction_effect(self) -> bool:
        """Whether the static collider's friction acts through this solver (listed next to the collider)."""
        return False

    @property
    def restitution_effect(self) -> bool:
        return False

    def begin_step(self, t: float, dt: float, n_sub: int) -> None:
        """Host work once a step, before its ``n_sub`` substeps of ``dt`` from ``t``: what the
        substeps will read uploaded at once, so that they touch the host no more (keyframed
        bodies' frames)."""

    def prepare(self, t: float, dt: float, first: bool) -> None:
        """Host work before a substep of ``dt`` starting at ``t``, outside any graph (a nozzle's
        emission); ``first``: whether this solver runs first in the substep."""

    def scene_bodies(self, bodies: list) -> list:
        """The scene's moving bodies as this solver has them (a body solver adds its articulations'
        links); the builder makes the colliders of the particle solvers from the result."""
        return bodies

    def dynamic_body_masses(self) -> np.ndarray | None:
        """Per body of the colliders, its mass if this solver moves it (0 where it does not); None
        if it moves no body."""
        return None

    def report(self) -> dict:
        """What this solver adds to the trajectory's meta at the end of a run."""
        return {}

    def reorder(self) -> None:
        """Sort the particle arrays in memory (spatially); the physics must not depend on it."""

    def ledger_numpy(self) -> dict:
        """External impulses applied so far (N s) by source."""
        return {}

    def stored_energy(self) -> float:
        """Potential energy the solver's own state stores besides gravity's (J): MPM's elastic
        energy; 0 for a solver that reports none (a fluid's compression, XPBD's constraints)."""
        return 0.0

    def body_reach(self, half_thickness: np.ndarray) -> np.ndarray:
        """How far each moving body may go in one substep, over cfl, for this solver to see it."""
        return np.full_like(half_thickness, np.inf)

    def attach_bodies(self, bodies, masses: np.ndarray) -> str | None:
        """The scene's moving bodies (BodyColliders) and their masses (0: kinematic), for solvers
        whose own passes meet them; returns a line for the build log, if any."""
        return None

    def check_state(self, step: int, time: float) -> None:
        """Raise SimulationBlowUp if this solver's state went bad (counted on the device)."""
        if self.v is None or len(self.x) == 0:
            return
        bad = self._count(_count_nonfinite, [self.x, self.v], len(self.x))[0]
        if bad:
            raise SimulationBlowUp(self.name, step, time, f"{bad} of {len(self.x)} particles have non-finite state")

    def write_state(self, x: np.ndarray, v: np.ndarray) -> None:
        """Write this solver's particle positions and velocities into the scene-order arrays."""
        if len(self.scene_index) == 0:
            return
        idx = self.scene_index[self.ids.numpy()] if self.reordered else self.scene_index
        x[idx] = self.x.numpy()
        v[idx] = self.v.numpy()

    def active_mask(self, mask: np.ndarray) -> None:
        """Clear, in the scene-order ``mask``, the particles not simulated yet."""
        mask[self.scene_index[self.n_active:]] = False

    # ---- helpers -------------------------------------------------------------------------
    def _scalar_f64(self) -> wp.array:
        if getattr(self, "_f64", None) is None:
            self._f64 = wp.zeros(1, dtype=wp.float64, device=self.device)
        else:
            self._f64.zero_()
        return self._f64

    def _count(self, kernel, inputs: list, n: int, slots: int = 1) -> np.ndarray:
        """Run a counting kernel over n elements into ``slots`` ints and read them (one copy)."""
        if getattr(self, "_counts", None) is None or len(self._counts) < slots:
            self._counts = wp.zeros(max(slots, 2), dtype=int, device=self.device)
        else:
            self._counts.zero_()
        wp.launch(kernel, dim=n, inputs=inputs + [self._counts], device=self.device)
        return self._counts.numpy()
