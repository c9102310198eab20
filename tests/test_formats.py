"""Point-file readers against files written by independent writers (hand-made bytes, laspy, numpy,
pye57, plain Python text)."""

from __future__ import annotations

import struct
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from bridgetwin_core.errors import InputError
from bridgetwin_core.formats.arrays import read_npy, read_npz
from bridgetwin_core.formats.e57 import read_e57
from bridgetwin_core.formats.las import read_las
from bridgetwin_core.formats.ply import ply_vertex_count, read_ply, read_ply_mesh, write_ply
from bridgetwin_core.formats.text import read_text
from bridgetwin_core.loading import read_points

RNG = np.random.default_rng(42)


# --------------------------------------------------------------------------------------------------
# PLY written by hand
# --------------------------------------------------------------------------------------------------

def _ply_header(fmt: str, n_vert: int, vprops: list[tuple[str, str]], faces: tuple | None = None,
                face_first: bool = False) -> bytes:
    lines = ["ply", f"format {fmt} 1.0", "comment written by hand in a test"]
    vert = [f"element vertex {n_vert}"] + [f"property {t} {n}" for t, n in vprops]
    face = []
    if faces is not None:
        n_face, count_t, index_t, extra = faces
        face = [f"element face {n_face}", f"property list {count_t} {index_t} vertex_indices"]
        face += [f"property {t} {n}" for t, n in extra]
    lines += (face + vert) if face_first else (vert + face)
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


@pytest.mark.parametrize("endian,fmt", [("<", "binary_little_endian"), (">", "binary_big_endian")])
@pytest.mark.parametrize("ctype,ptype", [("f4", "float"), ("f8", "double"), ("f4", "float32"),
                                         ("f8", "float64")])
def test_ply_binary_by_hand(tmp_path, endian, fmt, ctype, ptype):
    n = 257
    xyz = RNG.normal(size=(n, 3)) * 50
    intensity = RNG.integers(0, 65535, n).astype(np.uint16)
    label = RNG.integers(-5, 5, n).astype(np.int32)
    # properties out of the usual order and an extra one in between
    dt = np.dtype([("intensity", endian + "u2"), ("x", endian + ctype), ("y", endian + ctype),
                   ("label", endian + "i4"), ("z", endian + ctype)])
    rec = np.empty(n, dtype=dt)
    rec["x"], rec["y"], rec["z"] = xyz.T
    rec["intensity"], rec["label"] = intensity, label
    head = _ply_header(fmt, n, [("ushort", "intensity"), (ptype, "x"), (ptype, "y"), ("int", "label"),
                                (ptype, "z")])
    p = tmp_path / "hand.ply"
    p.write_bytes(head + rec.tobytes())
    got, fields = read_ply(p)
    expect = xyz.astype(ctype).astype(np.float64)
    assert got.dtype == np.float64 and got.shape == (n, 3)
    np.testing.assert_array_equal(got, expect)
    np.testing.assert_array_equal(fields["intensity"], intensity)
    np.testing.assert_array_equal(fields["label"], label)
    assert fields["label"].dtype == np.int32
    assert set(fields) == {"intensity", "label"}
    assert ply_vertex_count(p) == n


def test_ply_ascii_by_hand_with_faces(tmp_path):
    text = ("ply\r\nformat ascii 1.0\r\nelement vertex 4\r\nproperty float x\r\nproperty float y\r\n"
            "property float z\r\nproperty uchar red\r\nelement face 3\r\n"
            "property list uchar int vertex_indices\r\nend_header\r\n"
            "0 0 0 255\r\n1.5 0 0 1\r\n1.5 2.25 0 2\r\n0 2.25 -1e-3 3\r\n"
            "4 0 1 2 3\r\n3 0 1 2\r\n2 0 1\r\n")
    p = tmp_path / "a.ply"
    p.write_bytes(text.encode())
    xyz, fields = read_ply(p)
    np.testing.assert_allclose(xyz, [[0, 0, 0], [1.5, 0, 0], [1.5, 2.25, 0], [0, 2.25, -1e-3]],
                               atol=1e-7)
    assert fields["red"].dtype == np.uint8 and fields["red"].tolist() == [255, 1, 2, 3]
    v, f = read_ply_mesh(p)
    # the quad is fan-split, the triangle kept, the 2-gon dropped
    assert f.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 2]]
    assert f.dtype == np.int64


