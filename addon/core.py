"""The add-on's use cases as plain functions over a scene tool (no bpy in here).

Every function takes the scene *tool* (:class:`addon.tool.SceneTool` in Blender; a small fake in
``tests/test_addon_core.py``) as its first argument and does its Blender work only through it,
so the logic runs and is tested without Blender, as in Bonsai's ``core`` modules.  The
operators (``operators.py``) only read their arguments, call one function here and report.

The tool holds the scene's state: its settings (``tool.settings``), the cluster and element
objects, the in-memory :class:`SceneMemory` and the model saved with the .blend.

Cache or fit: :func:`model_for` is the one place that decides whether a model is fitted, and
:func:`fit` the one call of ``bridgetwin_core.fit.twin``; :func:`params_key` the one place that
turns the scene's twinning parameters (``settings.twin_parameters()``) into a cache key.
"""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from typing import Any

import numpy as np

from . import model_store
from .colour_scale import fitted_range


# ------------------------------------------------------------------------------------------------
# the model cache: what was fitted from which clusters with which parameters
# ------------------------------------------------------------------------------------------------

@dataclasses.dataclass
class SceneMemory:
    """What a scene keeps in memory between operators (lost with the session, rebuilt from the
    .blend): the ClusterSet rebuilt from its objects, the model fitted from it with the
    parameters under ``params`` (:func:`params_key`), and the model->real distances of the last
    colour map ((M,) float64 metres)."""

    clusters: Any = None
    model: Any = None
    params: Any = None
    model_to_real: np.ndarray | None = None


def params_key(params) -> list:
    """The cache key of twinning parameters ``params`` (JSON-able, compared with ==)."""
    return sorted(params.to_dict().items())


def stored_key(clusters, params) -> str:
    """The key saved beside a model in the .blend: its parameters and its clusters' digest."""
    return json.dumps({"params": params_key(params), "clusters": model_store.fingerprint(clusters)})


def fit(clusters, params, progress=None):
    """Fit the bridge model (the add-on's only call of ``fit.twin``)."""
    from bridgetwin_core.fit import twin
    return twin(clusters, params, progress=progress)


def cached_model(tool, params):
    """(clusters, model): the scene's clusters and the model fitted from them with ``params``
    (the one in memory, else the one saved in the .blend), or None for the model."""
    cs = tool.clusters()                # drops the remembered model when the clusters changed
    memo = tool.memory()
    key = params_key(params)
    if memo.model is not None and memo.params == key and memo.clusters is cs:
        return cs, memo.model
    stored = tool.stored_model()
    if stored is not None and stored[1] == stored_key(cs, params):
        model = model_store.decode(stored[0])
        memo.clusters, memo.model, memo.params = cs, model, key
        return cs, model
    return cs, None


def remember(tool, clusters, model, params) -> None:
    """Keep ``model`` in memory and in the scene (saved with the .blend)."""
    memo = tool.memory()
    key, stored = stored_key(clusters, params), tool.stored_model()
    if memo.model is model and stored is not None and stored[1] == key:
        return                              # kept already (encoding it takes ~1 % of a fit)
    memo.clusters, memo.model, memo.params = clusters, model, params_key(params)
    tool.store_model(model_store.encode(model), key)


def model_for(tool, params, progress=None):
    """(clusters, model): the cached model, or one fitted now (and remembered)."""
    cs, model = cached_model(tool, params)
    if model is None:
        model = fit(cs, params, progress=progress)
        remember(tool, cs, model, params)
    return cs, model


class TwinJob:
    """Runs :func:`fit` in a worker thread; ``cancel()`` stops it at the next progress call."""

    def __init__(self, clusters, params):
        self.clusters = clusters
        self.params = params
        self.stage = "starting"
        self.fraction = 0.0
        self.model = None
        self.error: BaseException | None = None
        self._cancel = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bridgetwin-twin", daemon=True)

    def progress(self, stage: str, fraction: float) -> None:
        self.stage, self.fraction = stage, float(fraction)
        if self._cancel.is_set():
            from bridgetwin_core.errors import Cancelled
            raise Cancelled()

    def _run(self) -> None:
        try:
            self.model = fit(self.clusters, self.params, progress=self.progress)
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread
            self.error = exc

    def start(self) -> "TwinJob":
        self._thread.start()
        return self

    def cancel(self) -> None:
        self._cancel.set()

    @property
    def done(self) -> bool:
        return not self._thread.is_alive()

    def wait(self, timeout: float | None = None) -> bool:
        self._thread.join(timeout)
        return self.done


