"""The Blender add-on, with the real bpy module, on the "mini" synthetic bridge.

Every operator runs with EXEC_DEFAULT (what headless Blender and scripts run); the results are
checked against the core run directly on the same input.  bpy is imported once for this module
(tests/blender_env.py points BLENDER_USER_RESOURCES at a temporary folder first).
"""

from __future__ import annotations

import importlib
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import blender_env  # noqa: E402  (must come before bpy)

bpy = pytest.importorskip("bpy")

from bridgetwin_core.loading import load_clusters  # noqa: E402
from bridgetwin_core.params import TwinParameters, count_to_ui  # noqa: E402

REPO = blender_env.REPO


def _addon_module(name: str):
    return importlib.import_module(f"{blender_env.ADDON_MODULE}.{name}")


@pytest.fixture(scope="module")
def addon():
    return blender_env.enable_source_addon()


@pytest.fixture(scope="module")
def mini_clusters(mini):
    return load_clusters(str(mini))


@pytest.fixture(scope="module")
def mini_model(mini_clusters):
    from bridgetwin_core.fit import twin
    return twin(mini_clusters)


@pytest.fixture()
def fresh(addon):
    blender_env.reset_scene()
    return bpy.context.scene


def _objects(scene, role):
    return [o for o in scene.objects if o.get("bt_role") == role]


def _color(mesh, name):
    attr = mesh.color_attributes[name]
    out = np.empty(len(attr.data) * 4, dtype=np.float32)
    attr.data.foreach_get("color", out)
    return out.reshape(-1, 4)


def _float_attr(mesh, name):
    attr = mesh.attributes[name]
    out = np.empty(len(attr.data), dtype=np.float32)
    attr.data.foreach_get("value", out)
    return out


class _FakeLayout:
    """Records what a panel draws (UILayout cannot be made outside a running UI)."""

    def __init__(self, log):
        self.log, self.enabled, self.use_property_split = log, True, False

    def _child(self, *a, **k):
        return _FakeLayout(self.log)

    box = column = row = _child

    def label(self, text="", **k):
        self.log.append(text)

    def prop(self, data, name, **k):
        assert hasattr(data, name), name

    def operator(self, idname, **k):
        assert hasattr(getattr(bpy.ops, idname.split(".")[0]), idname.split(".")[1]), idname
        self.log.append(idname)
        return type("OpProps", (), {})()


def _draw_panel(context):
    log = []
    panel = type("P", (), {"layout": _FakeLayout(log)})()
    bpy.types.BRIDGETWIN_PT_main.draw(panel, context)
    return log


def _imported(scene, mini):
    bpy.ops.bridgetwin.import_clusters(directory=str(mini))
    return sorted(_objects(scene, "cluster"), key=lambda o: o["bt_index"])


# ------------------------------------------------------------------------------------------------

def test_parameter_properties_carry_the_core_defaults(addon, fresh):
    """The preferences and the scene settings are built from TwinParameters: same defaults,
    limits and help; a fresh scene twins with exactly the core's defaults."""
    from bridgetwin_core.params import spec
    prefs = bpy.context.preferences.addons[blender_env.ADDON_MODULE].preferences
    s = fresh.bridgetwin
    defaults = TwinParameters()
    for owner in (prefs, s):
        props = owner.bl_rna.properties
        for name in ("slices", "pier_slices", "girder_slices"):
            want = spec(TwinParameters, name)
            assert props[name].default == count_to_ui(getattr(defaults, name))   # None: 0
            assert (props[name].hard_min, props[name].soft_max) == (want.ui_min, want.ui_soft_max)
            assert want.help[1:] in props[name].description
        assert props["alpha_auto"].default is (defaults.max_edge is None)
        assert props["alpha"].name == spec(TwinParameters, "max_edge").label
    assert s.twin_parameters() == defaults
    s.slices = -3                                 # Blender clamps to the spec's minimum
    assert s.slices == spec(TwinParameters, "slices").ui_min == 0      # 0: from the data
    assert s.twin_parameters().slices is None
    chosen = TwinParameters(slices=700, pier_slices=9, girder_slices=11, max_edge=0.4)
    s.set_twin_parameters(chosen)
    assert s.twin_parameters() == chosen and not s.alpha_auto
    s.set_twin_parameters(defaults)
    assert s.twin_parameters() == defaults and s.alpha_auto


