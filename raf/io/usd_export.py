"""One USD stage per run (``scene.usdc``) with time samples, for Omniverse, Blender, usdview, ...

Layout (defaultPrim /World; z up, 1 metre per unit, time codes = output frames at the scene's fps):
  /World/StaticMesh            UsdGeom.Mesh (M_static, unvarying)
  /World/Assets/<name>         3DGS asset: UsdVol.ParticleField3DGaussianSplat with time-sampled
                               positions, orientations, scales (standard deviations, m),
                               opacities and radiance SH coefficients ((deg+1)^2 per splat, DC
                               first), or, with ``gaussians_as="points"`` for readers without that
                               schema, UsdGeom.Points with primvars orientations/scales/displayColor
  /World/Particles/<name>      UsdGeom.Points of the physics particles (purpose "guide": hidden in
                               renders unless asked for), widths = particle spacing
  /World/Meshes/<name>         UsdGeom.Mesh with time-sampled points (skinned templates, cloth)
  /World/Fluids/<name>         UsdGeom.Points (fluid particles are their own visual form)
  /World/Bodies/<name>         UsdGeom.Xform with time-sampled translate + orient (rigid links)
Quaternions: RAF's wxyz rows become Gf.Quatf(w, x, y, z) through Vt.QuatfArray.FromNumpy, which
reads rows as x, y, z, w; the conversion happens here and nowhere else.
The stage is built in memory and exported to a temporary file that is renamed at the end.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from raf.assets.gaussians import SH_C0, GaussianData
from raf.io.atomic import atomic_path


class UsdSceneWriter:
    def __init__(self, path: Path, fps: float, gaussians_as: str = "particle_field", resume_from: Path | None = None):
        from pxr import Gf, Sdf, Usd, UsdGeom, Vt

        self.Gf, self.Sdf, self.Usd, self.UsdGeom, self.Vt = Gf, Sdf, Usd, UsdGeom, Vt
        self.path = Path(path)
        self.gaussians_as = gaussians_as
        self._prims: dict = {}
        self.last_frame = 0
        if resume_from is not None:  # a resumed run goes on with the checkpoint's stage
            self.stage = Usd.Stage.Open(Sdf.Layer.OpenAsAnonymous(str(resume_from)))
            self.last_frame = int(self.stage.GetEndTimeCode())
            return
        self.stage = Usd.Stage.CreateInMemory()
        st = self.stage
        UsdGeom.SetStageUpAxis(st, UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(st, 1.0)
        st.SetTimeCodesPerSecond(fps)
        st.SetFramesPerSecond(fps)
        st.SetStartTimeCode(0)
        world = UsdGeom.Xform.Define(st, "/World")
        st.SetDefaultPrim(world.GetPrim())
        UsdGeom.Scope.Define(st, "/World/Assets")
        UsdGeom.Scope.Define(st, "/World/Particles")

    def _extent(self, pts: np.ndarray, pad=None):
        if len(pts) == 0:  # nothing poured yet
            return self.Vt.Vec3fArray([self.Gf.Vec3f(0.0), self.Gf.Vec3f(0.0)])
        lo, hi = pts.min(0), pts.max(0)
        if pad is not None:
            lo, hi = lo - pad, hi + pad
        return self.Vt.Vec3fArray([self.Gf.Vec3f(*map(float, lo)), self.Gf.Vec3f(*map(float, hi))])

    def _mesh_prim(self, prim_path: str, faces: np.ndarray, rgb):
        """A triangle mesh prim with its topology and colour (points are set by the caller)."""
        m = self.UsdGeom.Mesh.Define(self.stage, prim_path)
        m.CreateFaceVertexCountsAttr(self.Vt.IntArray.FromNumpy(np.full(len(faces), 3, np.int32)))
        m.CreateFaceVertexIndicesAttr(self.Vt.IntArray.FromNumpy(np.asarray(faces, np.int32).ravel()))
        m.CreateSubdivisionSchemeAttr(self.UsdGeom.Tokens.none)
        m.CreateDisplayColorAttr(self.Vt.Vec3fArray([self.Gf.Vec3f(*map(float, rgb))]))
        return m

    def static_mesh(self, mesh, prim_path: str = "/World/StaticMesh") -> None:
        if mesh is None:
            return
        m = self._mesh_prim(prim_path, mesh.faces, (0.67, 0.67, 0.7))
        v = np.asarray(mesh.vertices, np.float32)
        m.CreatePointsAttr(self.Vt.Vec3fArray.FromNumpy(v))
        m.CreateExtentAttr(self._extent(v))

    def gaussians(self, name: str, frame: int, g: GaussianData) -> None:
        t = self.Usd.TimeCode(frame)
        self.last_frame = max(self.last_frame, frame)
        pos = np.asarray(g.means, np.float32)
        scales, q, opac = g.activated_f32()
        quat_xyzw = np.ascontiguousarray(q[:, [1, 2, 3, 0]])
        pad = 3.0 * scales.max()
        if self.gaussians_as == "particle_field":
            from pxr import UsdVol

            prim = self._prims.get(name)
            if prim is None:
                prim = UsdVol.ParticleField3DGaussianSplat.Define(self.stage, f"/World/Assets/{name}")
                prim.CreateRadianceSphericalHarmonicsDegreeAttr(int(g.sh_degree))
                self._prims[name] = prim
            prim.CreatePositionsAttr().Set(self.Vt.Vec3fArray.FromNumpy(pos), t)
            prim.CreateOrientationsAttr().Set(self.Vt.QuatfArray.FromNumpy(quat_xyzw), t)
            prim.CreateScalesAttr().Set(self.Vt.Vec3fArray.FromNumpy(scales), t)
            prim.CreateOpacitiesAttr().Set(self.Vt.FloatArray.FromNumpy(opac), t)
            sh = np.concatenate([g.sh_dc[:, None, :], g.sh_rest], axis=1).reshape(-1, 3)  # float32 already
            prim.CreateRadianceSphericalHarmonicsCoefficientsAttr().Set(self.Vt.Vec3fArray.FromNumpy(sh), t)
            prim.CreateExtentAttr().Set(self._extent(pos, pad), t)
        else:
            pts = self._prims.get(name)
            if pts is None:
                pts = self.UsdGeom.Points.Define(self.stage, f"/World/Assets/{name}")
                self._prims[name] = pts
            api = self.UsdGeom.PrimvarsAPI(pts)
            pts.CreatePointsAttr().Set(self.Vt.Vec3fArray.FromNumpy(pos), t)
            pts.CreateWidthsAttr().Set(self.Vt.FloatArray.FromNumpy(2.0 * scales.max(1)), t)
            api.CreatePrimvar("orientations", self.Sdf.ValueTypeNames.QuatfArray,
                              self.UsdGeom.Tokens.vertex).Set(self.Vt.QuatfArray.FromNumpy(quat_xyzw), t)
            api.CreatePrimvar("scales", self.Sdf.ValueTypeNames.Float3Array,
                              self.UsdGeom.Tokens.vertex).Set(self.Vt.Vec3fArray.FromNumpy(scales), t)
            rgb = np.clip(0.5 + SH_C0 * g.sh_dc.astype(np.float64), 0, 1).astype(np.float32)
            pts.CreateDisplayColorPrimvar(self.UsdGeom.Tokens.vertex).Set(self.Vt.Vec3fArray.FromNumpy(rgb), t)
            pts.CreateDisplayOpacityPrimvar(self.UsdGeom.Tokens.vertex).Set(self.Vt.FloatArray.FromNumpy(opac), t)
            pts.CreateExtentAttr().Set(self._extent(pos, pad), t)

    def particles(self, name: str, frame: int, x: np.ndarray, width: float) -> None:
        key = ("particles", name)
        pts = self._prims.get(key)
        if pts is None:
            pts = self.UsdGeom.Points.Define(self.stage, f"/World/Particles/{name}")
            pts.CreatePurposeAttr(self.UsdGeom.Tokens.guide)
            pts.CreateWidthsAttr(self.Vt.FloatArray.FromNumpy(np.full(len(x), width, np.float32)))
            self._prims[key] = pts
        t = self.Usd.TimeCode(frame)
        self.last_frame = max(self.last_frame, frame)
        x = np.asarray(x, np.float32)
        pts.CreatePointsAttr().Set(self.Vt.Vec3fArray.FromNumpy(x), t)
        pts.CreateExtentAttr().Set(self._extent(x, 0.5 * width), t)

    def fluid(self, name: str, frame: int, x: np.ndarray, width: float) -> None:
        key = ("fluid", name)
        pts = self._prims.get(key)
        if pts is None:
            pts = self.UsdGeom.Points.Define(self.stage, f"/World/Fluids/{name}")
            self._prims[key] = pts
        t = self.Usd.TimeCode(frame)
        self.last_frame = max(self.last_frame, frame)
        x = np.asarray(x, np.float32)
        pts.CreatePointsAttr().Set(self.Vt.Vec3fArray.FromNumpy(x), t)
        pts.CreateWidthsAttr().Set(self.Vt.FloatArray.FromNumpy(np.full(len(x), width, np.float32)), t)
        pts.CreateExtentAttr().Set(self._extent(x, 0.5 * width), t)

    def mesh(self, name: str, frame: int, vertices: np.ndarray, faces: np.ndarray) -> None:
        """A deforming mesh (a cloth, a skinned soft body): topology once, points per frame."""
        key = ("mesh", name)
        m = self._prims.get(key)
        if m is None:
            m = self._mesh_prim(f"/World/Meshes/{name}", faces, (0.35, 0.47, 0.78))
            m.CreateDoubleSidedAttr(True)  # a cloth is seen from both sides
            self._prims[key] = m
        t = self.Usd.TimeCode(frame)
        self.last_frame = max(self.last_frame, frame)
        v = np.asarray(vertices, np.float32)
        m.CreatePointsAttr().Set(self.Vt.Vec3fArray.FromNumpy(v), t)
        m.CreateExtentAttr().Set(self._extent(v), t)

    def body(self, name: str, frame: int, position, quat_wxyz, mesh=None) -> None:
        """A rigid body's pose: translate then orient ops, sampled per frame; ``mesh`` (in the body
        frame, given once) becomes its child /World/Bodies/<name>/mesh."""
        key = ("body", name)
        ops = self._prims.get(key)
        if ops is None:
            xf = self.UsdGeom.Xform.Define(self.stage, f"/World/Bodies/{name}")
            ops = tuple(xf.GetOrderedXformOps()) or (xf.AddTranslateOp(), xf.AddOrientOp())  # a resumed stage has them
            self._prims[key] = ops
            if mesh is not None:
                self.static_mesh(mesh, f"/World/Bodies/{name}/mesh")
        t = self.Usd.TimeCode(frame)
        self.last_frame = max(self.last_frame, frame)
        w, x, y, z = (float(c) for c in quat_wxyz)
        ops[0].Set(self.Gf.Vec3d(*map(float, position)), t)
        ops[1].Set(self.Gf.Quatf(w, x, y, z), t)

    def discard(self) -> None:
        """Drop the stage: it lives in memory until :meth:`close`, so nothing is on disk to remove."""
        self.stage = None

    def snapshot(self, folder: Path) -> None:
        """The stage so far as ``folder/scene.usdc`` (a checkpoint's): what a resumed run starts from."""
        self.stage.SetEndTimeCode(self.last_frame)
        self.stage.GetRootLayer().Export(str(Path(folder) / self.path.name))

    def salvage(self) -> None:
        """The run's process died: the stage so far goes aside as ``.scene.partial.usdc``."""
        self.stage.SetEndTimeCode(self.last_frame)
        self.stage.GetRootLayer().Export(str(self.path.with_name(f".{self.path.stem}.partial{self.path.suffix}")))

    def close(self) -> None:
        self.stage.SetEndTimeCode(self.last_frame)
        with atomic_path(self.path) as tmp:
            # USD picks the file format from the extension: export under a .usdc name, then rename
            tmp_usd = tmp.with_name(tmp.name + self.path.suffix)
            try:
                self.stage.GetRootLayer().Export(str(tmp_usd))
                tmp_usd.replace(tmp)
            finally:
                tmp_usd.unlink(missing_ok=True)