# ------------------------------------------------------------------------------------------------
# import
# ------------------------------------------------------------------------------------------------

@dataclasses.dataclass
class ImportReport:
    """What an import brought in, for the operator's messages (times in seconds)."""

    n_clusters: int
    n_points: int
    warnings: list[str]
    skipped: list[str]
    read_seconds: float
    total_seconds: float


def import_clusters(tool, inputs, *, units: str, gap: float, labels: str | None,
                    label_field: str | None) -> ImportReport:
    """Replace the scene's clusters (and anything fitted from them) by those read from ``inputs``
    (a folder, a file or a list of files; coordinates in ``units``)."""
    from bridgetwin_core.errors import InputError
    from bridgetwin_core.loading import load_clusters
    t0 = time.perf_counter()
    cs = load_clusters(inputs, units=units, gap=gap, labels=labels, label_field=label_field)
    t_load = time.perf_counter() - t0
    if not cs.clusters:
        raise InputError("no clusters to fit were found", where=str(inputs),
                         hint="name cluster files after their label (slab, pier, piercap, girder)")
    tool.init_settings()
    tool.remove_bridgetwin_objects()
    tool.forget_memory()
    source = str(cs.source) or (";".join(inputs) if isinstance(inputs, list) else str(inputs))
    tool.set_input(cs, source, units)
    tool.add_cluster_objects(cs)
    tool.forget_stored_model()
    # fit from what the scene holds (and a reopened file gives back), not the loader's arrays:
    # the two paths cannot differ
    tool.clusters()
    return ImportReport(len(cs.clusters), cs.n_points, list(cs.warnings),
                        [s.name for s in cs.skipped], t_load, time.perf_counter() - t0)


# ------------------------------------------------------------------------------------------------
# the model in the scene, slices
# ------------------------------------------------------------------------------------------------

def show_model(tool, clusters, model, params) -> list:
    """Remember ``model`` and replace the scene's element objects by its own; the slice outlines
    and the colour map's figures, which belong to the old elements, go.  Returns the objects."""
    remember(tool, clusters, model, params)
    tool.remove_slice_outlines()
    tool.settings.show_slices = False
    tool.settings.c2c_shown = False
    tool.forget_c2c_stats()
    return tool.add_model_objects(model)


def require_model(tool) -> None:
    if not tool.has_elements():
        from bridgetwin_core.errors import InputError
        raise InputError("there is no fitted model in this scene", hint="run Run Twinning first")


def toggle_slices(tool, params) -> int | None:
    """Show the slice outlines and per-slice colours (returns the number of outlines), or hide
    them again when shown (returns None)."""
    require_model(tool)
    s = tool.settings
    if s.show_slices:
        tool.remove_slice_outlines()
        tool.colour_elements_by_label()
        s.show_slices = False
        return None
    _, model = model_for(tool, params)
    outlines = tool.add_slice_outlines(model)
    tool.colour_elements_by_slice()
    s.show_slices = True
    return len(outlines)


# ------------------------------------------------------------------------------------------------
# C2C colour map
# ------------------------------------------------------------------------------------------------

def check_range(vmin: float, vmax: float) -> None:
    if vmax <= vmin:
        from bridgetwin_core.errors import InputError
        raise InputError(f"the C2C range is empty ({vmin:g} to {vmax:g} m)",
                         hint="set Red at above Blue at, or tick Fit to data")


