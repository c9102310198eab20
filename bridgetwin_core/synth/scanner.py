"""Terrestrial laser scanner simulation over a :class:`~.bridge.Bridge`.

Per station:

1. every component surface facing the station (back faces of closed meshes are never visible) is
   sampled at random, area-weighted, with about ``oversample`` samples per scanner pixel (the count
   per triangle comes from the solid angle it subtends; long triangles are split to <= 0.5 m first so
   the density is even within each);
2. each sample falls in a pixel of the station's spherical grid: rings of constant elevation
   ``angular_step`` apart, each ring split into as many azimuth cells as fit at that elevation (an
   equal-area grid, so the zenith above an under-deck station is not oversampled); the nearest sample
   of each pixel is the return (a spherical depth buffer: occlusion, shadows, density falling with
   range, a maximum range all follow);
3. returns at grazing incidence are dropped, the range gets Gaussian noise along the ray;
4. mixed pixels: at a small share of depth discontinuities between neighbouring pixels a point is put
   between the foreground edge and the background (labelled with the foreground component).

Then, over all stations: optional thinning of one slab region (a sparsely scanned deck), and
optional mislabelling: a share of the points within ``mislabel_band`` of another component's
surface get that component's label (segmentation errors at junctions).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..errors import Cancelled  # noqa: F401  (progress callbacks may raise it; we let it through)
from ..progress import report
from .geometry import sample_triangles, subdivide_triangles

_CHUNK = 1_500_000          # samples per vectorised batch
_SCAN_EDGE = 0.5            # max triangle edge for sampling (m)


@dataclass
class ScanResult:
    """Points per component (local coordinates) and how they came about."""

    points: dict
    mixed: dict                 # name -> bool mask of mixed-pixel points
    mislabelled: dict           # name -> bool mask of points that belong to another component
    stations: list = field(default_factory=list)    # per-station dicts (name, kind, position, n_points)
    n_samples: int = 0

    @property
    def n_points(self) -> int:
        return int(sum(len(p) for p in self.points.values()))


def scan(bridge, *, seed: int | None = None, progress=None, angular_step_deg: float | None = None) -> ScanResult:
    """Scan every station of ``bridge``; deterministic for a given ``seed`` (default: the bridge's)."""
    sc = bridge.spec.scan
    step = np.radians(angular_step_deg if angular_step_deg is not None else sc.angular_step_deg)
    rng = np.random.default_rng(np.random.SeedSequence([bridge.seed if seed is None else seed, 7]))
    comps = bridge.components
    tri_list, comp_list, nrm_list = [], [], []
    for ci, c in enumerate(comps):
        t, src = subdivide_triangles(c.mesh.triangles, _SCAN_EDGE)
        tri_list.append(t)
        comp_list.append(np.full(len(t), ci, dtype=np.int32))
        nrm_list.append(c.mesh.face_normals()[src])
    tris = np.concatenate(tri_list)
    tcomp = np.concatenate(comp_list)
    tnrm = np.concatenate(nrm_list)
    grid = _Grid(step)

    all_pts, all_comp, all_mixed = [], [], []
    st_info = []
    n_samples = 0
    for si, st in enumerate(bridge.stations):
        report(progress, f"scanning station {si + 1}/{len(bridge.stations)}", si / len(bridge.stations))
        pts, comp, mixed, ns = _scan_station(st.position, tris, tcomp, tnrm, grid, sc, rng)
        n_samples += ns
        all_pts.append(pts)
        all_comp.append(comp)
        all_mixed.append(mixed)
        st_info.append(dict(name=st.name, kind=st.kind, position=[float(v) for v in st.position],
                            n_points=int(len(pts))))
    report(progress, f"scanning station {len(bridge.stations)}/{len(bridge.stations)}", 1.0)
    pts = np.concatenate(all_pts)
    comp = np.concatenate(all_comp)
    mixed = np.concatenate(all_mixed)

    if sc.sparse:
        slab = [i for i, c in enumerate(comps) if c.label == "slab"]
        s, _ = bridge.alignment.station_offset(pts[:, :2])
        region = np.isin(comp, slab) & (s >= sc.sparse["from"]) & (s <= sc.sparse["to"])
        keep = ~region | (rng.random(len(pts)) < sc.sparse["keep"])
        pts, comp, mixed = pts[keep], comp[keep], mixed[keep]

    true_comp = comp.copy()
    if sc.mislabel_share > 0:
        report(progress, "mislabelling junctions", 0.0)
        comp = _mislabel(pts, comp, mixed, comps, sc.mislabel_band, sc.mislabel_share, rng)

    out_pts, out_mixed, out_wrong = {}, {}, {}
    order = np.argsort(comp, kind="stable")
    bounds = np.searchsorted(comp[order], np.arange(len(comps) + 1))
    for ci, c in enumerate(comps):
        sel = order[bounds[ci]:bounds[ci + 1]]
        out_pts[c.name] = pts[sel]
        out_mixed[c.name] = mixed[sel]
        out_wrong[c.name] = true_comp[sel] != ci
    return ScanResult(out_pts, out_mixed, out_wrong, st_info, n_samples)


class _Grid:
    """Equal-area spherical pixel grid: elevation rings, azimuth cells per ring."""

    def __init__(self, step: float):
        self.step = step
        self.n_rings = int(np.ceil(np.pi / step))
        el = -np.pi / 2 + (np.arange(self.n_rings) + 0.5) * step
        self.n_az = np.maximum(1, np.round(2 * np.pi * np.cos(el) / step)).astype(np.int64)
        self.offset = np.concatenate([[0], np.cumsum(self.n_az)[:-1]])

    def pixel(self, d: np.ndarray, r: np.ndarray):
        el = np.arcsin(np.clip(d[:, 2] / r, -1.0, 1.0))
        az = np.arctan2(d[:, 1], d[:, 0])
        ring = np.minimum(((el + np.pi / 2) / self.step).astype(np.int64), self.n_rings - 1)
        naz = self.n_az[ring]
        cell = ((az + np.pi) / (2 * np.pi) * naz).astype(np.int64) % naz
        return self.offset[ring] + cell, ring


def _nearest_per_pixel(pid: np.ndarray, r: np.ndarray, rmax: float) -> np.ndarray:
    """Indices of the nearest sample of every pixel, in pixel order."""
    key = pid.astype(np.float64) + r / (rmax * 1.0001)
    order = np.argsort(key)
    p = pid[order]
    first = np.ones(len(p), dtype=bool)
    first[1:] = p[1:] != p[:-1]
    return order[first]


def _stratified_offsets(a, e1, e2, tri, counts, rng):
    """Evenly spread random points on triangles ``a + u e1 + v e2`` (station-relative, float32).

    ``tri`` repeats each triangle index ``counts`` times; the points of one triangle follow a
    jittered rank-1 lattice warped onto it (see :func:`.geometry.sample_triangles`).
    """
    n = np.repeat(counts, counts)
    start = np.repeat(np.cumsum(counts) - counts, counts)
    k = np.arange(len(tri)) - start
    u1 = ((k + rng.random(len(tri), dtype=np.float32)) / n).astype(np.float32)
    u2 = np.mod(k * 0.6180339887498949 + np.repeat(rng.random(len(counts)), counts), 1.0).astype(np.float32)
    r1 = np.sqrt(u1)
    w1 = r1 * (1.0 - u2)
    w2 = r1 * u2
    return a[tri] + w1[:, None] * e1[tri] + w2[:, None] * e2[tri]


def _solid_angles(a, b, c):
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    num = np.abs(np.einsum("ij,ij->i", a, np.cross(b, c)))
    den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb
           + np.einsum("ij,ij->i", b, c) * la)
    return 2.0 * np.arctan2(num, den), np.minimum(np.minimum(la, lb), lc), np.maximum(np.maximum(la, lb), lc)


