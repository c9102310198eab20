"""corresponding_rings matches outline points by the outlines' corners and arc length between them
(bridgetwin_core.fit.alignment._matched_features) where the nearest point of the reference outline
leaves a ring that is not clean: on a thin deck plate that point can be on the other face, metres
along the outline away."""

from __future__ import annotations

import time

import numpy as np
import shapely

from bridgetwin_core.fit.alignment import CLEARANCE, corresponding_rings


def _plate(width: float, notches: list[tuple[float, float]], thick: float = 0.25) -> np.ndarray:
    """A thin deck plate outline, counter-clockwise from its bottom-left corner: a flat soffit
    with rectangular notches (centre offset, depth) 0.3 m wide, as a hull of a beam-and-slab deck's
    slab gets where the girders hide its soffit, and a top with a 2 % crossfall."""
    h = width / 2
    pts = [[-h, -thick]]
    for c, depth in sorted(notches):
        pts += [[c - 0.15, -thick], [c - 0.15, -thick + depth], [c + 0.15, -thick + depth],
                [c + 0.15, -thick]]
    pts += [[h, -thick], [h, -0.02 * h], [0.0, 0.0], [-h, -0.02 * h]]
    return np.array(pts, dtype=float)


def _slides(out: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(out, axis=0), axis=2)


def test_thin_plates_with_different_notches_keep_their_faces():
    """Sections of one thin plate whose soffit notches differ from section to section (different
    places and depths) and whose width changes a little: every point stays on its face (top points
    on the top, soffit points on the soffit), the plate's four corners correspond, and no point
    slides along the outline by more than the notches move."""
    rings = [_plate(12.0, [(-4.0, 0.12), (1.0, 0.1)]),
             _plate(12.04, [(-3.6, 0.15)]),
             _plate(11.98, [(-4.2, 0.1), (1.3, 0.12), (4.0, 0.14)]),
             _plate(12.02, [])]
    out = corresponding_rings(rings, features=True)
    for r, o in zip(rings, out):
        assert shapely.Polygon(o).is_valid
        assert shapely.Polygon(o).area == shapely.Polygon(r).area or \
            abs(shapely.Polygon(o).area - shapely.Polygon(r).area) < 2e-3 * shapely.Polygon(r).area
        assert np.linalg.norm(np.roll(o, -1, axis=0) - o, axis=1).min() > CLEARANCE
    top = out[..., 1] > -0.1                      # on the top face (the soffit is at -0.25 m)
    assert np.all(top == top[0])                  # every point stays on its face
    for corner in ([-6.0, -0.25], [6.0, -0.25], [6.0, -0.12], [-6.0, -0.12]):
        i = np.argmin(np.linalg.norm(out[0] - corner, axis=1))
        assert np.linalg.norm(out[:, i] - out[0, i], axis=1).max() < 0.05
    assert _slides(out).max() < 1.0


def test_matching_is_not_quadratic_in_ring_size():
    """Hull outlines can have thousands of vertices: matching an outline's points to the reference
    (its corners, then arc length) costs ten times the vertices far less than a hundred times the
    time (it was quadratic: every vertex against every reference edge)."""
    from bridgetwin_core.fit.alignment import _features, _ring_params

    def cpu(n: int) -> float:
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        ref = np.column_stack([6 * np.cos(t), 0.5 * np.sin(t)])
        ring = np.column_stack([6.05 * np.cos(t + 0.3 / n), 0.51 * np.sin(t + 0.3 / n)])
        box = np.array([[-6.0, -0.5], [6.0, -0.5], [6.0, 0.5], [-6.0, 0.5]])
        ref, ring = np.vstack([box[:1], ref[(ref[:, 1] < 0)]]), np.vstack([box[:1], ring[ring[:, 1] < 0]])
        seg = np.linalg.norm(np.roll(ref, -1, axis=0) - ref, axis=1)
        ref_t = np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / seg.sum()
        best = np.inf
        for _ in range(3):
            t0 = time.process_time()
            idx, turn = _features(ref)
            _ring_params(ring, ref, ref_t, (idx, turn, ref[idx], ref))
            best = min(best, time.process_time() - t0)
        return best

    small, large = cpu(2000), cpu(20000)
    assert large < 30 * max(small, 0.002)


def test_projection_matching_is_not_quadratic_in_ring_size():
    """The first matching, each vertex where it projects onto the reference, finds the nearest edge
    in an R-tree: ten times the vertices far less than a hundred times the time."""
    from bridgetwin_core.fit.alignment import _projected_params

    def cpu(n: int) -> float:
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        ref = np.column_stack([6 * np.cos(t), 0.5 * np.sin(t)])
        ring = np.column_stack([6.05 * np.cos(t + 0.3 / n), 0.51 * np.sin(t + 0.3 / n)])
        seg = np.linalg.norm(np.roll(ref, -1, axis=0) - ref, axis=1)
        ref_t = np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / seg.sum()
        best = np.inf
        for _ in range(3):
            t0 = time.process_time()
            _projected_params(ring, ref, ref_t, 0.01)
            best = min(best, time.process_time() - t0)
        return best

    small, large = cpu(2000), cpu(20000)
    assert large < 30 * max(small, 0.002)
