"""RAF compiles its kernels forward only: no module of RAF's, nor of Newton's, carries adjoint code
(which RAF never launches and which cost a third of robot_arm_cube's cold compile:
raf/bodies/forward_only.py), and Warp's global default is left as it was.

In a fresh interpreter each: a Warp module takes its options when its Python module is first
imported, so what ran first in a process decides. One check builds a World first; the other poses
a KinematicArm first (as scripts/robot_keyframes.py and tests/test_robot.py do), which imports
Newton outside any build, and then builds a World."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

CHECK = """
import json
import warp as wp
from warp._src.context import user_modules  # Warp exposes no public registry of modules
from raf.config import compose
from raf.engine.build import build_world
from raf.engine.world import World

wp.config.quiet = True
default = wp.config.enable_backward
if ARM_FIRST:
    from omegaconf import OmegaConf
    from raf.bodies.articulated import KinematicArm
    from raf.config import BodyConfig

    KinematicArm("pendulum", "pendulum", OmegaConf.merge(OmegaConf.structured(BodyConfig), dict(
        kind="robot", path="assets/robots/pendulum.urdf", joint_keyframes=[{"t": 0.0, "q": [0.0]}])))
    assert any(k.startswith("newton.") for k in user_modules)
before = set(user_modules)
build_world(compose(["scene=fruits_in_basket", "accuracy=draft"]), log=lambda *_: None)
made_by_build = [k for k in user_modules if k not in before]
ours = [k for k in user_modules if k.startswith(("raf.", "newton."))] + made_by_build
# Warp's own geometry modules (marching cubes, ...) are imported by RAF's abstraction with
# Warp's default; they are Warp's to set
checked = [k for k in ours if not k.startswith("warp.")]
print(json.dumps({"restored": wp.config.enable_backward == default, "checked": checked,
                  "with_adjoints": [k for k in checked if user_modules[k].options["enable_backward"]]}))
"""


@pytest.mark.parametrize("arm_first", [False, True], ids=["build_first", "arm_first"])
def test_raf_and_newton_modules_have_no_adjoints_and_the_default_is_restored(arm_first):
    proc = subprocess.run([sys.executable, "-c", f"ARM_FIRST = {arm_first}\n" + CHECK], capture_output=True,
                          text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["restored"]
    checked = out["checked"]
    assert any(k.startswith("newton.") for k in checked) and any(k.startswith("raf.solvers") for k in checked)
    assert out["with_adjoints"] == []