@pytest.mark.parametrize("endian,fmt", [("<", "binary_little_endian"), (">", "binary_big_endian")])
@pytest.mark.parametrize("count_t,index_t", [("uchar", "int"), ("int", "uint"), ("ushort", "int"),
                                             ("uint8", "int32")])
def test_ply_binary_faces_list_types(tmp_path, endian, fmt, count_t, index_t):
    codes = {"uchar": "B", "uint8": "B", "ushort": "H", "int": "i", "int32": "i", "uint": "I"}
    nv = 50
    verts = RNG.normal(size=(nv, 3)).astype(endian + "f4")
    tris = RNG.integers(0, nv, size=(40, 3))
    body = verts.tobytes()
    for t in tris:
        body += struct.pack(endian + codes[count_t] + "3" + codes[index_t], 3, *t)
    p = tmp_path / "m.ply"
    p.write_bytes(_ply_header(fmt, nv, [("float", "x"), ("float", "y"), ("float", "z")],
                              (len(tris), count_t, index_t, [])) + body)
    v, f = read_ply_mesh(p)
    np.testing.assert_array_equal(v, verts.astype(np.float64))
    np.testing.assert_array_equal(f, tris)


def test_ply_mixed_polygons_with_face_property_and_faces_first(tmp_path):
    """Variable-length faces (tri, quad, pentagon) with a property after the list, stored *before*
    the vertices: the reader must walk the faces to find where the vertices start."""
    verts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 1.5, 0], [2, 0, 0]], ">f8")
    polys = [[0, 1, 2], [0, 1, 2, 3], [0, 1, 2, 4, 3], [1, 5, 2]]
    body = b""
    for poly in polys:
        body += struct.pack(">B%dI" % len(poly), len(poly), *poly) + struct.pack(">H", 7)
    body += verts.tobytes()
    head = _ply_header("binary_big_endian", len(verts), [("double", "x"), ("double", "y"),
                                                         ("double", "z")],
                       (len(polys), "uchar", "uint", [("ushort", "flags")]), face_first=True)
    p = tmp_path / "poly.ply"
    p.write_bytes(head + body)
    v, f = read_ply_mesh(p)
    np.testing.assert_array_equal(v, verts.astype(np.float64))
    expect = [[0, 1, 2], [0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 2, 4], [0, 4, 3], [1, 5, 2]]
    assert f.tolist() == expect
    xyz, _ = read_ply(p)
    np.testing.assert_array_equal(xyz, v)


def test_ply_many_mixed_faces_vectorised(tmp_path):
    nv = 1000
    verts = RNG.normal(size=(nv, 3))
    sizes = RNG.integers(3, 6, size=3000)
    polys = [RNG.integers(0, nv, size=k) for k in sizes]
    lines = [" ".join(f"{c:.17g}" for c in row) for row in verts]
    lines += [f"{len(q)} " + " ".join(str(i) for i in q) for q in polys]
    head = _ply_header("ascii", nv, [("double", "x"), ("double", "y"), ("double", "z")],
                       (len(polys), "uchar", "int", []))
    p = tmp_path / "mix.ply"
    p.write_bytes(head + ("\n".join(lines) + "\n").encode())
    v, f = read_ply_mesh(p)
    np.testing.assert_array_equal(v, verts)
    assert len(f) == int((sizes - 2).sum())
    expect = np.array([[q[0], q[j], q[j + 1]] for q in polys for j in range(1, len(q) - 1)])
    np.testing.assert_array_equal(f, expect)


def test_write_ply_round_trip_binary_and_ascii(tmp_path):
    v = RNG.normal(size=(500, 3)) * 1e3
    faces = RNG.integers(0, 500, size=(200, 3))
    cls = RNG.integers(0, 10, 500).astype(np.uint8)
    dist = RNG.normal(size=500)
    for binary in (True, False):
        p = write_ply(tmp_path / f"w{binary}.ply", v, faces=faces,
                      fields={"classification": cls, "dist": dist}, colors=np.full((500, 3), 9),
                      binary=binary)
        xyz, fields = read_ply(p)
        np.testing.assert_array_equal(xyz, v)
        np.testing.assert_array_equal(fields["classification"], cls)
        np.testing.assert_array_equal(fields["dist"], dist)
        assert fields["red"].tolist() == [9] * 500
        vv, ff = read_ply_mesh(p)
        np.testing.assert_array_equal(ff, faces)


