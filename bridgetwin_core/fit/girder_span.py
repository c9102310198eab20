"""A girder too sparsely scanned to fit alone, placed from the girders of its span.

Far from a deck-top scanner, or behind closely spaced neighbours, a girder may keep a few dozen
points: a strip of its bottom flange, a corner.  That is too little for :func:`.girder.fit_girder`
(it needs the cross-section and the axis), but plenty to say *where* the girder is, and the
girders of one span are normally one type, parallel and evenly spaced.  So the sparse girder takes
the section, the direction and the length of its nearest fitted span mate, moved sideways to its
own slot and to the height the span's girders give at that slot.

:func:`place_from_span` is the one use case; it returns None when the span offers no mate that
was fitted as one catalogue extrusion (the caller then leaves the girder out with a warning).
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np

from ..kinds import KINDS
from ..model import Element, Extrusion

#: A sparse girder snaps to the span's regular spacing when its points' median offset lies within
#: this share of the spacing of a free slot; otherwise it stays at its points' median offset.
SLOT_SNAP_SHARE = 0.35
#: The flag on a girder placed from its span.
FLAG = "girder_from_span"


def _axis(s: Extrusion) -> tuple[np.ndarray, np.ndarray]:
    """The extrusion's axis direction (3,) in the bridge frame and its horizontal left normal (3,)."""
    d = s.rotation @ s.direction
    n = np.array([-d[1], d[0], 0.0])
    return d, n / max(float(np.linalg.norm(n)), 1e-12)


def _height_at(s: Extrusion, xy: np.ndarray) -> float:
    """The height (m) of the extrusion's placement axis above the plan point ``xy`` (2,)."""
    d, _ = _axis(s)
    h = d[:2] @ d[:2]
    lam = float((xy - s.origin[:2]) @ d[:2] / h) if h > 1e-12 else 0.0
    return float(s.origin[2] + lam * d[2])


def _slot(offset: float, mates: np.ndarray) -> float:
    """The lateral slot (m) of a girder whose points lie at median ``offset``, given the sorted
    offsets ``mates`` (K,) of its fitted span mates: the nearest free multiple of their spacing."""
    near = float(mates[np.argmin(np.abs(mates - offset))])
    if len(mates) < 2:
        return offset
    spacing = float(np.median(np.diff(mates)))
    if spacing <= 1e-3:
        return offset
    slot = near + round((offset - near) / spacing) * spacing
    free = np.all(np.abs(mates - slot) > 0.5 * spacing)
    return slot if free and abs(offset - slot) < SLOT_SNAP_SHARE * spacing else offset


def _across(offsets: np.ndarray, values: list[float], slot: float, k: int) -> tuple[float, float]:
    """(mate k's value, the value at ``slot``) of a quantity of the span's girders at lateral
    ``offsets`` (K,): the least-squares line across the span when the mates spread over more
    than half a metre, else mate k's own value for both."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) >= 2 and np.ptp(offsets) > 0.5:
        slope, icpt = np.polyfit(offsets, v, 1)
        return float(v[k]), float(v[k] + slope * (slot - offsets[k]))
    return float(v[k]), float(v[k])


def place_from_span(points: np.ndarray, name: str, mates: list[Element], why: str) -> Element | None:
    """The girder ``name`` whose ``points`` (N, 3) float64 m are too few to fit alone, as a copy of
    the nearest of ``mates`` (the fitted girders of its span; only those fitted as one extrusion
    count) moved to its own slot: across, the points' median offset snapped to the span's regular
    spacing (:data:`SLOT_SNAP_SHARE`); up, the line through the mates' heights at that offset
    (crossfall), and along, the line through the mates' ends (skewed supports); with one mate,
    its height and ends.  Flag ``girder_from_span``, and
    ``PlacedFromSpan`` in its property set says from which girder and ``why``.  None when no
    mate qualifies or ``points`` is empty."""
    solid = [m for m in mates if len(m.solids) == 1 and m.kind == "girder"]
    if not solid or len(points) == 0:
        return None
    d, n = _axis(solid[0].solids[0])
    centre = np.median(points, axis=0)
    offsets = np.array([float(m.solids[0].origin @ n) for m in solid])
    order = np.argsort(offsets)
    offsets, solid = offsets[order], [solid[i] for i in order]
    slot = _slot(float(np.median(points @ n)), offsets)
    k = int(np.argmin(np.abs(offsets - slot)))
    # heights (crossfall) and end positions (skewed supports) change linearly across the span
    heights = _across(offsets, [_height_at(m.solids[0], centre[:2]) for m in solid], slot, k)
    starts = _across(offsets, [float(m.solids[0].origin @ d) for m in solid], slot, k)
    ends = _across(offsets, [float(m.solids[0].origin @ d) + m.solids[0].depth for m in solid], slot, k)
    base = solid[k]
    s = base.solids[0]
    origin = (s.origin + (slot - offsets[k]) * n + (starts[1] - starts[0]) * d
              + np.array([0.0, 0.0, heights[1] - heights[0]]))
    psets = copy.deepcopy(base.psets)
    psets.setdefault(KINDS["girder"].element_pset, {})["PlacedFromSpan"] = f"{base.name}: {why}"
    return dataclasses.replace(base, name=name, cluster=name,
                               solids=[dataclasses.replace(s, origin=origin, depth=ends[1] - starts[1])],
                               slice_properties=[], psets=psets, body=None,
                               flags=[f for f in base.flags if f != FLAG] + [FLAG])
