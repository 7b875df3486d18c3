"""Probe: which part of Newton's substep goes wrong when replayed as a CUDA graph.

    python scripts/probe_graphs.py --device cuda:0 --duration 0.4

Runs the ``archimedes`` validation case's box (WCSPH + Newton, s = 10 mm) eagerly (twice: on CUDA
atomics make two eager runs differ a little) and with every substep replayed as graphs, the rigid
stage whole or with one piece of RigidBodies.step launched eagerly between graph segments
(``graph-B``: Newton's collision pipeline eager; ``hybrid``: every piece of it eager, the
rest of the rigid stage and the other solvers still in graphs), and
prints where the box's centre goes. On the CPU every run must agree bit for bit; on CUDA the
whole-graph run sank the box to the tank's floor (RigidBodies.graph_safe), and the pieces say
which launch the capture gets wrong."""

from __future__ import annotations

import argparse
import time

import numpy as np
import warp as wp

import raf.engine.world as world_mod
from raf.bodies.rigid import RigidBodies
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
    if isinstance(g, Segments):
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
    with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
        launches()
    return capture.graph


def run(device, duration, mode):
    global EAGER_CHUNKS
    w = floating_box_world(0.01, duration=duration, dev=device)
    rigid = w.solvers["rigid"]
    if mode == "eager":
        w.substep_graphs = False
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


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--duration", type=float, default=0.4)
    ap.add_argument("--modes", default="eager,eager,graph,hybrid,graph-A,graph-B,graph-C,graph-D,graph-BC")
    args = ap.parse_args(argv)
    wp.config.quiet = True
    RigidBodies.graph_safe = property(lambda self: True)
    RigidBodies.step = rigid_step
    world_mod.World._capture = patched_capture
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
