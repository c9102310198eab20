"""Point clouds and files the tests build: small boxes and LAS files for the input tests, and
synthetic scans of known solids (decks, pier caps, piers, girders) for the fitter tests.

A helper module, not a test module: test modules import from here, never from one another."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient


def box(lo, hi, n=300, seed=0) -> np.ndarray:
    """(n, 3) float64 points filling the axis-aligned box ``lo``..``hi`` (metres)."""
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, 3))


def write_las(path, xyz, cls=None):
    """``xyz`` (N, 3) as a LAS 1.2 file at millimetre scale, with classification ``cls`` (N,)."""
    import laspy

    h = laspy.LasHeader(point_format=1, version="1.2")
    h.scales = [0.001] * 3
    h.offsets = np.floor(xyz.min(axis=0))
    las = laspy.LasData(h)
    las.x, las.y, las.z = xyz.T
    if cls is not None:
        las.classification = np.asarray(cls, dtype=np.uint8)
    las.write(path)
    return path


def thin_clusters(folder: Path, every: int) -> Path:
    """Keep every ``every``-th point of each cluster file in ``folder`` (in place): the same
    bridge for the fitters, a fraction of the work.  The truth meshes are left alone."""
    from bridgetwin_core.formats import read_points
    from bridgetwin_core.formats.ply import write_ply
    for ply in Path(folder).glob("*.ply"):
        xyz, _ = read_points(ply)
        write_ply(ply, xyz[::every])
    return Path(folder)


def thinned_copy(src: Path, dst: Path, every: int) -> Path:
    """A copy of the synth folder ``src`` at ``dst`` with every ``every``-th point (``src`` is
    left as it is: the session's generated bridges are read-only)."""
    shutil.copytree(src, dst)
    return thin_clusters(dst, every)


# ------------------------------------------------------------------ synthetic scans of known solids

SCAN_SIGMA = 0.0025                    # noise of the pier and girder scans (m, 1 sigma)
GIRDER_START = np.array([12.0, -3.0, 7.5])    # where scan_girder's girders start (soffit centre)
# a plain box deck section in (offset left of the centreline, height above the profile), m
BOX_SECTION = orient(Polygon([(-4.0, 0.0), (4.0, 0.0), (4.0, -0.5), (-4.0, -0.5)]), 1.0)


class Deck:
    """A deck swept along a circular (or straight) plan alignment with a grade and vertical curve."""

    def __init__(self, section, *, radius=None, length=40.0, grade=0.0, vertical_radius=None,
                 start=(10.0, 5.0), heading=0.3, z0=12.0):
        self.section, self.R, self.length = section, radius, length
        self.grade, self.Rv = grade, vertical_radius
        self.start, self.heading, self.z0 = np.asarray(start, float), heading, z0

    def plan(self, s):
        if self.R is None:
            d = np.array([np.cos(self.heading), np.sin(self.heading)])
            return self.start + s[:, None] * d, np.tile([-d[1], d[0]], (len(s), 1))
        th = self.heading + s / self.R
        x = self.start[0] + self.R * (np.sin(th) - np.sin(self.heading))
        y = self.start[1] - self.R * (np.cos(th) - np.cos(self.heading))
        return np.column_stack([x, y]), np.column_stack([-np.sin(th), np.cos(th)])

    def z(self, s):
        z = self.z0 + self.grade * s
        return z + (s ** 2 / (2 * self.Rv) if self.Rv else 0.0)

    def surface(self, n, rng, keep=None):
        """(points (N, 3), station, offset, height) on the surface, optionally filtered by ``keep``."""
        ring = self.section.exterior
        wh = shapely.get_coordinates(shapely.line_interpolate_point(ring, rng.uniform(0, ring.length, n)))
        s = rng.uniform(0, self.length, n)
        if keep is not None:
            k = keep(s, wh[:, 0], wh[:, 1])
            s, wh = s[k], wh[k]
        c, nrm = self.plan(s)
        xy = c + wh[:, :1] * nrm
        return np.column_stack([xy, self.z(s) + wh[:, 1]]), s, wh[:, 0], wh[:, 1]

    def scan(self, n, rng, sigma=0.003, keep=None):
        pts = self.surface(n, rng, keep)[0]
        return pts + rng.normal(0, sigma, pts.shape)


def box_cap(n, rng, *, length=8.0, width=2.0, height=1.5, centre=(20.0, -3.0), bottom=8.0,
            angle=np.radians(30.0), sigma=0.003, faces=("bottom", "x-", "x+", "y-", "y+")):
    """Points on the faces of a rotated box; returns (points, plan polygon)."""
    hx, hy = length / 2, width / 2
    areas = {"bottom": length * width, "top": length * width, "x-": width * height,
             "x+": width * height, "y-": length * height, "y+": length * height}
    total = sum(areas[f] for f in faces)
    parts = []
    for f in faces:
        m = int(round(n * areas[f] / total))
        u = rng.uniform(-1, 1, m)
        v = rng.uniform(0, 1, m)
        if f in ("bottom", "top"):
            p = np.column_stack([u * hx, rng.uniform(-hy, hy, m), np.full(m, 0.0 if f == "bottom" else height)])
        elif f in ("x-", "x+"):
            p = np.column_stack([np.full(m, -hx if f == "x-" else hx), u * hy, v * height])
        else:
            p = np.column_stack([u * hx, np.full(m, -hy if f == "y-" else hy), v * height])
        parts.append(p)
    p = np.vstack(parts)
    c, s = np.cos(angle), np.sin(angle)
    xy = p[:, :2] @ np.array([[c, s], [-s, c]]) + centre
    pts = np.column_stack([xy, p[:, 2] + bottom]) + rng.normal(0, sigma, p.shape)
    corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]) @ np.array([[c, s], [-s, c]]) + centre
    return pts, Polygon(corners)