def test_ply_without_faces_gives_empty_faces(tmp_path):
    p = write_ply(tmp_path / "pts.ply", np.eye(3))
    v, f = read_ply_mesh(p)
    assert v.shape == (3, 3) and f.shape == (0, 3)


def test_ply_empty_vertex_element(tmp_path):
    p = tmp_path / "empty.ply"
    p.write_bytes(_ply_header("binary_little_endian", 0, [("float", "x"), ("float", "y"),
                                                          ("float", "z")]))
    xyz, fields = read_ply(p)
    assert xyz.shape == (0, 3)


# --------------------------------------------------------------------------------------------------
# LAS / LAZ written by laspy
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("ext", [".las", ".laz"])
def test_las_laz_written_by_laspy(tmp_path, ext):
    import laspy

    n = 2000
    xyz = RNG.uniform([500000, 5000000, 100], [500100, 5000050, 130], size=(n, 3))
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = [0.001, 0.001, 0.001]
    header.offsets = [500000, 5000000, 0]
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz.T
    cls = RNG.integers(1, 5, n).astype(np.uint8)
    las.classification = cls
    las.intensity = np.arange(n, dtype=np.uint16)
    p = tmp_path / f"cloud{ext}"
    las.write(p)
    got, fields = read_las(p)
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, xyz, atol=0.0005 + 1e-9)
    np.testing.assert_array_equal(fields["classification"], cls)
    np.testing.assert_array_equal(fields["intensity"], np.arange(n))
    got2, _ = read_points(p)
    np.testing.assert_array_equal(got2, got)


# --------------------------------------------------------------------------------------------------
# plain text written with Python
# --------------------------------------------------------------------------------------------------

def test_text_whitespace_no_header(tmp_path):
    pts = RNG.normal(size=(100, 3))
    p = tmp_path / "c.xyz"
    p.write_text("\n".join(f"{float(a)!r}\t{float(b)!r}   {float(c)!r}" for a, b, c in pts) + "\n")
    xyz, fields = read_text(p)
    np.testing.assert_array_equal(xyz, pts)
    assert fields == {}


def test_text_csv_with_header_and_extra_columns(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text("Intensity,X,Y,Z,Label\r\n5,1.5,2.5,3.5,2\r\n6,4,5,6,3\r\n\r\n")
    xyz, fields = read_text(p)
    np.testing.assert_array_equal(xyz, [[1.5, 2.5, 3.5], [4, 5, 6]])
    assert fields["Intensity"].tolist() == [5, 6] and fields["Label"].tolist() == [2, 3]


def test_text_semicolon_decimal_comma_and_cloudcompare_header(tmp_path):
    p = tmp_path / "c.txt"
    p.write_text("//X;Y;Z;Classification\n1,25;2,5;-3,75;1\n10;20;30;2\n")
    xyz, fields = read_text(p)
    np.testing.assert_array_equal(xyz, [[1.25, 2.5, -3.75], [10, 20, 30]])
    assert fields["Classification"].tolist() == [1, 2]


def test_text_pts_with_count_lines_per_scan(tmp_path):
    p = tmp_path / "scan.pts"
    p.write_text("2\n1 2 3 -100 10 20 30\n4 5 6 -90 10 20 30\n1\n7 8 9 -80 1 2 3\n")
    xyz, fields = read_text(p)
    np.testing.assert_array_equal(xyz, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])
    assert fields["intensity"].tolist() == [-100, -90, -80]
    assert fields["blue"].tolist() == [30, 30, 3]


def test_text_label_names_column_kept_as_strings(tmp_path):
    p = tmp_path / "named.txt"
    p.write_text("x y z cls\n0 0 0 slab\n1 1 1 Pier\n")
    xyz, fields = read_text(p)
    assert xyz.shape == (2, 3)
    assert fields["cls"].tolist() == ["slab", "Pier"]


# --------------------------------------------------------------------------------------------------
# numpy
# --------------------------------------------------------------------------------------------------

def test_npy_plain_and_structured(tmp_path):
    pts = RNG.normal(size=(30, 4))
    np.save(tmp_path / "a.npy", pts)
    xyz, fields = read_npy(tmp_path / "a.npy")
    np.testing.assert_array_equal(xyz, pts[:, :3])
    np.testing.assert_array_equal(fields["column_4"], pts[:, 3])
    rec = np.zeros(10, dtype=[("X", "f4"), ("Y", "f4"), ("Z", "f4"), ("label", "i2")])
    rec["X"] = np.arange(10)
    rec["label"] = 3
    np.save(tmp_path / "b.npy", rec)
    xyz, fields = read_npy(tmp_path / "b.npy")
    assert xyz[:, 0].tolist() == list(range(10)) and fields["label"].tolist() == [3] * 10


