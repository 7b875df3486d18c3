"""Newton's Warp modules, made without adjoint code.

A Warp module takes its options when it is created: Newton's when ``newton`` is first imported,
its collision pipeline's narrow phase when a pipeline is built (generated per device). RAF never
differentiates, and Newton asks for forward-only kernels but leaves its modules' default, so the
adjoints of every function (GJK, MPR, ...) were compiled too. robot_arm_cube at draft, cold
cache, this project's CPU: 78.1 s with them, 50.6 s without, the same trajectory bit for bit.
Everything of RAF's that imports Newton or builds a Newton model does it under
``forward_only_modules`` (as a decorator on its constructor), whoever calls it first: a script
that poses a KinematicArm before any build_world gets the same modules as a build. RAF's own
modules say the same with ``wp.set_module_options``.
"""

from __future__ import annotations

import contextlib

import warp as wp


@contextlib.contextmanager
def forward_only_modules():
    """Warp modules created inside get no adjoint code; Warp's global default is restored after."""
    before = wp.config.enable_backward
    wp.config.enable_backward = False
    try:
        yield
    finally:
        wp.config.enable_backward = before
