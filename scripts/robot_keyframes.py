#!/usr/bin/env python3
"""Joint-space keyframes for the Panda of conf/scene/robot_arm_cube.yaml from Cartesian targets of
its tool (raf.bodies.articulated.tool_keyframes: least squares on Newton's forward kinematics),
printed as scene YAML.

    python scripts/robot_keyframes.py
"""

from __future__ import annotations

import numpy as np
from omegaconf import OmegaConf

from raf.bodies.articulated import KinematicArm, tool_keyframes
from raf.config import BodyConfig

READY = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.0, 0.0]  # the Panda's "ready" pose; fingers closed
BASE = [-0.35, 0.0, 0.014]
# above the cube's near side, down to 5 cm, push 14.5 cm along +x (dense keyframes keep the tool on
# the line: joint-space interpolation between them bows the path only by millimetres), lift
TARGETS = ([(1.0, [0.055, 0.0, 0.15]), (1.6, [0.055, 0.0, 0.05])]
           + [(1.6 + 0.2 * k, [0.055 + 0.145 * k / 6, 0.0, 0.05]) for k in range(1, 7)] + [(3.2, [0.20, 0.0, 0.15])])


def main():
    cfg = OmegaConf.merge(OmegaConf.structured(BodyConfig), dict(
        kind="robot", path="pybullet:franka_panda/panda.urdf", transform={"position": BASE},
        joint_keyframes=[{"t": 0.0, "q": READY}]))
    arm = KinematicArm("panda", "panda", cfg)
    frames = [(0.0, READY)] + tool_keyframes(arm, "panda/panda_grasptarget", TARGETS, READY)
    print("joint_keyframes:")
    for t, qk in frames:
        print(f"  - {{t: {t}, q: [{', '.join(f'{v:.4f}' for v in qk)}]}}")


if __name__ == "__main__":
    main()
