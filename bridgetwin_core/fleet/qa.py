"""The QA picture of one bridge: plan and elevation of the scan, coloured by its exact distance
to the model (the real->model half of C2C, without sampling noise), over the model's silhouette --
something a reviewer scans in a second.

One fixed colour scale for the whole stock (0 to :data:`C2C_MAX`), so that a red bridge in the
fleet index is worse than a blue one, not merely differently scaled.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..files import atomic_target
from ..kinds import display_colour

#: Distance (m) shown in red; the scale runs blue (0) - green - yellow - red (this or more).
C2C_MAX = 0.05
#: Points drawn at most (a random subset beyond); enough to see every element.
MAX_POINTS = 60_000


def _frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (3,) of the plan's along-bridge axis and its horizontal normal."""
    from ..loading import principal_horizontal_direction
    u = np.asarray(principal_horizontal_direction(points), dtype=np.float64)
    u = np.array([u[0], u[1], 0.0]) / max(np.hypot(u[0], u[1]), 1e-12)
    return u, np.array([-u[1], u[0], 0.0])


def _subset(n: int, seed: int = 0) -> np.ndarray:
    if n <= MAX_POINTS:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, MAX_POINTS, replace=False))


def _point_values(clusters, evaluation) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) RGB in [0, 1] and (N,) drawing order keys: the exact real->model distance when
    evaluated (far points drawn last, on top), else the label colour."""
    from matplotlib.colors import to_rgb
    if evaluation is not None:
        from ..evaluation.report import colour_ramp
        d = np.asarray(evaluation.get("_real_mesh_distances", evaluation["_real_distances"]))
        return colour_ramp(d, 0.0, C2C_MAX), np.nan_to_num(d)
    n = clusters.n_points
    return np.concatenate([np.tile(to_rgb(display_colour(c.label)), (c.n_points, 1))
                           for c in clusters.clusters]), np.zeros(n)


def _model_polygons(model, axes: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The model's triangles projected on ``axes`` (two (3,) vectors): (T, 3, 2)."""
    from ..mesh import model_meshes
    tris = [m.vertices[m.faces] for m in model_meshes(model, circle_segments=24) if len(m.faces)]
    if not tris:
        return np.zeros((0, 3, 2))
    t = np.concatenate(tris)
    return np.stack([t @ axes[0], t @ axes[1]], axis=-1)


def _panel(ax, xy: np.ndarray, rgb: np.ndarray, polys: np.ndarray, title: str) -> None:
    from matplotlib.collections import PolyCollection
    ax.add_collection(PolyCollection(polys, facecolors="#e4e4e4", edgecolors="none", zorder=0))
    ax.scatter(xy[:, 0], xy[:, 1], c=rgb, s=2.5, marker=".", linewidths=0, zorder=1)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title, fontsize=10, loc="left")
    ax.tick_params(labelsize=7)
    ax.autoscale_view()


def _headline(name: str, rec) -> str:
    def cm(v):
        return "-" if v is None else f"{v * 100:.2f} cm"
    text = (f"{name}: {rec.points:,} points, {rec.elements} elements   "
            f"C2C {cm(rec.c2c)}   exact {cm(rec.exact_c2c)}")
    if rec.model_to_truth is not None:
        text += f"   model->truth {cm(rec.model_to_truth)}"
    if rec.flags:
        text += f"   {len(rec.flags)} flags"
    return text


def write_qa_png(path, name: str, clusters, model, evaluation, rec) -> Path:
    """Plan (top) and elevation (bottom) of the scan over the model; PNG 1200 x 750 px.

    ``evaluation``: the dict of :func:`~bridgetwin_core.evaluation.evaluate` or None (points then
    coloured by label); ``rec``: the bridge's :class:`~.step.BridgeRecord` for the headline."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import ListedColormap, Normalize
    from matplotlib.figure import Figure

    pts = clusters.all_points()
    colours, order = _point_values(clusters, evaluation)
    keep = _subset(len(pts))
    keep = keep[np.argsort(order[keep], kind="stable")]
    p, rgb = pts[keep], colours[keep]
    u, v = _frame(pts)
    z = np.array([0.0, 0.0, 1.0])
    fig = Figure(figsize=(12, 7.5), dpi=100)
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, gridspec_kw={"height_ratios": [1.2, 1]})
    _panel(top, np.column_stack([p @ u, p @ v]), rgb, _model_polygons(model, (u, v)),
           "plan (along the bridge, across; m)")
    _panel(bottom, np.column_stack([p @ u, p @ z]), rgb, _model_polygons(model, (u, z)),
           "elevation (along the bridge, height; m)")
    fig.suptitle(_headline(name, rec), fontsize=13, x=0.01, ha="left")
    if evaluation is not None:
        from ..evaluation.report import colour_ramp
        cmap = ListedColormap(colour_ramp(np.linspace(0, C2C_MAX, 256), 0, C2C_MAX))
        bar = fig.colorbar(ScalarMappable(Normalize(0, C2C_MAX * 100), cmap), ax=[top, bottom],
                           fraction=0.025, pad=0.01)
        bar.set_label("real->model, exact (cm)")
    with atomic_target(path, what="QA picture") as tmp:
        fig.savefig(tmp, format="png")
    return Path(path)