def test_registration_preferences_and_menus(addon):
    for op in ("import_clusters", "run_twinning", "show_slices", "c2c_colour_map", "export_ifc",
               "render_c2c", "label_colours"):
        assert hasattr(bpy.types, f"BRIDGETWIN_OT_{op}"), op
    assert hasattr(bpy.types, "BRIDGETWIN_PT_main")
    assert bpy.types.BRIDGETWIN_PT_main.bl_category == "BridgeTwin"
    prefs = bpy.context.preferences.addons[blender_env.ADDON_MODULE].preferences
    from bridgetwin_core.params import SCHEMA
    assert prefs.schema == SCHEMA
    ops = _addon_module("operators")
    assert ops.menu_import in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()
    assert ops.menu_export in bpy.types.TOPBAR_MT_file_export._dyn_ui_initialize()
    for cls in (bpy.types.BRIDGETWIN_OT_import_clusters, bpy.types.BRIDGETWIN_OT_run_twinning,
                bpy.types.BRIDGETWIN_OT_c2c_colour_map, bpy.types.BRIDGETWIN_OT_show_slices):
        assert {"REGISTER", "UNDO"} <= set(cls.bl_options)


def test_panel_draws_in_an_empty_scene(fresh):
    log = _draw_panel(bpy.context)
    assert "bridgetwin.import_clusters" in log and "bridgetwin.run_twinning" in log
    assert not any("C2C" in line for line in log)


def test_scene_settings_start_from_preferences(fresh, mini):
    prefs = bpy.context.preferences.addons[blender_env.ADDON_MODULE].preferences
    prefs.slices = 7
    try:
        bpy.ops.bridgetwin.import_clusters(directory=str(mini))
        assert fresh.bridgetwin.slices == 7
    finally:
        prefs.slices = count_to_ui(TwinParameters().slices)


def test_import_makes_one_coloured_object_per_cluster(fresh, mini, mini_clusters):
    objs = _imported(fresh, mini)
    cs = mini_clusters
    assert [o["bt_name"] for o in objs] == [c.name for c in cs.clusters]
    assert [o["bt_label"] for o in objs] == [c.label for c in cs.clusters]
    np.testing.assert_allclose(np.array(fresh["bt_origin"]), cs.origin)
    scene_mod = _addon_module("scene")
    for obj, cluster in zip(objs, cs.clusters):
        assert len(obj.data.vertices) == cluster.n_points
        # the stored float64 bits give back the loader's local coordinates exactly
        np.testing.assert_array_equal(scene_mod.object_points(obj), cluster.points)
        pos = np.empty(cluster.n_points * 3, dtype=np.float32)
        obj.data.attributes["position"].data.foreach_get("vector", pos)
        np.testing.assert_allclose(pos.reshape(-1, 3), cluster.points, rtol=0, atol=1e-3)
        shown = _color(obj.data, "bt_display")
        np.testing.assert_allclose(shown, np.broadcast_to(obj.color, shown.shape), atol=1e-6)
        assert any(m.type == 'NODES' and m.node_group.name == "BridgeTwin Points"
                   for m in obj.modifiers)
        assert obj.users_collection[0].name.endswith(" clusters")
    # a point the modeller moves in Edit Mode is read where it now is
    first = objs[0]
    first.data.vertices[0].co = (1.5, 2.5, 3.5)
    got = scene_mod.object_points(first)
    np.testing.assert_array_equal(got[0], [1.5, 2.5, 3.5])
    np.testing.assert_array_equal(got[1:], cs.clusters[0].points[1:])
    label_colours = {tuple(np.round(o.color[:3], 1)) for o in objs}
    assert len(label_colours) >= min(3, len({c.label for c in cs.clusters}))
    # the points are drawn: Geometry Nodes turn the mesh into a point cloud carrying the colours
    deps = bpy.context.evaluated_depsgraph_get()
    deps.update()
    evaluated = objs[0].evaluated_get(deps)
    if hasattr(evaluated, "evaluated_geometry"):     # not in bpy 4.2: it cannot look inside
        geom = evaluated.evaluated_geometry()
        assert geom.pointcloud is not None
        assert len(geom.pointcloud.points) == cs.clusters[0].n_points
        assert "bt_display" in [a.name for a in geom.pointcloud.attributes]


