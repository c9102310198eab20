"""The legend of the C2C colour map: what the colours mean, in centimetres.

The same bar and texts show in the 3D Viewport (a POST_PIXEL overlay while the map is shown, GUI
only: headless Blender never draws) and in the Workbench render of the batch
(``render.py``).  The range and the bar themselves are computed in ``colour_scale.py``.
"""

from __future__ import annotations

import bpy

from . import scene as sc
from .colour_scale import FIT_PERCENTILE, TITLE, bar, fitted_range, nice_ceiling, range_texts  # noqa: F401


def shown(scene) -> tuple[float, float] | None:
    """The range of the C2C map shown in ``scene``, or None when the points show labels."""
    if scene is None or sc.S_C2C not in scene or not sc.settings(scene).c2c_shown:
        return None
    s = sc.settings(scene)
    return float(s.c2c_min), float(s.c2c_max)


def draw(span: tuple[float, float], x0: float, y0: float, scale: float = 1.0) -> None:
    """Draw the bar (200 x 12 px at ``scale`` 1) with its lower left corner at pixel (x0, y0),
    the title above and the range below it, in the current framebuffer with the gpu module."""
    import blf
    import gpu
    from gpu_extras.batch import batch_for_shader
    w, h = 200 * scale, 12 * scale
    pos, rgba, tris = bar(x0, y0, w, h, *span)
    shader = gpu.shader.from_builtin('SMOOTH_COLOR')
    batch_for_shader(shader, 'TRIS', {"pos": pos, "color": rgba}, indices=tris).draw(shader)
    font = 0
    blf.size(font, 11 * scale)
    blf.color(font, 1.0, 1.0, 1.0, 1.0)
    lo, hi = range_texts(*span)
    for text, x, y in ((TITLE, x0, y0 + h + 6 * scale), (lo, x0, y0 - 16 * scale),
                       (hi, x0 + w - blf.dimensions(font, hi)[0], y0 - 16 * scale)):
        blf.position(font, x, y, 0)
        blf.draw(font, text)


def _draw_viewport() -> None:
    """POST_PIXEL callback of every 3D Viewport: the legend in the lower left, over the view."""
    context = bpy.context
    span = shown(context.scene)
    if span is None or context.region is None:
        return
    scale = context.preferences.view.ui_scale
    draw(span, 20 * scale, 40 * scale, scale)


_handle = None


def register():
    global _handle
    _handle = bpy.types.SpaceView3D.draw_handler_add(_draw_viewport, (), 'WINDOW', 'POST_PIXEL')


def unregister():
    global _handle
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, 'WINDOW')
        _handle = None
