"""The add-on's use cases (``addon/core.py``) without Blender, over a small fake scene tool.

As in Bonsai's core tests, the tool is a stand-in written here: it keeps the scene's state in
plain Python (the model's meshes from ``bridgetwin_core.mesh``).  Everything else is real: the
mini bridge's clusters, the fits, the distances, the IFC file.  The real tool
(``addon/tool.py``) is exercised with the real bpy module by tests/test_addon.py.
"""

from __future__ import annotations

import dataclasses
import importlib
import subprocess
import sys
import types
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from bridgetwin_core.errors import InputError
from bridgetwin_core.loading import load_clusters
from bridgetwin_core.params import TwinParameters

REPO = Path(__file__).resolve().parent.parent
PURE_PACKAGE = "bt_addon_pure"

#: How the add-on's pure modules are imported without Blender: addon/ as the path of a package
#: whose __init__ (which registers Blender classes) is not run.
IMPORT_PURE = f"""
import importlib, sys, types
pkg = types.ModuleType({PURE_PACKAGE!r})
pkg.__path__ = [{str(REPO / 'addon')!r}]
sys.modules[{PURE_PACKAGE!r}] = pkg
"""


def _pure(name: str):
    if PURE_PACKAGE not in sys.modules:
        pkg = types.ModuleType(PURE_PACKAGE)
        pkg.__path__ = [str(REPO / "addon")]
        sys.modules[PURE_PACKAGE] = pkg
    return importlib.import_module(f"{PURE_PACKAGE}.{name}")


core = _pure("core")


def _params(slices: int = 4) -> TwinParameters:
    """Twinning parameters as the scene settings give them (``twin_parameters()``)."""
    return TwinParameters(slices=slices, pier_slices=slices)


class FakeTool:
    """A scene: its settings, its clusters (a ClusterSet), the model's elements, what was stored."""

    def __init__(self, clusters, sources=()):
        self.settings = SimpleNamespace(show_slices=False, c2c_shown=False, c2c_auto_range=True,
                                        c2c_min=0.0, c2c_max=0.05, c2c_whole_model=False)
        self.cs = clusters
        self.sources = list(sources)
        self.memo = core.SceneMemory()
        self.stored = None
        self.model = None
        self.outlines = 0
        self.distances: dict[str, np.ndarray] = {}
        self.colours: dict[str, np.ndarray] = {}
        self.c2c_stats = None
        self.log: list[str] = []

    # clusters
    def clusters(self):
        if self.memo.clusters is not self.cs:          # as scene.clusters_from_scene
            self.memo.clusters, self.memo.model = self.cs, None
        return self.cs

    def cluster_names(self):
        return [c.name for c in self.cs.clusters] if self.cs is not None else []

    def cluster_points(self, name):
        return next(c.points for c in self.cs.clusters if c.name == name)

    def cluster_display(self, name):
        p = self.cluster_points(name)
        return p, self.colours.get(name, np.ones((len(p), 4), dtype=np.float32))

    def input_sources(self):
        return self.sources

    def init_settings(self):
        self.log.append("init_settings")

    def remove_bridgetwin_objects(self):
        self.log.append("remove_bridgetwin_objects")
        self.cs, self.model = None, None

    def set_input(self, cs, source, units):
        self.log.append("set_input")
        self.source, self.units = source, units

    def add_cluster_objects(self, cs):
        self.log.append("add_cluster_objects")
        self.cs = cs

    # the model
    def memory(self):
        return self.memo

    def forget_memory(self):
        self.memo = core.SceneMemory()

    def stored_model(self):
        return self.stored

    def store_model(self, text, key):
        self.log.append("store_model")
        self.stored = (text, key)

    def forget_stored_model(self):
        self.log.append("forget_stored_model")
        self.stored = None

    def has_elements(self):
        return self.model is not None

    def add_model_objects(self, model):
        self.model = model
        return list(model.elements)

    def element_triangles(self, cluster=None):
        from bridgetwin_core.mesh import element_mesh
        els = [e for e in self.model.elements if cluster is None or e.cluster == cluster]
        if not els:
            return None
        meshes = [element_mesh(e) for e in els]
        offsets = np.cumsum([0] + [len(V) for V, _ in meshes[:-1]])
        return (np.concatenate([V for V, _ in meshes]),
                np.concatenate([F + o for (_, F), o in zip(meshes, offsets)]))

    def remove_slice_outlines(self):
        self.outlines = 0

    def add_slice_outlines(self, model):
        self.outlines = sum(len(e.solids) for e in model.elements)
        return [None] * self.outlines

    def colour_elements_by_label(self):
        self.log.append("colour_elements_by_label")

    def colour_elements_by_slice(self):
        self.log.append("colour_elements_by_slice")

    # the colour map
    def set_c2c_range(self, vmin, vmax):
        self.settings.c2c_min, self.settings.c2c_max = vmin, vmax

    def stored_distances(self, name):
        return self.distances.get(name)

    def store_distances(self, name, d):
        self.log.append(f"store_distances {name}")
        self.distances[name] = d.astype(np.float32)       # a float attribute, as in Blender

    def show_colours(self, name, rgb):
        self.colours[name] = rgb

    def show_label_colours(self, name):
        self.colours.pop(name, None)

    def has_c2c_stats(self):
        return self.c2c_stats is not None

    def store_c2c_stats(self, stats):
        self.c2c_stats = stats

    def forget_c2c_stats(self):
        self.c2c_stats = None

    def shown_c2c_range(self):
        return (self.settings.c2c_min, self.settings.c2c_max) if self.settings.c2c_shown else None

    # rendering
    def render_points(self, path, P, C, view, resolution, *, show_model, legend):
        self.rendered = SimpleNamespace(P=P, C=C, view=view, resolution=resolution, legend=legend)
        Path(path).write_bytes(b"\x89PNG")

    @staticmethod
    def file_exists(path):
        return Path(path).is_file()