@pytest.mark.parametrize("case", ["missing", "empty"])
def test_import_errors_reach_the_user(fresh, tmp_path, case):
    target = tmp_path / ("nowhere" if case == "missing" else "empty")
    if case == "empty":
        target.mkdir()
    with pytest.raises(RuntimeError) as err:
        bpy.ops.bridgetwin.import_clusters(directory=str(target))
    text = str(err.value)
    assert str(target) in text
    assert ("no such" in text) if case == "missing" else ("empty" in text)
    assert "Traceback" not in text
    assert not _objects(fresh, "cluster")


def test_import_of_one_classified_las_with_a_label_mapping(fresh, mini_clusters, tmp_path):
    import laspy
    cs = mini_clusters
    code = {"slab": 1, "piercap": 2, "pier": 3, "girder": 4}
    xyz = np.concatenate([c.points for c in cs.clusters]) + cs.origin
    header = laspy.LasHeader(point_format=1, version="1.4")
    header.scales, header.offsets = [0.0005] * 3, np.floor(xyz.min(axis=0))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz.T
    las.classification = np.concatenate([np.full(c.n_points, code[c.label]) for c in cs.clusters])
    path = tmp_path / "scan.las"
    las.write(path)
    # numeric classes need the mapping: without it the modeller is told which values there are
    with pytest.raises(RuntimeError, match="classification") as err:
        bpy.ops.bridgetwin.import_clusters(filepath=str(path))
    assert "Traceback" not in str(err.value)
    bpy.ops.bridgetwin.import_clusters(filepath=str(path), labels="1=slab,2=piercap,3=pier,4=girder")
    objs = _objects(fresh, "cluster")
    got = sorted((o["bt_label"], len(o.data.vertices)) for o in objs)
    assert [lab for lab, _ in got] == sorted(c.label for c in cs.clusters)
    assert sum(n for _, n in got) == pytest.approx(cs.n_points, rel=0.002)   # strays dropped


def test_operators_without_input_report_errors(fresh, tmp_path):
    for call in (bpy.ops.bridgetwin.run_twinning, bpy.ops.bridgetwin.c2c_colour_map,
                 bpy.ops.bridgetwin.show_slices):
        with pytest.raises(RuntimeError, match="Error: "):
            call()
    with pytest.raises(RuntimeError, match="no imported clusters"):
        bpy.ops.bridgetwin.export_ifc(filepath=str(tmp_path / "x.ifc"))
    assert not (tmp_path / "x.ifc").exists()


def test_twin_builds_element_objects_and_nothing_fits_twice(fresh, mini, mini_model, tmp_path,
                                                            monkeypatch):
    import bridgetwin_core.fit as fit
    calls = []
    real = fit.twin
    monkeypatch.setattr(fit, "twin", lambda *a, **k: calls.append(1) or real(*a, **k))
    _imported(fresh, mini)
    bpy.ops.bridgetwin.run_twinning()
    assert len(calls) == 1
    elements = _objects(fresh, "element")
    model = mini_model
    assert len(elements) == sum(1 if e.body is not None else len(e.solids) for e in model.elements)
    by_name = {e.name: e for e in model.elements}
    for obj in elements:
        el = by_name[obj["bt_element"]]
        assert obj["ifc_class"] == el.ifc_class
        assert obj["ifc_predefined_type"] == el.predefined_type
        assert obj["bt_cluster"] == el.cluster
        assert obj.users_collection[0].name == el.name            # one collection per component
        assert len(obj.data.polygons) > 0
        if el.psets:
            assert set(obj["ifc_psets"].keys()) == set(el.psets)
    # meshes are the core's meshes (same volume up to float32)
    from bridgetwin_core.geometry import mesh_volume
    from bridgetwin_core.mesh import element_mesh
    meshes_mod = _addon_module("meshes")
    first = model.elements[0]
    objs = sorted((o for o in elements if o["bt_element"] == first.name), key=lambda o: o["bt_slice"])
    V, F = meshes_mod.world_triangles(objs)
    assert mesh_volume(V, F) == pytest.approx(mesh_volume(*element_mesh(first)), rel=1e-4)
    # export and a second run reuse the cached model
    bpy.ops.bridgetwin.export_ifc(filepath=str(tmp_path / "a.ifc"))
    bpy.ops.bridgetwin.run_twinning()
    assert len(calls) == 1
    # a changed parameter refits
    fresh.bridgetwin.slices = 5
    bpy.ops.bridgetwin.run_twinning()
    assert len(calls) == 2
    slab = [e for e in model.elements if e.kind == "slab"]
    if slab:
        assert len([o for o in _objects(fresh, "element") if o["bt_label"] == "slab"]) == len(slab)   # one loft each