def _scan_station(S, tris, tcomp, tnrm, grid: _Grid, sc, rng):
    S = np.asarray(S, dtype=np.float64)
    cen = tris.mean(axis=1)
    facing = np.einsum("ij,ij->i", tnrm, cen - S) < 0
    a, b, c = tris[:, 0] - S, tris[:, 1] - S, tris[:, 2] - S
    omega, rmin, rmax = _solid_angles(a, b, c)
    vis = facing & (rmin < sc.max_range) & (rmax > sc.min_range) & (omega > 0)
    idx = np.nonzero(vis)[0]
    pix_omega = grid.step ** 2
    expect = sc.oversample * omega[idx] / pix_omega * (rmax[idx] / np.maximum(rmin[idx], 1e-3)) ** 2
    counts = np.floor(expect + rng.random(len(idx))).astype(np.int64)
    keep = counts > 0
    idx, counts = idx[keep], counts[keep]
    csum = np.cumsum(counts)
    n_total = int(csum[-1]) if len(csum) else 0

    cand = []       # per chunk: (pid, ring, r, point, tri)
    a32 = a.astype(np.float32)
    e1 = (b - a).astype(np.float32)
    e2 = (c - a).astype(np.float32)
    start = 0
    while start < len(idx):
        base = csum[start - 1] if start else 0
        stop = int(np.searchsorted(csum, base + _CHUNK, side="right"))
        stop = max(stop, start + 1)
        ti, cn = idx[start:stop], counts[start:stop]
        tri = np.repeat(ti, cn)
        d = _stratified_offsets(a32, e1, e2, tri, cn, rng)       # sample - station, float32
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        ok = (r >= sc.min_range) & (r <= sc.max_range)
        d, r, tri = d[ok], r[ok], tri[ok]
        pid, ring = grid.pixel(d, r)
        w = _nearest_per_pixel(pid, r, sc.max_range)
        cand.append((pid[w], ring[w], r[w].astype(np.float64), S + d[w].astype(np.float64), tri[w]))
        start = stop
    if not cand:
        z = np.zeros((0, 3))
        return z, np.zeros(0, dtype=np.int32), np.zeros(0, dtype=bool), 0
    pid, ring, r, p, tri = (np.concatenate(x) for x in zip(*cand))
    w = _nearest_per_pixel(pid, r, sc.max_range)
    pid, ring, r, p, tri = pid[w], ring[w], r[w], p[w], tri[w]
    d = (p - S) / r[:, None]
    # grazing returns are lost
    cosi = np.abs(np.einsum("ij,ij->i", tnrm[tri], d))
    good = cosi >= np.cos(np.radians(sc.max_incidence_deg))
    # mixed pixels at depth edges between neighbouring cells of a ring
    nb = (pid[1:] == pid[:-1] + 1) & (ring[1:] == ring[:-1]) & (np.abs(r[1:] - r[:-1]) > 0.5)
    nb &= good[1:] & good[:-1]
    edges = np.nonzero(nb)[0]
    n_mix = min(len(edges), int(round(sc.mixed_fraction * good.sum())))
    pick = rng.choice(edges, size=n_mix, replace=False) if n_mix else np.zeros(0, dtype=np.int64)
    i0, i1 = pick, pick + 1
    fg = np.where(r[i0] < r[i1], i0, i1)
    bg = np.where(r[i0] < r[i1], i1, i0)
    mdir = d[fg] + d[bg]
    mdir /= np.linalg.norm(mdir, axis=1, keepdims=True)
    mr = r[fg] + rng.uniform(0.1, 0.9, n_mix) * (r[bg] - r[fg])
    mix_comp = tcomp[tri[fg]]

    r, d, tri = r[good], d[good], tri[good]
    r_noisy = r + rng.normal(0.0, sc.noise_sigma, len(r))
    pts = S + d * r_noisy[:, None]
    mix_pts = S + mdir * mr[:, None]
    out = np.concatenate([pts, mix_pts])
    comp = np.concatenate([tcomp[tri], mix_comp]).astype(np.int32)
    mixed = np.concatenate([np.zeros(len(pts), dtype=bool), np.ones(n_mix, dtype=bool)])
    return out, comp, mixed, n_total