def c2c_statistics(distances: dict[str, np.ndarray], model_to_real: np.ndarray) -> dict:
    """The figures the panel shows, each named for what it is: real->model exact point-to-mesh
    distances and model->real nearest-neighbour distances (``distance_stats`` of each: mean,
    median, p95, p99, points beyond 1 m, the paper's matched percentages), and the mean per
    cluster.  (``c2c``/``hausdorff`` of ``c2c_pair`` stay in the dict for scripts; the paper's
    quadric C2C is what ``bridgetwin evaluate`` reports.)"""
    from bridgetwin_core.evaluation import c2c_pair
    real_to_model = np.concatenate(list(distances.values())) if distances else np.zeros(0)
    stats = c2c_pair(model_to_real, real_to_model)
    stats["clusters"] = {k: float(v.mean()) for k, v in distances.items() if v.size}
    return stats


def model_to_real_distances(triangles, cluster_points: list[np.ndarray], seed: int = 0) -> np.ndarray:
    """Nearest-neighbour distances (M,) float64 m from points sampled on the model's
    ``triangles`` ((V, 3) float64, (F, 3) int), as many as real points, to the real points: the
    model -> real half of the paper's C2C."""
    from bridgetwin_core.evaluation import nn_distance, sample_surface
    real = np.concatenate(cluster_points)
    samples = sample_surface(*triangles, len(real), seed)
    return np.asarray(nn_distance(samples, real), dtype=np.float64)


def real_to_model_distances(tool, recompute: bool):
    """{cluster name: (N,) float64 real->model distances (m)} (measured again, or the stored
    ones when ``recompute`` is off and there are some), the clusters' (N, 3) points, and the
    whole model's (V, F) when it was needed."""
    from bridgetwin_core.evaluation import MeshDistance, point_to_mesh_distance
    whole = None                # (V, F) of the whole model and its MeshDistance, once
    distances: dict[str, np.ndarray] = {}
    real_points: list[np.ndarray] = []
    for name in tool.cluster_names():
        d = None if recompute else tool.stored_distances(name)
        pts = tool.cluster_points(name)
        real_points.append(pts)
        if d is None:
            own = None if tool.settings.c2c_whole_model else tool.element_triangles(name)
            if own is not None:
                d = point_to_mesh_distance(pts, *own)
            else:
                if whole is None:
                    V, F = tool.element_triangles()
                    whole = (V, F), MeshDistance(V, F)
                d = whole[1].distance(pts)
            tool.store_distances(name, np.asarray(d, dtype=np.float64))
        distances[name] = np.asarray(d, dtype=np.float64)
    return distances, real_points, (whole[0] if whole else None)


def colour_range(tool, distances: dict[str, np.ndarray]) -> tuple[float, float]:
    """The colour map's range (m): fitted to the distances when the settings say so."""
    s = tool.settings
    if s.c2c_auto_range:
        tool.set_c2c_range(*fitted_range(np.concatenate(list(distances.values()))))
    vmin, vmax = float(s.c2c_min), float(s.c2c_max)
    check_range(vmin, vmax)
    return vmin, vmax


def c2c_colour_map(tool, recompute: bool = True) -> dict:
    """Colour every real point by its distance to the fitted model; returns the statistics the
    panel shows (also stored in the scene), with the colours' ``range`` (m)."""
    from bridgetwin_core.errors import InputError
    from bridgetwin_core.evaluation import colour_ramp
    s = tool.settings
    if not s.c2c_auto_range:
        check_range(float(s.c2c_min), float(s.c2c_max))
    if not tool.cluster_names():
        raise InputError("the scene has no imported clusters", hint="import clusters first")
    require_model(tool)
    distances, real_points, triangles = real_to_model_distances(tool, recompute)
    vmin, vmax = colour_range(tool, distances)
    for name, d in distances.items():
        tool.show_colours(name, np.asarray(colour_ramp(d, vmin, vmax), dtype=np.float32))
    memo = tool.memory()
    if recompute or not tool.has_c2c_stats() or memo.model_to_real is None:
        memo.model_to_real = model_to_real_distances(
            triangles if triangles is not None else tool.element_triangles(), real_points)
    stats = c2c_statistics(distances, memo.model_to_real)
    stats["range"] = [vmin, vmax]
    tool.store_c2c_stats(stats)
    s.c2c_shown = True
    return stats