def test_npz_single_named_and_fields(tmp_path):
    pts = RNG.normal(size=(20, 3))
    np.savez(tmp_path / "one.npz", pts)
    xyz, _ = read_npz(tmp_path / "one.npz")
    np.testing.assert_array_equal(xyz, pts)
    lab = np.arange(20) % 3
    np.savez_compressed(tmp_path / "two.npz", points=pts, label=lab, meta=np.arange(5))
    xyz, fields = read_points(tmp_path / "two.npz")
    np.testing.assert_array_equal(xyz, pts)
    np.testing.assert_array_equal(fields["label"], lab)
    assert "meta" not in fields


# --------------------------------------------------------------------------------------------------
# E57 written by pye57
# --------------------------------------------------------------------------------------------------

def test_e57_round_trip_with_pose(tmp_path):
    import pye57

    a = RNG.normal(size=(300, 3))
    b = RNG.normal(size=(200, 3))
    p = tmp_path / "scans.e57"
    e57 = pye57.E57(str(p), mode="w")
    e57.write_scan_raw({"cartesianX": a[:, 0], "cartesianY": a[:, 1], "cartesianZ": a[:, 2],
                        "intensity": np.full(300, 0.5)})
    half = np.sqrt(0.5)          # quaternion (w, x, y, z) of 90 degrees about z
    e57.write_scan_raw({"cartesianX": b[:, 0], "cartesianY": b[:, 1], "cartesianZ": b[:, 2],
                        "intensity": np.full(200, 0.25)},
                       rotation=np.array([half, 0.0, 0.0, half]), translation=np.array([10.0, 20, 30]))
    e57.close()
    xyz, fields = read_e57(p)
    assert xyz.shape == (500, 3)
    np.testing.assert_allclose(xyz[:300], a, atol=1e-5)
    np.testing.assert_allclose(xyz[300:], np.column_stack([-b[:, 1], b[:, 0], b[:, 2]]) + [10, 20, 30],
                               atol=1e-5)
    assert fields["scan_index"].tolist() == [0] * 300 + [1] * 200
    np.testing.assert_allclose(fields["intensity"][298:302], [0.5, 0.5, 0.25, 0.25], atol=1e-6)


# --------------------------------------------------------------------------------------------------
# property-based round trips
# --------------------------------------------------------------------------------------------------

_finite = st.floats(allow_nan=False, allow_infinity=False, width=64, min_value=-1e12, max_value=1e12)
_clouds = st.integers(1, 60).flatmap(lambda n: arrays(np.float64, (n, 3), elements=_finite))
_HSET = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@_HSET
@given(pts=_clouds, binary=st.booleans())
def test_hypothesis_ply_round_trip(pts, binary):
    with tempfile.TemporaryDirectory() as d:
        p = write_ply(Path(d) / "h.ply", pts, binary=binary)
        xyz, _ = read_ply(p)
    np.testing.assert_array_equal(xyz, pts)


@_HSET
@given(pts=_clouds, sep=st.sampled_from([" ", "\t", ",", ";"]), header=st.booleans())
def test_hypothesis_text_round_trip(pts, sep, header):
    lines = ([sep.join(["x", "y", "z"])] if header else [])
    lines += [sep.join(repr(float(v)) for v in row) for row in pts]
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "h.txt"
        p.write_text("\n".join(lines) + "\n")
        xyz, _ = read_text(p)
    np.testing.assert_array_equal(xyz, pts)


@_HSET
@given(pts=_clouds)
def test_hypothesis_npy_round_trip(pts):
    with tempfile.TemporaryDirectory() as d:
        np.save(Path(d) / "h.npy", pts)
        xyz, _ = read_points(Path(d) / "h.npy")
    np.testing.assert_array_equal(xyz, pts)


def test_readers_raise_input_error_for_missing_files(tmp_path):
    for reader, name in [(read_ply, "x.ply"), (read_las, "x.las"), (read_text, "x.xyz"),
                         (read_npy, "x.npy"), (read_npz, "x.npz"), (read_e57, "x.e57")]:
        with pytest.raises(InputError, match="x\\.") as err:
            reader(tmp_path / name)
        assert "not found" in str(err.value)
