"""Stage 1 of a run: the scene's config turned into what the solvers are built from.

``Scene.build`` splits static captures, turns every dynamic asset into particles of one
ParticleSet (with its visual cache: Gaussians bound to particles, skinned templates, cloth
faces, nozzles), merges the static sources into M_static, reads the bodies, picks the collider
the ablation asks for, and checks the start (initial overlap, particles inside the grid,
nozzles outside the collider) before any solver is built. Nothing here steps.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from raf.abstraction.emitters import make_nozzle
from raf.abstraction.lattices import cloth_grid, fluid_block
from raf.abstraction.meshes import bind_skin, particles_in_mesh
from raf.abstraction.overlap import check_initial_overlap
from raf.abstraction.particles import (Material, ParticleSet, bind_gaussians, particles_from_gaussians,
                                       particles_in_box)
from raf.abstraction.segmentation import split_capture
from raf.abstraction.tetrahedra import bind_to_tets, tetrahedralise
from raf.abstraction.static_world import compose_static_mesh, load_capture
from raf.geometry import GroundPlane, StaticWorld
from raf.assets.gaussians import euler_xyz_deg_to_matrix, transform_gaussians
from raf.assets.meshes import read_mesh
from raf.assets.synthetic import load_gaussian_source
from raf.bodies.articulated import KinematicArm
from raf.bodies.kinematic import kinematic_body, rigid_body
from raf.config import resolve_path
from raf.errors import ConfigError
from raf.kinds import AssetKind, BodyKind, SolverName, StaticKind
from raf.solvers.mpm import WALL_CELLS


class Scene:
    """What Stage 1 made of a config: particles, M_static, the collider, bodies. The builder adds
    ``colliders`` (the bodies as the particle solvers see them) once the solvers exist."""

    def __init__(self, cfg, log=print):
        self.cfg, self.log = cfg, log
        self.device = str(cfg.device)
        self.dx = float(cfg.accuracy.dx)
        self.gravity = np.asarray(cfg.scene.gravity, np.float64)
        self.particles = ParticleSet()
        self.captures: dict = {}  # static capture name -> SplitCapture, for captures with objects split out
        self.nozzles: dict = {}
        self.cloth_faces: dict = {}  # cloth asset -> (F,3) faces over its own vertices
        self.skins: dict = {}  # mesh soft body -> SkinBinding (template vertices from its particles)
        self.soft_tets: dict = {}  # PBD soft body -> (T,4) tetrahedra over its own particles
        self.static_mesh: trimesh.Trimesh | None = None  # the scene's real M_static (metrics use it)
        self.static_world: StaticWorld | None = None
        self.collider_world = None  # what the solvers collide with: M_static or the ablation's plane
        self.collider_kind: str | None = None
        self.bodies: list = []  # kinematic and rigid bodies and robot links, in the scene's order
        self.articulations: list = []  # (name, key, cfg) of dynamic articulations
        self.colliders = None

    @classmethod
    def build(cls, cfg, log=print) -> "Scene":
        s = cls(cfg, log)
        s._split_captures(cfg, log)
        s._build_particles(cfg, log)
        s._build_static(cfg, log)
        s._build_bodies(cfg, log)
        s._pick_collider(cfg)
        check_initial_overlap(s, cfg, log)
        s._check_domain(cfg)
        s._check_nozzles()
        return s

    def _split_captures(self, cfg, log):
        """Objects taken out of static 3DGS captures (scene.static.<name>.split)."""
        self.captures = {}
        for name, s in cfg.scene.static.items():
            if s.kind != StaticKind.GAUSSIANS or not s.split:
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
        fluid = any(d.kind == AssetKind.FLUID for d in cfg.scene.dynamic.values())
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
            if a.kind == AssetKind.GAUSSIANS:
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
            elif a.kind == AssetKind.FLUID:  # emitted on the domain's lattice of the fluid spacing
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
            elif a.kind == AssetKind.MESH:  # a virtual mesh soft body: particles inside, the template skinned back
                template = read_mesh(resolve_path(a.source))
                template.apply_scale(a.transform.scale)
                template.apply_transform(np.block([[rot, pos[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))
                where = f"scene.dynamic.{name}.source ({a.source})"
                if a.solver == SolverName.PBD:  # XPBD tetrahedra; the render mesh by barycentric coordinates
                    x, tets = tetrahedralise(template, acc.cloth_spacing_dx * acc.dx, self.device, where)
                    vtot = float(template.volume)
                    self.soft_tets[name] = tets
                    self.skins[name] = bind_to_tets(template, x, tets)
                else:
                    x, vtot = particles_in_mesh(template, acc.dx, r_min, cfg.seed + i, self.device, where)
                    self.skins[name] = bind_skin(template, x, a.binding_neighbors)
                cache_fn = None
            elif a.kind == AssetKind.CLOTH:  # its vertices are its particles; the mesh rides along for output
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
                                       ghosts if a.kind == AssetKind.GAUSSIANS else None)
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
            if b.kind == BodyKind.ARTICULATED:
                articulations.append((name, key, b))
            elif b.kind == BodyKind.KINEMATIC:
                bodies.append(kinematic_body(name, key, b))
            elif b.kind == BodyKind.RIGID:
                bodies.append(rigid_body(name, key, b, sc.contact))
            else:  # robot: one kinematic body per link, posed by the robot's forward kinematics
                arm = KinematicArm(name, key, b)
                bodies += arm.bodies()
                log(f"[abstraction] robot {name}: {len(arm.links)} links with collision meshes, {arm.n_dof} joints, "
                    f"{len(arm.times)} joint keyframes")
        self.bodies, self.articulations = bodies, articulations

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

    def _check_nozzles(self) -> None:
        """A nozzle whose disc lies inside the collider would emit into it."""
        if self.collider_world is None:
            return
        for name, nz in self.nozzles.items():
            sdf, _, _ = self.collider_world.query(nz.layer, max_dist=1.0)
            if np.any(sdf < 0):
                raise ConfigError(f"scene.dynamic.{name}.transform.position: the nozzle disc lies inside the "
                                  f"{self.collider_kind} ({int((sdf < 0).sum())} of {len(sdf)} of its points); move it out")