@pytest.fixture(scope="module")
def mini_clusters(mini):
    return load_clusters(str(mini))


@pytest.fixture()
def fits(monkeypatch):
    """The parameters of each call of the real ``fit.twin`` (a list that grows by one per fit)."""
    import bridgetwin_core.fit as fit
    calls, real = [], fit.twin

    def counted(clusters, params, **kw):
        calls.append(params)
        return real(clusters, params, **kw)

    monkeypatch.setattr(fit, "twin", counted)
    return calls


@pytest.fixture(scope="module")
def fitted(mini_clusters):
    """A tool holding the mini bridge's model, as after Run Twinning."""
    tool = FakeTool(mini_clusters)
    cs, model = core.model_for(tool, _params())
    core.show_model(tool, cs, model, _params())
    return tool


def test_core_imports_without_blender():
    code = IMPORT_PURE + "sys.modules['bpy'] = None\nimportlib.import_module('bt_addon_pure.core')\n"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr


def test_model_is_fitted_once_then_cached_then_read_back(mini_clusters, fits):
    tool = FakeTool(mini_clusters)
    cs, model = core.model_for(tool, _params())
    assert len(fits) == 1 and cs is mini_clusters and model.elements
    assert core.model_for(tool, _params())[1] is model and len(fits) == 1
    # a session later: the model saved in the scene, rebuilt exactly, without a fit
    tool.forget_memory()
    _, back = core.model_for(tool, _params())
    assert len(fits) == 1 and back is not model
    assert [e.name for e in back.elements] == [e.name for e in model.elements]
    for a, b in zip(back.elements, model.elements):
        for sa, sb in zip(a.solids, b.solids):
            np.testing.assert_array_equal(sa.sweep, sb.sweep)
    # other parameters, or moved points, fit again
    core.model_for(tool, _params(slices=3))
    assert len(fits) == 2 and fits[-1].slices == 3
    moved = dataclasses.replace(mini_clusters, clusters=[
        dataclasses.replace(c, points=c.points + (0.01 if i == 0 else 0.0))
        for i, c in enumerate(mini_clusters.clusters)])
    tool.cs = moved
    tool.forget_memory()
    core.model_for(tool, _params(slices=3))
    assert len(fits) == 3


def test_import_replaces_the_scene_and_forgets_the_old_model(mini, mini_clusters):
    tool = FakeTool(None)
    tool.stored = ("old model", "old key")
    report = core.import_clusters(tool, str(mini), units="m", gap=0.3, labels=None,
                                  label_field=None)
    assert report.n_clusters == len(mini_clusters.clusters)
    assert report.n_points == mini_clusters.n_points
    assert 0 <= report.read_seconds <= report.total_seconds
    assert tool.stored is None and tool.source == str(mini_clusters.source)
    assert tool.log.index("remove_bridgetwin_objects") < tool.log.index("add_cluster_objects")
    assert tool.memo.clusters is tool.cs


def test_show_model_drops_outlines_and_colour_map_figures(fitted):
    tool = FakeTool(fitted.cs)
    tool.outlines, tool.c2c_stats = 5, {"old": 1}
    tool.settings.show_slices = tool.settings.c2c_shown = True
    cs, model = core.cached_model(fitted, _params())
    objs = core.show_model(tool, cs, model, _params())
    assert objs == list(model.elements) and tool.outlines == 0 and tool.c2c_stats is None
    assert not tool.settings.show_slices and not tool.settings.c2c_shown
    assert core.cached_model(tool, _params())[1] is model
    # shown again: kept already, not encoded again; after an undo took the saved copy: saved again
    writes = tool.log.count("store_model")
    core.show_model(tool, cs, model, _params())
    assert tool.log.count("store_model") == writes
    tool.stored = None
    core.show_model(tool, cs, model, _params())
    assert tool.log.count("store_model") == writes + 1 and tool.stored is not None


