"""Pier cap fitting on synthetic scans of a box cap (top hidden by the deck, sides occluded)."""

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from bridgetwin_core.geometry import point_to_mesh_distance, sample_surface
from bridgetwin_core.mesh import extrusion_mesh
from bridgetwin_core.model import Extrusion, Profile

from bridgetwin_core.clusters import Cluster
from bridgetwin_core.errors import FitError
from bridgetwin_core.fit import fit_piercap
from clouds import box_cap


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


# ---- caps whose side elevation is not a rectangle -------------------------------------------------


def prism_cap(n, rng, elevation, *, width=1.6, grade=0.02, angle=np.radians(25.0),
              centre=(12.0, 4.0), sigma=0.0025, hidden_top=True, front_bands=None, shear=0.0,
              hidden_soffit=False, hidden_ends=False):
    """Points on a prism: the (along, z) ``elevation`` polygon swept across ``width`` (rising by
    ``grade`` and moving along by ``shear`` per m across: skewed ends).  The top faces (outward
    normal pointing up) are hidden when ``hidden_top``, the flat soffit (pointing down) when
    ``hidden_soffit``, the vertical end faces when ``hidden_ends``; ``front_bands`` =
    [(u0, u1), ...] keeps the front/back faces only there (girders hide the rest).  Returns
    (points, truth solid)."""
    ax = np.array([np.cos(angle), np.sin(angle)])
    nrm = np.array([ax[1], -ax[0]])
    poly = Polygon(elevation).buffer(0)
    ring = np.asarray(poly.exterior.coords)[:-1]
    if not Polygon(ring).exterior.is_ccw:
        ring = ring[::-1]
    truth = Extrusion(profile=Profile("polygon", points=ring), origin=np.array([*centre, 0.0]),
                      x_axis=np.array([*ax, 0.0]), z_axis=np.array([*nrm, 0.0]),
                      depth=width * np.sqrt(1 + grade ** 2 + shear ** 2),
                      direction=np.array([shear, grade, 1.0]) / np.sqrt(1 + grade ** 2 + shear ** 2))
    edges = np.roll(ring, -1, axis=0) - ring
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    outward = np.column_stack([edges[:, 1], -edges[:, 0]]) / lengths[:, None]
    keep = ~((hidden_top & (outward[:, 1] > 0.5)) | (hidden_soffit & (outward[:, 1] < -0.95))
             | (hidden_ends & (np.abs(outward[:, 0]) > 0.95)))
    face_area = poly.area
    areas = np.r_[lengths * width * keep, face_area, face_area]
    counts = np.round(n * areas / areas.sum()).astype(int)
    parts = []
    for i in np.flatnonzero(keep):
        t = rng.uniform(0, 1, counts[i])
        parts.append(np.column_stack([ring[i, 0] + t * edges[i, 0], ring[i, 1] + t * edges[i, 1],
                                      rng.uniform(0, width, counts[i])]))
    (x0, y0, x1, y1) = poly.bounds
    for side, m in ((0.0, counts[-2]), (width, counts[-1])):
        q = np.column_stack([rng.uniform(x0, x1, 3 * m), rng.uniform(y0, y1, 3 * m)])
        q = q[shapely.contains_xy(poly, q[:, 0], q[:, 1])][:m]
        if front_bands is not None:
            q = q[np.any([(q[:, 0] > a) & (q[:, 0] < b) for a, b in front_bands], axis=0)]
        parts.append(np.column_stack([q, np.full(len(q), side)]))
    uzw = np.vstack(parts)
    u, z, w = uzw[:, 0] + shear * uzw[:, 2], uzw[:, 1] + grade * uzw[:, 2], uzw[:, 2]
    xy = np.asarray(centre) + u[:, None] * ax + w[:, None] * nrm
    pts = np.column_stack([xy, z]) + rng.normal(0, sigma, (len(u), 3))
    return pts, truth


def mean_surface_distance(a: Extrusion, b: Extrusion, n=4000, seed=0) -> float:
    """Mean distance of points spread over the surface of ``a`` to the surface of ``b``."""
    va, fa = extrusion_mesh(a)
    vb, fb = extrusion_mesh(b)
    return float(point_to_mesh_distance(sample_surface(va, fa, n, seed=seed), vb, fb).mean())