def test_show_slices_toggles_outlines_and_colours(fresh, mini, mini_model):
    _imported(fresh, mini)
    bpy.ops.bridgetwin.run_twinning()
    bpy.ops.bridgetwin.show_slices()
    assert fresh.bridgetwin.show_slices
    outlines = _objects(fresh, "slice_outline")
    n_solids = sum(len(e.solids) for e in mini_model.elements)
    assert len(outlines) == n_solids
    assert all(o.type == 'CURVE' and len(o.data.splines) == 2 for o in outlines)
    sliced = max(mini_model.elements, key=lambda e: len(e.solids))
    objs = [o for o in _objects(fresh, "element") if o["bt_element"] == sliced.name]
    if len(objs) > 1:
        assert len({tuple(np.round(o.color[:3], 3)) for o in objs}) == len(objs)
    # an outline lies on its solid's profile: its first ring at the extrusion origin's plane
    ext = sliced.solids[0]
    o0 = next(o for o in outlines if o["bt_element"] == sliced.name and o["bt_slice"] == 0)
    co = np.empty(len(o0.data.splines[0].points) * 4, dtype=np.float32)
    o0.data.splines[0].points.foreach_get("co", co)
    ring = co.reshape(-1, 4)[:, :3]
    np.testing.assert_allclose((ring - ext.origin) @ ext.z_axis, 0, atol=1e-3)
    bpy.ops.bridgetwin.show_slices()
    assert not fresh.bridgetwin.show_slices
    assert not _objects(fresh, "slice_outline")


