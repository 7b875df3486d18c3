"""M_static: composition, watertightness, SDF queries and extraction from a 3DGS capture."""

from types import SimpleNamespace as NS

import numpy as np
import pytest
import trimesh

from raf.abstraction.static_world import compose_static_mesh, extract_mesh_from_gaussians
from raf.geometry import StaticWorld
from raf.assets.synthetic import tabletop
from raf.errors import StaticWorldError


def T(p=(0, 0, 0)):
    return NS(position=list(p), rotation_deg=[0, 0, 0], scale=1.0)


def table_and_plate():
    return {"table": NS(kind="box", size=[0.6, 0.6, 0.3], transform=T((0, 0, 0.15))),
            "plate": NS(kind="cylinder", radius=0.12, height=0.012, transform=T((0, 0, 0.3055)))}


def test_union_is_one_watertight_mesh_with_the_right_volume():
    m = compose_static_mesh(table_and_plate(), "cpu")
    assert m.is_watertight
    # box + the part of the cylinder above the table top (the plate sinks 0.5 mm into it);
    # the cylinder is a 64-gon, whose area is (64/2pi) sin(2pi/64) = 0.9984 of the circle's
    poly = 64 / (2 * np.pi) * np.sin(2 * np.pi / 64)
    want = 0.6 * 0.6 * 0.3 + poly * np.pi * 0.12**2 * 0.0115
    assert m.volume == pytest.approx(want, rel=1e-6)


def test_signed_distance_queries():
    w = StaticWorld(compose_static_mesh(table_and_plate(), "cpu"), "cpu")
    pts = np.array([[0.0, 0.0, 0.2], [0.0, 0.0, 0.33], [0.25, 0.25, 0.35], [0.5, 0.0, 0.15]])
    sdf, n, cp = w.query(pts)
    # under the plate (top at 0.3115); above the plate; above the bare table top (0.3); beside the table
    assert sdf == pytest.approx([-0.1115, 0.33 - 0.3115, 0.05, 0.2], abs=1e-5)
    assert np.allclose(n[1], [0, 0, 1], atol=1e-5) and np.allclose(n[3], [1, 0, 0], atol=1e-5)
    assert np.allclose(cp[3], [0.3, 0.0, 0.15], atol=1e-5)


def test_non_watertight_mesh_file_is_rejected(tmp_path):
    tube = trimesh.creation.cylinder(radius=0.1, height=0.2, sections=32)
    keep = np.abs(tube.face_normals[:, 2]) < 0.5  # drop both caps: an open tube
    open_mesh = trimesh.Trimesh(tube.vertices, tube.faces[keep])
    p = tmp_path / "tube.obj"
    open_mesh.export(str(p))
    with pytest.raises(StaticWorldError, match=r"scene\.static\.tube.*tube\.obj.*not watertight"):
        compose_static_mesh({"tube": NS(kind="mesh", path=str(p), transform=T())}, "cpu")


def test_extraction_from_a_3dgs_capture_is_watertight_and_in_place():
    g = tabletop()  # a captured slab 0.6 x 0.6 x 0.04 m with its top at z = 0
    m = extract_mesh_from_gaussians(g, 0.01, 0.15, "cpu", "tabletop")
    assert m.is_watertight
    lo, hi = m.bounds
    # the iso-surface lies within about two cells of the captured surface
    assert np.allclose(lo[:2], [-0.3, -0.3], atol=0.02) and np.allclose(hi[:2], [0.3, 0.3], atol=0.02)
    assert hi[2] == pytest.approx(0.0, abs=0.02)
    w = StaticWorld(m, "cpu")
    # solid, not a hollow shell: every point of the slab's interior is inside
    z = np.linspace(-0.035, -0.005, 4)
    inner = np.stack(np.meshgrid(np.linspace(-0.25, 0.25, 11), np.linspace(-0.25, 0.25, 11), z, indexing="ij"), -1)
    assert (w.query(inner.reshape(-1, 3))[0] < 0).all()
    assert w.query([[0, 0, 0.1]])[0][0] > 0