def test_chamfered_cap_is_fitted_as_an_elevation_extrusion():
    rng = np.random.default_rng(11)
    L, zb, ch, drop = 10.0, 7.0, 0.8, 0.6
    top = lambda u: zb + 1.4 - 0.025 * u          # noqa: E731  sloped top (cross-fall)
    elev = [(-L / 2 + ch, zb), (L / 2 - ch, zb), (L / 2, zb + drop), (L / 2, top(L / 2)),
            (-L / 2, top(-L / 2)), (-L / 2, zb + drop)]
    pts, truth = prism_cap(40000, rng, elev)
    el = fit_piercap(Cluster("piercap", "cap", pts))
    pset = el.psets["Pset_PierCapProperties"]
    assert pset["ExtrusionMode"] == "elevation"
    assert pset["ElevationScore"] < pset["PlanScore"]
    assert pset["Width"] == pytest.approx(1.6, abs=0.01)
    assert pset["Length"] == pytest.approx(L, abs=0.03)
    assert pset["SweepGrade"] == pytest.approx(0.02, abs=0.004)
    assert pset["TopSlope"] == pytest.approx(0.025, abs=0.005) or \
        pset["TopSlope"] == pytest.approx(-0.025, abs=0.005)
    sol = el.solids[0]
    assert abs(np.dot(sol.z_axis, [0, 0, 1])) < 1e-9          # swept horizontally
    fit_to_truth = mean_surface_distance(sol, truth)
    truth_to_fit = mean_surface_distance(truth, sol, seed=1)
    assert fit_to_truth < 0.01 and truth_to_fit < 0.01
    # the paper's plan extrusion cannot follow the chamfers: clearly worse on the same points
    assert pset["PlanScore"] > 1.5 * pset["ElevationScore"]
    assert pset["Volume"] == pytest.approx(Polygon(elev).area * 1.6, rel=0.03)


def test_diaphragm_wall_between_girders():
    rng = np.random.default_rng(12)
    L, depth = 10.0, 1.2
    bot = lambda u: 7.0 + 0.025 * u               # noqa: E731  parallel to the deck cross-fall
    elev = [(-L / 2, bot(-L / 2)), (L / 2, bot(L / 2)), (L / 2, bot(L / 2) + depth),
            (-L / 2, bot(-L / 2) + depth)]
    bands = [(-L / 2, -4.4), (-3.6, -2.4), (-1.6, -0.4), (0.4, 1.6), (2.4, 3.6), (4.4, L / 2)]
    pts, truth = prism_cap(30000, rng, elev, width=1.4, grade=-0.015, front_bands=bands)
    el = fit_piercap(Cluster("piercap", "diaphragm", pts))
    pset = el.psets["Pset_PierCapProperties"]
    assert pset["ExtrusionMode"] == "elevation"
    assert pset["Width"] == pytest.approx(1.4, abs=0.01)
    sol = el.solids[0]
    assert mean_surface_distance(sol, truth) < 0.012
    assert mean_surface_distance(truth, sol, seed=1) < 0.012


def test_rectangular_elevation_keeps_the_plan_extrusion():
    rng = np.random.default_rng(13)
    elev = [(-4.0, 8.0), (4.0, 8.0), (4.0, 9.5), (-4.0, 9.5)]
    pts, truth = prism_cap(40000, rng, elev, width=2.0, grade=0.0)
    el = fit_piercap(Cluster("piercap", "box", pts))
    pset = el.psets["Pset_PierCapProperties"]
    assert pset["ExtrusionMode"] == "plan"
    assert np.allclose(el.solids[0].z_axis, [0, 0, 1])
    assert pset["Area"] == pytest.approx(16.0, rel=0.02)
    assert mean_surface_distance(el.solids[0], truth) < 0.008


def test_prism_score_matches_the_mesh_distance():
    """The exact prism score (no mesh) equals the mean mesh distance of the same plan solid."""
    import shapely
    from bridgetwin_core.geometry import point_to_mesh_distance
    from bridgetwin_core.fit.piercap import _prism_score
    from bridgetwin_core.mesh import extrusion_mesh
    from bridgetwin_core.model import Extrusion, Profile
    ring = np.array([[0, 0], [4, 0], [4, 1], [2, 1.5], [0, 1]], dtype=float)
    solid = Extrusion(profile=Profile("polygon", points=ring), origin=np.array([0.0, 0.0, 1.0]),
                      x_axis=np.array([1.0, 0.0, 0.0]), z_axis=np.array([0.0, 0.0, 1.0]), depth=2.0)
    rng = np.random.default_rng(3)
    pts = rng.uniform([-0.5, -0.5, 0.5], [4.5, 2.0, 3.5], size=(2000, 3))
    V, F = extrusion_mesh(solid)
    want = float(np.mean(point_to_mesh_distance(pts, V, F, max_distance=1.0)))
    got = _prism_score(shapely.Polygon(ring), 1.0, 3.0, pts, n=len(pts))
    assert abs(got - want) < 1e-9