def test_slices_toggle(fitted, fits):
    assert core.toggle_slices(fitted, _params()) == sum(len(e.solids) for e in fitted.model.elements)
    assert fitted.settings.show_slices and not fits          # the cached model
    assert core.toggle_slices(fitted, _params()) is None
    assert not fitted.settings.show_slices and fitted.outlines == 0
    with pytest.raises(InputError, match="no fitted model"):
        core.toggle_slices(FakeTool(fitted.cs), _params())


def test_colour_map_distances_range_and_reuse(fitted):
    from bridgetwin_core.evaluation import point_to_mesh_distance
    tool = fitted
    tool.settings.c2c_auto_range, tool.settings.c2c_whole_model = True, False
    stats = core.c2c_colour_map(tool)
    names = tool.cluster_names()
    own = {n: point_to_mesh_distance(tool.cluster_points(n), *tool.element_triangles(n))
           for n in names if tool.element_triangles(n) is not None}
    for n, d in own.items():
        np.testing.assert_allclose(tool.distances[n], d, rtol=1e-6, atol=1e-7)
    every = np.concatenate([tool.distances[n] for n in names])
    assert stats["real_to_model"]["n"] == every.size
    assert stats["real_to_model"]["mean"] == pytest.approx(every.mean(), rel=1e-5)
    colour_scale = _pure("colour_scale")
    vmax = colour_scale.nice_ceiling(np.percentile(every, colour_scale.FIT_PERCENTILE))
    assert stats["range"] == [0.0, pytest.approx(vmax, rel=1e-5)] and tool.settings.c2c_shown
    assert all(tool.colours[n].shape == (len(tool.cluster_points(n)), 3) for n in names)
    # only recoloured: the stored distances, no new measurement
    tool.log.clear()
    tool.settings.c2c_auto_range, tool.settings.c2c_max = False, 0.2
    again = core.c2c_colour_map(tool, recompute=False)
    assert not any(x.startswith("store_distances") for x in tool.log)
    assert again["range"] == [0.0, 0.2]
    assert again["model_to_real"] == stats["model_to_real"]
    # against the whole model no point is farther than from its own element
    tool.settings.c2c_whole_model = True
    core.c2c_colour_map(tool)
    for n, d in own.items():
        assert np.all(tool.distances[n] <= d + 1e-6)
    tool.settings.c2c_whole_model = False


def test_colour_map_refuses_an_empty_range_and_a_scene_without_model(fitted, mini_clusters):
    tool = FakeTool(mini_clusters)
    tool.settings.c2c_auto_range, tool.settings.c2c_min, tool.settings.c2c_max = False, 0.1, 0.1
    with pytest.raises(InputError, match="range is empty"):
        core.c2c_colour_map(tool)
    tool.settings.c2c_max = 0.2
    with pytest.raises(InputError, match="no fitted model"):
        core.c2c_colour_map(tool)
    with pytest.raises(InputError, match="no imported clusters"):
        core.c2c_colour_map(FakeTool(None))
    assert not tool.distances and not tool.colours


def test_export_writes_the_cached_model_and_never_a_scan(fitted, mini, tmp_path, fits):
    import ifcopenshell
    path = core.export_ifc(fitted, str(tmp_path / "mini.ifc"), "IFC4X3_ADD2", _params())
    assert not fits                                             # the model Run Twinning fitted
    f = ifcopenshell.open(str(path))
    assert f.schema.startswith("IFC4X3") and len(f.by_type("IfcElement")) >= len(fitted.model.elements)
    scan = sorted(mini.iterdir())[0]
    tool = FakeTool(fitted.cs, sources=[str(mini)])
    with pytest.raises(InputError):
        core.export_ifc(tool, str(scan), "IFC4X3_ADD2", _params())
    assert not fits and scan.stat().st_size > 0


def test_render_view_frames_every_point(mini_clusters):
    P = np.concatenate([c.points for c in mini_clusters.clusters])
    for width, height in ((960, 540), (300, 900)):
        v = core.render_view(P, width, height)
        rel = P - v.centre
        assert np.abs(rel @ v.right).max() <= v.scale / 2
        assert np.abs(rel @ v.up).max() <= v.scale / v.aspect / 2
        assert np.all(rel @ v.view > -v.depth)                  # all in front of the camera
        for a, b in ((v.right, v.up), (v.up, v.view), (v.view, v.right)):
            assert abs(a @ b) < 1e-12


def test_render_subsamples_and_draws_the_legend_of_a_shown_map(fitted, tmp_path):
    tool = fitted
    tool.settings.c2c_shown = True
    path = core.render_c2c(tool, str(tmp_path / "c2c.png"), 320, 240, 1000, False)
    n = sum(len(tool.cluster_points(n)) for n in tool.cluster_names())
    assert Path(path).is_file() and len(tool.rendered.P) == len(tool.rendered.C) <= 1000 < n
    assert tool.rendered.legend == (tool.settings.c2c_min, tool.settings.c2c_max)
    core.show_label_colours(tool)
    assert not tool.settings.c2c_shown and not tool.colours
    with pytest.raises(InputError, match="no imported clusters"):
        core.render_c2c(FakeTool(None), str(tmp_path / "x.png"), 320, 240, 1000, False)
