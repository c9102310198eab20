"""load_clusters: the folder convention, single labelled clouds, units, origin shift, inspect."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bridgetwin_core.clusters import ClusterSet
from bridgetwin_core.errors import Cancelled
from bridgetwin_core.formats.ply import write_ply
from bridgetwin_core.loading import (UNITS, connected_components, format_cluster_table, load_clusters,
                                     parse_cluster_name, parse_label_mapping,
                                     principal_horizontal_direction, split_girder_groups)

RNG = np.random.default_rng(7)


def box(lo, hi, n=400):
    """Points filling an axis-aligned box (a volume, so it passes validation)."""
    return RNG.uniform(lo, hi, size=(n, 3))


def write_las(path, xyz, classification, scale=0.001):
    import laspy

    header = laspy.LasHeader(point_format=1, version="1.2")
    header.scales = [scale] * 3
    header.offsets = np.floor(xyz.min(axis=0))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz.T
    las.classification = np.asarray(classification, dtype=np.uint8)
    las.write(path)
    return path


# --------------------------------------------------------------------------------------------------
# folder convention
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("stem,label,name", [
    ("pier_1", "pier", "pier_1"), ("Column_3", "pier", "pier_3"), ("PIERSTEM-2a", "pier", "pier_2a"),
    ("deck_slab_main", "slab", "slab_main"), ("Deck_1", "slab", "slab_1"),
    ("deckslab_x", "slab", "slab_x"), ("pier_cap_2", "piercap", "piercap_2"),
    ("Cap_1", "piercap", "piercap_1"), ("crosshead_east", "piercap", "piercap_east"),
    ("beam_G4", "girder", "girder_g4"), ("girder_7", "girder", "girder_7"),
    ("Pier3", "pier", "pier_3"), ("slab", "slab", "slab"),
    ("abutment_1", None, "abutment_1"), ("parapet_x", None, "parapet_x"),
])
def test_parse_cluster_name(stem, label, name):
    got_label, _, got_name = parse_cluster_name(stem)
    assert (got_label, got_name) == (label, name)


def test_folder_convention_aliases_and_skipped(tmp_path):
    write_ply(tmp_path / "Deck_main.ply", box([0, 0, 5], [30, 10, 5.5], 800))
    write_ply(tmp_path / "column_1.ply", box([5, 4, 0], [6, 5, 5]), binary=False)
    np.save(tmp_path / "pier_cap_1.npy", box([4, 2, 4.5], [7, 8, 5]))
    (tmp_path / "beam_G1.xyz").write_text(
        "\n".join(" ".join(repr(float(v)) for v in r) for r in box([0, 1, 4.4], [30, 1.5, 5])) + "\n")
    write_las(tmp_path / "girder_2.laz", box([0, 3, 4.4], [30, 3.5, 5]), np.zeros(400))
    write_ply(tmp_path / "abutment_1.ply", box([-1, 0, 0], [0, 10, 5], 123))
    write_ply(tmp_path / "parapet_x.ply", box([0, 0, 5.5], [30, 0.3, 6], 50))
    (tmp_path / "notes.md").write_text("not a cloud")
    (tmp_path / "meta.json").write_text("{}")
    (tmp_path / "sub").mkdir()
    write_ply(tmp_path / "sub" / "pier_9.ply", box([0, 0, 0], [1, 1, 1]))   # not recursive
    cs = load_clusters(tmp_path)
    assert isinstance(cs, ClusterSet)
    names = [c.name for c in cs]
    assert names == ["slab_main", "piercap_1", "pier_1", "girder_2", "girder_g1"]
    assert [c.label for c in cs] == ["slab", "piercap", "pier", "girder", "girder"]
    assert cs.get("pier_1").source.endswith("column_1.ply")
    assert cs.get("slab_main").n_points == 800
    assert {(s.name, s.label, s.n_points) for s in cs.skipped} == {("abutment_1", "abutment", 123),
                                                                   ("parapet_x", "parapet", 50)}
    assert np.all(cs.origin == 0) and cs.units == "m"
    assert cs.get("girder_g1").points.dtype == np.float64


def test_list_of_files(tmp_path):
    a = write_ply(tmp_path / "pier_1.ply", box([0, 0, 0], [1, 1, 5]))
    b = write_ply(tmp_path / "pier_2.ply", box([10, 0, 0], [11, 1, 5]))
    write_ply(tmp_path / "pier_3.ply", box([20, 0, 0], [21, 1, 5]))
    cs = load_clusters([a, b])
    assert [c.name for c in cs] == ["pier_1", "pier_2"]


def test_single_convention_file_is_one_cluster(tmp_path):
    p = write_ply(tmp_path / "girder_1.ply", box([0, 0, 0], [20, 0.5, 1.5]),
                  fields={"classification": np.full(400, 3, np.uint8)})
    cs = load_clusters(p)
    assert [c.name for c in cs] == ["girder_1"]


def test_natural_order_of_names(tmp_path):
    for k in (10, 2, 1):
        write_ply(tmp_path / f"pier_{k}.ply", box([k, 0, 0], [k + 0.8, 1, 5]))
    cs = load_clusters(tmp_path)
    assert [c.name for c in cs] == ["pier_1", "pier_2", "pier_10"]


# --------------------------------------------------------------------------------------------------
# single labelled cloud
# --------------------------------------------------------------------------------------------------

def _three_pier_cloud(direction=(1.0, 0.0)):
    """A slab, three separated piers along ``direction`` and an abutment; LAS-style classes."""
    d = np.array([*direction, 0.0]) / np.linalg.norm(direction)
    n = np.array([-d[1], d[0], 0.0])
    pts, cls = [], []
    slab = box([0, -4, 5], [40, 4, 5.6], 4000)
    pts.append(slab[:, :1] * d + slab[:, 1:2] * n + slab[:, 2:] * [0, 0, 1])
    cls.append(np.full(4000, 1))
    centres = [30.0, 5.0, 17.5]                      # written out of order on purpose
    for c in centres:
        p = box([-0.5, -0.5, 0], [0.5, 0.5, 4.9], 300)
        pts.append((c + p[:, :1]) * d + p[:, 1:2] * n + p[:, 2:] * [0, 0, 1])
        cls.append(np.full(300, 2))
    pts.append(box([-2, -4, 0], [-1, 4, 5], 200))
    cls.append(np.full(200, 7))
    return np.concatenate(pts), np.concatenate(cls), d


@pytest.mark.parametrize("direction", [(1.0, 0.0), (-1.0, 2.0)])
def test_labelled_las_split_into_ordered_instances(tmp_path, direction):
    xyz, cls, d = _three_pier_cloud(direction)
    p = write_las(tmp_path / "bridge.las", xyz + [0, 0, 100], cls)
    cs = load_clusters(p, labels="1=slab,2=pier,7=abutment", gap=1.0)
    assert [c.name for c in cs] == ["slab_1", "pier_1", "pier_2", "pier_3"]
    piers = cs.by_label("pier")
    assert [c.n_points for c in piers] == [300, 300, 300]
    s = [float(c.centroid @ principal_horizontal_direction(cs.all_points())) for c in piers]
    assert s == sorted(s)
    # along the bridge the piers are at 5, 17.5 and 30 m
    along = [float(c.centroid[:2] @ d[:2]) for c in piers]
    sign = np.sign(principal_horizontal_direction(xyz) @ d)
    np.testing.assert_allclose(sorted(along), [5, 17.5, 30], atol=0.2)
    assert (np.diff(along) * sign > 0).all()
    assert [(s.label, s.n_points) for s in cs.skipped] == [("abutment", 200)]
    assert "classification=2" in piers[0].source


def _girder_line(ends, joint=0.05, cap_z=(4.0, 5.0), caps=None):
    """Girders end to end along x (a ``joint`` apart at each inner support), each a 0.6 x 1 m box
    on top of a pier cap 1.2 m long and 6 m across at every inner support (or at ``caps``)."""
    girders, caps_out = [], []
    for a, b in zip(ends[:-1], ends[1:]):
        girders.append(box([a + joint / 2, -0.3, cap_z[1]], [b - joint / 2, 0.3, cap_z[1] + 1.0],
                           int(300 * (b - a))))
    for x in (ends[1:-1] if caps is None else caps):
        caps_out.append(box([x - 0.6, -3, cap_z[0]], [x + 0.6, 3, cap_z[1]], 800))
    return girders, caps_out


@pytest.mark.parametrize("joint", [0.05, 0.0])
def test_labelled_girders_of_consecutive_spans_are_cut_over_the_caps(tmp_path, joint):
    girders, caps = _girder_line([0.0, 12.0, 27.0, 38.0], joint=joint)
    xyz = np.concatenate(girders + caps)
    cls = np.concatenate([np.full(len(g), 4) for g in girders] + [np.full(len(c), 2) for c in caps])
    p = write_las(tmp_path / "girders.las", xyz, cls)
    cs = load_clusters(p, labels="2=piercap,4=girder", gap=0.3)
    got = cs.by_label("girder")
    assert len(got) == 3 and len(cs.by_label("piercap")) == 2
    lo = sorted(float(c.points[:, 0].min() + cs.origin[0]) for c in got)
    hi = sorted(float(c.points[:, 0].max() + cs.origin[0]) for c in got)
    np.testing.assert_allclose(lo, [0, 12, 27], atol=0.05)
    np.testing.assert_allclose(hi, [12, 27, 38], atol=0.05)
    assert sum(c.n_points for c in got) == sum(len(g) for g in girders)
    assert any("were cut into 3 girders" in w for w in cs.warnings)


def _side_by_side(n=6, spacing=1.5, width=1.0, length=18.0, skew_deg=12.0):
    """``n`` girders 0.5 m apart at the flanges, their ends staggered along a skewed support line
    (so that the group's principal direction is off their axis), with stray points between."""
    girders = []
    for i in range(n):
        shift = i * spacing * np.tan(np.radians(skew_deg))
        girders.append(box([shift, i * spacing - width / 2, 5], [shift + length, i * spacing + width / 2, 6.2],
                           4000))
    # a stray point every 7 cm across each gap, at random places along the girders
    y = np.concatenate([i * spacing + width / 2 + np.arange(0.035, spacing - width, 0.07)
                        for i in range(n - 1)])
    strays = np.column_stack([RNG.uniform(5, length - 5, len(y)), y, RNG.uniform(5, 6.2, len(y))])
    return girders, strays


def test_labelled_girders_side_by_side_are_cut_apart(tmp_path):
    girders, strays = _side_by_side()
    xyz = np.concatenate(girders + [strays])
    p = write_las(tmp_path / "girders.las", xyz, np.full(len(xyz), 4))
    cs = load_clusters(p, labels="4=girder", gap=0.3)
    got = cs.by_label("girder")
    assert len(got) == 6
    y = sorted(float(np.median(c.points[:, 1] + cs.origin[1])) for c in got)
    np.testing.assert_allclose(y, np.arange(6) * 1.5, atol=0.05)
    for c in got:                                          # whole girders: 4000 points, +- strays
        assert abs(c.n_points - 4000) <= len(strays)
    # one girder alone, an I-section wider at the top than at the bottom, is never cut
    web = box([0, -0.1, 0.2], [20, 0.1, 1.8], 3000)
    top = box([0, -0.6, 1.8], [20, 0.6, 2.0], 2000)
    bottom = box([0, -0.4, 0], [20, 0.4, 0.2], 2000)
    assert len(split_girder_groups([np.concatenate([web, top, bottom])], [])) == 1


def test_girders_are_not_cut_where_they_end_on_a_cap_or_pass_high_above_it():
    # one girder ending on a cap at each end: nothing to cut
    g, _ = _girder_line([0.0, 12.0])
    caps = [box([-0.6, -3, 4], [0.6, 3, 5], 800), box([11.4, -3, 4], [12.6, 3, 5], 800)]
    assert len(split_girder_groups(g, caps)) == 1
    # a cap 6 m below a girder that passes over it (another structure): not its support
    low = [box([5.4, -3, -2], [6.6, 3, -1], 800)]
    assert len(split_girder_groups(g, low)) == 1
    # beside the girder, not under it
    aside = [box([5.4, 2, 4], [6.6, 6, 5], 800)]
    assert len(split_girder_groups(g, aside)) == 1
    # under its middle: cut at the cap's middle when no joint shows
    mid = [box([5.4, -3, 4], [6.6, 3, 5], 800)]
    pieces = split_girder_groups(g, mid)
    assert len(pieces) == 2
    np.testing.assert_allclose(sorted(p[:, 0].max() for p in pieces)[0], 6.0, atol=0.03)


def test_labelled_fragments_join_their_neighbour_or_are_dropped_when_flat(tmp_path):
    slab = box([0, -4, 5], [40, 4, 5.6], 6000)
    piece = box([40.6, -1, 5], [41.0, 1, 5.6], 120)            # cut off by an occlusion, 0.6 m away
    flat = np.column_stack([RNG.uniform(50, 51, 60), RNG.uniform(0, 1, 60), np.full(60, 5.0)])
    piers = [box([x - 0.5, -0.5, 0], [x + 0.5, 0.5, 4.9], 3000) for x in (10.0, 30.0)]
    lone = box([20 - 0.3, 6, 0], [20 + 0.3, 6.6, 2], 100)      # small but a pier of its own, far
    xyz = np.concatenate([slab, piece, flat] + piers + [lone])
    cls = np.concatenate([np.full(6180, 1), np.full(6100, 2)])
    cs = load_clusters(write_las(tmp_path / "b.las", xyz, cls), labels="1=slab,2=pier", gap=0.3)
    slabs = cs.by_label("slab")
    assert len(slabs) == 1 and slabs[0].n_points == 6120       # the piece joined, the patch gone
    assert any("joined 1 fragment(s) (120 points)" in w for w in cs.warnings)
    assert any("dropped a fragment of 60 points" in w and "plane" in w for w in cs.warnings)
    assert sorted(c.n_points for c in cs.by_label("pier")) == [100, 3000, 3000]


def test_labelled_cloud_mapping_forms_and_unmapped_values(tmp_path):
    xyz, cls, _ = _three_pier_cloud()
    p = write_ply(tmp_path / "cloud.ply", xyz, fields={"scalar_Classification": cls.astype(np.float32)})
    js = tmp_path / "map.json"
    js.write_text(json.dumps({"1": "Deck", "2": "column"}))
    for labels in ("1=slab,2=pier", {1: "slab", 2: "pier"}, str(js), js):
        cs = load_clusters(p, labels=labels, gap=1.0)
        assert [c.name for c in cs] == ["slab_1", "pier_1", "pier_2", "pier_3"]
        # value 7 is not in the mapping: listed as skipped with its point count
        assert [(s.label, s.n_points) for s in cs.skipped] == [("scalar_Classification=7", 200)]


def test_labelled_cloud_named_field_and_npz(tmp_path):
    xyz, cls, _ = _three_pier_cloud()
    np.savez(tmp_path / "cloud.npz", points=xyz, segment=cls)
    cs = load_clusters(tmp_path / "cloud.npz", labels="2=pier", label_field="segment", gap=1.0)
    assert [c.name for c in cs] == ["pier_1", "pier_2", "pier_3"]


def test_labelled_text_cloud_with_label_names_needs_no_mapping(tmp_path):
    xyz, cls, _ = _three_pier_cloud()
    names = np.array(["x", "Slab", "pier", "x", "x", "x", "x", "abutment"])[cls]
    p = tmp_path / "cloud.txt"
    p.write_text("x y z label\n" + "\n".join(f"{float(a)!r} {float(b)!r} {float(c)!r} {n}"
                                            for (a, b, c), n in zip(xyz, names)) + "\n")
    cs = load_clusters(p, gap=1.0)
    assert [c.name for c in cs] == ["slab_1", "pier_1", "pier_2", "pier_3"]
    assert [s.label for s in cs.skipped] == ["abutment"]


def test_labelled_segmentation_works_on_arrays_in_memory():
    from bridgetwin_core.labelled import LabelledCloud, split_labelled
    xyz, cls, _ = _three_pier_cloud()
    cloud = LabelledCloud(xyz=xyz, fields={"classification": cls}, where="memory")
    seg = split_labelled(cloud, parse_label_mapping("1=slab,2=pier,7=abutment"), gap=1.0,
                         min_points=30)
    assert [c.name for c in seg.clusters] == ["slab_1", "pier_1", "pier_2", "pier_3"]
    assert sum(c.n_points for c in seg.clusters) == 4900
    assert [(s.label, s.n_points, s.source) for s in seg.skipped] == [
        ("abutment", 200, "memory [classification=7]")]
    assert seg.warnings == []


def test_labelled_cloud_in_two_files_segments_like_one(tmp_path):
    xyz, cls, _ = _three_pier_cloud()
    half = xyz[:, 0] < 20.0                          # the slab and a pier cut across the files
    one = load_clusters(write_las(tmp_path / "all.las", xyz, cls), labels="1=slab,2=pier", gap=1.0)
    two = load_clusters([write_las(tmp_path / "a.las", xyz[half], cls[half]),
                         write_las(tmp_path / "b.las", xyz[~half], cls[~half])],
                        labels="1=slab,2=pier", gap=1.0)
    assert [c.name for c in two] == [c.name for c in one]
    for a, b in zip(one, two):
        # the same points (LAS stores them to the mm), in either order
        np.testing.assert_allclose(np.sort(a.points, axis=0), np.sort(b.points, axis=0), atol=2e-3)
    assert "a.las; " in two.clusters[0].source


def test_small_components_dropped_with_warning_and_gap(tmp_path):
    xyz, cls, _ = _three_pier_cloud()
    stray = np.array([[200.0, 0, 0], [200.2, 0, 0], [200, 0.2, 0], [200, 0, 0.2]])  # a tetrahedron
    p = write_las(tmp_path / "c.las", np.concatenate([xyz, stray]), np.r_[cls, [2, 2, 2, 2]])
    cs = load_clusters(p, labels="1=slab,2=pier", gap=1.0)
    assert len(cs.by_label("pier")) == 3
    assert any("fewer than 30 points" in w and "pier" in w for w in cs.warnings)
    # a gap larger than the spacing of the piers joins them into one instance
    cs = load_clusters(p, labels="2=pier", gap=12.0, min_points=4)
    assert [c.n_points for c in cs.by_label("pier")] == [900, 4]


def test_connected_components_gap_semantics():
    a = box([0, 0, 0], [1, 1, 1], 500)
    b = a + [1.0 + 0.35 * 2 * np.sqrt(3) + 0.01, 0, 0]       # farther than 2*sqrt(3)*gap
    n, comp = connected_components(np.concatenate([a, b]), gap=0.35)
    assert n == 2 and len(set(comp[:500])) == 1 and len(set(comp[500:])) == 1
    c = a + [1.2, 0, 0]                                      # 0.2 m apart: closer than the gap
    n, _ = connected_components(np.concatenate([a, c]), gap=0.35)
    assert n == 1


def test_parse_label_mapping_forms():
    assert parse_label_mapping("1=slab, 2:pier;3=cap") == {1.0: "slab", 2.0: "pier", 3.0: "cap"}
    assert parse_label_mapping({"Slab": "slab"}) == {"slab": "slab"}
    assert parse_label_mapping(None) == {}


# --------------------------------------------------------------------------------------------------
# units and the origin shift
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("units", ["mm", "cm", "ft", "usft"])
def test_units_convert_to_metres(tmp_path, units):
    metres = box([0, 0, 0], [1.2, 1.2, 6.0])
    write_ply(tmp_path / "pier_1.ply", metres / UNITS[units])
    cs = load_clusters(tmp_path, units=units)
    np.testing.assert_allclose(cs.get("pier_1").points, metres, atol=1e-9)
    assert cs.units == units
    assert UNITS["usft"] == pytest.approx(1200 / 3937)


def test_origin_shift_preserves_georeferenced_coordinates(tmp_path):
    off = np.array([512345.678, 5012345.432, 0.0])
    slab = box([0, 0, 5], [30, 10, 5.5], 1000) + off
    pier = box([5, 4, 0], [6, 5, 5]) + off
    write_ply(tmp_path / "slab_1.ply", slab)
    write_las(tmp_path / "pier_1.las", pier, np.zeros(len(pier)), scale=0.0001)
    cs = load_clusters(tmp_path)
    o = cs.origin
    assert o[0] > 5e5 and o[1] > 5e6 and o[2] == 0           # z is small: not shifted
    assert np.all(o == np.round(o))                          # whole metres
    assert np.abs(cs.get("slab_1").points).max() < 100       # local coordinates are small
    np.testing.assert_allclose(cs.get("slab_1").points + o, slab, atol=1e-9)
    np.testing.assert_allclose(cs.get("pier_1").points + o, pier, atol=1e-3)  # LAS 0.1 mm scale
    assert any("local origin" in w for w in cs.warnings)
    text = format_cluster_table(cs)
    assert f"{o[0]:.3f}" in text and "global = local + origin" in text


def test_origin_shift_of_large_z_and_labelled_cloud(tmp_path):
    xyz, cls, _ = _three_pier_cloud()
    off = np.array([500000.0, 5000000.0, 20000.0])
    p = write_las(tmp_path / "geo.las", xyz + off, cls)
    cs = load_clusters(p, labels="1=slab,2=pier", gap=1.0)
    assert [c.name for c in cs] == ["slab_1", "pier_1", "pier_2", "pier_3"]
    assert cs.origin[2] != 0
    got = np.sort((cs.all_points() + cs.origin).round(3), axis=0)
    want = np.sort((xyz[cls <= 2] + off).round(3), axis=0)
    np.testing.assert_allclose(got, want, atol=1.5e-3)


# --------------------------------------------------------------------------------------------------
# inspect table and progress
# --------------------------------------------------------------------------------------------------

def test_format_cluster_table(tmp_path):
    write_ply(tmp_path / "slab_1.ply", box([0, 0, 5], [30, 10, 5.5], 500))
    write_ply(tmp_path / "pier_1.ply", box([5, 4, 0], [6, 5, 5]))
    pts = box([-1, 0, 0], [0, 10, 5], 100)
    pts[:1] = np.nan
    write_ply(tmp_path / "pier_2.ply", np.concatenate([box([15, 4, 0], [16, 5, 5], 400), pts[:1]]))
    write_ply(tmp_path / "abutment_w.ply", pts[1:])
    cs = load_clusters(tmp_path)
    text = format_cluster_table(cs)
    lines = text.splitlines()
    assert "label" in lines[1] and "extent x" in lines[1] and "centroid z" in lines[1]
    row = next(l for l in lines if l.startswith("slab"))
    assert "slab_1" in row and " 500 " in row
    slab = cs.get("slab_1")
    assert f"{slab.extent[0]:.3f}" in row and f"{slab.centroid[2]:.3f}" in row
    assert 29 < slab.extent[0] <= 30
    assert "origin shift: none" in text
    assert "abutment_w" in text and "99 points" in text
    assert "dropped 1 of 401 points with NaN" in text and "pier_2.ply" in text


def test_progress_is_called_per_file_and_can_cancel(tmp_path):
    for k in range(3):
        write_ply(tmp_path / f"pier_{k}.ply", box([3 * k, 0, 0], [3 * k + 1, 1, 5]))
    calls = []
    load_clusters(tmp_path, progress=lambda s, f: calls.append((s, f)))
    reading = [f for s, f in calls if s == "reading point clouds"]
    assert reading[0] == 0 and reading[-1] == 1 and len(reading) == 4
    assert reading == sorted(reading)

    def cancel(stage, fraction):
        if fraction > 0.5:
            raise Cancelled()

    with pytest.raises(Cancelled):
        load_clusters(tmp_path, progress=cancel)