# ---- the hidden top: girders on bearings over the cap, or an integral crosshead -------------------


def girders_across(rng, centre, angle, offsets, bottom, *, depth=1.0, flange=0.6, reach=3.0,
                   sigma=0.003, n=3000):
    """Points on the webs (vertical side faces) of girders crossing a cap at right angles: one
    girder per along-cap offset in ``offsets``, its bottom at ``bottom`` (m), running ``reach``
    either side of the cap's axis (their bottoms over the cap are hidden by it)."""
    ax = np.array([np.cos(angle), np.sin(angle)])
    nrm = np.array([-ax[1], ax[0]])
    parts = []
    for off in offsets:
        for side in (-0.5, 0.5):
            w = rng.uniform(-reach, reach, n)
            z = rng.uniform(bottom, bottom + depth, n)
            xy = np.asarray(centre) + (off + side * flange) * ax + w[:, None] * nrm
            parts.append(np.column_stack([xy, z]))
    pts = np.vstack(parts)
    return pts + rng.normal(0, sigma, pts.shape)


def test_girders_on_bearings_keep_the_cap_top_under_them():
    """A deck soffit just above the scanned sides is the top of an integral crosshead only: with
    girders bearing on the cap, its top stays where its sides end, under the girders' bottoms."""
    rng = np.random.default_rng(21)
    pts, _ = box_cap(60000, rng)                       # bottom 8.0, top 9.5 (hidden)
    girders = girders_across(rng, (20.0, -3.0), np.radians(30.0), [-3.0, -1.0, 1.0, 3.0], 9.58)
    cap = Cluster("piercap", "cap", pts)
    on = fit_piercap(cap, ceiling=9.62, girders=girders).psets["Pset_PierCapProperties"]
    assert on["GirdersOnCap"] is True and on["TopSource"] != "deck_soffit"
    assert on["TopElevation"] == pytest.approx(9.5, abs=0.015)
    assert on["BearingGap"] == pytest.approx(0.08, abs=0.02)
    # the same cap without girders on it (an integral crosshead): the soffit is its top
    alone = fit_piercap(cap, ceiling=9.62).psets["Pset_PierCapProperties"]
    assert alone["GirdersOnCap"] is False and alone["TopSource"] == "deck_soffit"
    assert alone["TopElevation"] == pytest.approx(9.62, abs=1e-9)
    assert np.isnan(alone["BearingGap"])


def test_girder_ends_against_a_diaphragm_are_not_on_it():
    """Girders ending against a diaphragm's faces reach below its top beside it: no seat."""
    from bridgetwin_core.fit.piercap import _seat
    rng = np.random.default_rng(22)
    pts, _ = box_cap(40000, rng, faces=("bottom", "x-", "x+", "y-", "y+"))
    # girder end faces 1 cm off the cap's long faces, over the cap's full height
    ax = np.array([np.cos(np.radians(30.0)), np.sin(np.radians(30.0))])
    nrm = np.array([-ax[1], ax[0]])
    ends = []
    for off in (-3.0, -1.0, 1.0, 3.0):
        for s in (-1.01, 1.01):
            m = 400
            xy = np.array([20.0, -3.0]) + rng.uniform(off - 0.3, off + 0.3, m)[:, None] * ax + s * nrm
            ends.append(np.column_stack([xy, rng.uniform(8.0, 9.5, m)]))
    assert _seat(np.vstack(ends), pts) is None
    assert _seat(girders_across(rng, (20.0, -3.0), np.radians(30.0), [-3.0, 3.0], 9.58), pts) is not None


