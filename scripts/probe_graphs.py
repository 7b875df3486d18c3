"""Probe: which part of Newton's substep goes wrong when replayed as a CUDA graph.

    python scripts/probe_graphs.py --device cuda:0 --duration 0.4

Runs the ``archimedes`` validation case's box (WCSPH + Newton, s = 10 mm) eagerly (twice: on CUDA
atomics make two eager runs differ a little) and with every substep replayed as graphs, the rigid
stage whole or with one piece of RigidBodies.step launched eagerly between graph segments
(``graph-B``: Newton's collision pipeline eager; ``hybrid``: every piece of it eager, the
rest of the rigid stage and the other solvers still in graphs), or with whole stages launched
eagerly in their place (``eager:sph``, ``eager:rigid+end_substep``: a solver's, or the
couplings' ``begin_substep`` and ``end_substep``; ``split``: the SPH stage's moving boundary
particles and their hash grid eager before the rest of its graph), and
prints where the box's centre goes. On the CPU every run must agree bit for bit. On CUDA (an
H100 and an H200) every mode with the SPH stage in a graph sank the box 34 mm deeper and
``eager:sph`` floated it as eager launches do: the SPH stage then rebuilt two hash grids (the
fluid's and the moving boundary's), and Warp replays a captured grid build with the descriptor
the host built last. SPH now finds the moving boundary in a grid of the body's frame built once,
and World.graphs_allowed keeps a substep that rebuilds two grids eager on CUDA. ``--scenes fruits_in_basket,robot_arm_cube`` instead runs
shipped scenes eagerly twice and with graphs, with the graph rules as shipped (``--force-graphs``:
graphs wherever the solvers are graph-safe, even where World.graphs_allowed keeps them off), and
prints how far apart they end."""

from __future__ import annotations

import argparse
import time

import numpy as np
import warp as wp

import raf.engine.world as world_mod
from raf.bodies.rigid import RigidBodies
from raf.solvers.sph import SPHSolver
from raf.validation.floating import floating_box_world

EAGER_CHUNKS: set = set()
_SEG = None
_real_capture_launch = wp.capture_launch


class Segments:
    """The rigid stage as graph segments with the eager pieces between them, launched in order
    by ``capture_launch``."""

    def __init__(self, device):
        self.parts, self.device = [], device

    def begin(self):
        wp.capture_begin(device=self.device, force_module_load=False)

    def end(self):
        self.parts.append(wp.capture_end(device=self.device))

    def chunk(self, name, fn):
        if name in EAGER_CHUNKS:
            self.end()
            self.parts.append(fn)
            self.begin()
        else:
            fn()


def capture_launch(g):
    if callable(g) and not isinstance(g, Segments):  # a stage launched eagerly (``eager-...`` modes)
        g()
    elif isinstance(g, Segments):
        for p in g.parts:
            p() if callable(p) else _real_capture_launch(p)
    else:
        _real_capture_launch(g)


def run_chunk(name, fn):
    if _SEG is not None:
        _SEG.chunk(name, fn)
    else:
        fn()


def rigid_step(self, dt):
    """RigidBodies.step's four pieces (A: before_solve, B: Newton's collide, C: Newton's step,
    D: after_solve), each one that EAGER_CHUNKS names launched between graph segments."""
    run_chunk("A", lambda: self.before_solve(dt))
    run_chunk("B", lambda: self.pipeline.collide(self.state0, self.contacts))
    run_chunk("C", lambda: self.solver.step(self.state0, self.state1, self.control, self.contacts, dt))
    run_chunk("D", lambda: self.after_solve(dt))


def patched_capture(self, launches):
    """World._capture, but the rigid stage's graph (its lambda's default argument names it) in
    segments when EAGER_CHUNKS names a piece to launch eagerly."""
    global _SEG
    if getattr(launches, "__defaults__", None) == ("rigid",) and EAGER_CHUNKS:
        _SEG = Segments(self.device)
        _SEG.begin()
        try:
            launches()
            _SEG.end()
        finally:
            seg, _SEG = _SEG, None
        return seg
    CAPTURING[0] = True
    try:
        with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
            launches()
    finally:
        CAPTURING[0] = False
    return capture.graph


EAGER_STAGES: set = set()
SPLIT_BOUNDARY = [False]
CAPTURING = [False]  # inside World._capture
_real_substep_graphs = world_mod.World._substep_graphs
_real_update_boundary = SPHSolver._update_boundary


def update_boundary(self):
    """SPHSolver._update_boundary, or nothing where the ``split`` mode launches it eagerly before
    the SPH stage's graph instead."""
    if not (SPLIT_BOUNDARY[0] and CAPTURING[0]):
        _real_update_boundary(self)


