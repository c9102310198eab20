"""Triangle meshes of extrusions and the OBJ / GLB exports (real files written and parsed back)."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from bridgetwin_core.catalogue import get_section
from bridgetwin_core.errors import InputError
from bridgetwin_core.geometry import mesh_volume
from bridgetwin_core.mesh import (ElementMesh, element_mesh, extrusion_mesh, model_meshes,
                                  write_glb, write_obj)
from bridgetwin_core.model import BridgeModel, Element, Extrusion, Profile

# a deck section with cantilevers and two downstand beams: clearly non-convex, counter-clockwise
DECK = np.array([[-6, 0], [-6, -0.25], [-4, -0.35], [-3.5, -1.2], [-2.5, -1.2], [-2.2, -0.4], [2.2, -0.4],
                 [2.5, -1.2], [3.5, -1.2], [4, -0.35], [6, -0.25], [6, 0]], dtype=float)


def oblique_deck(direction=(0.0, 0.3, 1.0), profile=DECK):
    ang = 0.3
    t = np.array([np.cos(ang), np.sin(ang), 0.0])
    left = np.array([-np.sin(ang), np.cos(ang), 0.0])
    return Extrusion(Profile("polygon", profile), origin=[3.0, -2.0, 8.0], x_axis=left, z_axis=t,
                     depth=4.0, direction=direction)


def assert_closed_and_oriented(V, F):
    """Every directed edge once and its reverse once: closed 2-manifold, consistently oriented."""
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    n = len(V)
    directed = e[:, 0] * n + e[:, 1]
    assert len(np.unique(directed)) == len(directed), "a directed edge is used twice"
    reverse = e[:, 1] * n + e[:, 0]
    assert np.array_equal(np.sort(directed), np.sort(reverse)), "an edge is not shared by two faces"
    assert F.min() >= 0 and F.max() < n


def expected_volume(ext: Extrusion) -> float:
    return ext.profile.area * ext.depth * ext.direction[2]


def test_oblique_nonconvex_extrusion_is_closed_outward_with_exact_volume():
    ext = oblique_deck()
    V, F = extrusion_mesh(ext)
    assert V.dtype == np.float64 and F.dtype == np.int64 and V.shape[1] == 3 and F.shape[1] == 3
    assert_closed_and_oriented(V, F)
    assert ext.direction[2] < 0.99                      # genuinely oblique
    assert mesh_volume(V, F) == pytest.approx(expected_volume(ext), rel=1e-12)
    # the top ring is the bottom ring moved by the (oblique) sweep vector
    m = len(DECK)
    np.testing.assert_allclose(V[m:] - V[:m], np.broadcast_to(ext.sweep, (m, 3)), atol=1e-12)


def test_each_face_normal_points_away_from_the_solid():
    ext = oblique_deck(direction=(0.2, 0.0, 1.0))
    V, F = extrusion_mesh(ext)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    centre = (a + b + c) / 3
    # a point just outside each face is outside the prism: map it back to profile coordinates
    probe = centre + 1e-4 * normal
    R = ext.rotation
    loc = (probe - ext.origin) @ R
    s = loc[:, 2] / ext.direction[2]                     # sweep parameter
    xy = loc[:, :2] - s[:, None] * ext.direction[:2]
    poly = shapely.Polygon(DECK)
    inside = shapely.contains_xy(poly, xy[:, 0], xy[:, 1]) & (s > 0) & (s < ext.depth)
    assert not inside.any()


def test_nonconvex_cap_triangulation_covers_the_profile_exactly():
    ext = Extrusion(Profile("polygon", DECK), [0, 0, 0], [1, 0, 0], [0, 0, 1], 1.0)
    V, F = extrusion_mesh(ext)
    m = len(DECK)
    top = F[(F >= m).all(axis=1)] - m
    a, b, c = (DECK[top[:, i]] for i in range(3))
    area = 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    assert (area > 0).all()                               # CCW seen from +z: the top cap faces up
    assert area.sum() == pytest.approx(Profile("polygon", DECK).area, rel=1e-12)
    cent = (a + b + c) / 3
    assert shapely.contains_xy(shapely.Polygon(DECK), cent[:, 0], cent[:, 1]).all()
    assert len(top) == m - 2


def test_clockwise_profile_and_downward_sweep_still_give_an_outward_mesh():
    cw = Extrusion(Profile("polygon", DECK[::-1]), [0, 0, 0], [1, 0, 0], [0, 0, 1], 2.0)
    V, F = extrusion_mesh(cw)
    assert_closed_and_oriented(V, F)
    assert mesh_volume(V, F) == pytest.approx(abs(Profile("polygon", DECK).area) * 2.0)
    down = Extrusion(Profile("polygon", DECK), [0, 0, 0], [1, 0, 0], [0, 0, 1], 2.0, direction=[0, 0.1, -1])
    V, F = extrusion_mesh(down)
    assert mesh_volume(V, F) == pytest.approx(Profile("polygon", DECK).area * 2.0 * abs(down.direction[2]))


def test_circle_mesh_segments_and_volume():
    ext = Extrusion(Profile("circle", radius=0.6), [1, 2, 0], [1, 0, 0], [0, 0, 1], 6.0, direction=[0.05, 0, 1])
    for n in (16, 64):
        V, F = extrusion_mesh(ext, circle_segments=n)
        assert len(V) == 2 * n
        assert_closed_and_oriented(V, F)
        polygon_area = 0.5 * n * 0.36 * np.sin(2 * np.pi / n)
        assert mesh_volume(V, F) == pytest.approx(polygon_area * 6.0 * ext.direction[2], rel=1e-10)
        # every vertex on the cylinder: radial distance from the (oblique) axis is the radius
        loc = (V - ext.origin) @ ext.rotation
        xy = loc[:, :2] - (loc[:, 2] / ext.direction[2])[:, None] * ext.direction[:2]
        np.testing.assert_allclose(np.hypot(xy[:, 0], xy[:, 1]), 0.6, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(radii=st.lists(st.floats(0.3, 2.0), min_size=5, max_size=24),
       dx=st.floats(-0.8, 0.8), dy=st.floats(-0.8, 0.8), depth=st.floats(0.05, 30.0))
def test_random_star_polygons_are_watertight_with_exact_volume(radii, dx, dy, depth):
    n = len(radii)
    t = np.arange(n) * 2 * np.pi / n
    pts = np.column_stack([np.cos(t), np.sin(t)]) * np.asarray(radii)[:, None]
    ext = Extrusion(Profile("polygon", pts), [5, -3, 2], [0, 1, 0], [1, 0, 1], depth, direction=[dx, dy, 1])
    V, F = extrusion_mesh(ext)
    assert_closed_and_oriented(V, F)
    assert mesh_volume(V, F) == pytest.approx(expected_volume(ext), rel=1e-9)


def test_bad_profiles_raise_input_errors():
    nan = DECK.copy()
    nan[3, 1] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        extrusion_mesh(Extrusion(Profile("polygon", nan), [0, 0, 0], [1, 0, 0], [0, 0, 1], 1.0))
    bowtie = np.array([[0, 0], [3, 1], [3, 0], [0, 2]], dtype=float)   # crosses itself
    with pytest.raises(InputError, match="simple polygon"):
        extrusion_mesh(Extrusion(Profile("polygon", bowtie), [0, 0, 0], [1, 0, 0], [0, 0, 1], 1.0))
    with pytest.raises(InputError, match="radius"):
        extrusion_mesh(Extrusion(Profile("circle", radius=0.0), [0, 0, 0], [1, 0, 0], [0, 0, 1], 1.0))


# --------------------------------------------------------------------------------------------------
# models and files

def small_model() -> BridgeModel:
    deck = Element("slab", "deck slab", "slab_0",
                   [oblique_deck(), oblique_deck(direction=(0.1, 0.0, 1.0))], [{"i": 0}, {"i": 1}])
    pier = Element("pier", "pier_1", "pier_1",
                   [Extrusion(Profile("circle", radius=0.6), [0, 0, 0], [1, 0, 0], [0, 0, 1], 6.0)])
    sec = get_section("AASHTO Type IV")
    girder = Element("girder", "girder_1", "girder_1",
                     [Extrusion(Profile("polygon", sec.profile, name=sec.name), [0, 2, 7], [0, 1, 0], [1, 0, 0],
                                20.0, direction=[0, 0.05, 1])])
    return BridgeModel([deck, pier, girder], origin=[512345.0, 4312678.0, 120.0], name="Mesh test")


def model_volumes(model, circle_segments=64):
    return [sum(mesh_volume(*extrusion_mesh(s, circle_segments=circle_segments)) for s in e.solids)
            for e in model.elements]


def test_element_and_model_meshes_concatenate_solids():
    model = small_model()
    deck = model.elements[0]
    V, F = element_mesh(deck)
    parts = [extrusion_mesh(s) for s in deck.solids]
    assert len(V) == sum(len(v) for v, _ in parts) and len(F) == sum(len(f) for _, f in parts)
    assert mesh_volume(V, F) == pytest.approx(sum(expected_volume(s) for s in deck.solids))
    meshes = model_meshes(model)
    assert [m.name for m in meshes] == [e.name for e in model.elements]
    assert all(isinstance(m, ElementMesh) for m in meshes)
    assert [m.ifc_class for m in meshes] == ["IfcSlab", "IfcColumn", "IfcBeam"]
    assert meshes[0].n_solids == 2 and len(meshes[0].solid_index) == len(meshes[0].faces)
    # faces of solid k only use the vertices of solid k
    n0 = len(parts[0][0])
    assert (meshes[0].faces[meshes[0].solid_index == 0] < n0).all()
    assert (meshes[0].faces[meshes[0].solid_index == 1] >= n0).all()


def parse_obj(path):
    objects, verts, current = {}, [], None
    for line in path.read_text().splitlines():
        tag, *rest = line.split() or [""]
        if tag == "o":
            current = rest[0]
            objects[current] = []
        elif tag == "v":
            verts.append([float(x) for x in rest])
        elif tag == "f":
            objects[current].append([int(x.split("/")[0]) - 1 for x in rest])
    return np.array(verts), {k: np.array(v, dtype=np.int64) for k, v in objects.items()}


def test_obj_written_and_read_back(tmp_path):
    model = small_model()
    path = write_obj(model, tmp_path / "bridge.obj")
    assert path.exists() and list(tmp_path.iterdir()) == [path]
    assert "# origin 512345.000000 4312678.000000 120.000000" in path.read_text()
    V, objects = parse_obj(path)
    assert list(objects) == ["deck_slab", "pier_1", "girder_1"]      # whitespace in names replaced
    assert len(V) == sum(len(m.vertices) for m in model_meshes(model))
    for (name, F), vol in zip(objects.items(), model_volumes(model)):
        assert_closed_and_oriented(V, F)
        assert mesh_volume(V, F) == pytest.approx(vol, rel=1e-5)       # 6-decimal coordinates


def test_glb_written_and_read_back(tmp_path):
    model = small_model()
    path = write_glb(model, tmp_path / "bridge.glb")
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<III", data, 0)
    assert magic == 0x46546C67 and version == 2 and length == len(data)
    json_len, json_type = struct.unpack_from("<II", data, 12)
    assert json_type == 0x4E4F534A and json_len % 4 == 0
    doc = json.loads(data[20:20 + json_len])
    bin_off = 20 + json_len
    bin_len, bin_type = struct.unpack_from("<II", data, bin_off)
    assert bin_type == 0x004E4942 and bin_len == doc["buffers"][0]["byteLength"]
    binary = data[bin_off + 8: bin_off + 8 + bin_len]
    assert doc["asset"]["version"] == "2.0"
    assert doc["asset"]["extras"]["origin"] == [512345.0, 4312678.0, 120.0]
    assert [n["name"] for n in doc["nodes"]] == [e.name for e in model.elements]
    assert doc["scenes"][doc["scene"]]["nodes"] == list(range(len(model.elements)))
    meshes = model_meshes(model)
    for node, m, vol in zip(doc["nodes"], meshes, model_volumes(model)):
        prim = doc["meshes"][node["mesh"]]["primitives"][0]
        pa, ia = doc["accessors"][prim["attributes"]["POSITION"]], doc["accessors"][prim["indices"]]
        assert pa["count"] == len(m.vertices) and ia["count"] == 3 * len(m.faces)
        assert pa["componentType"] == 5126 and pa["type"] == "VEC3" and ia["componentType"] == 5125

        def view(acc, dtype, width):
            bv = doc["bufferViews"][acc["bufferView"]]
            assert bv["byteOffset"] % 4 == 0
            raw = binary[bv["byteOffset"]: bv["byteOffset"] + bv["byteLength"]]
            return np.frombuffer(raw, dtype=dtype).reshape(-1, width)

        pos = view(pa, "<f4", 3).astype(np.float64)
        np.testing.assert_allclose(pos.min(axis=0), pa["min"], rtol=1e-6)
        np.testing.assert_allclose(pos.max(axis=0), pa["max"], rtol=1e-6)
        faces = view(ia, "<u4", 3).astype(np.int64)
        local = np.column_stack([pos[:, 0], -pos[:, 2], pos[:, 1]])   # Y-up back to Z-up
        np.testing.assert_allclose(local, m.vertices, atol=1e-5)
        assert mesh_volume(local, faces) == pytest.approx(vol, rel=1e-4)


def test_failed_export_leaves_no_file(tmp_path):
    model = small_model()
    bad = model.elements[2].solids[0].profile
    bad.points = bad.points.copy()
    bad.points[0, 0] = np.nan
    for writer, name in ((write_obj, "x.obj"), (write_glb, "x.glb")):
        with pytest.raises(InputError, match="girder_1"):
            writer(model, tmp_path / name)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(InputError, match="does not exist"):
        write_obj(small_model(), tmp_path / "missing" / "x.obj")