def test_c2c_colour_map(fresh, mini, mini_clusters, mini_model):
    from bridgetwin_core.evaluation import colour_ramp, point_to_mesh_distance
    from bridgetwin_core.mesh import element_mesh
    objs = _imported(fresh, mini)
    bpy.ops.bridgetwin.run_twinning()
    s = fresh.bridgetwin
    s.c2c_min, s.c2c_max = 0.0, 0.05
    bpy.ops.bridgetwin.c2c_colour_map()
    by_cluster = {e.cluster: e for e in mini_model.elements}
    all_d = []
    for obj, cluster in zip(objs, mini_clusters.clusters):
        d = _float_attr(obj.data, "bt_c2c")
        assert d.shape == (cluster.n_points,) and np.all(d >= 0)
        el = by_cluster.get(cluster.name)
        if el is not None:
            V, F = element_mesh(el)
            ref = point_to_mesh_distance(cluster.points, V, F)
            np.testing.assert_allclose(d, ref, atol=2e-4)
        rgb = _color(obj.data, "bt_display")[:, :3]
        np.testing.assert_allclose(rgb, colour_ramp(d, 0.0, 0.05), atol=1e-5)
        np.testing.assert_allclose(_color(obj.data, "bt_c2c_color")[:, :3], rgb, atol=1e-6)
        all_d.append(d)
    all_d = np.concatenate(all_d)
    stats = fresh["bt_c2c_stats"].to_dict()        # a copy: the operator replaces it
    r2m = stats["real_to_model"]
    assert r2m["n"] == len(all_d)
    assert r2m["mean"] == pytest.approx(float(all_d.mean()), rel=1e-4)
    assert r2m["pct_within"]["5cm"] == pytest.approx(100 * np.mean(all_d < 0.05), abs=1e-3)
    assert stats["model_to_real"]["n"] == len(all_d)
    assert stats["c2c"] == pytest.approx(max(r2m["mean"], stats["model_to_real"]["mean"]))
    assert 0 < r2m["mean"] < 0.1                               # the fit is close to the scan
    # recolour with a new range, without measuring again
    s.c2c_max = 0.5
    bpy.ops.bridgetwin.c2c_colour_map(recompute=False)
    d0 = _float_attr(objs[0].data, "bt_c2c")
    np.testing.assert_allclose(_color(objs[0].data, "bt_display")[:, :3],
                               colour_ramp(d0, 0.0, 0.5), atol=1e-5)
    s.c2c_min, s.c2c_max = 0.2, 0.1
    with pytest.raises(RuntimeError, match="C2C range"):
        bpy.ops.bridgetwin.c2c_colour_map()
    lines = _draw_panel(bpy.context)
    text = "\n".join(lines)
    # each figure named for what it is: no "C2C" that differs from `bridgetwin evaluate`'s
    assert "Real->model (exact):" in lines and "Model->real (nearest):" in lines
    assert f"  mean {r2m['mean'] * 100:.2f} cm" in lines
    assert f"  p99 {r2m['p99'] * 100:.2f} cm" in lines
    assert f"  beyond 1 m: {r2m['n_beyond_1m']:,} points" in lines and "5cm:" in text
    assert "Hausdorff" not in text and not any(line.startswith("C2C") for line in lines)
    bpy.ops.bridgetwin.label_colours()
    np.testing.assert_allclose(_color(objs[0].data, "bt_display"),
                               np.broadcast_to(objs[0].color, (len(d0), 4)), atol=1e-6)


def test_c2c_range_fits_the_data_and_the_legend_shows_it(fresh, mini):
    from bridgetwin_core.evaluation import colour_ramp
    legend = _addon_module("legend")
    objs = _imported(fresh, mini)
    bpy.ops.bridgetwin.run_twinning()
    s = fresh.bridgetwin
    assert s.c2c_auto_range and legend.shown(fresh) is None
    bpy.ops.bridgetwin.c2c_colour_map()
    d = np.concatenate([_float_attr(o.data, "bt_c2c") for o in objs]).astype(np.float64)
    p95 = np.percentile(d, 95)
    # 0 to the 95th percentile rounded up to 1, 2, 2.5 or 5 x 10^k: the colours spread
    assert s.c2c_min == 0.0 and p95 <= s.c2c_max * (1 + 1e-6) <= max(2 * p95, 0.001) * 1.001
    assert s.c2c_max == pytest.approx(legend.nice_ceiling(p95), rel=1e-6)
    assert np.median(d) / s.c2c_max > 0.05
    rgb = _color(objs[0].data, "bt_display")[:, :3]
    np.testing.assert_allclose(rgb, colour_ramp(_float_attr(objs[0].data, "bt_c2c"), 0.0, s.c2c_max),
                               atol=1e-5)
    # the legend: shown in the viewport overlay and named in the panel
    assert legend.shown(fresh) == pytest.approx((0.0, s.c2c_max))
    assert legend._handle is not None
    assert f"Colours: 0.0 to {s.c2c_max * 100:.1f} cm" in _draw_panel(bpy.context)
    pos, rgba, tris = legend.bar(10, 20, 100, 8, 0.0, s.c2c_max, n=8)
    assert pos.shape == (32, 2) and rgba.shape == (32, 4) and tris.shape == (16, 3)
    assert pos[:, 0].min() == 10 and pos[:, 0].max() == 110 and set(pos[:, 1]) == {20, 28}
    np.testing.assert_allclose(rgba[:, :3], colour_ramp((pos[:, 0] - 10) / 100 * s.c2c_max, 0.0,
                                                        s.c2c_max), atol=1e-6)
    # a range the modeller sets is kept
    s.c2c_max = 0.5
    assert not s.c2c_auto_range
    bpy.ops.bridgetwin.c2c_colour_map()
    assert s.c2c_max == pytest.approx(0.5)
    bpy.ops.bridgetwin.label_colours()
    assert legend.shown(fresh) is None
    assert not any(line.startswith("Colours:") for line in _draw_panel(bpy.context))


