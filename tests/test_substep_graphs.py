"""Substeps replayed as captured graphs (World._substep_graphs) give the eager launches' results.

On CUDA the World replays each solver's substep as a CUDA graph once the first step has run;
Warp captures CPU graphs too, so the same path is checked here on the CPU: the same kernels in
the same order on the same arrays, so the states must agree bit for bit.
"""

import numpy as np
import pytest

from raf.engine.build import build_world
from raf.engine.world import World


def run(cfg, graphs: bool, steps: int, reorder: bool = False):
    w = build_world(cfg, log=lambda *a: None)
    w.substep_graphs = graphs
    if reorder:  # what the World does on CUDA: particle arrays sorted in place once a step
        for s in w.solvers.values():
            s.reorder_every = 1
    for _ in range(steps):
        w.step()
    return w


@pytest.mark.parametrize("scene,reorder", [("sauce_on_donut", False), ("cloth_on_statue", False),
                                           ("fluid_in_bowl", False), ("stir_in_bowl", False),
                                           ("sauce_on_donut", True), ("stir_in_bowl", True),
                                           ("fruits_in_basket", False), ("robot_arm_cube", False)])
def test_graph_replay_matches_eager_substeps(compose_cfg, scene, reorder):
    # sauce_on_donut: MPM + WCSPH + the grid exchange; cloth_on_statue: XPBD cloth on M_static;
    # fluid_in_bowl: a nozzle emitting between substeps; stir_in_bowl: that and a keyframed spoon;
    # fruits_in_basket: Newton's rigid bodies in a captured basket; robot_arm_cube: a keyframed
    # robot's links pushing a Newton cube (the frames of both kinds of body set on the device);
    # reorder: the arrays the graphs hold are also sorted in place between steps, as on CUDA
    cfg = compose_cfg([f"scene={scene}", "accuracy=draft", "accuracy.sph_variant=wcsph"])
    eager = run(cfg, False, 4, reorder)
    replay = run(cfg, True, 4, reorder)
    assert not eager._graphs and replay._graphs  # the replayed run did capture (steps 2-4)
    if reorder:  # and its arrays were sorted under the graphs
        assert all(getattr(sol, "reordered", False) for sol in replay.solvers.values())
    x0, v0 = eager.particle_state()
    x1, v1 = replay.particle_state()
    assert np.array_equal(x0, x1) and np.array_equal(v0, v1)
    for k, led in eager.ledger().items():
        assert np.array_equal(led, replay.ledger()[k]), k
    if eager.bodies is not None:  # what the fluid did to the spoon, and where the spoon is
        for name, j in eager.bodies.impulses().items():
            for key in ("impulse", "moment"):
                assert np.array_equal(j[key], replay.bodies.impulses()[name][key]), (name, key)
        assert all(np.array_equal(a, b) for a, b in zip(eager.bodies.poses(), replay.bodies.poses()))
    if "rigid" in eager.solvers:  # Newton's state itself, and the impulses inferred from it
        for a, b in zip(eager.solvers["rigid"].frames(), replay.solvers["rigid"].frames()):
            assert np.array_equal(a, b)
        assert np.array_equal(eager.solvers["rigid"].contact_impulse.numpy(),
                              replay.solvers["rigid"].contact_impulse.numpy())


def test_a_nozzle_gets_a_graph_per_particle_count(compose_cfg):
    # emission decides on the host, between substeps, which particles enter; each new count of
    # active particles is captured once and replayed until the next layer enters
    w = run(compose_cfg(["scene=fluid_in_bowl", "accuracy=draft"]), True, 3)
    sph = w.solvers["sph"]
    assert sph.emitting
    counts = {key[-1] for key in w._graphs}
    assert len(counts) > 1 and sph.n_active in counts
    # far fewer captures than substeps: each graph was replayed many times
    assert len(w._graphs) * 10 < w.substeps


def test_cuda_graphs_replay_one_rebuilt_hash_grid_at_most(compose_cfg):
    # Warp replays a captured HashGrid build with the descriptor of the grid the host built last,
    # so on CUDA a substep that rebuilds two grids must not be replayed; on the CPU Warp's graphs
    # rebuild each grid from its own inputs. SPH rebuilds its fluid's grid only: a moving spoon's
    # boundary particles are found in a grid of the spoon's own frame, built once
    from types import SimpleNamespace

    from raf.engine.world import graphs_allowed

    stir = build_world(compose_cfg(["scene=stir_in_bowl", "accuracy=draft"]), log=lambda *a: None)
    assert stir.solvers["sph"].n_moving_boundary > 0 and stir.solvers["sph"].hash_grids_rebuilt == 1
    assert graphs_allowed(stir.solvers.values(), stir.coupling_objects.values(), cuda=True)
    two = [SimpleNamespace(graph_safe=True, hash_grids_rebuilt=1) for _ in range(2)]
    assert not graphs_allowed(two, [], cuda=True) and graphs_allowed(two, [], cuda=False)
    # a solver that is not graph-safe (DFSPH reads its error on the host) keeps graphs off anywhere
    dfsph = build_world(compose_cfg(["scene=fluid_in_bowl", "accuracy=draft", "accuracy.sph_variant=dfsph"]),
                        log=lambda *a: None)
    assert not graphs_allowed(dfsph.solvers.values(), dfsph.coupling_objects.values(), cuda=False)