def ccw_exterior(poly):
    """The exterior ring of ``poly``, counter-clockwise."""
    ring = poly.exterior
    return ring if ring.is_ccw else shapely.LinearRing(list(ring.coords)[::-1])


def ring_points(ring, d):
    """Points (N, 2) at arc lengths ``d`` (N,) along the CCW ``ring`` and their outward unit normals."""
    p = shapely.get_coordinates(shapely.line_interpolate_point(ring, d))
    q = shapely.get_coordinates(shapely.line_interpolate_point(ring, (d + 1e-4) % ring.length))
    t = (q - p) / np.linalg.norm(q - p, axis=1)[:, None]
    return p, np.column_stack([t[:, 1], -t[:, 0]])


def _boundary(poly, n, rng):
    ring = ccw_exterior(poly)
    return ring_points(ring, rng.uniform(0, ring.length, n))


def visible(normals, views):
    """(N,) bool: which outward plan normals (N, 2) face one of the view azimuths (degrees); all if None."""
    if views is None:
        return np.ones(len(normals), dtype=bool)
    v = np.array([[np.cos(np.radians(a)), np.sin(np.radians(a))] for a in views])
    return (normals @ v.T > 0.05).any(axis=1)


def scan_prism(poly, z0, z1, n, rng, *, views=None, taper=0.0):
    """Side-surface points of a vertical prism over ``poly`` (scaled by 1 - taper * height fraction)."""
    p, nrm = _boundary(poly, n, rng)
    z = rng.uniform(z0, z1, n)
    c = np.asarray(poly.centroid.coords[0])
    p = c + (p - c) * (1.0 - taper * (z - z0) / (z1 - z0))[:, None]
    keep = visible(nrm, views)
    pts = np.column_stack([p, z])[keep]
    return pts + rng.normal(0, SCAN_SIGMA, pts.shape)


def scan_girder(ring, length, n, rng, *, mode="full", azim_deg=20.0, slope=0.02):
    """Surface points of a straight prismatic girder with section ``ring`` (soffit-centre frame).

    The top face is hidden under the slab.  ``mode``: "full" (every other face), "one_side" (the
    soffit and the faces of one side), "soffit_web" (the soffit and one web, no top flange).
    """
    ring = np.asarray(ring, dtype=np.float64)
    nxt = np.roll(ring, -1, axis=0)
    depth = ring[:, 1].max()
    e = nxt - ring
    el = np.linalg.norm(e, axis=1)
    u = e / el[:, None]
    nrm = np.column_stack([u[:, 1], -u[:, 0]])
    mid = 0.5 * (ring + nxt)
    top = (np.abs(ring[:, 1] - depth) < 1e-9) & (np.abs(nxt[:, 1] - depth) < 1e-9)
    soffit = nrm[:, 1] < -0.9
    keep = {"full": ~top,
            "one_side": ~top & (((mid[:, 0] > -1e-9) & (nrm[:, 0] > -0.05)) | soffit),
            "soffit_web": soffit | ((mid[:, 0] > 0) & (nrm[:, 0] > 0.05) & (mid[:, 1] < 0.85 * depth)),
            }[mode]
    w = el * keep
    k = rng.choice(len(ring), n, p=w / w.sum())
    xy = ring[k] + rng.uniform(0, 1, n)[:, None] * e[k]
    s = rng.uniform(0, length, n)
    a = np.radians(azim_deg)
    t = np.array([np.cos(a), np.sin(a), slope])
    t /= np.linalg.norm(t)
    h = np.cross([0.0, 0.0, 1.0], t)
    h /= np.linalg.norm(h)
    v = np.cross(t, h)
    pts = GIRDER_START + s[:, None] * t + xy[:, :1] * h + xy[:, 1:2] * v
    return pts + rng.normal(0, SCAN_SIGMA, pts.shape), t