@pytest.mark.parametrize("x, want", [(0.0134, 0.02), (0.02, 0.02), (0.021, 0.025), (0.03, 0.05),
                                     (0.07, 0.1), (1.2, 2.0), (0.0004, 0.001), (float("nan"), 0.001)])
def test_nice_ceiling(addon, x, want):
    assert _addon_module("legend").nice_ceiling(x) == pytest.approx(want)


def test_hull_max_edge_shows_adaptive_until_one_is_chosen(fresh):
    s = fresh.bridgetwin
    assert s.alpha_auto and s.twin_parameters().max_edge is None
    lines = _draw_panel(bpy.context)
    assert "Hull max edge: adaptive" in lines
    s.alpha = 0.3                                 # e.g. the batch's --max-edge
    assert not s.alpha_auto and s.twin_parameters().max_edge == pytest.approx(0.3)
    assert "Hull max edge: adaptive" not in _draw_panel(bpy.context)
    s.alpha_auto = True
    assert s.twin_parameters().max_edge is None


#: The default 3D Viewport sidebar is 220 px wide (UI scale 1); panel and box margins leave about
#: 180 px for a label.  Labels are measured in the UI font at its default 11 pt.
LABEL_BUDGET_PX = 170


def test_panel_labels_fit_the_default_sidebar(fresh, mini):
    import blf
    big = {"n": 12_345_678, "mean": 12.3456, "median": 9.87, "p95": 75.8, "p99": 758.0,
           "max": 7580.0, "n_beyond_1m": 1_234_567,
           "pct_within": {"10cm": 100.0, "7.5cm": 100.0, "5cm": 100.0, "2.5cm": 100.0}}
    panel = _addon_module("panel")
    lines = panel.stats_lines({"real_to_model": big, "model_to_real": big}, (0.0, 2.5))
    _imported(fresh, mini)
    lines += _draw_panel(bpy.context)
    blf.size(0, 11)
    too_wide = [(t, blf.dimensions(0, t)[0]) for t in lines
                if blf.dimensions(0, t)[0] > LABEL_BUDGET_PX]
    assert not too_wide


def _ifc_products(path):
    import ifcopenshell
    f = ifcopenshell.open(str(path))
    rows = sorted((e.GlobalId, e.is_a(), e.Name or "") for e in f.by_type("IfcElement"))
    depths = sorted(s.Depth for s in f.by_type("IfcExtrudedAreaSolid"))
    return f.schema, rows, depths


def test_export_ifc_matches_the_command_line(fresh, mini, tmp_path):
    _imported(fresh, mini)
    bpy.ops.bridgetwin.run_twinning()
    ours = tmp_path / "addon.ifc"
    bpy.ops.bridgetwin.export_ifc(filepath=str(ours))
    cli = tmp_path / "cli.ifc"
    res = subprocess.run([sys.executable, "-m", "bridgetwin_core", "-q", "twin", str(mini),
                          "-o", str(cli)], capture_output=True, text=True, cwd=str(REPO))
    assert res.returncode == 0, res.stderr
    schema, rows, depths = _ifc_products(ours)
    schema_cli, rows_cli, depths_cli = _ifc_products(cli)
    assert schema == schema_cli and schema.startswith("IFC4X3")
    assert rows and rows == rows_cli                      # same elements, same GlobalIds
    assert depths == depths_cli
    # the IFC4 option
    ifc4 = tmp_path / "addon4.ifc"
    bpy.ops.bridgetwin.export_ifc(filepath=str(ifc4), schema="IFC4")
    assert _ifc_products(ifc4)[0] == "IFC4"


def _ifc_data(path) -> str:
    """The DATA section of an IFC file (the header holds the time it was written)."""
    text = Path(path).read_text()
    return text[text.index("DATA;"):]