def show_label_colours(tool) -> None:
    for name in tool.cluster_names():
        tool.show_label_colours(name)
    tool.settings.c2c_shown = False


# ------------------------------------------------------------------------------------------------
# export IFC
# ------------------------------------------------------------------------------------------------

def check_export(path: str, sources: list[str]) -> None:
    """The IFC path against the files and folders the scene's clusters came from
    (:func:`bridgetwin_core.files.check_outputs`): an export never overwrites a scan."""
    from bridgetwin_core.files import check_outputs
    from bridgetwin_core.loading import POINT_EXTENSIONS
    check_outputs({"IFC file": path}, [x for x in dict.fromkeys(sources) if x],
                  readable_suffixes=POINT_EXTENSIONS, kinds={"IFC file": (".ifc",)})


def export_ifc(tool, path: str, schema: str, params) -> str:
    """Write the scene's model (cached, or fitted now) as IFC ``schema`` to ``path``; returns
    the path written."""
    from bridgetwin_core.ifc import write_ifc
    check_export(path, tool.input_sources())        # before the fit, as the command line does
    _, model = model_for(tool, params)
    return write_ifc(model, path, schema=schema)


# ------------------------------------------------------------------------------------------------
# render the colour map
# ------------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class RenderView:
    """An orthographic view of points, looking along ``view`` (unit (3,)) from ``depth`` m before
    ``centre`` (3,) m; ``right``/``up`` unit (3,) image axes; ``scale`` the picture's width (m),
    ``aspect`` width/height; ``splat`` the size of one point's triangle (m)."""

    centre: np.ndarray
    right: np.ndarray
    up: np.ndarray
    view: np.ndarray
    depth: float
    scale: float
    aspect: float
    splat: float


#: The camera looks 18 degrees down, from the side, a little along the bridge.
_DOWN_DEG, _ALONG = 18.0, 0.35


def render_view(points: np.ndarray, width: int, height: int) -> RenderView:
    """A view of (N, 3) float64 ``points`` that frames them all in a ``width`` x ``height`` px
    picture, seen from the side along the longer horizontal extent, slightly from above."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, ext = (lo + hi) / 2, hi - lo
    along = np.array([1.0, 0.0, 0.0]) if ext[0] >= ext[1] else np.array([0.0, 1.0, 0.0])
    side = np.cross([0.0, 0.0, 1.0], along)
    down = np.radians(_DOWN_DEG)
    view = -(side * np.cos(down) + np.array([0, 0, 1.0]) * np.sin(down))
    view -= along * _ALONG
    view /= np.linalg.norm(view)
    right = np.cross(view, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, view)
    rel = points - centre
    w = np.ptp(rel @ right) if len(points) > 1 else 1.0
    h = np.ptp(rel @ up) if len(points) > 1 else 1.0
    aspect = width / height
    scale = max(w, h * aspect, 1e-3) * 1.08
    return RenderView(centre, right, up, view, float(np.linalg.norm(ext)) + 10.0, float(scale),
                      aspect, scale / width * 1.2)


def render_c2c(tool, path: str, width: int, height: int, max_points: int,
               show_model: bool) -> str:
    """Render the points in their current colours (at most ``max_points``, an even subsample),
    with the colour map's legend when one is shown, to the PNG ``path``; returns the path."""
    from bridgetwin_core.errors import InputError
    names = tool.cluster_names()
    if not names:
        raise InputError("the scene has no imported clusters", hint="import clusters first")
    pts, cols = zip(*(tool.cluster_display(name) for name in names))
    P, C = np.concatenate(pts), np.concatenate(cols)
    step = max(1, int(np.ceil(len(P) / max_points)))
    P, C = P[::step], C[::step]
    view = render_view(P, width, height)
    tool.render_points(path, P, C, view, (width, height), show_model=show_model,
                       legend=tool.shown_c2c_range())
    if not tool.file_exists(path):
        raise InputError("the render wrote no image", where=path)
    return path
