"""The kernel builds only what a scene calls for."""

import numpy as np

from raf.kernel.world import World
from raf.solvers.mpm import mpm_kernels


def quiet(*_):
    pass


def test_scene_without_dynamic_assets_builds_no_solver(compose_cfg):
    cfg = compose_cfg(["scene=block_drop", "accuracy=draft", "~scene.dynamic.block"])
    w = World.build(cfg, log=quiet)
    assert w.solvers == {} and w.recouplers == {} and w.effects == []
    assert w.static_world is not None  # the static world still exists (for metrics and future solvers)
    w.step()  # stepping an empty scene is valid and allocates nothing
    assert list(w.ledger()) == ["gravity"] and not w.ledger()["gravity"].any()


def test_scene_without_static_sources_has_no_collider_arrays(compose_cfg):
    cfg = compose_cfg(["scene=block_drop", "accuracy=draft", "~scene.static.slab"])
    w = World.build(cfg, log=quiet)
    mpm = w.solvers["mpm"]
    assert mpm.collider is None and mpm.node_sdf.shape == (1, 1, 1)  # placeholder, no grid-sized SDF
    assert not any("collision" in e for e in w.effects)


def test_kernel_variants_follow_the_models_used(compose_cfg):
    w = World.build(compose_cfg(["scene=block_drop", "accuracy=draft"]), log=quiet)
    mpm = w.solvers["mpm"]
    assert mpm.models == frozenset({"fixed_corotated"}) and not mpm.plastic
    assert mpm.F_total.shape == (1,)  # no total-F array without plasticity
    assert "plasticity" not in w.effects
    # different model sets compile different kernels; the same set reuses them
    assert mpm_kernels(frozenset({"fixed_corotated"}), True) is mpm_kernels(frozenset({"fixed_corotated"}), True)
    assert mpm_kernels(frozenset({"von_mises"}), True)[0] is not mpm_kernels(frozenset({"fixed_corotated"}), True)[0]
    wp_ = World.build(compose_cfg(["scene=block_drop", "accuracy=draft", "scene.dynamic.block.material.model=von_mises",
                                   "scene.dynamic.block.material.yield_stress=1e3"]), log=quiet)
    assert wp_.solvers["mpm"].plastic and wp_.solvers["mpm"].F_total.shape[0] == wp_.solvers["mpm"].n
    assert "plasticity" in wp_.effects


def test_no_static_mesh_ablation_uses_the_ground_plane(compose_cfg):
    w = World.build(compose_cfg(["scene=block_drop", "accuracy=draft", "ablation=no_static_mesh"]), log=quiet)
    assert w.collider_kind == "ground_plane"
    assert w.static_mesh is not None  # still kept: penetration is measured against it
    sdf = w.solvers["mpm"].node_sdf.numpy()
    nodes = w.solvers["mpm"].node_positions(w.cfg.scene.domain_lower, w.cfg.scene.domain_upper, w.dx)
    assert np.allclose(sdf, nodes[..., 2] - w.cfg.scene.ground_plane_z, atol=1e-6)
