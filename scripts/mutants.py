"""Targeted physics mutants: apply each one-line bug to a copy of the checkout, run the tests
that should catch it, and print (and write) which survive.

    python scripts/mutants.py                       # every mutant -> results/mutants.md
    python scripts/mutants.py --only sph_wall_lift --out /tmp/mutants.md

A mutant that survives means its tests would pass a wrong implementation."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# name: (file, exact text, replacement, tests that must fail)
MUTANTS = {
    "mpm_stress_halved": ("raf/solvers/mpm.py", "affine = -dt * vol[p] * 4.0 * inv_dx", "affine = -dt * vol[p] * 2.0 * inv_dx",
                          ["tests/test_validation.py::test_a_clamped_beam_sags_and_swings_as_euler_bernoulli_says"]),
    "mpm_clamp_as_hinge": ("raf/solvers/mpm.py", "                        vel = wp.vec3(0.0)\n",
                           "                        vel = wp.vec3(vel[0], vel[1], 0.0)\n",
                           ["tests/test_validation.py::test_a_clamped_beam_sags_and_swings_as_euler_bernoulli_says"]),
    "mpm_viscosity_on_rotation": ("raf/solvers/mpm.py", "visc[p] * (cp + wp.transpose(cp))", "visc[p] * (cp + cp)",
                                  ["tests/test_mpm_physics.py::test_viscous_dissipation_of_a_simple_shear_is_eta_gamma_squared"]),
    "sph_viscosity_halved": ("raf/solvers/smoothing.py", "return (10.0 * mu * m / (ri * rj))", "return (5.0 * mu * m / (ri * rj))",
                             ["tests/test_sph.py::test_the_viscous_terms_on_a_lattice_against_the_exact_laplacian"]),
    "sph_viscous_dt_on_support": ("raf/solvers/sph.py", "0.125 * (0.5 * self.h) ** 2", "0.125 * self.h ** 2",
                                  ["tests/test_sph.py::test_taylor_green_vortex_decays_at_the_analytic_viscous_rate"]),
    "dfsph_cfl_current_speed_only": ("raf/solvers/sph.py", "max(vmax, self.config.expected_speed)", "vmax",
                                     ["tests/test_sph.py::test_a_deep_dfsph_column_at_rest_gains_no_energy[True]"]),
    "dfsph_no_warm_start": ("raf/solvers/sph.py", "w = 0.5 * total[i]", "w = 0.0 * total[i]",
                            ["tests/test_sph.py::test_hydrostatic_column_dfsph"]),
    "dfsph_alpha_without_boundary": ("raf/solvers/sph.py", "acc.s2 = acc.s2 + wp.dot(gb, gb)", "acc.s2 = acc.s2",
                                     ["tests/test_validation.py::test_a_box_floats_in_dfsph_water_too"]),
    "sph_wall_lift": ("raf/solvers/sph.py", "self.wall_reset = (0.0, 0.0)", "self.wall_reset = (0.25 * self.s, 0.5 * self.s)",
                      ["tests/test_validation.py::test_wcsph_collapse_gains_no_mechanical_energy",
                       "tests/test_validation.py::test_dfsph_collapse_gains_no_mechanical_energy"]),
    "sph_gravity_0.8": ("raf/solvers/sph.py", "self.gravity = ", "self.gravity = 0.8 * ",
                        ["tests/test_sph.py::test_dam_break_front_against_koshizuka_oka"]),
    "mpm_elastic_energy_halved": ("raf/solvers/mpm_materials.py", "return mu * wp.ddot(d, d) + 0.5 * lam",
                                  "return 0.5 * mu * wp.ddot(d, d) + 0.5 * lam",
                                  ["tests/test_mpm_physics.py::test_free_bar_trades_kinetic_for_elastic_energy"]),
    "pbf_boundary_impulse_halved": ("raf/solvers/pbf.py", "wp.atomic_add(ledger, 0, m * (vi - free))",
                                    "wp.atomic_add(ledger, 0, 0.5 * m * (vi - free))",
                                    ["tests/test_pbf.py::test_a_column_at_rest_keeps_its_density_and_the_floor_carries_its_weight"]),
    "pbf_lattice_normalisation_dropped": ("raf/solvers/pbf.py", "self.k = 1.0 / lattice_sum", "self.k = 1.0",
                                          ["tests/test_pbf.py::test_the_rest_lattice_has_the_rest_density"]),
    "pbf_jacobi_not_relaxed": ("raf/solvers/pbf.py", "JACOBI_OMEGA = 0.5", "JACOBI_OMEGA = 1.0",
                               ["tests/test_pbf.py::test_jacobi_relaxation_converges_even_compressed",
                                "tests/test_pbf.py::test_dam_break_front_against_koshizuka_oka"]),
    "pbf_xsph_one_sided": ("raf/solvers/pbf.py", "a.xsph * 2.0 * a.m / (acc.ri + rj)", "a.xsph * a.m / rj",
                           ["tests/test_pbf.py::test_pbf_and_mpm_conserve_momentum_through_the_grid",
                            "tests/test_pbf.py::test_vorticity_confinement_is_in_the_ledger"]),
    "pbf_gravity_0.8": ("raf/solvers/pbf.py", "self.gravity = ", "self.gravity = 0.8 * ",
                        ["tests/test_pbf.py::test_a_column_at_rest_keeps_its_density_and_the_floor_carries_its_weight"]),
    "soft_volume_constraint_off": ("raf/solvers/pbd_soft.py", "cv = wp.dot(wp.cross(a, b), c) / 6.0 - rest[k]",
                                   "cv = 0.0 * wp.dot(wp.cross(a, b), c) / 6.0",
                                   ["tests/test_pbd_soft.py::test_a_soft_block_keeps_its_volume_through_an_impact_and_gains_no_energy"]),
    "soft_edge_compliance_100x": ("raf/solvers/pbd_soft.py", "f32(rest_len**2 / ev_e)", "f32(100.0 * rest_len**2 / ev_e)",
                                  ["tests/test_pbd_soft.py::test_a_squashed_block_returns_to_its_rest_shape"]),
    "pbf_viscosity_at_rim_density": ("raf/solvers/pbf.py", "paper_viscosity(xij, r, vij, wp.max(acc.ri, a.rho0), wp.max(rj, a.rho0)",
                                     "paper_viscosity(xij, r, vij, acc.ri, rj",
                                     ["tests/test_pbf.py::test_a_viscous_drop_at_rest_in_zero_gravity_stays_at_rest"]),
    "cloth_contact_impulse_halved": ("raf/coupling/cloth_contact.py", "    jn = -un / wsum", "    jn = -0.5 * un / wsum",
                                     ["tests/test_cloth_contact.py::test_one_contact_is_perfectly_inelastic_at_the_contact_point"]),
    "cloth_contact_sheet_share_halved": ("raf/coupling/cloth_contact.py", "(-b[a] * cw[t[a]]) * p)",
                                         "(-0.5 * b[a] * cw[t[a]]) * p)",
                                         ["tests/test_cloth_contact.py::test_a_thrown_body_meets_a_free_sheet_and_momentum_balances"]),
    "cloth_contact_side_forgotten": ("raf/coupling/cloth_contact.py", "    if wp.length(xi - cp) >= radius:  # out of contact",
                                     "    if True:  # out of contact",
                                     ["tests/test_cloth_contact.py::test_a_thrown_body_meets_a_free_sheet_and_momentum_balances"]),
    "pbd_rest_length_2pc_long": ("raf/solvers/pbd_particles.py", "    c = l - rest\n", "    c = l - 1.02 * rest\n",
                                 ["tests/test_validation.py::test_a_strip_between_two_supports_hangs_as_a_catenary"]),
    "sph_body_reaction_halved": ("raf/solvers/sph.py", "_react(fa.bodies, b, fa.xb[b], fa.m * fa.dt * f)",
                                 "_react(fa.bodies, b, fa.xb[b], 0.5 * fa.m * fa.dt * f)",
                                 ["tests/test_validation.py::test_a_box_half_as_dense_as_water_floats_at_half_its_height"]),
    "sph_static_ledger_halved": ("raf/solvers/sph.py", "wp.atomic_add(ledger, 0, m * dt * acc.ab)",
                                 "wp.atomic_add(ledger, 0, 0.5 * m * dt * acc.ab)",
                                 ["tests/test_sph.py::test_hydrostatic_column"]),
    "sph_boundary_pressure_halved": ("raf/solvers/sph.py", "f = -fa.psi[b] * acc.pi_ * gw", "f = -0.5 * fa.psi[b] * acc.pi_ * gw",
                                     ["tests/test_sph.py::test_hydrostatic_column"]),
    "sph_free_slip_dummies_at_wall_speed": ("raf/solvers/sph.py", "wp.where(reflect[b] > 0.0, 2.0 * vb[b] - avg, avg)",
                                            "wp.where(reflect[b] > 0.0, 2.0 * vb[b] - avg, vb[b])",
                                      ["tests/test_sph.py::test_taylor_green_vortex_decays_at_the_analytic_viscous_rate"]),
    "sph_morris_viscosity_halved": ("raf/solvers/smoothing.py", "return (2.0 * mu * m / (ri * rj))", "return (1.0 * mu * m / (ri * rj))",
                                    ["tests/test_sph.py::test_the_viscous_terms_on_a_lattice_against_the_exact_laplacian"]),
    "sph_viscous_term_ignored": ("raf/solvers/sph.py", "viscosity = morris_viscosity if morris else paper_viscosity",
                                 "viscosity = paper_viscosity",
                                 ["tests/test_sph.py::test_the_viscous_terms_on_a_lattice_against_the_exact_laplacian"]),
    "sph_no_slip_halved": ("raf/solvers/sph.py", "f += viscosity(xib, r, acc.vi - fa.vw[b]", "f += 0.5 * viscosity(xib, r, acc.vi - fa.vw[b]",
                           ["tests/test_sph.py::test_a_vortex_in_a_no_slip_cylinder_spins_down_at_the_analytic_rate"]),
    "sph_no_slip_dummy_at_wall_speed": ("raf/solvers/sph.py", "wp.where(reflect[b] > 0.0, 2.0 * vb[b] - avg, avg)", "wp.where(reflect[b] > 0.0, vb[b], avg)",
                                        ["tests/test_sph.py::test_a_vortex_in_a_no_slip_cylinder_spins_down_at_the_analytic_rate"]),
    "sph_no_slip_wall_speed_dropped": ("raf/solvers/sph.py", "2.0 * vb[b] - avg, avg)", "-avg, avg)",
                                       ["tests/test_sph.py::test_a_no_slip_wall_drags_the_fluid_only_as_it_moves_past_it"]),
    "render_jacobian_unclamped": ("raf/render/rasterize.py",
                                  "jx = z * wp.clamp(p[0] / z, -cx / fx - mx, (width - cx) / fx + mx)", "jx = p[0]",
                                  ["tests/test_render.py::test_projection_colours_and_image_match_gsplats_reference_functions"]),
    "rigid_body_takes_static_restitution": ("raf/bodies/rigid.py", "restitution=float(body.restitution))",
                                            "restitution=float(contact.restitution))",
                                            ["tests/test_rigid_bodies.py::test_bouncing_ball_heights_follow_e_to_the_2k"]),
}


def run_mutant(name: str, timeout: int) -> tuple[str, float, str]:
    path, old, new, tests = MUTANTS[name]
    with tempfile.TemporaryDirectory(prefix=f"raf-mutant-{name}-") as tmp:
        copy = Path(tmp) / "raf"
        if (ROOT.parent / "shared").is_dir():  # the tests read ../shared (validation data, the real donut)
            (Path(tmp) / "shared").symlink_to(ROOT.parent / "shared")
        shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns(".git", ".venv", "outputs", "multirun", "results",
                                                                    "__pycache__", ".tools"))
        target = copy / path
        text = target.read_text()
        if text.count(old) != 1:
            return "not applied", 0.0, f"'{old}' found {text.count(old)} times in {path}"
        target.write_text(text.replace(old, new))
        t0 = time.perf_counter()
        # the copy's sources come first on the path, so its raf is the mutated one
        r = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                           cwd=copy, capture_output=True, text=True, timeout=timeout,
                           env={**__import__("os").environ, "PYTHONPATH": str(copy)})
        wall = time.perf_counter() - t0
        tail = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else r.stderr.strip()[-200:]
        if r.returncode and " failed" not in tail:  # an error before any test ran is no kill
            return "error", wall, tail
        return ("killed" if r.returncode else "SURVIVED"), wall, tail


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default="", help="comma-separated mutant names")
    ap.add_argument("--out", default=str(ROOT / "results" / "mutants.md"))
    ap.add_argument("--timeout", type=int, default=900)
    args = ap.parse_args(argv)
    names = [n for n in args.only.split(",") if n] or list(MUTANTS)
    sys.path.insert(0, str(ROOT))
    from raf.provenance import cpu_model, git_state, utc_now

    g = git_state()
    lines = ["# Physics mutants", "", "Each row: a one-line bug applied to a copy, the tests that must catch it, "
             "and whether they did. Reproduce: `python scripts/mutants.py`.", "",
             f"Commit {(g['commit'] or 'unknown')[:10]}{'+dirty' if g['dirty'] else ''}, {utc_now()[:10]}, "
             f"CPU ({cpu_model()}).", "",
             "| mutant | file | tests | result | wall s |", "|---|---|---|---|---|"]
    survivors = 0
    for name in names:
        result, wall, tail = run_mutant(name, args.timeout)
        survivors += result == "SURVIVED"
        path, _, _, tests = MUTANTS[name]
        print(f"{name}: {result} ({wall:.0f} s) {tail}", flush=True)
        lines.append(f"| {name} | {path} | {', '.join(t.split('::')[-1] for t in tests)} | {result} | {wall:.0f} |")
    Path(args.out).write_text("\n".join(lines) + "\n")
    return 1 if survivors else 0


if __name__ == "__main__":
    sys.exit(main())