def test_integral_crosshead_follows_the_soffit():
    """A sloped cap whose sides are scanned up to the deck between girder ends: no girder on
    it, so its top is the deck soffit (given as a function of plan position)."""
    rng = np.random.default_rng(23)
    L, zb = 10.0, 7.0
    top = lambda u: zb + 1.2 + 0.03 * u           # noqa: E731  the soffit's cross-fall
    elev = [(-L / 2 + 0.4, zb), (L / 2 - 0.4, zb), (L / 2, zb + 0.4), (L / 2, top(L / 2)),
            (-L / 2, top(-L / 2)), (-L / 2, zb + 0.4)]
    bands = [(-L / 2, -4.4), (-3.6, -2.4), (-1.6, -0.4), (0.4, 1.6), (2.4, 3.6), (4.4, L / 2)]
    angle, centre, grade = np.radians(25.0), np.array([12.0, 4.0]), 0.02
    pts, truth = prism_cap(40000, rng, elev, grade=grade, front_bands=bands, angle=angle,
                           centre=tuple(centre))
    # the shadow of the girder ends: the top 25 cm of the sides only between them
    ax = np.array([np.cos(angle), np.sin(angle)])
    nrm = np.array([ax[1], -ax[0]])
    u = (pts[:, :2] - centre) @ ax
    w = (pts[:, :2] - centre) @ nrm
    high = pts[:, 2] - grade * w > top(u) - 0.25
    keep = ~high | np.any([(u > a) & (u < b) for a, b in bands], axis=0)
    pts = pts[keep]

    def soffit(xy):
        rel = np.asarray(xy)[:, :2] - centre
        return top(rel @ ax) + grade * (rel @ nrm)

    el = fit_piercap(Cluster("piercap", "crosshead", pts), soffit=soffit)
    pset = el.psets["Pset_PierCapProperties"]
    assert pset["ExtrusionMode"] == "elevation" and pset["TopSource"] == "deck_soffit"
    assert mean_surface_distance(el.solids[0], truth) < 0.006


def test_envelope_line_ignores_strays_and_shadowed_bins():
    from bridgetwin_core.fit.piercap import _line_fit
    x = np.linspace(-5, 5, 40)
    y = 9.0 + 0.04 * x
    y[[3, 17]] += 1.4                              # mixed pixels far above
    y[[8, 9, 10, 25, 26, 30]] -= np.array([0.02, 0.5, 0.8, 0.3, 0.01, 0.6])   # shadowed bins
    c = _line_fit(x, y, keep_below=0.03)
    assert c[0] == pytest.approx(9.0, abs=0.003) and c[1] == pytest.approx(0.04, abs=0.001)


# ---- the sweep along the deck, sparse lower and upper edges, strays under the soffit -------------


def deck_direction(angle, shear, grade):
    """The 3D direction of a deck whose plan tangent makes ends sheared by ``shear`` (du/dw) on
    a cap along ``angle`` and whose grade rises ``grade`` per m across the cap."""
    ax = np.array([np.cos(angle), np.sin(angle)])
    nrm = np.array([ax[1], -ax[0]])
    d = np.r_[shear * ax + nrm, grade]
    return d / np.linalg.norm(d)


def test_skewed_cap_with_hidden_ends_and_soffit_sweeps_along_the_deck():
    """A skewed dropped-end cap scanned sparsely on its long faces and drops only (its top hidden
    by the girders, its flat soffit and end faces not scanned): its ends run with the deck and
    its soffit with the deck's grade, which the points do not contradict."""
    rng = np.random.default_rng(31)
    angle, shear, grade = np.radians(25.0), 0.45, 0.035
    elev = [(-4.0, 7.0), (4.0, 7.0), (5.0, 7.6), (5.0, 8.4), (-5.0, 8.4), (-5.0, 7.6)]
    pts, truth = prism_cap(4000, rng, elev, width=1.8, grade=grade, angle=angle, shear=shear,
                           hidden_soffit=True, hidden_ends=True, sigma=0.003)
    cap = Cluster("piercap", "skewed", pts)
    el = fit_piercap(cap, deck_direction=deck_direction(angle, shear, grade))
    pset = el.psets["Pset_PierCapProperties"]
    assert pset["ExtrusionMode"] == "elevation"
    assert pset["SweepGrade"] == pytest.approx(grade, abs=0.003)
    d = el.solids[0].rotation @ el.solids[0].direction
    want = truth.rotation @ truth.direction
    assert abs(float(d @ want)) > np.cos(np.radians(0.5))
    # (its own estimates of the shear and grade from these points: ~8 mm)
    assert mean_surface_distance(el.solids[0], truth) < 0.006
    assert mean_surface_distance(truth, el.solids[0], seed=1) < 0.006


