"""The colour map's scale: its range fitted to the data and its colour bar (no bpy in here).

The default range fits the data: 0 to the 95th percentile of the real->model distances, rounded
up to 1, 2, 2.5 or 5 times a power of ten, so a map of 2 mm deviations is not all one blue.  The
same bar and texts show in the 3D Viewport and in the Workbench render (``legend.py``).
"""

from __future__ import annotations

import math

import numpy as np

TITLE = "Distance real->model"
#: The range fitted to the data ends at this percentile of the distances.
FIT_PERCENTILE = 95.0
_STEPS = (1.0, 2.0, 2.5, 5.0, 10.0)
#: The range (m, blue at / red at) of a new scene when "Fit to data" is switched off, until the
#: user types one; the preferences and the scene settings both start from it.
MANUAL_RANGE = (0.0, 0.05)


def nice_ceiling(x: float) -> float:
    """The smallest of 1, 2, 2.5, 5 x 10^k (metres) that is >= ``x``; 1 mm at least."""
    x = float(x)
    if not math.isfinite(x) or x <= 0.001:
        return 0.001
    k = math.floor(math.log10(x))
    for step in _STEPS:
        v = step * 10.0 ** k
        if v >= x * (1 - 1e-12):
            return float(f"{v:.6g}")
    return float(f"{10.0 ** (k + 1):.6g}")


def fitted_range(distances) -> tuple[float, float]:
    """(0, the rounded-up 95th percentile) of the (N,) distances in metres."""
    d = np.asarray(distances, dtype=np.float64).reshape(-1)
    d = d[np.isfinite(d)]
    return 0.0, nice_ceiling(np.percentile(d, FIT_PERCENTILE) if d.size else 0.05)


def range_texts(vmin: float, vmax: float) -> tuple[str, str]:
    """The texts at the bar's two ends."""
    return f"{vmin * 100:.1f} cm", f"{vmax * 100:.1f} cm"


def bar(x0: float, y0: float, width: float, height: float, vmin: float, vmax: float, n: int = 32):
    """A horizontal colour bar of ``n`` quads from (x0, y0): corner positions (4n, 2), their RGBA
    colours (4n, 4) float32 (the ramp at each quad's left and right edge) and triangles (2n, 3)."""
    from bridgetwin_core.evaluation import colour_ramp
    xs = x0 + np.linspace(0.0, width, n + 1)
    left, right = xs[:-1], xs[1:]
    pos = np.stack([np.column_stack([left, np.full(n, y0)]), np.column_stack([right, np.full(n, y0)]),
                    np.column_stack([right, np.full(n, y0 + height)]),
                    np.column_stack([left, np.full(n, y0 + height)])], axis=1).reshape(-1, 2)
    values = vmin + (vmax - vmin) * (pos[:, 0] - x0) / width
    rgb = np.asarray(colour_ramp(values, vmin, vmax), dtype=np.float32)
    rgba = np.column_stack([rgb, np.ones(len(rgb), dtype=np.float32)])
    quads = 4 * np.arange(n)[:, None]
    tris = np.concatenate([quads + [0, 1, 2], quads + [0, 2, 3]]).astype(np.int32)
    return pos.astype(np.float32), rgba, tris
