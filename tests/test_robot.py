"""The kinematic Panda of robot_arm_cube: URDF import and forward kinematics, joint limits, and
the push (the cube moves with the gripper, stays on the table, never inside a link)."""

from __future__ import annotations

import numpy as np
import pytest
from omegaconf import OmegaConf

pytest.importorskip("pybullet_data", reason="the Panda URDF comes with pybullet (pip install -e '.[robots]')")

from raf.geometry import StaticWorld  # noqa: E402
from raf.bodies.articulated import KinematicArm  # noqa: E402
from raf.config import BodyConfig  # noqa: E402
from raf.errors import ConfigError  # noqa: E402
from raf.engine.build import build_world  # noqa: E402

READY = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.0, 0.0]


def arm(keyframes, base=(0.0, 0.0, 0.0)):
    cfg = OmegaConf.merge(OmegaConf.structured(BodyConfig), dict(
        kind="robot", path="pybullet:franka_panda/panda.urdf", transform={"position": list(base)},
        joint_keyframes=keyframes))
    return KinematicArm("panda", "scene.bodies.panda", cfg)


def test_panda_forward_kinematics_and_link_velocity():
    a = arm([{"t": 0.0, "q": [0.0] * 9}, {"t": 1.0, "q": [0.5] + [0.0] * 8}])
    assert a.n_dof == 9 and len(a.links) == 11
    hand = a.labels.index("panda/panda_hand")
    # the Panda's published zero-pose geometry: flange at x = 0.088, hand at z = 0.333 + 0.316 + 0.384 - 0.107 - 0.0
    r, p = a.link_pose(hand, 0.0)
    assert np.allclose(p, [0.088, 0.0, 0.926], atol=1e-3)
    # joint 1 turns everything about z at 0.5 rad/s: a point's velocity is w x r
    v, w = a.link_velocity(hand, 0.5)
    r, p = a.link_pose(hand, 0.5)
    assert np.allclose(w, [0, 0, 0.5], atol=1e-5)
    assert np.allclose(v, np.cross(w, p), atol=1e-4)


def test_joint_limits_and_keyframe_sizes_are_checked():
    with pytest.raises(ConfigError, match=r"joint_keyframes\[0\].q\[3\] = 0.5 is outside the joint's limits"):
        arm([{"t": 0.0, "q": [0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]}])
    with pytest.raises(ConfigError, match=r"joint_keyframes\[0\].q: 7 values; panda.urdf has 9"):
        arm([{"t": 0.0, "q": READY[:7]}])


@pytest.mark.slow
def test_arm_pushes_the_cube_across_the_table(compose_cfg):
    w = build_world(compose_cfg(["scene=robot_arm_cube", "accuracy=draft"]), log=lambda *a: None)
    names = [b.name for b in w.bodies.bodies]
    ci = names.index("cube")
    links = [(i, b) for i, b in enumerate(w.bodies.bodies) if b.name.startswith("panda/")]
    queries = [StaticWorld(b.mesh, "cpu") for _, b in links]
    # points on the cube's surface (a 5 x 5 grid on each face), in its frame
    g = np.linspace(-0.025, 0.025, 5)
    face = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    pts = np.concatenate([np.insert(face, k, s * 0.025, axis=1) for k in range(3) for s in (-1, 1)])
    table_top = 0.039 - 0.025  # the cube's rest height minus its half size, measured before the push
    start = w.solvers["rigid"].frames()[1][ci].copy()
    worst, z = 0.0, []
    for _ in range(w.n_steps):
        w.step()
        rot, pos, _, _ = w.solvers["rigid"].frames()
        cube = pts @ rot[ci].T + pos[ci]
        z.append(pos[ci][2])
        for (li, _), q in zip(links, queries):
            local = (cube - pos[li]) @ rot[li]
            worst = max(worst, float(-q.query(local, max_dist=1.0)[0].min()))
    end = w.solvers["rigid"].frames()[1][ci]
    # pushed: the tool travels 14.5 cm along +x from behind the cube; the cube follows it >= 10 cm
    assert end[0] - start[0] > 0.10 and abs(end[1]) < 0.01
    # on the table all along: its centre within 2 mm of the resting height (no sinking in, no hopping)
    assert np.all(np.abs(np.array(z) - (table_top + 0.025)) < 2e-3)
    # and never inside a link of the gripper or arm by more than 3 mm (XPBD contact is soft by a margin)
    assert worst < 3e-3


@pytest.mark.slow
def test_arm_pressing_the_cube_into_the_table_stays_stable(compose_cfg):
    """Hard case: the kinematic tool is driven 14 mm into the top of the cube that lies on the
    table (an infinite-mass body squeezing a rigid one against a static one: no solution exists),
    held there, then lifted. The run stays finite; the cube is not shot away (speed < 0.5 m/s),
    sinks into the table by less than the imposed 14 mm (XPBD shares the overlap between the two
    contacts: measured 8 mm) and is back at its resting height within 2 mm once the arm has lifted."""
    from omegaconf import open_dict

    from raf.bodies.articulated import tool_keyframes
    from raf.config import JointKeyframeConfig

    cfg = compose_cfg(["scene=robot_arm_cube", "accuracy=draft", "scene.duration=1.3"])
    a = arm([{"t": 0.0, "q": READY}], base=(-0.35, 0.0, 0.014))
    frames = tool_keyframes(a, "panda/panda_grasptarget",  # starts above the cube
                            [(0.0, [0.105, 0.0, 0.15]), (0.4, [0.105, 0.0, 0.05]), (0.8, [0.105, 0.0, 0.05]),
                             (1.1, [0.105, 0.0, 0.15])], READY)
    with open_dict(cfg):
        cfg.scene.bodies.panda.joint_keyframes = [JointKeyframeConfig(t=t, q=q) for t, q in frames]
    w = build_world(cfg, log=lambda *a: None)
    ci = [b.name for b in w.bodies.bodies].index("cube")
    rest = 0.039
    for _ in range(w.n_steps):
        w.step()
        _, pos, vel, _ = w.solvers["rigid"].frames()
        assert np.isfinite(pos).all() and np.linalg.norm(vel[ci]) < 0.5
        assert rest - 0.014 < pos[ci][2] < rest + 5e-3
    assert abs(w.solvers["rigid"].frames()[1][ci][2] - rest) < 2e-3
