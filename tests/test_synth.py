"""Synthetic scanned bridges: files, truth meshes, scanner behaviour, determinism."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest
from scipy.spatial import cKDTree

from bridgetwin_core.catalogue import get_section
from bridgetwin_core.clusters import LABELS
from bridgetwin_core.errors import InputError
from bridgetwin_core.formats.ply import read_ply, read_ply_mesh
from bridgetwin_core.synth import PIER_CLASSES, build_bridge, generate, list_presets, scan
from bridgetwin_core.synth.geometry import Mesh

REQUIRED = {"mini", "slab-2span", "beam-slab", "curved", "skewed", "sparse-slab", "one-side-girders",
            "diaphragm", "georef", "mixed-piers", "large"}
OTHER_LABELS = {"abutment", "parapet"}


def _read_points(path) -> np.ndarray:
    return read_ply(path)[0]


@pytest.fixture(scope="module")
def mini_dir(mini_synth):
    return mini_synth.folder, mini_synth.meta, mini_synth.stages


@pytest.fixture(scope="module")
def mini_bridge():
    b = build_bridge("mini", 0)
    return b, scan(b)


# ----------------------------------------------------------------------------- presets

def test_presets_listed_with_short_names():
    presets = list_presets()
    names = {p.name for p in presets}
    assert REQUIRED <= names
    for p in presets:
        assert re.fullmatch(r"[a-z0-9]+(-[a-z0-9]+)*", p.name)
        assert p.kind in ("slab", "beam-slab") and p.points > 0 and p.description
    mini = next(p for p in presets if p.name == "mini")
    assert "test" in mini.description.lower() and mini.points <= 150_000
    assert next(p for p in presets if p.name == "large").points >= 3_000_000


def test_unknown_preset_lists_the_presets(tmp_path):
    with pytest.raises(InputError) as err:
        generate("no-such-bridge", tmp_path)
    assert "no-such-bridge" in str(err.value) and "mini" in str(err.value) and "georef" in str(err.value)
    with pytest.raises(InputError):
        build_bridge("Mini", 0)


def test_refuses_a_folder_with_foreign_ply_files(tmp_path):
    (tmp_path / "pier_9.ply").write_bytes(b"ply\n")
    with pytest.raises(InputError, match="already holds"):
        generate("mini", tmp_path)


# ----------------------------------------------------------------------------- files

def test_files_follow_the_folder_convention(mini_dir):
    out, meta, stages = mini_dir
    files = sorted(p.name for p in out.glob("*.ply"))
    assert files == sorted(c["file"] for c in meta["components"] if c["file"])
    for name in files:
        label = name.split("_", 1)[0]
        assert label in LABELS or label in OTHER_LABELS, name
    stems = {c["name"] for c in meta["components"]}
    assert {"slab_deck", "pier_1", "pier_2", "piercap_1", "girder_s1_g1", "girder_s2_g3",
            "abutment_1", "abutment_2"} <= stems
    for c in meta["components"]:
        assert re.fullmatch(r"[a-z]+_[a-z0-9_]+", c["name"])
        assert c["name"].split("_", 1)[0] == c["label"]
        assert (out / c["truth"]).is_file()
        if c["file"]:
            assert len(_read_points(out / c["file"])) == c["n_points"] > 0
    assert meta["n_points"] == sum(c["n_points"] for c in meta["components"])
    assert 60_000 <= meta["n_points"] <= 300_000
    assert any(s.startswith("scanning station") for s, _ in stages)
    assert json.loads((out / "metadata.json").read_text()) == meta


def test_truth_meshes_are_closed_and_match_the_metadata(mini_dir):
    out, meta, _ = mini_dir
    for c in meta["components"]:
        v, f = read_ply_mesh(out / c["truth"])
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert (counts == 2).all(), c["name"]
        mesh = Mesh(v, f)
        assert mesh.is_closed()
        assert mesh.volume == pytest.approx(c["truth_volume_m3"], rel=1e-6)


def test_scan_points_lie_on_their_truth_mesh(mini_dir):
    out, meta, _ = mini_dir
    rng = np.random.default_rng(1)
    for c in meta["components"]:
        if not c["file"]:
            continue
        pts = _read_points(out / c["file"])
        pts = pts[rng.choice(len(pts), min(len(pts), 3000), replace=False)]
        v, f = read_ply_mesh(out / c["truth"])
        d = _point_triangle_distance(pts, v[f])
        assert np.percentile(d, 95) < 0.01, c["name"]
        assert 0.0008 < np.median(d) < 0.004, c["name"]       # range noise of a few mm is there
        assert (d > 0.05).mean() < 0.03, c["name"]            # outliers (mixed, mislabelled) are few


def test_metadata_truths(mini_dir):
    _, meta, _ = mini_dir
    assert meta["preset"] == "mini" and meta["seed"] == 0 and meta["format"]
    comps = {c["name"]: c for c in meta["components"]}
    assert comps["pier_1"]["pier_class"] == "circular" and comps["pier_1"]["shape"] == "circular"
    assert comps["pier_2"]["pier_class"] == "quadrilateral" and comps["pier_2"]["shape"] == "rectangular"
    assert meta["pier_classes"] == {"pier_1": "circular", "pier_2": "quadrilateral"}
    sections = {c["section"] for c in meta["components"] if c["label"] == "girder"}
    assert sections == set(meta["girder_sections"]) == {"AASHTO Type I"}
    for s in sections:
        assert get_section(s).has_profile
    girders = [c for c in meta["components"] if c["label"] == "girder"]
    assert len(girders) == 6
    for g in girders:
        assert g["span_length"] == meta["span_lengths"][g["span"] - 1]
        assert 0.7 * g["span_length"] < g["length"] < g["span_length"]
    assert sum(meta["span_lengths"]) == pytest.approx(meta["alignment"]["length"])
    assert meta["alignment"]["type"] == "straight"
    slab = comps["slab_deck"]
    assert slab["alignment"] == meta["alignment"] and slab["span_lengths"] == meta["span_lengths"]
    assert "generation_s" in meta["timing"] and meta["timing"]["points_per_second"] > 0
    assert sum(c["n_mixed_pixels"] for c in meta["components"]) > 0
    assert sum(c["n_mislabelled"] for c in meta["components"]) > 0


def test_same_seed_same_files_other_seed_other_points(mini_dir, tmp_path):
    out, meta, _ = mini_dir
    again = generate("mini", tmp_path / "a", seed=0)
    for p in sorted(out.glob("*.ply")) + sorted((out / "truth").glob("*.ply")):
        q = tmp_path / "a" / p.relative_to(out)
        assert q.read_bytes() == p.read_bytes(), p.name
    strip = lambda m: {k: v for k, v in m.items() if k != "timing"}  # noqa: E731
    assert strip(again) == strip(meta)
    other = generate("mini", tmp_path / "b", seed=1)
    assert other["seed"] == 1 and strip(other) != strip(meta)
    a = _read_points(out / "pier_1.ply")
    b = _read_points(tmp_path / "b" / "pier_1.ply")
    assert a.shape != b.shape or not np.allclose(a, b)
    # regenerating into a synth folder replaces it
    generate("mini", tmp_path / "b", seed=0)
    assert (tmp_path / "b" / "pier_1.ply").read_bytes() == (out / "pier_1.ply").read_bytes()


# ----------------------------------------------------------------------------- scanner

def _first_hits(origin, dirs, tris):
    """Distance along each ray to the first truth triangle (Moller-Trumbore), inf if none."""
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    s = origin - tris[:, 0]
    q = np.cross(s, e1)
    out = np.full(len(dirs), np.inf)
    for i in range(0, len(dirs), 256):
        d = dirs[i:i + 256]
        p = np.cross(d[:, None, :], e2[None])
        det = np.einsum("ijk,jk->ij", p, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            u = np.einsum("jk,ijk->ij", s, p) * inv
            v = (d @ q.T) * inv
            t = (e2 * q).sum(1)[None, :] * inv
        hit = (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6)
        out[i:i + 256] = np.where(hit, t, np.inf).min(axis=1)
    return out


def test_scanner_sees_only_unoccluded_surfaces(mini_bridge):
    bridge, _ = mini_bridge
    truth = np.concatenate([c.mesh.triangles for c in bridge.components])
    rng = np.random.default_rng(3)
    for st in bridge.stations:
        one = dataclasses.replace(bridge, stations=[st])
        res = scan(one)
        pts = np.concatenate([p[~res.mixed[k]] for k, p in res.points.items()])
        pts = pts[rng.choice(len(pts), min(1500, len(pts)), replace=False)]
        d = pts - st.position
        r = np.linalg.norm(d, axis=1)
        hit = _first_hits(st.position, d / r[:, None], truth)
        blocked = hit < r - 0.03
        assert blocked.mean() < 0.01, st.name          # nearly every return is the first surface hit
        assert np.isfinite(hit).all()


def test_density_falls_with_range_and_range_is_limited(mini_bridge):
    bridge, _ = mini_bridge
    st = next(s for s in bridge.stations if s.kind == "under")
    res = scan(dataclasses.replace(bridge, stations=[st]))
    slab = res.points["slab_deck"]
    slab = slab[~res.mixed["slab_deck"]]
    r = np.linalg.norm(slab - st.position, axis=1)
    near = slab[r < 5.5]
    far = slab[(r > 7.0) & (r < 10.0)]
    assert len(near) > 200 and len(far) > 200
    # mean nearest-neighbour spacing grows with range (the angular grid)
    sp_near = cKDTree(near).query(near, k=2)[0][:, 1].mean()
    sp_far = cKDTree(far).query(far, k=2)[0][:, 1].mean()
    assert sp_far > 1.5 * sp_near
    short = dataclasses.replace(bridge, stations=[st],
                                spec=dataclasses.replace(bridge.spec, scan=dataclasses.replace(bridge.spec.scan, max_range=8.0)))
    res2 = scan(short)
    allp = np.concatenate([p[~res2.mixed[k]] for k, p in res2.points.items()])
    assert np.linalg.norm(allp - st.position, axis=1).max() < 8.05
    assert res2.n_points < res.n_points


def test_mixed_pixels_are_rare_and_between_surfaces(mini_bridge):
    bridge, res = mini_bridge
    n_mixed = sum(int(m.sum()) for m in res.mixed.values())
    assert 0 < n_mixed <= 0.003 * res.n_points
    n_wrong = sum(int(m.sum()) for m in res.mislabelled.values())
    assert 0 < n_wrong < 0.05 * res.n_points


# ----------------------------------------------------------------------------- every preset's geometry

def _point_triangle_distance(p, tris, chunk=400):
    """Exact distances from points (N, 3) to the nearest of triangles (M, 3, 3), vectorised."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    edges = [(a, b - a), (b, c - b), (c, a - c)]
    out = np.empty(len(p))
    for i in range(0, len(p), chunk):
        x = p[i:i + chunk, None, :]                           # (k, 1, 3)
        h = ((x - a) * n).sum(-1)                             # (k, M)
        proj = x - h[..., None] * n
        inside = np.ones(h.shape, dtype=bool)
        d = np.full(h.shape, np.inf)
        for u, e in edges:
            inside &= (np.cross(e, proj - u) * n).sum(-1) >= -1e-12
            t = np.clip(((x - u) * e).sum(-1) / (e * e).sum(-1), 0.0, 1.0)
            d = np.minimum(d, np.linalg.norm(x - (u + t[..., None] * e), axis=-1))
        d = np.where(inside, np.minimum(d, np.abs(h)), d)
        out[i:i + chunk] = d.min(axis=1)
    return out


