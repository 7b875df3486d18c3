"""One parametrised suite of hard cases across solvers and couplings (draft accuracy, CPU).

Each case runs a whole scene through the runner, outputs and all, and states how it must end.
A "stable" case must finish with finite state, particle energy (kinetic + potential) that never
exceeds its start by more than 1 % of the energy it can release (its kinetic energy and its
potential energy above the domain's floor, so the bound does not depend on where z = 0 is) plus
what the case itself feeds in (a nozzle's inflow, a thrown rigid ball's energy, the lift of
particles pushed out of M_static), and no particle deeper than two spacings inside M_static. A
"stops" case must stop with a SimulationBlowUp that names the solver, the step and the expected
cause, leave failure.json saying the same, and have written no NaN into anything it did write.
Whichever way a case ends, ending the other way fails it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from omegaconf import OmegaConf, open_dict

from raf.config import BodyConfig, StaticSourceConfig, TransformConfig
from raf.errors import SimulationBlowUp
from raf.io.trajectory import Trajectory
from raf.runner import run_scene

G = 9.81


def _wall(cfg):
    with open_dict(cfg.scene.static):
        cfg.scene.static["wall"] = StaticSourceConfig(kind="box", size=[0.006, 0.3, 0.3],
                                                      transform=TransformConfig(position=[0.08, 0.0, 0.15]))


def _ball(cfg):
    with open_dict(cfg):
        cfg.scene.bodies = {"ball": OmegaConf.merge(OmegaConf.structured(BodyConfig), dict(
            kind="rigid", shape="sphere", radius=0.02, density=7800.0, transform={"position": [0, 0, 0.3]},
            velocity=[0, 0, -5.0]))}


def _ball_energy(cfg, traj):  # the rigid ball's kinetic + potential energy at the start, J
    b = cfg.scene.bodies.ball
    m = b.density * 4 / 3 * np.pi * b.radius**3
    return m * (0.5 * np.dot(b.velocity, b.velocity) + G * b.transform.position[2])


def _inflow(cfg, traj):  # what a nozzle brings in: 1/2 m u^2 per particle, and its height
    w = cfg.scene.dynamic.water
    return float(traj.mass.sum()) * (0.5 * np.dot(w.velocity, w.velocity))


def _push_out(cfg, traj):  # lifting the block out of the 2 cm overlap with the slab
    return float(traj.mass.sum()) * G * 0.02


BLOCK = ["scene=block_drop", "accuracy=draft"]
EXTRA = {"mpm_starts_inside_static": _push_out, "rigid_into_mpm": _ball_energy, "sph_viscous_jet": _inflow}
CASES = {
    # stiff: E = 1e8 Pa (1000x block_drop's): the CFL rule asks for 2450 substeps a frame, more than
    # accuracy.max_substeps_per_step (2000) allows, so the run must stop and say so
    "mpm_stiff": (BLOCK + ["scene.dynamic.block.material.youngs_modulus=1e8", "scene.duration=0.3"], None,
                  "stops: CFL needs"),
    # a step at the stability limit's edge: cfl = 1
    "mpm_cfl_1": (BLOCK + ["accuracy.cfl=1.0", "scene.duration=0.4"], None, "stable"),
    # a fast impact on thin geometry: 8 m/s sideways into a 6 mm wall
    "mpm_fast_into_thin_wall": (BLOCK + ["scene.dynamic.block.velocity=[8.0,0.0,0.0]", "scene.gravity=[0.0,0.0,0.0]",
                                         "scene.dynamic.block.transform.position=[-0.02,0.0,0.15]", "scene.duration=0.1"],
                                _wall, "stable"),
    # particles starting inside the static mesh: the block overlaps the slab by 2 cm (the build's
    # initial-overlap check would stop it: its tolerance is widened so the solver's push-out is tested)
    "mpm_starts_inside_static": (BLOCK + ["scene.dynamic.block.transform.position=[0.0,0.0,0.05]", "scene.duration=0.3",
                                          "scene.overlap_tolerance=0.05"], None, "stable"),
    # inverted elements: a 20 Pa jelly dropped hard; det(F) <= 0 must be caught and named
    "mpm_inversion": (BLOCK + ["scene.dynamic.block.material.youngs_modulus=20.0", "scene.dynamic.block.velocity=[0,0,-6]",
                               "scene.duration=0.4"], None, "stops: det(F) <= 0"),
    # plasticity at a low yield stress, squashed on impact
    "mpm_von_mises_splat": (BLOCK + ["scene.dynamic.block.material.model=von_mises", "scene.dynamic.block.material.yield_stress=50",
                                     "scene.dynamic.block.velocity=[0,0,-4]", "scene.duration=0.3"], None, "stable"),
    # a long run: 2000 output steps
    "mpm_long_run": (BLOCK + ["scene.fps=400", "scene.duration=5.0", "scene.dynamic.block.material.viscosity=2.0",
                              "output.export_ply=false", "output.export_splat=false", "output.export_particles=false"], None, "stable"),
    # SPH: a dense, very viscous fluid (10 Pa s) poured fast into the bowl
    "sph_viscous_jet": (["scene=fluid_in_bowl", "accuracy=draft", "scene.dynamic.water.material.viscosity=10.0",
                         "scene.dynamic.water.material.density=3000", "scene.dynamic.water.velocity=[0,0,-3]",
                         "scene.duration=0.3"], None, "stable"),
    # SPH much lighter and MPM much denser than usual, coupled
    "mpm_sph_density_ratio": (["scene=sauce_on_donut", "accuracy=draft", "scene.dynamic.sauce.material.density=20",
                               "scene.dynamic.donut.material.density=20000", "scene.duration=0.2"], None, "stable"),
    # a 7.8 kg/l rigid ball at 5 m/s into the elastic block, on the slab
    "rigid_into_mpm": (BLOCK + ["scene.duration=0.3"], _ball, "stable"),
    # cloth on a sharp statue at draft, with bending off (compliance 1e9): maximal folding
    "cloth_floppy_on_statue": (["scene=cloth_on_statue", "accuracy=draft", "scene.dynamic.cloth.material.bend_compliance=1e9",
                                "scene.duration=0.5"], None, "stable"),
}


def _energy(traj, frame):
    m = traj.mass.astype(np.float64)
    v = traj.v[frame].astype(np.float64)
    x = traj.x[frame].astype(np.float64)
    return float((0.5 * m * (v**2).sum(1)).sum() + (m * G * x[:, 2]).sum())


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CASES))
def test_hard_case_is_stable_or_stops_cleanly(case, compose_cfg, tmp_path):
    overrides, mutate, expect = CASES[case]
    cfg = compose_cfg(overrides + ["output.rerun=false", "output.usd=false"])
    if mutate is not None:
        mutate(cfg)
    run = tmp_path / case
    try:
        m = run_scene(cfg, run, log=lambda *a: None)
    except SimulationBlowUp as exc:
        assert expect.startswith("stops: ") and expect[7:] in exc.detail, (expect, str(exc))
        f = json.loads((run / "failure.json").read_text())
        assert f["solver"] == exc.solver and f["step"] == exc.step and f["detail"] == exc.detail and exc.detail
        assert str(exc).startswith(f"{exc.solver}: numerical blow-up detected at step {exc.step}")
        m = None
    else:
        assert expect == "stable", f"{case} was to stop ({expect}) and finished"
    # what was written is finite, whichever way it ended
    t = Trajectory.load(run)
    assert all(np.isfinite(x).all() and np.isfinite(v).all() for x, v in zip(t.x, t.v))
    for ply in (run / "frames").glob("*.ply"):
        from plyfile import PlyData

        for el in PlyData.read(str(ply)).elements:
            for prop in el.data.dtype.names:
                if np.issubdtype(el.data[prop].dtype, np.number):  # (face index lists are objects)
                    assert np.isfinite(el.data[prop]).all(), (ply.name, prop)
    if m is not None:
        assert all(np.isfinite(v) for v in (m["penetration"]["max_m"], m["momentum"]["relative_error"]))
        e0 = _energy(t, 0)
        # what the particles can release: their kinetic energy and their potential energy above the floor
        floor = float(cfg.scene.domain_lower[2])
        scale = 0.5 * float((t.mass * (t.v[0].astype(float) ** 2).sum(1)).sum()) \
            + float((t.mass * G * (t.x[0][:, 2].astype(float) - floor)).sum()) + 1e-9
        extra = EXTRA[case](cfg, t) if case in EXTRA else 0.0
        assert max(_energy(t, k) for k in range(len(t.times))) <= e0 + 0.01 * scale + extra
        assert m["penetration"]["max_spacing"] < 2.0