def mixed_substep_graphs(self, n_sub, dt):
    """World._substep_graphs, but the stages EAGER_STAGES names (a solver, ``begin_substep`` or
    ``end_substep``) launched eagerly in their place, the others replayed."""
    graphs = _real_substep_graphs(self, n_sub, dt)
    if graphs is None or not (EAGER_STAGES or SPLIT_BOUNDARY[0]):
        return graphs
    out, phases = {}, self.phases
    for name, g in graphs.items():
        if SPLIT_BOUNDARY[0] and name == "sph":  # the moving boundary eager, the rest of the stage replayed
            out["sph_boundary"] = lambda: _real_update_boundary(self.solvers["sph"])
        if name not in EAGER_STAGES:
            out[name] = g
        elif name == "begin_substep":
            out[name] = lambda: phases.begin_substep(self.time, dt)
        elif name == "end_substep":
            out[name] = phases.end_substep
        else:
            out[name] = lambda name=name: self.solvers[name].stage(dt, self.time, phases)
    return out


def run(device, duration, mode):
    global EAGER_CHUNKS, EAGER_STAGES
    EAGER_STAGES = set(mode.split(":")[1].split("+")) if mode.startswith("eager:") else set()
    SPLIT_BOUNDARY[0] = mode == "split"
    w = floating_box_world(0.01, duration=duration, dev=device)
    rigid = w.solvers["rigid"]
    if mode == "eager":
        w.substep_graphs = False
        EAGER_CHUNKS = set()
    elif EAGER_STAGES or SPLIT_BOUNDARY[0]:  # "eager:sph+end_substep": those stages eager, the rest replayed
        EAGER_CHUNKS = set()
    elif mode == "hybrid":  # every piece of RigidBodies.step eager, the rest in graphs
        EAGER_CHUNKS = {"A", "B", "C", "D"}
    else:  # "graph" or "graph-X...": X launched eagerly
        EAGER_CHUNKS = set(mode.split("-")[1]) if "-" in mode else set()
    t0 = time.perf_counter()
    zs = []
    for _ in range(w.n_steps):
        w.step()
        zs.append(float(rigid.state0.body_q.numpy()[0, 2]))
    wp.synchronize()
    return np.array(zs), time.perf_counter() - t0, len(w._graphs)


def run_scene(device, scene, steps, graphs):
    """A shipped scene for ``steps`` steps, substeps replayed as graphs or launched one by one:
    every particle's position and every body's origin at the end (host float64)."""
    from raf.config import compose
    from raf.engine.build import build_world

    w = build_world(compose([f"device={device}", f"scene={scene}", "accuracy=draft"]), log=lambda *_: None)
    w.substep_graphs = graphs
    for _ in range(steps):
        w.step()
    wp.synchronize()
    x, _ = w.particle_state()
    poses = w.bodies.poses()[1] if w.bodies is not None else np.zeros((0, 3))
    return x.astype(np.float64), poses, len(w._graphs)


def compare_scene(device, scene, steps):
    """Eager twice (CUDA atomics make two eager runs differ a little) and with graphs: how far the
    graph run ends from the first eager one, against how far the second eager one does."""
    runs = {label: run_scene(device, scene, steps, graphs) for label, graphs in
            (("eager", False), ("eager again", False), ("graphs", True))}
    x0, p0, _ = runs["eager"]
    for label, (x, p, ng) in runs.items():
        dx = np.abs(x - x0).max() if len(x) else 0.0
        dp = np.abs(p - p0).max() if len(p) else 0.0
        print(f"{scene} {label:12s} after {steps} steps: particles max |x - eager| {dx:.2e} m, "
              f"bodies max |p - eager| {dp:.2e} m, {ng} graph sets", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--duration", type=float, default=0.4)
    ap.add_argument("--scenes", default="", help="comma-separated shipped scenes to compare eager and graphs in "
                                                 "(draft accuracy), instead of the modes")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--force-graphs", action="store_true",
                    help="with --scenes: replay graphs where World.graphs_allowed would not (to see why not)")
    ap.add_argument("--modes", default="eager,eager,graph,hybrid,graph-A,graph-B,graph-C,graph-D,graph-BC")
    args = ap.parse_args(argv)
    wp.config.quiet = True
    if args.scenes:
        if args.force_graphs:
            world_mod.graphs_allowed = lambda solvers, couplings, cuda: True
        for scene in args.scenes.split(","):
            compare_scene(args.device, scene, args.steps)
        return 0
    world_mod.graphs_allowed = lambda solvers, couplings, cuda: True  # the modes replay what the rule forbids
    RigidBodies.step = rigid_step
    world_mod.World._capture = patched_capture
    world_mod.World._substep_graphs = mixed_substep_graphs
    SPHSolver._update_boundary = update_boundary
    world_mod.wp.capture_launch = capture_launch  # the same module object: patched for all
    print("device:", wp.get_device(args.device).name, "mempool:",
          wp.is_mempool_enabled(args.device) if wp.get_device(args.device).is_cuda else None, flush=True)
    ref = None
    for mode in args.modes.split(","):
        try:
            zs, wall, ng = run(args.device, args.duration, mode)
        except Exception as e:  # noqa: BLE001 - a probe reports and goes on
            print(f"{mode:9s} failed: {type(e).__name__}: {e}", flush=True)
            continue
        if ref is None:
            ref = zs
        print(f"{mode:9s} box centre z at the end {zs[-1]:.5f}, lowest {zs.min():.5f}, "
              f"max |z - first run| {np.abs(zs - ref).max():.2e}, {ng} graphs, {wall:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