def _top_face_points(mesh: Mesh) -> np.ndarray:
    """Every vertex, edge midpoint and centroid of a pier's upward faces (its top)."""
    tris = mesh.triangles[mesh.face_normals()[:, 2] > 0.3]
    w = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1], [1, 1, 1]], dtype=float)
    w /= w.sum(axis=1, keepdims=True)
    return np.einsum("bk,tkd->tbd", w, tris).reshape(-1, 3)


def _z_on_triangles(xy, tris):
    """Highest z of the triangles (M, 3, 3) straight above/below each xy (N, 2); nan where none."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    dx, dy = xy[:, None, 0] - a[:, 0], xy[:, None, 1] - a[:, 1]
    l1 = (dx * (c[:, 1] - a[:, 1]) - dy * (c[:, 0] - a[:, 0])) / det
    l2 = (dy * (b[:, 0] - a[:, 0]) - dx * (b[:, 1] - a[:, 1])) / det
    inside = (l1 >= -1e-9) & (l2 >= -1e-9) & (l1 + l2 <= 1 + 1e-9)
    z = a[:, 2] + l1 * (b[:, 2] - a[:, 2]) + l2 * (c[:, 2] - a[:, 2])
    top = np.where(inside, z, -np.inf).max(axis=1)
    return np.where(inside.any(axis=1), top, np.nan)


def _girder_end_rings(b, support: int) -> list:
    """(girder name, end-face vertices) of every girder ending at intermediate ``support``."""
    out = []
    for g in b.by_label("girder"):
        t = g.truth
        start, end = np.array(t["start_bottom_centre"]), np.array(t["end_bottom_centre"])
        axis = (end - start) * np.array([1.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        for p, sup in ((start, t["span"] - 1), (end, t["span"])):
            if sup == support:
                v = g.mesh.vertices
                out.append((g.name, v[np.abs((v - p) @ axis) < 1e-6]))
    return out


def test_piers_and_caps_that_do_not_fit_their_support_are_refused():
    from bridgetwin_core.synth.bridge import build
    from bridgetwin_core.synth.presets import preset_spec
    spec = preset_spec("skewed", np.random.default_rng(0))
    wide = dataclasses.replace(spec.supports[0].piers[0], width=7.5)     # corners reach the chamfer
    bad = dataclasses.replace(spec, supports=[dataclasses.replace(spec.supports[0], piers=[wide])])
    with pytest.raises(ValueError, match="pier_1"):
        build(bad)
    spec = preset_spec("mini", np.random.default_rng(0))
    short = dataclasses.replace(spec.supports[0], cap={**spec.supports[0].cap, "length": 4.0})
    with pytest.raises(ValueError, match="piercap_1"):
        build(dataclasses.replace(spec, supports=[short]))


@pytest.mark.parametrize("name", sorted(REQUIRED))
def test_every_preset_builds_closed_touching_components(name):
    b = build_bridge(name, 0)
    names = [c.name for c in b.components]
    assert len(names) == len(set(names))
    for c in b.components:
        assert c.mesh.is_closed() and c.mesh.volume > 0, c.name
        assert c.name.split("_", 1)[0] == c.label
    labels = {c.label for c in b.components}
    assert {"slab", "pier"} <= labels
    piers = b.by_label("pier")
    for p in piers:
        assert PIER_CLASSES[p.truth["shape"]] == p.truth["pier_class"]
    supports = b.by_label("slab") + b.by_label("piercap")
    support_tris = np.concatenate([c.mesh.triangles for c in supports])
    for p in piers:                     # the pier's whole top lies on the slab, cap or diaphragm soffit
        top = _top_face_points(p.mesh)
        lo, hi = top.min(axis=0) - 0.5, top.max(axis=0) + 0.5
        near = support_tris[((support_tris.max(axis=1) >= lo) & (support_tris.min(axis=1) <= hi)).all(axis=1)]
        d = _point_triangle_distance(top, near)
        assert d.max() < 0.002, (p.name, float(d.max()))
    if b.spec.kind == "beam-slab":
        assert "girder" in labels and "piercap" in labels
        slab_tris = b.component("slab_deck").mesh.triangles
        for g in b.by_label("girder")[:4]:
            get_section(g.truth["section"])
            v = g.mesh.vertices
            s, n = b.alignment.station_offset(v[:, :2])
            soffit = b.alignment.top_z(s, n) - b.spec.slab_thickness
            assert (v[:, 2] <= soffit + 1e-3).all(), g.name            # no intersection with the slab
            assert _point_triangle_distance(v[v[:, 2] > v[:, 2].max() - 0.05], slab_tris).min() < 0.002
    for cap in b.by_label("piercap"):   # girders sit on caps a bearing gap up, or end on diaphragm faces
        ends = _girder_end_rings(b, cap.truth["support"])
        assert ends, cap.name
        if cap.truth["type"] == "cap":
            cap_top = cap.mesh.triangles[cap.mesh.face_normals()[:, 2] > 0.5]
            for g, ring in ends:
                low = ring[ring[:, 2] < ring[:, 2].min() + 0.02]          # bottom flange corners
                gap = low[:, 2] - _z_on_triangles(low[:, :2], cap_top)
                assert np.isfinite(gap).all(), (g, cap.name)           # over the cap, not past its end
                assert (gap > b.spec.bearing_gap - 0.001).all() and (gap < b.spec.bearing_gap + 0.04).all(), g
        else:
            for g, ring in ends:
                assert _point_triangle_distance(ring, cap.mesh.triangles).max() < 0.002, (g, cap.name)
    if name == "georef":
        assert b.origin[0] > 1e5 and b.origin[1] > 1e6
        assert 100 < b.origin[2] + b.alignment.z0 < 140
    if name == "curved":
        assert 150 <= abs(b.alignment.radius) <= 300 and b.alignment.has_vertical_curve
        assert b.alignment.cross_slope != 0
    if name == "skewed":
        assert 25 <= b.spec.skew_deg <= 35 and {p.truth["shape"] for p in piers} == {"wall"}
    if name == "mixed-piers":
        assert {"octagonal", "hammerhead", "tapered", "inclined", "rounded"} <= {p.truth["shape"] for p in piers}
    if name == "diaphragm":
        assert {c.truth["type"] for c in b.by_label("piercap")} == {"upstand_diaphragm"}
