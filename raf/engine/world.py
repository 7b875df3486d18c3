"""The unified kernel's stepping: a scheduler of registered solvers and couplings.

``build_world`` (raf/engine/build.py) makes the scene's Stage 1 (raf/engine/scene.py) and only
the solvers and couplings it calls for. ``World.step`` advances one kernel step (one output frame
of 1/fps s) in CFL-limited substeps: the smallest stable dt of all solvers is taken by all, and
no body moves further in a substep than a solver resolves it. Each step first uploads what its
substeps will read (every solver's ``begin_step`` and the couplings': keyframed bodies' frames).
Each substep: every solver's host preparation (a nozzle's emission), the couplings' ``begin_substep`` phase,
the solvers' stages in ``scene.solver_order`` (the paper's rigid/articulated -> MPM -> SPH -> PBD
by default; couplings act inside and after each), then ``end_substep``. After the step every
solver checks its own state for blow-up on the device, before anything of the step can be written
out. The World holds no solver-specific branch: what differs between solvers is behind the
contract in raf/solvers/base.py, what joins them behind raf/coupling/base.py.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from raf.abstraction.static_world import load_capture
from raf.coupling.base import Phases
from raf.errors import SimulationBlowUp
from raf.kinds import StaticKind

GRAPH_CACHE = 16  # substep graphs kept per World (keyed by substep count and active particles)


def graphs_allowed(solvers, couplings, cuda: bool) -> bool:
    """Whether a substep may be captured as graphs and replayed: every solver and coupling is
    ``graph_safe``, and on CUDA the substep rebuilds one wp.HashGrid at most. Warp builds a
    grid's device descriptor from one static host struct and a CUDA graph records that struct's
    address, not its value, so a replayed build copies in the descriptor of whichever grid the
    host built last (on an H100 and an H200, a graph that rebuilt an SPH fluid's grid and its
    moving boundary's sank the archimedes box 34 mm deeper than eager launches;
    scripts/probe_graphs.py). RAF's solvers rebuild one grid each (``hash_grids_rebuilt``)."""
    solvers, couplings = list(solvers), list(couplings)
    if not all(s.graph_safe for s in solvers) or not all(c.graph_safe for c in couplings):
        return False
    return not cuda or sum(s.hash_grids_rebuilt for s in solvers) <= 1


