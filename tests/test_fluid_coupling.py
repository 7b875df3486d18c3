"""MPM-SPH coupling: momentum balance, the no_coupling ablation, and the sauce_on_donut scene."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import warp as wp

from raf.errors import ConfigError

from raf.engine.build import build_world
from raf.engine.world import World

ROOT = Path(__file__).resolve().parent.parent
G = 9.81


def quiet(*_):
    pass


def total_momentum(w):
    x, v = w.particle_state()
    return (w.particles.mass[:, None] * v.astype(np.float64)).sum(0)


def test_coupling_conserves_momentum(compose_cfg):
    """Sauce thrown at a falling donut, no static world: every exchange is internal, so the net
    coupling impulse per substep is float rounding and P(t) - P(0) = M g t."""
    cfg = compose_cfg(["scene=sauce_on_donut", "accuracy=draft", "~scene.static.table", "~scene.static.plate",
                       "scene.dynamic.donut.transform.position=[0.0,0.0,0.25]",
                       "scene.dynamic.sauce.transform.position=[0.07,0.0,0.38]",
                       "scene.dynamic.sauce.velocity=[0.0,0.0,-2.5]", "scene.duration=0.1"])
    w = build_world(cfg, log=quiet)
    assert w.couplings == ["mpm_sph_grid_exchange"]
    p0 = total_momentum(w)
    for _ in range(w.n_steps):
        w.step()
    ci = w.coupling_objects["grid_exchange"].impulses()
    exchanged = np.linalg.norm(ci["to_particles"])
    assert exchanged > 1e-3  # they did collide: the sauce lost momentum to the donut
    # Newton's third law through the grid: what the SPH side gains the MPM side loses
    assert np.linalg.norm(ci["to_mpm"] + ci["to_particles"]) < 1e-6 * exchanged
    assert ci["net_max_per_substep"] < 1e-6 * exchanged
    led = w.ledger()
    assert not led["domain_walls"].any()  # no external contact at all
    mtot = w.particles.mass.sum()
    err = np.linalg.norm(total_momentum(w) - p0 - mtot * np.array([0, 0, -G]) * w.time)
    assert err / (mtot * G * w.time) < 1e-5  # float32 state over ~300 substeps


def test_only_what_the_scene_needs(compose_cfg):
    w = build_world(compose_cfg(["accuracy=draft"]), log=quiet)
    assert list(w.solvers) == ["mpm"] and "grid_exchange" not in w.coupling_objects  # gs_drop: no SPH, no coupling
    w = build_world(compose_cfg(["scene=sauce_on_donut", "accuracy=draft", "ablation=no_coupling"]), log=quiet)
    assert set(w.solvers) == {"mpm", "sph"} and "grid_exchange" not in w.coupling_objects and w.couplings == []
    w = build_world(compose_cfg(["scene=sauce_on_donut", "accuracy=draft", "~scene.dynamic.donut"]), log=quiet)
    assert list(w.solvers) == ["sph"] and w.recouplers == {}  # fluid only: no MPM grid


@pytest.mark.slow
def test_sauce_on_donut_ablation(tmp_path):
    bindir = Path(sys.executable).parent
    r = subprocess.run([str(bindir / "raf-sim"), "-m", "scene=sauce_on_donut", "ablation=none,no_coupling",
                        "accuracy=draft", "scene.duration=0.4", "output.rerun=false",
                        f"hydra.sweep.dir={tmp_path}/sweep"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    runs = {p.name.split("_", 1)[1].rsplit("_", 1)[0]: p for p in (tmp_path / "sweep").iterdir() if p.is_dir()}
    m = {k: json.loads((d / "metrics.json").read_text()) for k, d in runs.items()}
    # with the unified kernel the sauce settles on the donut; without, most of it passes through
    # (measured: 0 % vs 88 % of the sauce inside the donut at the worst frame)
    assert m["none"]["penetration"]["inter_body"]["sauce|donut"] < 0.05
    assert m["no_coupling"]["penetration"]["inter_body"]["sauce|donut"] > 0.5
    for k in m:
        assert m[k]["penetration"]["max_m"] < 0.01  # neither leaks into the plate or table
        assert m[k]["momentum"]["relative_error"] < 1e-4
    assert m["none"]["couplings"] == ["mpm_sph_grid_exchange"] and m["no_coupling"]["couplings"] == []
    assert m["none"]["momentum"]["coupling_net"] < 1e-6
    # fluid outputs: particle .ply frames hold the sauce, the USD stage has it as points
    from pxr import Usd, UsdGeom

    from raf.io.particles_ply import read_particles_ply

    d = runs["none"]
    x, v, aid, _ = read_particles_ply(sorted((d / "frames").glob("particles_*.ply"))[-1])
    assert (aid == 1).sum() == json.loads((d / "metrics.json").read_text())["particles"] - (aid == 0).sum() > 0
    stage = Usd.Stage.Open(str(d / "scene.usdc"))
    assert UsdGeom.Points(stage.GetPrimAtPath("/World/Fluids/sauce")).GetPointsAttr().GetNumTimeSamples() > 1


@pytest.mark.slow
def test_sauce_on_the_real_donut(tmp_path, real_donut):
    bindir = Path(sys.executable).parent
    # the real donut's bottom dips 9 mm below its origin, where the synthetic one it replaces has
    # its lowest point: it would start inside the plate, so it is lifted out (scene.resolve_overlap)
    r = subprocess.run([str(bindir / "raf-sim"), "scene=sauce_on_donut", f"scene.dynamic.donut.source={real_donut}",
                        "scene.resolve_overlap=true",
                        "accuracy=draft", "scene.duration=0.2", "output.rerun=false", f"hydra.run.dir={tmp_path}/run"],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["gaussians"]["donut"] == 45624 and m["couplings"] == ["mpm_sph_grid_exchange"]
    assert "donut: started inside M_static" in (tmp_path / "run" / "app.log").read_text()


@pytest.mark.slow
def test_fluid_stays_in_the_bowl_at_default_accuracy(tmp_path):
    """The most common complaint about SPH: leaking through thin walls. The poured fluid stays in
    the 12 mm-walled bowl (rim radius 0.10 m, at z = 0.01-0.09 m on the captured table) for the
    whole run at the default accuracy, and never enters M_static."""
    from raf.io.trajectory import Trajectory

    bindir = Path(sys.executable).parent
    r = subprocess.run([str(bindir / "raf-sim"), "scene=fluid_in_bowl", "output.rerun=false",
                        f"hydra.run.dir={tmp_path}/run"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["accuracy"] == "default" and m["solvers"] == ["sph"]
    assert m["penetration"]["max_m"] < 1e-3
    t = Trajectory.load(tmp_path / "run")
    for x in t.x:
        assert np.linalg.norm(x[:, :2], axis=1).max() < 0.10  # never beyond the rim
        assert x[:, 2].min() > 0.01  # never below the bowl's foot
    # and it ends in the cavity: the impact splashes ~6 % of it onto the 12 mm-wide rim top
    # (z = 0.09, r = 0.088-0.1), where viscosity and friction hold it; the rest lies below the rim
    assert np.percentile(t.x[-1][:, 2], 90) < 0.09


def test_coupling_iterations_converge_and_conserve(compose_cfg):
    """More passes of the grid exchange in one substep leave less relative momentum between the
    coupled nodes and the particles on them (Gauss-Seidel toward the fully inelastic state), and
    every pass conserves momentum."""
    cfg = compose_cfg(["scene=sauce_on_donut", "accuracy=draft", "~scene.static.table", "~scene.static.plate",
                       "scene.dynamic.donut.transform.position=[0.0,0.0,0.25]",
                       "scene.dynamic.sauce.transform.position=[0.07,0.0,0.38]",
                       "scene.dynamic.sauce.velocity=[0.0,0.0,-2.5]", "scene.duration=0.1"])
    w = build_world(cfg, log=quiet)
    for _ in range(2):  # until the sauce is on the donut
        w.step()
    mpm, sph, ex = w.solvers["mpm"], w.solvers["sph"], w.coupling_objects["grid_exchange"]
    out = {}

    def probe():
        gv, v = wp.clone(mpm.grid_v), wp.clone(sph.v)
        before = ex.residual()
        for k in (1, 2, 4, 8):
            mpm.grid_v.assign(gv)
            sph.v.assign(v)
            ex.ledger.zero_()
            ex.iterations = k
            ex()
            out[k] = ex.residual()
        out[0] = before

    mpm.substep(1e-4, after_grid=probe)
    assert out[0] > 0
    # monotone; measured 0.49, 0.34, 0.20, 0.096 of the start after 1, 2, 4, 8 passes (the particles
    # see a weighted mix of up to 27 nodes, so the passes converge like Jacobi, not in one step)
    assert out[0] > out[1] > out[2] > out[4] > out[8]
    assert out[1] < 0.6 * out[0] and out[8] < 0.3 * out[1]
    assert ex.net_max.numpy()[0] < 1e-6 * np.linalg.norm(ex.total.numpy()[1])


def test_solver_order_is_configurable(compose_cfg):
    base = ["scene=sauce_on_donut", "accuracy=draft", "~scene.static.table", "~scene.static.plate",
            "scene.dynamic.donut.transform.position=[0.0,0.0,0.25]", "scene.dynamic.sauce.transform.position=[0.07,0.0,0.38]",
            "scene.dynamic.sauce.velocity=[0.0,0.0,-2.5]", "scene.duration=0.1"]
    w = build_world(compose_cfg(base + ["scene.solver_order=[sph,mpm]"]), log=quiet)
    assert w.order == ["sph", "mpm"]
    p0 = total_momentum(w)
    for _ in range(w.n_steps):
        w.step()
    mtot = w.particles.mass.sum()
    err = np.linalg.norm(total_momentum(w) - p0 - mtot * np.array([0, 0, -G]) * w.time)
    assert err / (mtot * G * w.time) < 1e-5 and np.linalg.norm(w.coupling_objects["grid_exchange"].impulses()["to_particles"]) > 1e-3
    from raf.config import validate

    with pytest.raises(ConfigError, match=r"scene.solver_order: \['mpm'\] leaves out \['sph'\]"):
        validate(compose_cfg(base + ["scene.solver_order=[mpm]"]))
    with pytest.raises(ConfigError, match="scene.solver_order"):
        validate(compose_cfg(base + ["scene.solver_order=[mpm,sph,fem]"]))