def _mislabel(pts, comp, mixed, comps, band, share, rng):
    """Relabel ``share`` of the points within ``band`` of another component's surface.

    Coarse to fine: the other components' triangles, split to <= 0.25 m, mark the 0.3 m voxels
    around them (a surface point is within 0.25 m of its triangle's centroid); points in a voxel
    marked by another component are candidates; that component's triangles near the candidates are
    then sampled at 2 cm and the candidates within ``band`` of a sample qualify.
    """
    new = comp.copy()
    cell, reach = 0.3, band + 0.2
    subs = []
    for c in comps:
        st, _ = subdivide_triangles(c.mesh.triangles, 0.25)
        subs.append(st)
    cens = [st.mean(axis=1) for st in subs]
    lo = np.minimum(pts.min(axis=0), np.min([c.min(axis=0) for c in cens], axis=0)) - 2 * cell
    hi = np.maximum(pts.max(axis=0), np.max([c.max(axis=0) for c in cens], axis=0)) + 2 * cell
    dims = np.ceil((hi - lo) / cell).astype(np.int64) + 1

    def keys(ijk):
        return (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    nbr = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"), axis=-1).reshape(-1, 3)
    nbr_key = (nbr[:, 0] * dims[1] + nbr[:, 1]) * dims[2] + nbr[:, 2]     # no wrap: 2 cells of padding
    vk, vc = [], []
    for ci, cen in enumerate(cens):
        v = np.unique(keys(np.floor((cen - lo) / cell).astype(np.int64)))
        k = np.unique((v[:, None] + nbr_key[None, :]).ravel())
        vk.append(k)
        vc.append(np.full(len(k), ci, dtype=np.int32))
    vk, vc = np.concatenate(vk), np.concatenate(vc)
    order = np.argsort(vk, kind="stable")
    vk, vc = vk[order], vc[order]
    cand = np.nonzero(~mixed)[0]
    pk = keys(np.floor((pts[cand] - lo) / cell).astype(np.int64))
    a = np.searchsorted(vk, pk, "left")
    b = np.searchsorted(vk, pk, "right")
    cnt = b - a
    pi = np.repeat(cand, cnt)
    slot = np.repeat(a - np.cumsum(cnt) + cnt, cnt) + np.arange(cnt.sum())
    other = vc[slot]
    keep = other != comp[pi]
    pi, other = pi[keep], other[keep]
    taken = np.zeros(len(pts), dtype=bool)
    pair = comp[pi].astype(np.int64) * len(comps) + other
    order = np.argsort(pair, kind="stable")
    pi, pair = pi[order], pair[order]
    starts = np.nonzero(np.r_[True, pair[1:] != pair[:-1]])[0]
    for g0, g1 in zip(starts, np.r_[starts[1:], len(pair)]):
        bi = int(pair[g0] % len(comps))
        idx = pi[g0:g1]
        q = pts[idx]
        st, cen = subs[bi], cens[bi]
        box = np.all((cen >= q.min(axis=0) - reach) & (cen <= q.max(axis=0) + reach), axis=1)
        tsel, cb = st[box], cen[box]
        if not len(tsel):
            continue
        dq, _ = cKDTree(q).query(cb, distance_upper_bound=reach)
        tsel = tsel[np.isfinite(dq)]
        if not len(tsel):
            continue
        areas = 0.5 * np.linalg.norm(np.cross(tsel[:, 1] - tsel[:, 0], tsel[:, 2] - tsel[:, 0]), axis=1)
        spacing = 0.02
        n = np.floor(areas / spacing ** 2 + rng.random(len(tsel))).astype(np.int64)
        samples = np.concatenate([sample_triangles(tsel, n, rng, stratified=True), tsel.reshape(-1, 3)])
        dist, _ = cKDTree(samples).query(q, distance_upper_bound=band)
        close = idx[np.isfinite(dist) & (dist < band)]
        close = close[~taken[close]]
        chosen = close[rng.random(len(close)) < share]
        new[chosen] = bi
        taken[close] = True
    return new
