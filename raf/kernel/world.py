"""The unified kernel: builds what a scene calls for, then steps it.

``World.build`` runs Stage 1 (particles, visual caches, M_static) and constructs only the
solvers, colliders and effects that the scene's assets and the ablation need: no MPM grid
without MPM particles, no SDF cache without a collider. ``World.step`` advances one kernel
step (one output frame of 1/fps s) in CFL-limited substeps. Each substep moves the kinematic
bodies, lets nozzles emit, then runs the solvers in ``scene.solver_order`` (the paper's
rigid/articulated -> MPM -> SPH -> PBD by default; MPM and SPH exist so far), with the MPM-SPH
exchange ``accuracy.coupling_iterations`` times between MPM's grid update and G2P; after the
step it checks the state for blow-up before anything of that step can be written out.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import trimesh
import warp as wp

from raf.abstraction.emitters import make_nozzle, schedule
from raf.abstraction.meshes import bind_skin, particles_in_mesh
from raf.abstraction.overlap import check_initial_overlap
from raf.abstraction.particles import (Material, ParticleSet, bind_gaussians, particles_from_gaussians,
                                       particles_in_box)
from raf.abstraction.segmentation import split_capture
from raf.abstraction.static_world import GroundPlane, StaticWorld, compose_static_mesh, load_capture
from raf.assets.gaussians import euler_xyz_deg_to_matrix, transform_gaussians
from raf.assets.synthetic import load_gaussian_source
from raf.errors import ConfigError, SimulationBlowUp
from raf.recoupling.gaussians import GaussianRecoupler
from raf.bodies.articulated import KinematicArm, RobotLink
from raf.bodies.kinematic import KinematicBody, kinematic_body, rigid_body
from raf.bodies.rigid import ArticulatedLink, RigidBodies
from raf.coupling.body_contact import BodyColliders
from raf.coupling.grid_exchange import GridExchange
from raf.solvers.mpm import WALL_CELLS, Collider, MPMSolver
from raf.assets.meshes import read_mesh
from raf.config import resolve_path
from raf.solvers.pbd import PBDCloth, cloth_grid
from raf.solvers.sph import SPHSolver, boundary_particles, domain_wall_particles, fluid_block


GRAPH_CACHE = 16  # substep graphs kept per World (keyed by substep count and active particles)


class StageTimer:
    """Seconds spent per stage. On a CUDA device a stage is timed by two CUDA events on the
    device's stream, read after the step's synchronise: Warp's launches return before the
    kernels ran, so host clocks would charge a stage with its launch cost and the next
    synchronising stage with its kernels. Between the events is the stream's time for the
    stage, including its idle gaps while the host prepared the launches."""

    def __init__(self, device=None):
        self._totals: dict = {}
        self.cuda = device is not None and wp.get_device(device).is_cuda
        self.device = device
        self._pending: list = []  # (stage, start event, end event) not read yet
        self._free: list = []  # read events, reused

    def add(self, stage: str, seconds: float) -> None:
        self._totals[stage] = self._totals.get(stage, 0.0) + seconds

    def _event(self):
        return self._free.pop() if self._free else wp.Event(self.device, enable_timing=True)

    def flush(self) -> None:
        """Add the stages whose events were recorded (waits for the last of them)."""
        for stage, e0, e1 in self._pending:
            self.add(stage, wp.get_event_elapsed_time(e0, e1) * 1e-3)
            self._free += [e0, e1]
        self._pending.clear()

    @property
    def totals(self) -> dict:
        self.flush()
        return self._totals

    class _Ctx:
        def __init__(self, timer, stage):
            self.timer, self.stage = timer, stage

        def __enter__(self):
            if self.timer.cuda:
                self.e0 = wp.get_stream(self.timer.device).record_event(self.timer._event())
            else:
                self.t0 = time.perf_counter()

        def __exit__(self, *exc):
            t = self.timer
            if t.cuda:
                t._pending.append((self.stage, self.e0, wp.get_stream(t.device).record_event(t._event())))
            else:
                t.add(self.stage, time.perf_counter() - self.t0)

    def __call__(self, stage: str):
        return StageTimer._Ctx(self, stage)


class World:
    def __init__(self):
        self.particles = ParticleSet()
        self.static_mesh: trimesh.Trimesh | None = None  # the scene's real M_static (metrics use it)
        self.static_world: StaticWorld | None = None
        self.collider_kind: str | None = None
        self.collider_world = None  # what the solvers collide with: M_static or the ablation's plane
        self.solvers: dict = {}
        self.recouplers: dict[str, GaussianRecoupler] = {}
        self.effects: list[str] = []
        self.couplings: list[str] = []
        self.timer = StageTimer()
        self.step_index = 0
        self.time = 0.0
        self.substeps = 0
        self.last_substeps = 0  # of the last step
        self.eager_until = 0  # steps before this one run eagerly (graphs are captured after it)
        self.gravity_impulse = np.zeros(3)
        self.nozzles: dict = {}
        self.cloth_faces: dict = {}  # cloth asset -> (F,3) faces over its own vertices
        self.skins: dict = {}  # mesh soft body -> SkinBinding (template vertices from its particles)
        self.bodies: BodyColliders | None = None
        self.rigid: RigidBodies | None = None  # Newton, when a scene has dynamic rigid bodies
        self.captures: dict = {}  # static capture name -> SplitCapture, for captures with objects split out
        # sort the MPM particle arrays spatially every this many steps (0: never). On CUDA once a
        # step, so that every pass reads them coalesced; the CPU gains nothing from it
        self.mpm_reorder_every = 0
        self.sph_reorder_every = 0  # the same for the SPH particles (sorted by hash cell)
        # replay substeps as captured graphs where they allow it (_substep_graphs): CUDA graphs on a
        # GPU, where launch overhead dominates small scenes, Warp's CPU graphs on the CPU
        self.substep_graphs = True
        self._graphs: dict = {}

    # ------------------------------------------------------------------------------------
    @classmethod
    def build(cls, cfg, log=print) -> "World":
        w = cls()
        w.cfg = cfg
        dev = str(cfg.device)
        w.device = dev
        w.timer = StageTimer(dev)
        sc, acc = cfg.scene, cfg.accuracy
        w.dx = float(acc.dx)
        w.frame_dt = 1.0 / float(sc.fps)
        w.n_steps = int(math.ceil(sc.duration * sc.fps - 1e-9))
        w.gravity = np.asarray(sc.gravity, np.float64)
        w.mpm_reorder_every = w.sph_reorder_every = 1 if wp.get_device(dev).is_cuda else 0
        w._contact = sc.contact  # read every substep: looked up once (OmegaConf access costs microseconds)
        with w.timer("abstraction"):
            w._split_captures(cfg, log)
            w._build_particles(cfg, log)
            w._build_static(cfg, log)
            w._build_bodies(cfg, log)
            w._pick_collider(cfg)
            check_initial_overlap(w, cfg, log)
        w._check_domain(cfg)
        with w.timer("abstraction"):
            w._build_solvers(cfg, log)
        return w

    def _split_captures(self, cfg, log):
        """Objects taken out of static 3DGS captures (scene.static.<name>.split)."""
        self.captures = {}
        for name, s in cfg.scene.static.items():
            if s.kind != "gaussians" or not s.split:
                continue
            where = f"scene.static.{name}"
            g = load_capture(s, cfg.seed)
            sp = split_capture(g, s.split, s.path, s.footprint_radius, self.device, where)
            self.captures[name] = sp
            log(f"[abstraction] {name}: split {len(g)} Gaussians into " + ", ".join(f"{k} {v}" for k, v in sp.counts.items())
                + f" ({int(sp.footprint.sum())} static footprint Gaussians, "
                + ("kept" if s.keep_footprint else "dropped") + " in the static rendering)")

    @staticmethod
    def _ghost_spacing(cfg, a, r_asset: float) -> float:
        """Spacing of an asset's ghost particles, 0 for none: the fluid's particle spacing, when a
        fluid shares the scene and the asset's particles are sparser than ghost_ratio times it."""
        fluid = any(d.kind == "fluid" for d in cfg.scene.dynamic.values())
        s_fluid = cfg.accuracy.sph_spacing_dx * cfg.accuracy.dx
        if a.ghost_particles == "off" or (a.ghost_particles == "auto" and not fluid):
            return 0.0
        if a.ghost_particles == "on" or r_asset > a.ghost_ratio * s_fluid:
            return s_fluid
        return 0.0

    def _build_particles(self, cfg, log):
        sc, acc = cfg.scene, cfg.accuracy
        r_min = acc.r_min_dx * acc.dx
        for i, (name, a) in enumerate(sc.dynamic.items()):
            m = a.material
            mat = Material(m.model, m.density, m.youngs_modulus, m.poisson_ratio, m.yield_stress, m.viscosity,
                           m.surface_tension, m.speed_of_sound)
            rot = euler_xyz_deg_to_matrix(a.transform.rotation_deg)
            pos = np.asarray(a.transform.position, np.float64)
            if a.kind == "gaussians":
                if a.source.startswith("capture:"):  # already in place in the world (validate() checks)
                    g = self.captures[a.source.split(":", 1)[1]].objects[name]
                else:
                    g = load_gaussian_source(a.source, seed=cfg.seed)
                    g = transform_gaussians(g, rot, pos, a.transform.scale)
                r_asset = a.particle_spacing_dx * acc.dx if a.particle_spacing_dx > 0 else r_min
                x, vtot, ghosts = particles_from_gaussians(g, acc.dx, r_asset, a.opacity_threshold, a.fill_interior,
                                                           cfg.seed + i, self.device,
                                                           f"scene.dynamic.{name}.source ({a.source})",
                                                           self._ghost_spacing(cfg, a, r_asset))

                def cache_fn(asset, g=g, a=a, x=x):
                    return bind_gaussians(g, x, asset.start, a.binding_neighbors, acc.dx, a.rest_covariance, asset.spacing)
            elif a.kind == "fluid":  # emitted on the domain's lattice of the fluid spacing
                sp = acc.sph_spacing_dx * acc.dx
                if a.shape == "nozzle":
                    nz = make_nozzle(f"scene.dynamic.{name}", pos, a.velocity, a.rate, a.start, a.pour_duration, sp)
                    self.nozzles[name] = nz
                    x = nz.particles()
                elif a.shape == "sphere":
                    r = a.radius * a.transform.scale
                    x = fluid_block(pos - r, pos + r, sp, sc.domain_lower)
                    x = x[np.linalg.norm(x - pos, axis=1) <= r]
                else:
                    half = 0.5 * np.asarray(a.size) * a.transform.scale
                    x = fluid_block(pos - half, pos + half, sp, sc.domain_lower)
                vtot = len(x) * sp**3
                cache_fn = None
            elif a.kind == "mesh":  # a virtual mesh soft body: particles inside, the template skinned back
                template = read_mesh(resolve_path(a.source))
                template.apply_scale(a.transform.scale)
                template.apply_transform(np.block([[rot, pos[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))
                x, vtot = particles_in_mesh(template, acc.dx, r_min, cfg.seed + i, self.device,
                                            f"scene.dynamic.{name}.source ({a.source})")
                self.skins[name] = bind_skin(template, x, a.binding_neighbors)
                cache_fn = None
            elif a.kind == "cloth":  # its vertices are its particles; the mesh rides along for output
                sp = acc.cloth_spacing_dx * acc.dx
                if a.source:
                    sheet = read_mesh(resolve_path(a.source))
                    sheet.apply_scale(a.transform.scale)
                else:
                    sheet = cloth_grid([a.size[0] * a.transform.scale, a.size[1] * a.transform.scale], sp)
                x = np.asarray(sheet.vertices, np.float64) @ rot.T + pos
                self.cloth_faces[name] = np.asarray(sheet.faces, np.int32)
                # a sheet one spacing thick: V_p^(1/3) is then about the vertex spacing, m_p = rho_A A / N
                vtot = float(sheet.area) * sp
                mat = dataclasses.replace(mat, density=m.areal_density / sp)
                cache_fn = None
            else:  # box
                x, vtot = particles_in_box(np.asarray(a.size) * a.transform.scale, acc.dx, r_min, cfg.seed + i)
                x = x @ rot.T + pos
                cache_fn = None
            if len(x) == 0:
                raise ConfigError(f"scene.dynamic.{name}: abstraction produced no particles at dx={acc.dx}")
            v0 = np.zeros(3) if name in self.nozzles else a.velocity  # nozzle particles wait at rest
            asset = self.particles.add(name, a.kind, a.solver, mat, x, v0, vtot, cache_fn,
                                       ghosts if a.kind == "gaussians" else None)
            log(f"[abstraction] {name}: {asset.count} particles (V_total = {vtot:.4g} m^3, spacing {asset.spacing * 1e3:.2f} mm)"
                + (f", {len(asset.cache.gaussians)} Gaussians bound" if asset.cache else "")
                + (f", {asset.ghosts} of them ghost particles (density homogenisation)" if asset.ghosts else "")
                + (f", {len(self.skins[name].rest_vertices)} template vertices skinned" if name in self.skins else "")
                + (f", poured by a nozzle of radius {self.nozzles[name].radius * 1e3:.1f} mm in {len(self.nozzles[name].times)} "
                   f"layers of {len(self.nozzles[name].layer)} at {self.nozzles[name].rate:.4g} m^3/s" if name in self.nozzles else ""))

    def _build_static(self, cfg, log):
        sc = cfg.scene
        self.static_mesh = compose_static_mesh(sc.static, self.device, cfg.seed, self.captures)
        if self.static_mesh is not None:
            self.static_world = StaticWorld(self.static_mesh, self.device)
            log(f"[abstraction] M_static: {len(self.static_mesh.faces)} triangles, watertight, "
                f"volume {self.static_mesh.volume:.4g} m^3")

    def _build_bodies(self, cfg, log):
        sc = cfg.scene
        bodies, articulations = [], []
        for name, b in sc.bodies.items():
            key = f"scene.bodies.{name}"
            if b.kind == "articulated":
                articulations.append((name, key, b))
            elif b.kind == "kinematic":
                bodies.append(kinematic_body(name, key, b))
            elif b.kind == "rigid":
                bodies.append(rigid_body(name, key, b, sc.contact))
            else:  # robot: one kinematic body per link, posed by the robot's forward kinematics
                arm = KinematicArm(name, key, b)
                bodies += arm.bodies()
                log(f"[abstraction] robot {name}: {len(arm.links)} links with collision meshes, {arm.n_dof} joints, "
                    f"{len(arm.times)} joint keyframes")
        if not bodies and not articulations:
            return
        static = self.static_mesh if cfg.ablation.static_mesh else None  # what rigid bodies collide with
        plane = None if cfg.ablation.static_mesh else sc.ground_plane_z
        if articulations or any(not isinstance(b, KinematicBody) for b in bodies):
            acc = cfg.accuracy
            self.rigid = RigidBodies(bodies, static, plane, self.gravity, sc.contact, self.device, acc.rigid_iterations,
                                     articulations, acc.cfl * acc.dt_scale)
            bodies = self.rigid.bodies  # with the articulations' links
        self.bodies = BodyColliders(bodies, self.device)
        for b in bodies:
            if isinstance(b, RobotLink):
                continue
            if isinstance(b, KinematicBody):
                log(f"[abstraction] body {b.name}: kinematic, {len(b.mesh.faces)} triangles, "
                    f"{len(b.times)} keyframes over {b.times[0]:.3g}-{b.times[-1]:.3g} s")
            elif isinstance(b, ArticulatedLink):
                log(f"[abstraction] body {b.name}: articulated link, {len(b.mesh.faces)} hull triangles")
            else:
                log(f"[abstraction] body {b.name}: rigid, {len(b.mesh.faces)} triangles, density {b.density:g} kg/m^3")
        if self.rigid is not None:
            self.bodies.set_frames(*self._body_frames(0.0, 0.0))
            log(f"[kernel] rigid (Newton XPBD): {sum(self.rigid.dynamic)} dynamic, "
                f"{len(bodies) - sum(self.rigid.dynamic)} kinematic bodies against "
                f"{'M_static' if static is not None else ('the ground plane' if plane is not None else 'nothing')}, "
                f"contact gap {self.rigid.gap * 1e3:.2f} mm")

    def _body_frames(self, t: float, t_next: float):
        """Every body's (R, p, v, w): kinematic ones from their keyframes (pose at t_next, velocity of
        the segment from t), rigid ones from Newton's current state."""
        rot, pos, vel, ang = self.rigid.frames()
        for i, b in enumerate(self.bodies.bodies):
            if isinstance(b, KinematicBody):
                rot[i], pos[i], vel[i], ang[i] = b.substep_state(t, t_next)
        return rot, pos, vel, ang

    def _check_domain(self, cfg):
        """A scene whose particles would start outside the simulation grid fails here, early."""
        if len(self.particles) == 0:
            return
        lo = np.asarray(cfg.scene.domain_lower) + WALL_CELLS * self.dx
        hi = np.asarray(cfg.scene.domain_upper) - WALL_CELLS * self.dx
        for a in self.particles.assets:
            x = self.particles.x[a.slice]
            if np.any(x < lo) or np.any(x > hi):
                raise ConfigError(
                    f"scene.dynamic.{a.name}: particles span {x.min(0).round(4).tolist()} .. {x.max(0).round(4).tolist()}, "
                    f"outside the grid interior {lo.round(4).tolist()} .. {hi.round(4).tolist()} "
                    f"(scene.domain_lower/upper minus {WALL_CELLS} wall cells); enlarge the domain or move the asset")

    def _pick_collider(self, cfg) -> None:
        """M_static, or the ablation's ideal plane; None when a scene has no static source."""
        if cfg.ablation.static_mesh:
            self.collider_world = self.static_world
            self.collider_kind = "static_mesh" if self.static_world is not None else None
        else:
            self.collider_world = GroundPlane(cfg.scene.ground_plane_z)
            self.collider_kind = "ground_plane"

    def _build_solvers(self, cfg, log):
        """Only what the scene calls for: an MPM solver if there are MPM particles, an SPH solver if
        there is fluid, their coupling only if both exist and the ablation keeps it."""
        sc = cfg.scene
        ps = self.particles
        self.index = {name: ps.by_solver(name) for name in ("mpm", "sph", "pbd")}
        # SPH slots: fluids present at t = 0 first, then the nozzles' particles in emission order
        poured = [(self.nozzles[a.name], np.arange(a.start, a.start + a.count)) for a in ps.assets if a.name in self.nozzles]
        emission, emitted_idx = schedule(poured)
        if poured:
            self.index["sph"] = np.concatenate([np.setdiff1d(self.index["sph"], emitted_idx), emitted_idx])
        mpm_idx, sph_idx = self.index["mpm"], self.index["sph"]
        self._pick_collider(cfg)
        if poured and self.collider_world is not None:
            for name, nz in self.nozzles.items():
                sdf, _, _ = self.collider_world.query(nz.layer, max_dist=1.0)
                if np.any(sdf < 0):
                    raise ConfigError(f"scene.dynamic.{name}.transform.position: the nozzle disc lies inside the "
                                      f"{self.collider_kind} ({int((sdf < 0).sum())} of {len(sdf)} of its points); move it out")
        collider = None
        if len(mpm_idx) and self.collider_world is not None:
            nodes = MPMSolver.node_positions(sc.domain_lower, sc.domain_upper, self.dx)
            flat = nodes.reshape(-1, 3)
            sdf, nrm, _ = self.collider_world.query(flat, max_dist=float(np.ptp(flat, 0).max() * 2))
            collider = Collider(self.collider_kind, sdf.reshape(nodes.shape[:3]), nrm.reshape(nodes.shape))
        if len(mpm_idx):
            mpm_assets = [a for a in ps.assets if a.solver == "mpm"]
            mat_index = np.searchsorted([ps.assets.index(a) for a in mpm_assets], ps.asset_id[mpm_idx])
            self.solvers["mpm"] = MPMSolver(ps.x[mpm_idx], ps.v[mpm_idx], ps.mass[mpm_idx], ps.volume[mpm_idx],
                                            [a.material for a in mpm_assets], mat_index,
                                            sc.domain_lower, sc.domain_upper,
                                            self.dx, self.gravity, sc.contact, collider, self.device)
            mpm = self.solvers["mpm"]
            log(f"[kernel] mpm: {mpm.n} particles, grid {mpm.shape} at dx = {self.dx} m, models {sorted(mpm.models)}, "
                f"collider {self.collider_kind or 'none'}")
            if mpm.plastic:
                self.effects.append("plasticity")
            if mpm.viscous:
                self.effects.append("viscosity")
        if len(sph_idx):
            fluids = [a for a in ps.assets if a.solver == "sph"]
            if len({(a.material.density, a.material.viscosity, a.material.surface_tension) for a in fluids}) > 1:
                raise ConfigError("scene.dynamic: all fluid assets of a scene share one fluid material for now")
            mat = fluids[0].material
            sp = cfg.accuracy.sph_spacing_dx * self.dx
            lo = np.asarray(sc.domain_lower, float)
            hi = np.asarray(sc.domain_upper, float)
            xb = boundary_particles(self.collider_world, lo, hi, sp, 2 * sp)
            if cfg.accuracy.sph_variant == "dfsph":  # DFSPH needs the box's walls as a boundary too
                xb = np.concatenate([xb, domain_wall_particles(self.collider_world, lo, hi, sp, 2 * sp)])
            # 10x the fastest expected flow: free fall over the domain height, a nozzle's jet, what
            # moves at the start (fluids, rigid bodies), and at least 1 m/s (a still, weightless fluid)
            v_fast = max([1.0, float(np.sqrt(2 * np.linalg.norm(self.gravity) * (hi[2] - lo[2])))]
                         + [float(np.linalg.norm(nz.velocity)) for nz in self.nozzles.values()]
                         + [float(np.linalg.norm(ps.v[sph_idx], axis=1).max())]
                         + [float(np.linalg.norm(b.velocity)) for b in sc.bodies.values() if b.kind == "rigid"])
            c = mat.speed_of_sound or 10.0 * v_fast
            coll = {}
            if isinstance(self.collider_world, StaticWorld):
                coll = {"mesh_id": self.collider_world.wp_mesh.id}
            elif isinstance(self.collider_world, GroundPlane):
                coll = {"plane_z": self.collider_world.z0}
            self.solvers["sph"] = SPHSolver(ps.x[sph_idx], ps.v[sph_idx], sp, mat.density, mat.viscosity,
                                            mat.surface_tension, c, xb, lo, hi, self.gravity, self.device,
                                            contact=sc.contact, variant=cfg.accuracy.sph_variant,
                                            tolerance=cfg.accuracy.sph_tolerance,
                                            emission=emission if poured else None,
                                            softness=sc.contact.fluid_softness_dx * self.dx, **coll)
            sph = self.solvers["sph"]
            log(f"[kernel] sph ({sph.variant.upper()}): {sph.n} particles at spacing {sp * 1e3:.2f} mm, h = {sph.h * 1e3:.2f} mm, "
                f"c = {c:.3g} m/s, {sph.n_boundary} boundary particles")
            self.effects += [e for e in sph.effects if e not in self.effects] + [sph.variant]
        if len(self.index["pbd"]):
            self._build_cloth(cfg, log)
        if self.solvers:
            self.effects = ["gravity", "domain_walls"] + self.effects
            if self.collider_kind:
                self.effects.insert(2, f"{self.collider_kind}_collision")
                if sc.contact.friction > 0 and "mpm" in self.solvers and collider is not None:
                    self.effects.insert(3, "friction")
                if sc.contact.restitution > 0 and "mpm" in self.solvers:
                    self.effects.append("restitution")
        if self.bodies is not None and any(isinstance(b, KinematicBody) for b in self.bodies.bodies):
            self.effects.append("kinematic_bodies")
        if self.rigid is not None:
            self.effects.append("rigid_bodies")
        if self.bodies is not None and self.solvers:
            self.couplings += [f"body_sdf_impulse_{n}" for n in self.solvers if n != "pbd"]
            if "pbd" in self.solvers:
                self.couplings.append("body_position_correction_pbd")
                masses = np.zeros(len(self.bodies.bodies))
                if self.rigid is not None:
                    for i, (k, d) in enumerate(zip(self.rigid.index, self.rigid.dynamic)):
                        masses[i] = self.rigid.mass[k] if d else 0.0
                self.solvers["pbd"].attach_bodies(self.bodies, masses)
            if "sph" in self.solvers:
                sph = self.solvers["sph"]
                # boundary particles in each body's frame, on a lattice of the fluid spacing, to 2 s deep
                local = []
                for b in self.bodies.bodies:
                    lo_b, hi_b = b.mesh.bounds[0] - sph.s, b.mesh.bounds[1] + sph.s
                    local.append(boundary_particles(StaticWorld(b.mesh, self.device), lo_b, hi_b, sph.s, 2 * sph.s))
                sph.attach_bodies(self.bodies, local)
                log(f"[kernel] sph: {sum(map(len, local))} boundary particles on bodies")
        self.order = [name for name in sc.solver_order if name in self.solvers or (name == "rigid" and self.rigid)]
        self.coupling = None
        external = [self.solvers[n] for n in ("sph", "pbd") if n in self.solvers]
        if "mpm" in self.solvers and external and cfg.ablation.coupling:
            self.coupling = GridExchange(self.solvers["mpm"], external, cfg.accuracy.coupling_iterations)
            self.couplings.insert(0, self.coupling.name)
        for a in ps.assets:
            if a.cache is not None:
                # the binding holds ParticleSet indices; the MPM arrays hold only the MPM particles
                local = dataclasses.replace(a.cache, bind_idx=np.searchsorted(mpm_idx, a.cache.bind_idx).astype(np.int32))
                self.recouplers[a.name] = GaussianRecoupler(local, ps.x[mpm_idx], self.device)

    def _build_cloth(self, cfg, log):
        sc, ps = cfg.scene, self.particles
        cloths = [a for a in ps.assets if a.solver == "pbd"]
        if len({(a.material.density, cfg.scene.dynamic[a.name].material.stretch_compliance,
                 cfg.scene.dynamic[a.name].material.bend_compliance) for a in cloths}) > 1:
            raise ConfigError("scene.dynamic: all cloth assets of a scene share one cloth material for now")
        idx = self.index["pbd"]
        faces, pinned, start = [], np.zeros(len(idx), bool), 0
        for a in cloths:
            faces.append(self.cloth_faces[a.name] + start)
            ac = sc.dynamic[a.name]
            xa = ps.x[a.slice]
            for pt in ac.pin_points:
                pinned[start:start + a.count] |= np.linalg.norm(xa - np.asarray(pt, float), axis=1) <= ac.pin_radius
            start += a.count
        m = sc.dynamic[cloths[0].name].material
        coll = {}
        if isinstance(self.collider_world, StaticWorld):
            coll = {"mesh_id": self.collider_world.wp_mesh.id}
        elif isinstance(self.collider_world, GroundPlane):
            coll = {"plane_z": self.collider_world.z0}
        sp = cfg.accuracy.cloth_spacing_dx * self.dx
        self.solvers["pbd"] = PBDCloth(ps.x[idx], ps.v[idx], ps.mass[idx], np.concatenate(faces), pinned,
                                       m.stretch_compliance, m.bend_compliance, 0.5 * sp, cfg.accuracy.pbd_iterations,
                                       self.gravity, sc.domain_lower, sc.domain_upper, self.device, sc.contact.friction,
                                       max_dt=cfg.accuracy.pbd_max_dt, **coll)
        pbd = self.solvers["pbd"]
        log(f"[kernel] pbd (XPBD cloth): {pbd.n} vertices ({int(pinned.sum())} pinned), {len(pbd.edges_np)} distance and "
            f"{pbd.n_bend} bending constraints, {cfg.accuracy.pbd_iterations} iterations, collision radius {pbd.radius * 1e3:.1f} mm")
        self.effects += [e for e in pbd.effects if e not in self.effects]

    # ------------------------------------------------------------------------------------
    @property
    def solver_names(self) -> list[str]:
        return list(self.solvers)

    def step(self) -> None:
        """Advance one kernel step (1/fps s) in CFL substeps; raise SimulationBlowUp on bad state.
        Per substep: bodies to their pose at its end, nozzles, then the solvers in ``self.order``
        (MPM with moving colliders and the MPM-SPH exchange between its grid update and G2P)."""
        acc = self.cfg.accuracy
        mpm = self.solvers.get("mpm")
        if mpm is not None and self.mpm_reorder_every and self.step_index % self.mpm_reorder_every == 0:
            mpm.reorder()
        sph = self.solvers.get("sph")
        if sph is not None and self.sph_reorder_every and self.step_index % self.sph_reorder_every == 0:
            sph.reorder()
        if self.solvers or self.rigid is not None:
            dts = {}
            gravity_dv = float(np.linalg.norm(self.gravity)) * self.frame_dt  # what gravity can add within the step
            body_speed = self._body_speeds() + gravity_dv
            if self.rigid is not None:
                dts["rigid"] = self.rigid.stable_dt(acc.cfl, float(body_speed.max()), acc.rigid_max_dt)
            for name, solver in self.solvers.items():
                v = solver.v.numpy()
                vmax = float(np.sqrt((v.astype(np.float64) ** 2).sum(1).max())) if len(v) else 0.0
                vmax = max(vmax, getattr(solver, "inflow_speed", 0.0)) + gravity_dv  # and particles a nozzle will emit
                dts[name] = solver.stable_dt(acc.cfl, vmax)
                if self.bodies is not None:  # a solver sees a body's pose once a substep: no jump past its contact
                    reach = solver.body_reach(self.bodies.half_thickness)
                    dts[name] = min(dts[name], float(np.min(acc.cfl * reach / np.maximum(body_speed, 1e-9))))
            limiting = min(dts, key=dts.get)
            # dt_scale > 1 oversteps the CFL rule on purpose (stability maps); 1 everywhere else
            n_sub = max(1, int(math.ceil(self.frame_dt / (acc.dt_scale * dts[limiting]))))
            if n_sub > acc.max_substeps_per_step:
                raise SimulationBlowUp(limiting, self.step_index, self.time,
                                       f"CFL needs {n_sub} substeps (max {acc.max_substeps_per_step})")
            dt = self.frame_dt / n_sub
            bodies, rigid = self.bodies, self.rigid
            scheduled = bodies is not None and rigid is None  # kinematic bodies only: frames known ahead
            if scheduled:
                bodies.schedule_step(self.time, dt, n_sub, acc.max_substeps_per_step)
            for k in range(n_sub):
                t0 = self.time + k * dt
                if rigid is not None and self.order[0] != "rigid":  # else the rigid stage sets them first
                    bodies.set_frames(*self._body_frames(t0, t0 + dt))
                if sph is not None and sph.emission is not None:
                    sph.emit(t0)  # on the host, between substeps: a new particle count picks another graph
                graphs = self._substep_graphs(n_sub, dt)
                if graphs is not None:  # the same launches as below, replayed
                    for name, graph in graphs.items():
                        if name in self.solvers:
                            with self.timer(name):
                                wp.capture_launch(graph)
                        else:  # the bodies' frames and fold
                            wp.capture_launch(graph)
                else:
                    if scheduled:
                        bodies.next_frame()
                    for name in self.order:
                        with self.timer(name):
                            self._solver_stage(name, dt, t0)
                    if rigid is not None:
                        rigid.reaction(bodies)  # what the particles did to the bodies, for the next rigid step
                    if bodies is not None:
                        bodies.fold()
                self.gravity_impulse += sum(sol.total_mass for sol in self.solvers.values()) * self.gravity * dt
            wp.synchronize_device(self.device)
            self.timer.flush()
            self.substeps += n_sub
            self.last_substeps = n_sub
        self.step_index += 1
        self.time = self.step_index * self.frame_dt
        self._check_state()

    def _body_speeds(self) -> np.ndarray:
        """Per body, its fastest surface point (m/s): a kinematic one's over the coming frame, from
        its keyframes, a dynamic one's now, from Newton's state; empty without bodies."""
        if self.bodies is None:
            return np.zeros(0)
        t0, t1 = self.time, self.time + self.frame_dt
        speeds = self.rigid.surface_speeds() if self.rigid is not None else np.zeros(self.bodies.n)
        for i, b in enumerate(self.bodies.bodies):
            if isinstance(b, KinematicBody):
                speeds[i] = b.surface_speed(t0, t1)
        return speeds

    def _solver_stage(self, name: str, dt: float, t0: float) -> None:
        """One solver's part of a substep of size dt starting at t0, with its couplings."""
        bodies, contact = self.bodies, self._contact
        if name == "rigid":
            self.rigid.step(dt, t0)
            bodies.set_frames(*self._body_frames(t0, t0 + dt))
        elif name == "mpm":
            self.solvers["mpm"].substep(dt, after_grid=self._mpm_after_grid, after_g2p=self._mpm_after_g2p)
        elif name == "pbd":
            pbd = self.solvers["pbd"]
            pbd.substep(dt)
            if bodies is not None:  # position correction against bodies, reaction to them
                bodies.particles(pbd.x, pbd.v, pbd.mass, pbd.n, pbd.radius, pbd.radius, pbd.radius, contact)
        elif name == "sph":
            sph = self.solvers["sph"]
            sph.substep(dt)
            if bodies is not None:  # SDF impulse within s/2, and the fluid's wall rule
                bodies.particles(sph.x, sph.v, sph.mass, sph.n_active, 0.5 * sph.s, *sph.wall_reset,
                                 contact, sph.softness)

    def _substep_graphs(self, n_sub: int, dt: float) -> dict | None:
        """Captured graphs of a substep at this dt (each solver's stage, and the kinematic bodies'
        frames before and their fold after), or None where the substeps must be launched one by
        one. A small scene's substep is a few dozen microseconds of GPU work behind several
        hundred of Python launch overhead (results/performance/README.md); a graph replays the
        same launches for a few microseconds each. A substep can be replayed when it depends on
        nothing the host changes between substeps: kinematic bodies take their frames from the
        step's schedule on the device (BodyColliders.schedule_step), a nozzle emits on the host
        between substeps (each new particle count gets its graph: fluid_in_bowl emits every ~70
        substeps), but Newton's rigid bodies (their frames go through the host) and DFSPH (its
        solves read their error on the host) are launched one by one. Graphs are kept per substep
        count, which fixes dt, and per number of active particles; the first step (of a run, or
        after a resume: ``eager_until``) always runs eagerly, so every kernel is loaded before any
        capture."""
        if not self.substep_graphs or self.step_index <= self.eager_until or self.rigid is not None:
            return None
        sph = self.solvers.get("sph")
        if sph is not None and sph.variant == "dfsph":
            return None
        key = (n_sub,) + tuple(getattr(s, "n_active", s.n) for s in self.solvers.values())
        if key not in self._graphs:
            graphs = {}
            bodies = self.bodies
            if bodies is not None:
                graphs["bodies_frames"] = self._capture(bodies.next_frame)
            for name in self.order:
                graphs[name] = self._capture(lambda name=name: self._solver_stage(name, dt, self.time))
            if bodies is not None:
                graphs["bodies_fold"] = self._capture(bodies.fold)
            self._graphs[key] = graphs
            if len(self._graphs) > GRAPH_CACHE:  # the CFL rule changes n_sub often: keep the recent ones
                self._graphs.pop(next(iter(self._graphs)))
        return self._graphs[key]

    def _capture(self, launches):
        """A graph of what ``launches()`` launches (recorded, not run)."""
        with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
            launches()
        return capture.graph

    def _mpm_after_grid(self) -> None:
        """Between the MPM grid update and G2P: moving colliders at the nodes, then the MPM-SPH exchange."""
        if self.bodies is not None:
            self.bodies.grid(self.solvers["mpm"], self._contact)
        if self.coupling is not None:
            self.coupling()

    def _mpm_after_g2p(self) -> None:
        if self.bodies is not None:  # safety net: an MPM particle that ended inside a body goes to its surface
            mpm = self.solvers["mpm"]
            self.bodies.particles(mpm.x, mpm.v, mpm.mass, mpm.n, 0.0, 0.0, 0.0, self._contact)

    def _check_state(self) -> None:
        if self.rigid is not None:
            q = self.rigid.state0.body_q.numpy()
            qd = self.rigid.state0.body_qd.numpy()
            bad = ~(np.isfinite(q).all(1) & np.isfinite(qd).all(1))
            if bad.any():
                raise SimulationBlowUp("rigid", self.step_index, self.time,
                                       f"{int(bad.sum())} of {len(q)} bodies have non-finite state")
        for name, sol in self.solvers.items():
            x, v = sol.x.numpy(), sol.v.numpy()
            bad = ~(np.isfinite(x).all(1) & np.isfinite(v).all(1))
            if name == "mpm":
                f = sol.F.numpy()
                bad |= ~np.isfinite(f).reshape(len(f), -1).all(1)
            if bad.any():
                raise SimulationBlowUp(name, self.step_index, self.time,
                                       f"{int(bad.sum())} of {len(x)} particles have non-finite state")
            if name == "mpm":
                det = np.linalg.det(f.astype(np.float64))
                if np.any(det <= 0):
                    raise SimulationBlowUp("mpm", self.step_index, self.time,
                                           f"{int((det <= 0).sum())} particles have det(F) <= 0 (inverted elements)")
                esc = int(sol.escaped.numpy()[0])
                if esc:
                    raise SimulationBlowUp("mpm", self.step_index, self.time,
                                           f"particles reached the grid boundary {esc} times (they would leave the grid); "
                                           "enlarge scene.domain_lower/upper")

    # ---- state access for recoupling / outputs -----------------------------------------
    def static_renderings(self) -> dict:
        """Gaussians of each static capture with ``render: true``: after splitting, the rest with
        or without the removed objects' footprints (``keep_footprint``)."""
        out = {}
        for name, s in self.cfg.scene.static.items():
            if s.kind == "gaussians" and s.render:
                out[name] = (self.captures[name].render_rest(s.keep_footprint) if name in self.captures
                             else load_capture(s, self.cfg.seed))
        return out

    def particle_state(self):
        """All particles in ParticleSet order, as host copies (a CPU Warp array's .numpy() is a
        view that the next step overwrites)."""
        x = self.particles.x.astype(np.float32).copy()
        v = self.particles.v.astype(np.float32).copy()
        for name, sol in self.solvers.items():
            idx = self.index[name]
            if getattr(sol, "reordered", False):  # MPM and SPH keep their particles in spatial order
                idx = idx[sol.ids.numpy()]
            x[idx] = sol.x.numpy()
            v[idx] = sol.v.numpy()
        return x, v

    def shown(self) -> np.ndarray:
        """Which particles (ParticleSet order) outputs show: the active ones but ghost particles."""
        return self.active() & ~self.particles.ghost

    def active(self) -> np.ndarray:
        """Which particles (ParticleSet order) are in the simulation now: all but those a nozzle
        has not emitted yet."""
        mask = np.ones(len(self.particles), bool)
        sph = self.solvers.get("sph")
        if sph is not None:
            mask[self.index["sph"][sph.n_active:]] = False
        return mask

    def ledger(self) -> dict:
        """Cumulative external impulses (N s) by source, including gravity."""
        out = {"gravity": self.gravity_impulse.copy()}
        for sol in self.solvers.values():
            for key, val in sol.ledger_numpy().items():
                key = (self.collider_kind or "static_collider") if key == "static_collider" else key
                out[key] = out.get(key, np.zeros(3)) + val
        if self.bodies is not None:
            out["kinematic_bodies"] = sum(b["impulse"] for b in self.bodies.impulses().values())
        return out

    def coupling_impulses(self) -> dict | None:
        return None if self.coupling is None else self.coupling.impulses()
