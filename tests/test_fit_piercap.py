"""Pier cap fitting on synthetic scans of a box cap (top hidden by the deck, sides occluded)."""

import numpy as np
import pytest
from shapely.geometry import Polygon

from bridgetwin_core.clusters import Cluster
from bridgetwin_core.errors import FitError
from bridgetwin_core.fit import fit_piercap


def box_cap(n, rng, *, length=8.0, width=2.0, height=1.5, centre=(20.0, -3.0), bottom=8.0,
            angle=np.radians(30.0), sigma=0.003, faces=("bottom", "x-", "x+", "y-", "y+")):
    """Points on the faces of a rotated box; returns (points, plan polygon)."""
    hx, hy = length / 2, width / 2
    areas = {"bottom": length * width, "top": length * width, "x-": width * height,
             "x+": width * height, "y-": length * height, "y+": length * height}
    total = sum(areas[f] for f in faces)
    parts = []
    for f in faces:
        m = int(round(n * areas[f] / total))
        u = rng.uniform(-1, 1, m)
        v = rng.uniform(0, 1, m)
        if f in ("bottom", "top"):
            p = np.column_stack([u * hx, rng.uniform(-hy, hy, m), np.full(m, 0.0 if f == "bottom" else height)])
        elif f in ("x-", "x+"):
            p = np.column_stack([np.full(m, -hx if f == "x-" else hx), u * hy, v * height])
        else:
            p = np.column_stack([u * hx, np.full(m, -hy if f == "y-" else hy), v * height])
        parts.append(p)
    p = np.vstack(parts)
    c, s = np.cos(angle), np.sin(angle)
    xy = p[:, :2] @ np.array([[c, s], [-s, c]]) + centre
    pts = np.column_stack([xy, p[:, 2] + bottom]) + rng.normal(0, sigma, p.shape)
    corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]) @ np.array([[c, s], [-s, c]]) + centre
    return pts, Polygon(corners)


def test_box_cap_with_hidden_top():
    rng = np.random.default_rng(1)
    pts, plan = box_cap(80000, rng)
    el = fit_piercap(Cluster("piercap", "piercap_1", pts, "piercap_1.ply"))
    assert el.kind == "piercap" and el.name == "piercap_1" and len(el.solids) == 1
    pset = el.psets["Pset_PierCapProperties"]
    assert all(isinstance(v, (str, float, int, bool)) for v in pset.values())
    assert pset["Area"] == pytest.approx(plan.area, rel=0.02)
    assert pset["Height"] == pytest.approx(1.5, abs=0.02)
    assert pset["BottomElevation"] == pytest.approx(8.0, abs=0.005)
    assert pset["PointCount"] == len(pts)
    assert pset["OutlineSource"] == "side_faces"
    assert pset["BottomFaceScanned"] is True and pset["TopFaceScanned"] is False
    assert "piercap_top_not_scanned" in el.flags
    sol = el.solids[0]
    assert np.allclose(sol.z_axis, [0, 0, 1]) and np.allclose(sol.direction, [0, 0, 1])
    assert sol.depth == pytest.approx(pset["Height"])
    assert np.allclose(sol.rotation.T @ sol.rotation, np.eye(3))
    # the placed outline matches the plan polygon
    world = sol.to_world(np.column_stack([sol.profile.points, np.zeros(len(sol.profile.points))]))
    fitted = Polygon(world[:, :2])
    assert fitted.symmetric_difference(plan).area / plan.area < 0.02
    assert pset["Length"] == pytest.approx(8.0, abs=0.03)
    assert pset["Width"] == pytest.approx(2.0, abs=0.03)


def test_box_cap_with_top_and_missing_side():
    rng = np.random.default_rng(2)
    pts, plan = box_cap(60000, rng, faces=("bottom", "top", "x-", "y-", "y+"))
    el = fit_piercap(Cluster("piercap", "cap", pts))
    pset = el.psets["Pset_PierCapProperties"]
    assert pset["Area"] == pytest.approx(plan.area, rel=0.03)
    assert pset["Height"] == pytest.approx(1.5, abs=0.01)
    assert pset["TopFaceScanned"] is True
    sol = el.solids[0]
    world = sol.to_world(np.column_stack([sol.profile.points, np.zeros(len(sol.profile.points))]))
    assert Polygon(world[:, :2]).symmetric_difference(plan).area / plan.area < 0.03


def test_piercap_errors():
    rng = np.random.default_rng(3)
    with pytest.raises(FitError, match="too few"):
        fit_piercap(Cluster("piercap", "cap", rng.uniform(size=(5, 3)), "cap.ply"))
    flat = np.column_stack([rng.uniform(0, 5, 500), rng.uniform(0, 2, 500), np.zeros(500)])
    with pytest.raises(FitError, match="no height"):
        fit_piercap(Cluster("piercap", "cap", flat, "cap.ply"))
    line = np.column_stack([np.linspace(0, 5, 500), np.zeros(500), np.linspace(0, 1, 500)])
    with pytest.raises(FitError, match="cap"):
        fit_piercap(Cluster("piercap", "cap", line, "cap.ply"))