def test_a_square_cap_keeps_its_own_sweep_under_a_skewed_deck():
    """The deck's direction is a default, not a rule: a cap with square ends and a level soffit
    (both scanned) under a skewed, graded deck keeps them."""
    rng = np.random.default_rng(32)
    angle = np.radians(25.0)
    elev = [(-5.0, 7.0), (4.6, 7.0), (5.0, 7.4), (5.0, 8.4), (-5.0, 8.4)]
    pts, truth = prism_cap(20000, rng, elev, width=1.8, grade=0.0, angle=angle)
    el = fit_piercap(Cluster("piercap", "square", pts), deck_direction=deck_direction(angle, 0.5, 0.04))
    pset = el.psets["Pset_PierCapProperties"]
    assert pset["ExtrusionMode"] == "elevation"
    assert abs(pset["SweepGrade"]) < 0.004
    d = el.solids[0].rotation @ el.solids[0].direction
    assert abs(float(d @ (truth.rotation @ truth.direction))) > np.cos(np.radians(1.0))
    assert mean_surface_distance(el.solids[0], truth) < 0.006


def test_strays_under_the_soffit_do_not_hang_the_outline():
    """A few mixed pixels centimetres under a scanned soffit: the outline keeps to the soffit."""
    rng = np.random.default_rng(33)
    elev = [(-5.0, 7.0), (4.4, 7.0), (5.0, 7.5), (5.0, 8.4), (-5.0, 8.4)]
    pts, truth = prism_cap(30000, rng, elev, width=1.6, grade=0.0)
    ax = np.array([np.cos(np.radians(25.0)), np.sin(np.radians(25.0))])
    nrm = np.array([ax[1], -ax[0]])
    m = 6
    strays = np.column_stack([np.array([12.0, 4.0]) + rng.uniform(-3, 3, m)[:, None] * ax
                              + rng.uniform(0.2, 1.4, m)[:, None] * nrm, 7.0 - rng.uniform(0.03, 0.05, m)])
    el = fit_piercap(Cluster("piercap", "strays", np.vstack([pts, strays])))
    pset = el.psets["Pset_PierCapProperties"]
    assert pset["ExtrusionMode"] == "elevation"
    assert pset["BottomElevation"] == pytest.approx(7.0, abs=0.006)
    assert mean_surface_distance(el.solids[0], truth) < 0.004


def test_girders_framing_into_a_diaphragm_make_the_soffit_its_top():
    """A diaphragm between girder ends, its sides scanned only up to 30 cm under the deck: the
    girders reach down beside it (they frame into it, not onto it), so its top is the deck
    soffit; without them the scan's end of its sides is all there is."""
    rng = np.random.default_rng(34)
    angle, centre, L, zb, depth = np.radians(25.0), np.array([12.0, 4.0]), 10.0, 7.0, 1.4
    elev = [(-L / 2, zb), (L / 2, zb), (L / 2, zb + depth), (-L / 2, zb + depth)]
    pts, truth = prism_cap(20000, rng, elev, width=1.4, grade=0.0, angle=angle, centre=tuple(centre))
    pts = pts[pts[:, 2] < zb + depth - 0.3]
    ax = np.array([np.cos(angle), np.sin(angle)])
    nrm = np.array([ax[1], -ax[0]])
    ends = []
    for off in (-3.0, -1.0, 1.0, 3.0):
        for w in (-0.02, 1.42):                   # girder end faces against both long faces
            m = 300
            xy = centre + rng.uniform(off - 0.3, off + 0.3, m)[:, None] * ax + w * nrm
            ends.append(np.column_stack([xy, rng.uniform(zb, zb + depth, m)]))
    girders = np.vstack(ends)

    def soffit(xy):
        return np.full(len(xy), zb + depth)

    cap = Cluster("piercap", "diaphragm", pts)
    alone = fit_piercap(cap, soffit=soffit, ceiling=zb + depth).psets["Pset_PierCapProperties"]
    assert alone["TopSource"] != "deck_soffit" and alone["TopElevation"] < zb + depth - 0.2
    el = fit_piercap(cap, soffit=soffit, ceiling=zb + depth, girders=girders)
    pset = el.psets["Pset_PierCapProperties"]
    assert pset["GirdersOnCap"] is False and pset["TopSource"] == "deck_soffit"
    assert pset["TopElevation"] == pytest.approx(zb + depth, abs=0.01)
    assert mean_surface_distance(el.solids[0], truth) < 0.006



