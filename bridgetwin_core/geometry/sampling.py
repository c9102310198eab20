"""Area-weighted random points on triangle meshes (how the paper turned models into clouds)."""

from __future__ import annotations

import numpy as np


def triangle_areas(V, F) -> np.ndarray:
    """Areas (m,) of the triangles F (m, 3) over vertices V (n, 3)."""
    p = np.asarray(V, dtype=np.float64)[np.asarray(F, dtype=np.int64)]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def sample_surface(V, F, n: int, seed: int = 0, *, return_faces: bool = False):
    """``n`` points uniformly distributed over the surface of the mesh (V, F), reproducibly.

    Each triangle gets a multinomial share of the points proportional to its area (so the expected
    count per triangle is n * area / total area), then uniform positions inside it from two
    uniforms (the square-root trick).  ``seed`` fixes the result.  With ``return_faces`` also
    returns the index of the triangle each point lies on.
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n = int(n)
    rng = np.random.default_rng(seed)
    area = triangle_areas(V, F) if len(F) else np.zeros(0)
    total = float(area.sum())
    if n <= 0 or total <= 0:
        pts = np.zeros((0, 3))
        return (pts, np.zeros(0, dtype=np.int64)) if return_faces else pts
    counts = rng.multinomial(n, area / total)
    face = np.repeat(np.arange(len(F)), counts)
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    a, b, c = V[F[face, 0]], V[F[face, 1]], V[F[face, 2]]
    pts = (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c
    return (pts, face) if return_faces else pts
