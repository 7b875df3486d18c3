#!/usr/bin/env python3
"""Joint-space keyframes for a kinematic robot from Cartesian targets of its tool (inverse
kinematics by least squares on Newton's forward kinematics), printed as scene YAML.

    python scripts/robot_keyframes.py            # the keyframes of conf/scene/robot_arm_cube.yaml

Each target is (t, tool position in the world); the tool points straight down. Every solve starts
from the previous keyframe, so the arm moves without flipping between IK branches.
"""

from __future__ import annotations

import numpy as np
from omegaconf import OmegaConf
from scipy.optimize import least_squares

from raf.bodies.articulated import KinematicArm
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
    tool = arm.labels.index("panda/panda_grasptarget")
    lo, hi = arm.model.joint_limit_lower.numpy()[:7], arm.model.joint_limit_upper.numpy()[:7]

    def pose(q7):
        arm.q = np.array([list(q7) + [0.0, 0.0]])
        arm.times = np.array([0.0])
        arm._cache.clear()
        return arm.link_pose(tool, 0.0)

    frames, q = [(0.0, READY)], np.array(READY[:7])
    for t, target in TARGETS:
        def residual(q7, q_prev=q.copy()):
            r, p = pose(q7)
            # on target, pointing down, fingers along y; and near the previous keyframe (the arm is redundant)
            return np.concatenate([p - target, 0.3 * (r[:, 2] - [0, 0, -1]), 0.3 * r[1, 0:1], 0.01 * (q7 - q_prev)])
        q = least_squares(residual, q, bounds=(lo, hi), diff_step=1e-4).x  # FK runs in float32
        r, p = pose(q)
        print(f"# t = {t}: tool at {np.round(p, 4).tolist()} (target {target}), axis {np.round(r[:, 2], 3).tolist()}")
        frames.append((round(t, 3), list(q) + [0.0, 0.0]))
    print("joint_keyframes:")
    for t, qk in frames:
        print(f"  - {{t: {t}, q: [{', '.join(f'{v:.4f}' for v in qk)}]}}")


if __name__ == "__main__":
    main()