def test_unscanned_soffit_under_ragged_side_edges_takes_the_deck_grade():
    """A long chamfered cap whose soffit and end faces were not scanned, and whose side faces thin
    out raggedly towards their lower edges (shadowed by the columns and the ground): the soffit
    picks scatter centimetres about any plane, so their own grade across the width is noise and
    does not contradict the deck's grade, which the sweep takes (random-s25 piercap_4: its own
    -0.025 against the deck's -0.008, 13 mm)."""
    from bridgetwin_core.fit.piercap import _face_position, _sweep
    angle, shear, grade = np.radians(30.0), 0.6, -0.008
    elev = [(-9.2, 8.3), (-9.4, 8.1), (9.4, 8.1), (9.6, 8.3), (9.6, 10.2), (-9.4, 9.5)]
    ax = np.array([np.cos(angle), np.sin(angle)])
    nrm = np.array([ax[1], -ax[0]])
    for seed in (51, 52):
        rng = np.random.default_rng(seed)
        pts, _ = prism_cap(6000, rng, elev, width=1.56, grade=grade, angle=angle, shear=shear,
                           hidden_soffit=True, hidden_ends=True, sigma=0.003)
        # the lower 6-60 cm of the side faces scanned ever more sparsely towards the edge, unevenly
        # along the cap (in patches of 1 m)
        u = (pts[:, :2] - np.array([12.0, 4.0])) @ ax
        h = pts[:, 2] - 8.1
        reach = 0.6 * rng.uniform(0.1, 1.0, 40)[np.clip(((u + 20) // 1).astype(int), 0, 39)]
        pts = pts[(h > reach) | (rng.uniform(0, 1, len(pts)) < 0.05 * h / reach)]
        centre = pts[:, :2].mean(axis=0)
        rel = pts[:, :2] - centre
        w0, w1 = _face_position(rel @ nrm, "low"), _face_position(rel @ nrm, "high")
        su, sz = _sweep(deck_direction(angle, shear, grade), ax, nrm, rel, pts, centre, w0, w1 - w0,
                        float(np.ptp(rel @ ax)))
        assert sz == pytest.approx(grade, abs=0.002), seed


def test_level_bottom_cap_under_a_cross_fall_keeps_its_sloped_top():
    """A cap with a level soffit whose hidden top follows the deck's cross-fall, under girders on
    bearings that step down with it: every point lies as near a level plan prism (its side faces
    reach where the sides were scanned) as the elevation, so the scores tie; the top line's rise
    makes the elevation the fit, and a level top would clear the lowest girder, not the 2nd
    percentile of all the girder points (those of the high girders)."""
    from bridgetwin_core.fit.piercap import _seat_floor
    rng = np.random.default_rng(31)
    L, zb, slope = 8.0, 6.0, -0.04
    top = lambda u: zb + 1.5 + slope * u            # noqa: E731
    elev = [(-L / 2, zb), (L / 2, zb), (L / 2, top(L / 2)), (-L / 2, top(-L / 2))]
    angle = np.radians(25.0)
    pts, truth = prism_cap(40000, rng, elev, width=1.6, grade=0.0, angle=angle)
    ax = np.array([np.cos(angle), np.sin(angle)])
    centre = np.array([12.0, 4.0]) + 0.8 * np.array([ax[1], -ax[0]])   # the cap's plan centre
    girders = np.vstack([girders_across(rng, centre, angle, [off], top(off) + 0.1, n=1500 if off > 0 else 4500)
                         for off in (-3.0, -1.0, 1.0, 3.0)])
    el = fit_piercap(Cluster("piercap", "cap", pts), girders=girders)
    pset = el.psets["Pset_PierCapProperties"]
    assert pset["GirdersOnCap"] is True
    assert pset["ExtrusionMode"] == "elevation"
    assert pset["TopSlope"] == pytest.approx(slope, abs=0.01) or pset["TopSlope"] == pytest.approx(-slope, abs=0.01)
    assert mean_surface_distance(el.solids[0], truth) < 0.01
    assert mean_surface_distance(truth, el.solids[0], seed=1) < 0.01
    # the girders' webs reach 1 m up from their bottoms: the floor is the lowest girder's bottom
    assert _seat_floor(girders) == pytest.approx(top(3.0) + 0.1, abs=0.02)
    assert np.percentile(girders[:, 2], 2) > top(3.0) + 0.2