def _ifc_points(path) -> np.ndarray:
    import ifcopenshell
    f = ifcopenshell.open(str(path))
    return np.array([p.Coordinates + (0.0,) * (3 - len(p.Coordinates))
                     for p in f.by_type("IfcCartesianPoint")])


def test_saved_file_exports_the_same_ifc_without_refitting(fresh, mini, mini_clusters, tmp_path,
                                                           monkeypatch):
    import bridgetwin_core.fit as fit
    calls = []
    real = fit.twin
    monkeypatch.setattr(fit, "twin", lambda *a, **k: calls.append(1) or real(*a, **k))
    _imported(fresh, mini)
    bpy.ops.bridgetwin.run_twinning()
    assert len(calls) == 1
    first = tmp_path / "first.ifc"
    bpy.ops.bridgetwin.export_ifc(filepath=str(first))
    blend = tmp_path / "mini.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.open_mainfile(filepath=str(blend))        # the in-memory model is gone
    scene = bpy.context.scene
    # the clusters come back bit for bit as the loader read them
    cs = _addon_module("scene").clusters_from_scene(scene)
    for got, want in zip(cs.clusters, mini_clusters.clusters, strict=True):
        np.testing.assert_array_equal(got.points, want.points)
    again = tmp_path / "again.ifc"
    bpy.ops.bridgetwin.export_ifc(filepath=str(again))   # the model saved in the .blend
    assert len(calls) == 1, "Export IFC refitted after reopening"
    assert _ifc_data(again) == _ifc_data(first)
    # without the saved model it refits, from the same float64 values as right after the import
    assert _addon_module("scene").S_MODEL in scene
    del scene[_addon_module("scene").S_MODEL]
    _addon_module("scene").clear_cache()
    refit = tmp_path / "refit.ifc"
    bpy.ops.bridgetwin.export_ifc(filepath=str(refit))
    assert len(calls) == 2
    assert _ifc_products(refit)[1:] == _ifc_products(first)[1:]
    np.testing.assert_array_equal(_ifc_points(refit), _ifc_points(first))


def _assert_same(a, b, where="model"):
    """``a`` and ``b`` equal field by field, arrays and floats bit for bit."""
    import dataclasses
    assert type(a) is type(b), where
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            _assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        assert a.tobytes() == b.tobytes(), where
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and a != a:
        assert b != b, where
    else:
        assert a == b, where


def test_model_store_round_trips_any_model_fields(addon, mini_model, monkeypatch):
    import dataclasses
    import bridgetwin_core.model as model_mod
    store = _addon_module("model_store")
    back = store.decode(store.encode(mini_model))
    _assert_same(back, mini_model)
    assert back.elements and back.elements[0].solids[0].sweep.shape == (3,)
    # a field added to the model later (an alignment, say) needs no change in the store
    @dataclasses.dataclass
    class Alignment:
        kind: str
        coefficients: np.ndarray
        stations: tuple = (0.0, 1.0)

    @dataclasses.dataclass
    class ModelWithAlignment(model_mod.BridgeModel):
        alignment: Alignment | None = None
        extra: dict = dataclasses.field(default_factory=dict)

    for cls in (Alignment, ModelWithAlignment):
        cls.__module__, cls.__qualname__ = model_mod.__name__, cls.__name__
        monkeypatch.setattr(model_mod, cls.__name__, cls, raising=False)
    grown = ModelWithAlignment(elements=mini_model.elements, origin=mini_model.origin,
                               alignment=Alignment("poly2", np.array([0.1, 1 / 3, np.pi])),
                               extra={"n": np.int64(3), "nan": float("nan"), 1: "int key"})
    back = store.decode(store.encode(grown))
    _assert_same(back, grown)
    assert isinstance(back.alignment, Alignment) and back.alignment.stations == (0.0, 1.0)
    # only the core's own dataclasses are rebuilt from a file
    with pytest.raises(ValueError, match="not a bridgetwin_core class"):
        store._class("os:system")


