"""Building a World: Stage 1 (raf/engine/scene.py), then only the solvers, colliders, couplings
and recouplers the scene calls for. Each registered solver builds itself from the scene or
declines (raf/solvers/registry.py), each registered coupling decides whether it applies to the
solvers that exist (raf/coupling/base.py), once, here; the World then only steps them.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from raf.bodies.articulated import RobotLink
from raf.bodies.kinematic import KinematicBody
from raf.bodies.rigid import ArticulatedLink
from raf.coupling.base import build_couplings
from raf.coupling.body_contact import BodyColliders
from raf.engine.scene import Scene
from raf.engine.timer import StageTimer
from raf.engine.world import World
from raf.recoupling.gaussians import GaussianRecoupler
from raf.solvers.registry import SOLVER_CLASSES, solver_class


def build_world(cfg, log=print) -> World:
    timer = StageTimer(str(cfg.device))
    with timer("abstraction"):
        scene = Scene.build(cfg, log)
        solvers = {}
        for name in SOLVER_CLASSES:  # the registry's order: rigid, mpm, sph, pbd, pbf
            solver = solver_class(name).from_scene(scene)
            if solver is not None:
                solvers[name] = solver
        _build_colliders(scene, solvers, log)
        couplings = build_couplings(solvers, scene)
        recouplers = _build_recouplers(scene, solvers)
    return World(cfg, scene, solvers, couplings, recouplers, _effects(scene, solvers), timer)


def _build_colliders(scene: Scene, solvers: dict, log) -> None:
    """The scene's moving bodies as the particle solvers see them (BodyColliders), handed to
    every solver with each body's mass (0 where no solver moves it)."""
    bodies = scene.bodies
    for s in solvers.values():
        bodies = s.scene_bodies(bodies)
    if not bodies:
        return
    driver = next((s for s in solvers.values() if s.dynamic_body_masses() is not None), None)
    scene.colliders = colliders = BodyColliders(bodies, scene.device, driver)
    for b in bodies:
        if isinstance(b, RobotLink):
            continue
        if isinstance(b, KinematicBody):
            log(f"[abstraction] body {b.name}: kinematic, {len(b.mesh.faces)} triangles, "
                f"{len(b.times)} keyframes over {b.times[0]:.3g}-{b.times[-1]:.3g} s")
        elif isinstance(b, ArticulatedLink):
            log(f"[abstraction] body {b.name}: articulated link, {len(b.mesh.faces)} hull triangles")
        else:
            log(f"[abstraction] body {b.name}: rigid, {len(b.mesh.faces)} triangles, density {b.density:g} kg/m^3")
    masses = driver.dynamic_body_masses() if driver is not None else np.zeros(len(bodies))
    for s in solvers.values():
        line = s.attach_bodies(colliders, masses)
        if line:
            log(line)


def _build_recouplers(scene: Scene, solvers: dict) -> dict:
    """Stage 3's Gaussian recoupler of each 3DGS asset, on the particles of the solver it is bound to."""
    ps, out = scene.particles, {}
    for a in ps.assets:
        if a.cache is not None:
            owner = solvers[a.solver].scene_index
            # the binding holds ParticleSet indices; the solver's arrays hold only its own particles
            local = dataclasses.replace(a.cache, bind_idx=np.searchsorted(owner, a.cache.bind_idx).astype(np.int32))
            out[a.name] = GaussianRecoupler(local, ps.x[owner], scene.device)
    return out


def _effects(scene: Scene, solvers: dict) -> list[str]:
    """The physical effects the World applies (metrics.json ``effects``): gravity, the domain walls,
    the collider and its contact terms when anything has particles, each solver's own, then the bodies'."""
    particle_solvers = [s for s in solvers.values() if len(s.scene_index)]
    own: list[str] = []
    for s in particle_solvers:
        own += [e for e in s.effects if e not in own]
    effects = []
    if particle_solvers:
        effects = ["gravity", "domain_walls"]
        tail = []
        if scene.collider_kind:
            effects.append(f"{scene.collider_kind}_collision")
            if any(s.friction_effect for s in particle_solvers):
                effects.append("friction")
            if any(s.restitution_effect for s in particle_solvers):
                tail.append("restitution")
        effects += own + tail
    if scene.colliders is not None and any(isinstance(b, KinematicBody) for b in scene.colliders.bodies):
        effects.append("kinematic_bodies")
    for s in solvers.values():
        if not len(s.scene_index):
            effects += s.effects
    return effects
