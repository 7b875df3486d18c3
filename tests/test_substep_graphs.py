"""Substeps replayed as captured graphs (World._substep_graphs) give the eager launches' results.

On CUDA the World replays each solver's substep as a CUDA graph once the first step has run;
Warp captures CPU graphs too, so the same path is checked here on the CPU: the same kernels in
the same order on the same arrays, so the states must agree bit for bit.
"""

import numpy as np
import pytest

from raf.kernel.world import World


def run(cfg, graphs: bool, steps: int):
    w = World.build(cfg, log=lambda *a: None)
    w.substep_graphs = graphs
    for _ in range(steps):
        w.step()
    return w


@pytest.mark.parametrize("scene", ["sauce_on_donut", "cloth_on_statue"])
def test_graph_replay_matches_eager_substeps(compose_cfg, scene):
    # sauce_on_donut: MPM + WCSPH + the grid exchange; cloth_on_statue: XPBD cloth on M_static
    cfg = compose_cfg([f"scene={scene}", "accuracy=draft", "accuracy.sph_variant=wcsph"])
    eager = run(cfg, False, 4)
    replay = run(cfg, True, 4)
    assert not eager._graphs and replay._graphs  # the replayed run did capture (steps 2-4)
    x0, v0 = eager.particle_state()
    x1, v1 = replay.particle_state()
    assert np.array_equal(x0, x1) and np.array_equal(v0, v1)
    for k, led in eager.ledger().items():
        assert np.array_equal(led, replay.ledger()[k]), k


def test_no_graphs_while_a_nozzle_still_emits(compose_cfg):
    # emission decides on the host, substep by substep, which particles enter: launched eagerly
    w = run(compose_cfg(["scene=fluid_in_bowl", "accuracy=draft"]), True, 2)
    sph = w.solvers["sph"]
    assert sph.emitting and not w._graphs
