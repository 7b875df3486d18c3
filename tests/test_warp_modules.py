"""RAF compiles its kernels forward only: no module of RAF's, nor of Newton's that a build makes,
carries adjoint code (which RAF never launches and which cost a third of robot_arm_cube's cold
compile: raf/kernel/world.py, _forward_only_modules), and Warp's global default is left as it was."""

import warp as wp

from raf.kernel.world import World


def test_raf_and_newton_modules_have_no_adjoints_and_the_default_is_restored(compose_cfg):
    from warp._src.context import user_modules  # Warp exposes no public registry of modules

    default = wp.config.enable_backward
    before = set(user_modules)
    World.build(compose_cfg(["scene=fruits_in_basket", "accuracy=draft"]), log=lambda *_: None)
    assert wp.config.enable_backward == default
    made_by_build = [k for k in user_modules if k not in before]
    ours = [k for k in user_modules if k.startswith(("raf.", "newton."))] + made_by_build
    # Warp's own geometry modules (marching cubes, ...) are imported by RAF's abstraction with
    # Warp's default; they are Warp's to set
    checked = [k for k in ours if not k.startswith("warp.")]
    assert any(k.startswith("newton.") for k in checked) and any(k.startswith("raf.solvers") for k in checked)
    with_adjoints = [k for k in checked if user_modules[k].options["enable_backward"]]
    assert with_adjoints == []