def test_twin_job_runs_in_a_thread_and_cancels(addon, mini_clusters):
    from bridgetwin_core.errors import Cancelled
    ops = _addon_module("operators")
    from bridgetwin_core.params import TwinParameters
    job = ops.TwinJob(mini_clusters, TwinParameters())
    job.cancel()
    job.start()
    assert job.wait(120)
    assert isinstance(job.error, Cancelled) and job.model is None
    job = ops.TwinJob(mini_clusters, TwinParameters(slices=4, pier_slices=4, girder_slices=4))
    job.start()
    assert job.wait(300)
    assert job.error is None and job.model.elements
    assert 0.0 <= job.fraction <= 1.0 and job.stage != "starting"


@pytest.mark.perf
def test_import_of_a_million_points_is_fast(fresh, tmp_path):
    from bridgetwin_core.formats.ply import write_ply
    rng = np.random.default_rng(1)
    folder = tmp_path / "big"
    folder.mkdir()
    pts = rng.uniform([0, 0, 0], [40, 10, 0.5], (1_000_000, 3)) + [512000.0, 5400000.0, 100.0]
    write_ply(folder / "slab_1.ply", pts)
    t0 = time.perf_counter()
    bpy.ops.bridgetwin.import_clusters(directory=str(folder))
    dt = time.perf_counter() - t0
    obj = _objects(fresh, "cluster")[0]
    assert len(obj.data.vertices) == 1_000_000
    assert dt < 6.0, f"1 M points imported in {dt:.2f} s"    # goal 2 s; generous floor (shared CPU)


DRAW_LEGEND = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import blender_env
import bpy, gpu, importlib
import numpy as np
from mathutils import Matrix
blender_env.enable_source_addon()
legend = importlib.import_module(blender_env.ADDON_MODULE + ".legend")
if not hasattr(gpu, "init"):                # bpy 5.0 and older: no GPU drawing in background mode
    print(json.dumps({"skip": f"bpy {bpy.app.version_string} cannot draw headless (no gpu.init)"}))
    sys.exit(0)
gpu.init()                                  # headless: EGL, as the Workbench renders
W, H = 260, 80
off = gpu.types.GPUOffScreen(W, H)
with off.bind():
    fb = gpu.state.active_framebuffer_get()
    fb.clear(color=(0.0, 0.0, 0.0, 1.0))
    with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
        gpu.matrix.load_identity()
        pixels = Matrix(((2 / W, 0, 0, -1), (0, 2 / H, 0, -1), (0, 0, 1, 0), (0, 0, 0, 1)))
        gpu.matrix.load_projection_matrix(pixels)
        legend.draw((0.0, 0.02), 20, 30, 1.0)     # the bar spans x 20..220, y 30..42
    img = np.array(fb.read_color(0, 0, W, H, 4, 0, 'FLOAT').to_list()).reshape(H, W, 4)
off.free()
print(json.dumps({"left": img[36, 22, :3].tolist(), "mid": img[36, 120, :3].tolist(),
                  "right": img[36, 218, :3].tolist(),
                  "text_above": float(img[44:60, 20:140, :3].max()),
                  "text_below": float(img[12:28, 20:220, :3].max()),
                  "empty": float(img[65:, 230:, :3].max())}))
"""


def test_viewport_legend_draws_the_ramp_with_its_range(addon, tmp_path):
    """The overlay's drawing code, run into an offscreen buffer (the 3D Viewport calls the same
    function from its POST_PIXEL handler, which headless Blender never runs)."""
    import json
    import os
    from bridgetwin_core.evaluation import colour_ramp
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    res = subprocess.run([sys.executable, "-c", DRAW_LEGEND, str(Path(__file__).parent)],
                         capture_output=True, text=True, env=env, cwd=str(tmp_path), timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    px = json.loads(res.stdout.strip().splitlines()[-1])
    if "skip" in px:
        pytest.skip(px["skip"])                # run by the Python 3.13 half of `make test`
    ramp = colour_ramp(np.array([0.0002, 0.01, 0.0198]), 0.0, 0.02)
    np.testing.assert_allclose([px["left"], px["mid"], px["right"]], ramp, atol=0.06)
    assert px["text_above"] > 0.5 and px["text_below"] > 0.5     # title and range texts
    assert px["empty"] < 0.05
