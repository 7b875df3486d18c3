"""Density homogenisation: ghost particles inside a sparse 3DGS asset that meets a dense fluid."""

import numpy as np

from raf.engine.build import build_world

SPARSE = ["scene=sauce_on_donut", "accuracy=draft", "scene.duration=0.5", "scene.dynamic.donut.particle_spacing_dx=1.5",
          "scene.dynamic.sauce.material.viscosity=0.5"]


def fluid_inside_donut(w):
    """Fluid particles more than 1 cm deep inside the donut's 3 cm tube (major radius 7 cm)
    around the donut's current centre."""
    x, _ = w.particle_state()
    donut, sauce = w.particles.assets
    c = x[donut.real].mean(0)
    fl = x[sauce.slice]
    core = np.hypot(np.hypot(fl[:, 0] - c[0], fl[:, 1] - c[1]) - 0.07, fl[:, 2] - c[2])
    return int((core < 0.02).sum())


def test_fluid_leaks_into_a_sparse_asset_without_ghosts_and_not_with_them(compose_cfg):
    """The donut sampled 2.25 cm apart (3x the fluid's 7.5 mm spacing) leaves MPM grid nodes
    inside it nearly massless, so the sauce runs into it through the grid exchange: 25 of 434
    fluid particles end up inside its tube (measured). Ghost particles at the fluid's spacing
    fill it (1747 besides its 65 particles) and none gets in."""
    inside = {}
    for ghost in ("off", "auto"):
        w = build_world(compose_cfg(SPARSE + [f"scene.dynamic.donut.ghost_particles={ghost}"]), log=lambda *_: None)
        donut = w.particles.assets[0]
        if ghost == "auto":
            assert donut.ghosts > 10 * (donut.count - donut.ghosts)
            # the asset's mass is unchanged, spread over particles and ghosts
            assert np.isclose(w.particles.mass[donut.slice].sum(), 400.0 * 0.0009083, rtol=1e-3)
        else:
            assert donut.ghosts == 0
        for _ in range(w.n_steps):
            w.step()
        inside[ghost] = fluid_inside_donut(w)
    assert inside["off"] >= 10
    assert inside["auto"] == 0


def test_auto_ghosts_only_where_a_fluid_is_denser(compose_cfg):
    quiet = lambda *_: None  # noqa: E731
    # at the default spacing the donut is as dense as the fluid: no ghosts
    w = build_world(compose_cfg(["scene=sauce_on_donut", "accuracy=draft"]), log=quiet)
    assert w.particles.assets[0].ghosts == 0
    # without a fluid a sparse asset gets none either
    w = build_world(compose_cfg(["scene=gs_drop", "accuracy=draft", "scene.dynamic.donut.particle_spacing_dx=1.5"]), log=quiet)
    assert w.particles.assets[0].ghosts == 0 and not w.particles.ghost.any()


def test_ghosts_never_reach_an_output(tmp_path, compose_cfg):
    """Frames, particle files and the recording show the asset's own particles only; the
    trajectory (what raf-score reads) keeps every particle, so the momentum balance includes
    the ghosts' share of the mass."""
    from raf.io.particles_ply import read_particles_ply
    from raf.runner import run_scene

    cfg = compose_cfg(SPARSE + ["scene.duration=0.1", "output.rerun=false", "output.usd=false"])
    m = run_scene(cfg, tmp_path, log=lambda *_: None)
    w = build_world(cfg, log=lambda *_: None)
    donut, sauce = w.particles.assets
    frames = sorted((tmp_path / "frames").glob("particles_*.ply"))
    x, _, aid, _ = read_particles_ply(frames[-1])
    assert np.sum(aid == 0) == donut.count - donut.ghosts and np.sum(aid == 1) == sauce.count
    t = np.load(tmp_path / "trajectory.npz", allow_pickle=True)
    assert t["x"].shape[1] == len(w.particles)
    assert m["momentum"]["relative_error"] < 1e-4