class World:
    def __init__(self, cfg, scene, solvers: dict, couplings: dict, recouplers: dict, effects: list, timer):
        self.cfg = cfg
        sc = cfg.scene
        self.device = scene.device
        self.timer = timer
        self.dx = scene.dx
        self.gravity = scene.gravity
        self.frame_dt = 1.0 / float(sc.fps)
        self.n_steps = int(math.ceil(sc.duration * sc.fps - 1e-9))
        # Stage 1, as outputs and metrics read it
        self.particles = scene.particles
        self.static_mesh, self.static_world = scene.static_mesh, scene.static_world
        self.collider_world, self.collider_kind = scene.collider_world, scene.collider_kind
        self.captures, self.nozzles = scene.captures, scene.nozzles
        self.cloth_faces, self.skins = scene.cloth_faces, scene.skins
        self.bodies = scene.colliders  # BodyColliders, None without moving bodies
        # Stage 2 and 3
        self.solvers = solvers
        self.coupling_objects = couplings
        self.couplings = [label for c in couplings.values() for label in c.labels]
        self.phases = Phases(list(couplings.values()))
        self.recouplers = recouplers
        self.effects = effects
        self.order = [name for name in sc.solver_order if name in solvers]
        self._cfl = float(cfg.accuracy.cfl)
        # fixed at build: whether every solver and coupling allows a substep to be replayed as a graph
        self._graph_safe = graphs_allowed(solvers.values(), couplings.values(), wp.get_device(self.device).is_cuda)
        self.step_index = 0
        self.time = 0.0
        self.substeps = 0
        self.last_substeps = 0  # of the last step
        self.eager_until = 0  # steps before this one run eagerly (graphs are captured after it)
        self.gravity_impulse = np.zeros(3)
        # replay substeps as captured graphs where they allow it (_substep_graphs): CUDA graphs on a
        # GPU, where launch overhead dominates small scenes, Warp's CPU graphs on the CPU
        self.substep_graphs = True
        self._graphs: dict = {}

    # ------------------------------------------------------------------------------------
    @property
    def solver_names(self) -> list[str]:
        return [str(name) for name in self.solvers]

    def step(self) -> None:
        """Advance one kernel step (1/fps s) in CFL substeps; raise SimulationBlowUp on bad state."""
        for s in self.solvers.values():
            if s.reorder_every and self.step_index % s.reorder_every == 0:
                s.reorder()
        if self.solvers:
            n_sub = self._substep_count()
            dt = self.frame_dt / n_sub
            for s in self.solvers.values():
                s.begin_step(self.time, dt, n_sub)
            self.phases.begin_step(self.time, dt, n_sub)
            first = self.order[0]
            for k in range(n_sub):
                t0 = self.time + k * dt
                for name, s in self.solvers.items():
                    s.prepare(t0, dt, name == first)
                graphs = self._substep_graphs(n_sub, dt)
                if graphs is not None:  # the same launches as below, replayed
                    for name, graph in graphs.items():
                        if name in self.solvers:
                            with self.timer(name):
                                wp.capture_launch(graph)
                        else:  # the couplings' phases around the solvers
                            wp.capture_launch(graph)
                else:
                    self.phases.begin_substep(t0, dt)
                    for name in self.order:
                        with self.timer(name):
                            self.solvers[name].stage(dt, t0, self.phases)
                    self.phases.end_substep()
                self.gravity_impulse += sum(s.total_mass for s in self.solvers.values()) * self.gravity * dt
            wp.synchronize_device(self.device)
            self.timer.flush()
            self.substeps += n_sub
            self.last_substeps = n_sub
        self.step_index += 1
        self.time = self.step_index * self.frame_dt
        for s in self.solvers.values():
            s.check_state(self.step_index, self.time)

    def _substep_count(self) -> int:
        """Substeps of the coming step: every solver's stable dt at the fastest speed it reports
        plus what gravity can add within the step, and for a solver with particles, no body moving
        more than cfl x its reach (docs/coupling/bodies.md, "Moving bodies and the substep")."""
        acc = self.cfg.accuracy
        t0, t1 = self.time, self.time + self.frame_dt
        gravity_dv = float(np.linalg.norm(self.gravity)) * self.frame_dt
        body_speed = np.zeros(0)
        if self.bodies is not None:
            body_speed = self.bodies.surface_speeds(t0, t1) + gravity_dv
        dts = {}
        for name, s in self.solvers.items():
            dts[name] = s.stable_dt(self._cfl, s.max_speed(t0, t1) + gravity_dv)
            if len(body_speed) and len(s.scene_index):  # a solver sees a body's pose once a substep
                reach = s.body_reach(self.bodies.half_thickness)
                dts[name] = min(dts[name], float(np.min(self._cfl * reach / np.maximum(body_speed, 1e-9))))
        limiting = min(dts, key=dts.get)
        # dt_scale > 1 oversteps the CFL rule on purpose (stability maps); 1 everywhere else
        n_sub = max(1, int(math.ceil(self.frame_dt / (acc.dt_scale * dts[limiting]))))
        if n_sub > acc.max_substeps_per_step:
            raise SimulationBlowUp(limiting, self.step_index, self.time,
                                   f"CFL needs {n_sub} substeps (max {acc.max_substeps_per_step})")
        return n_sub

    def _substep_graphs(self, n_sub: int, dt: float) -> dict | None:
        """Captured graphs of a substep at this dt (each solver's stage, and the couplings' phases
        before and after), or None where the substeps must be launched one by one. A small
        scene's substep is a few dozen microseconds of GPU work behind several hundred of Python
        launch overhead (results/performance/README.md); a graph replays the same launches for a
        few microseconds each. A substep can be replayed when every solver and coupling says it
        depends on nothing the host changes between substeps (``graph_safe``): kinematic bodies
        and Newton's take their frames from the step's schedule on the device (uploaded in
        ``begin_step``), a nozzle emits on the host between substeps (each new particle count gets
        its graph), but DFSPH (its solves read their error on the host) and, on CUDA, a substep
        that rebuilds two hash grids (``graphs_allowed``) are launched one by one. Graphs are kept
        per substep count, which fixes dt, and per number of active particles; the first step (of a run, or
        after a resume: ``eager_until``) always runs eagerly, so every kernel is loaded before any
        capture."""
        if not self.substep_graphs or self.step_index <= self.eager_until or not self._graph_safe:
            return None
        key = (n_sub,) + tuple(s.n_active for s in self.solvers.values())
        if key not in self._graphs:
            graphs, phases = {}, self.phases
            if phases.acts_in("begin_substep"):
                graphs["begin_substep"] = self._capture(lambda: phases.begin_substep(self.time, dt))
            for name in self.order:
                graphs[name] = self._capture(lambda name=name: self.solvers[name].stage(dt, self.time, phases))
            if phases.acts_in("end_substep"):
                graphs["end_substep"] = self._capture(phases.end_substep)
            self._graphs[key] = graphs
            if len(self._graphs) > GRAPH_CACHE:  # the CFL rule changes n_sub often: keep the recent ones
                self._graphs.pop(next(iter(self._graphs)))
        return self._graphs[key]

    def _capture(self, launches):
        """A graph of what ``launches()`` launches (recorded, not run)."""
        with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
            launches()
        return capture.graph

    # ---- state access for recoupling / outputs -----------------------------------------
    def static_renderings(self) -> dict:
        """Gaussians of each static capture with ``render: true``: after splitting, the rest with
        or without the removed objects' footprints (``keep_footprint``)."""
        out = {}
        for name, s in self.cfg.scene.static.items():
            if s.kind == StaticKind.GAUSSIANS and s.render:
                out[name] = (self.captures[name].render_rest(s.keep_footprint) if name in self.captures
                             else load_capture(s, self.cfg.seed))
        return out

    def particle_state(self):
        """All particles in ParticleSet order, as host copies (a CPU Warp array's .numpy() is a
        view that the next step overwrites)."""
        x = self.particles.x.astype(np.float32).copy()
        v = self.particles.v.astype(np.float32).copy()
        for s in self.solvers.values():
            s.write_state(x, v)
        return x, v

    def shown(self) -> np.ndarray:
        """Which particles (ParticleSet order) outputs show: the active ones but ghost particles."""
        return self.active() & ~self.particles.ghost

    def active(self) -> np.ndarray:
        """Which particles (ParticleSet order) are in the simulation now: all but those a nozzle
        has not emitted yet."""
        mask = np.ones(len(self.particles), bool)
        for s in self.solvers.values():
            s.active_mask(mask)
        return mask

    def ledger(self) -> dict:
        """Cumulative external impulses (N s) by source, including gravity."""
        out = {"gravity": self.gravity_impulse.copy()}
        for s in list(self.solvers.values()) + list(self.coupling_objects.values()):
            for key, val in s.ledger_numpy().items():
                key = (self.collider_kind or "static_collider") if key == "static_collider" else key
                out[key] = out.get(key, np.zeros(3)) + val
        if self.bodies is not None:
            out["kinematic_bodies"] = sum(b["impulse"] for b in self.bodies.impulses().values())
        return out

    def body_work(self) -> float:
        """The work the moving bodies did on the particles so far (J): sum u . dp over their
        contacts, u the body's velocity where it gave the impulse dp (0 without bodies)."""
        return self.bodies.work_done() if self.bodies is not None else 0.0

    def stored_energy(self) -> dict:
        """Per solver, the potential energy its state stores besides gravity's (J)."""
        return {name: s.stored_energy() for name, s in self.solvers.items()}

    def report(self) -> dict:
        """What the solvers and couplings add to the trajectory's meta at the end of a run."""
        out = {}
        for part in list(self.solvers.values()) + list(self.coupling_objects.values()):
            out.update(part.report())
        return out
