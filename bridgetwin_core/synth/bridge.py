"""Parametric RC slab and beam-slab bridges built as exact closed meshes, with their truths.

A :class:`BridgeSpec` (what a preset chooses) becomes a :class:`Bridge`: a list of
:class:`Component` (name in the folder convention, label, closed :class:`~.geometry.Mesh`, and a
``truth`` dict of what the fitters must find), the alignment, the ground level and the scanner
stations.  Coordinates are local metres; ``Bridge.origin`` is the georeferenced offset.

Junctions are built to touch, not intersect: piers end on the slab soffit, the cap soffit or the
diaphragm soffit (their top ring follows that surface), girder top flanges touch the slab soffit at
their low edge, girders end on the diaphragm faces; caps sit a bearing gap below the girders.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from ..catalogue import get_section
from .alignment import Alignment
from ..geometry.polygon import polygon_area
from .geometry import (MESH_TOLERANCE, Mesh, circle_polygon, octagon_polygon, prism,
                       rectangle_polygon, stadium_polygon, triangulate_polygon, tube)

#: Pier shape detail -> the paper's three classes (section 3.4.3).
PIER_CLASSES = {
    "circular": "circular", "inclined": "circular",
    "rectangular": "quadrilateral", "wall": "quadrilateral", "tapered": "quadrilateral",
    "rounded": "other", "octagonal": "other", "hammerhead": "other",
    # the class is the cross-section's shape: a tapered circular column is circular, a column
    # whose width flares out towards its top has rectangular sections
    "tapered_circular": "circular", "flared": "quadrilateral",
}

Z = np.array([0.0, 0.0, 1.0])


# =========================================================================== specs

@dataclass
class PierSpec:
    """One pier of a support. ``offset``: along the support line from the centreline (+ left).

    ``width`` is along the support line (the diameter for circular/inclined), ``depth`` across it.
    ``params``: chamfer (octagonal), top_width/top_depth (tapered), head_width/head_height/
    flare_height (hammerhead), lean_deg/lean_azimuth_deg (inclined, azimuth from the support line),
    top_diameter (tapered_circular), top_width/flare_height (flared: the width grows along a
    quadratic over the top ``flare_height`` metres).
    """

    shape: str
    offset: float = 0.0
    width: float = 1.0
    depth: float = 1.0
    params: dict = field(default_factory=dict)


@dataclass
class SupportSpec:
    """An intermediate support: its piers and either a cap (crosshead) or an upstand diaphragm."""

    piers: list[PierSpec]
    cap: dict | None = None        # length, depth, width, end_chamfer, end_drop, bearing_gap
    diaphragm: dict | None = None  # width (along the bridge), overhang (beyond the outer girders)


@dataclass
class ScanSpec:
    """Scanner settings and station layout (see :mod:`.scanner`)."""

    angular_step_deg: float = 0.2
    max_range: float = 80.0
    min_range: float = 0.6
    noise_sigma: float = 0.0025
    mixed_fraction: float = 0.001
    mislabel_share: float = 0.0        # share of points within mislabel_band of a junction relabelled
    mislabel_band: float = 0.05
    max_incidence_deg: float = 86.0
    oversample: float = 4.0
    station_height: float = 1.6
    under_offsets: tuple = (0.0,)      # lateral offsets (m) of the under-deck station(s) in each span
    beside_sides: tuple = ("left", "right")
    beside_distance: float = 8.0       # from the deck edge
    beside_per_side: int = 2
    deck_stations: int = 2
    sparse: dict | None = None         # {"from": s0, "to": s1, "keep": fraction} thins the slab


@dataclass
class BridgeSpec:
    """Everything a bridge is made from; ``presets`` fills one in per preset and seed."""

    kind: str                           # "slab" (solid slab deck) or "beam-slab"
    spans: list
    width: float
    alignment: dict                     # Alignment fields (length is set from the spans)
    skew_deg: float = 0.0
    clearance: float = 7.0              # deck top at its lowest to the ground
    slab_thickness: float = 1.0         # solid slab core depth / beam-slab deck slab depth
    core_width: float = 7.0             # solid slab: soffit width of the core
    cantilever_root: float = 0.45
    cantilever_tip: float = 0.25
    chamfer: float = 0.4                # solid slab: horizontal width of the core's sloping edge
    girder_section: str | None = None
    n_girders: int = 0
    girder_spacing: float = 2.0
    girder_end_gap: float = 0.05        # half the joint between girders over a cap
    abutment_seat: float = 1.2          # abutment depth along the bridge
    bearing_gap: float = 0.06
    supports: list = field(default_factory=list)
    abutments: bool = True
    parapets: bool = False
    parapet_width: float = 0.35
    parapet_height: float = 1.0
    origin: tuple = (0.0, 0.0, 0.0)
    scan: ScanSpec = field(default_factory=ScanSpec)
    # the random family's additions (at their defaults every preset is built as before)
    span_sections: list | None = None   # girder section per span (None: girder_section everywhere)
    girder_variant: dict | None = None  # a manufacturer's variant: {"depth_scale", "width_scale",
    #                                     "spans": [1-based spans it applies to] or None for all}
    occluders: list = field(default_factory=list)   # ground boxes: {"xy", "size": (a, b, h), "yaw"}
    family: dict | None = None          # the random family's draws that are no BridgeSpec field

    def to_dict(self) -> dict:
        d = asdict(self)
        for key in ("span_sections", "girder_variant", "occluders", "family"):
            if not d[key]:                 # the presets' metadata stays as it was
                del d[key]
        return d


@dataclass(frozen=True)
class GirderShape:
    """The section of one span's girders: a catalogue profile, or a variant of one."""

    name: str                 # the catalogue section (the base of a variant)
    family: str
    profile: np.ndarray       # (M, 2) CCW, soffit centre at y = 0
    depth: float
    flange_half: float        # half the top flange width
    bottom_half: float        # half the bottom flange width
    exact: bool               # False: a variant, not equal to any catalogue section
    variant: dict | None = None


def girder_shape(name: str, variant: dict | None = None) -> GirderShape:
    """The :class:`GirderShape` of catalogue section ``name``, scaled by ``variant`` if given."""
    sec = get_section(name)
    if not sec.has_profile:
        raise ValueError(f"girder section {sec.name} has no profile")
    prof = np.asarray(sec.profile, dtype=np.float64)
    if polygon_area(prof) < 0:
        prof = prof[::-1]
    if variant:
        prof = prof - np.array([0.0, prof[:, 1].min()])
        prof = prof * np.array([variant.get("width_scale", 1.0), variant.get("depth_scale", 1.0)])
    top = prof[:, 1] >= prof[:, 1].max() - 0.01
    bot = prof[:, 1] <= prof[:, 1].min() + 0.01
    return GirderShape(name=sec.name, family=sec.family, profile=prof,
                       depth=float(prof[:, 1].max() - prof[:, 1].min()),
                       flange_half=float(np.abs(prof[top, 0]).max()),
                       bottom_half=float(np.abs(prof[bot, 0]).max()), exact=not variant,
                       variant=dict(variant) if variant else None)


# =========================================================================== results

@dataclass
class Component:
    """One bridge component: ``name`` is the file stem (``pier_2``), ``label`` its folder label."""

    name: str
    label: str
    mesh: Mesh
    truth: dict = field(default_factory=dict)


@dataclass
class Station:
    name: str
    position: np.ndarray
    kind: str            # "under", "beside" or "deck"


@dataclass
class Bridge:
    """A built synthetic bridge in local coordinates (``global = local + origin``)."""

    preset: str
    seed: int
    spec: BridgeSpec
    alignment: Alignment
    components: list
    stations: list
    ground_z: float
    origin: np.ndarray
    supports: list = field(default_factory=list)   # support line stations (abutments included)

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(name)

    def by_label(self, label: str) -> list:
        return [c for c in self.components if c.label == label]


# =========================================================================== builder

def build(spec: BridgeSpec, preset: str = "", seed: int = 0, rng: np.random.Generator | None = None) -> Bridge:
    """Build every component mesh of ``spec`` and place the scanner stations."""
    rng = rng if rng is not None else np.random.default_rng(seed)
    b = _Builder(spec)
    b.slab()
    if spec.kind == "beam-slab":
        b.girders()
    b.supports_()
    if spec.abutments:
        b.abutments()
    if spec.parapets:
        b.parapets()
    for i, occ in enumerate(spec.occluders, start=1):
        b.occluder(i, occ)
    stations = _stations(b, rng)
    return Bridge(preset=preset, seed=seed, spec=spec, alignment=b.al, components=b.components,
                  stations=stations, ground_z=b.ground_z, origin=np.asarray(spec.origin, dtype=np.float64),
                  supports=[float(s) for s in b.support_s])


class _Builder:
    def __init__(self, spec: BridgeSpec):
        self.spec = spec
        total = float(sum(spec.spans))
        self.al = Alignment(length=total, **spec.alignment)
        self.tan_skew = float(np.tan(np.radians(spec.skew_deg)))
        self.support_s = np.concatenate([[0.0], np.cumsum(spec.spans)])
        s = np.linspace(0, total, 200)
        self.ground_z = float(self.al.z(s).min() - spec.clearance)
        self.components: list[Component] = []
        self.girder_ends: dict[int, list[np.ndarray]] = {}   # support index -> soffit points (N, 3)
        self.girder_info: list[dict] = []
        self.shapes: list[GirderShape] = []          # per span
        if spec.girder_section or spec.span_sections:
            names = spec.span_sections or [spec.girder_section] * len(spec.spans)
            var = spec.girder_variant
            for k, name in enumerate(names, start=1):
                on = var and (var.get("spans") is None or k in var["spans"])
                self.shapes.append(girder_shape(name, var if on else None))
        # the deepest / widest section sets what the diaphragms and abutments must cover
        self.girder_depth = max((g.depth for g in self.shapes), default=0.0)
        self.flange_half = max((g.flange_half for g in self.shapes), default=0.0)
        self.bottom_half = max((g.bottom_half for g in self.shapes), default=0.0)

    # ------------------------------------------------------------ frames and surfaces
    def support_frame(self, s: float):
        """(centre xy, a: unit support-line direction (horizontal 3D), b3: 3D tangent)."""
        c = self.al.xy(s)
        cph, sph = np.cos(np.radians(self.spec.skew_deg)), np.sin(np.radians(self.spec.skew_deg))
        a2 = cph * self.al.normal(s) + sph * self.al.tangent(s)
        return c, np.array([a2[0], a2[1], 0.0]), self.al.tangent3(s)

    def section_polygon(self) -> np.ndarray:
        sp = self.spec
        w2 = sp.width / 2
        if sp.kind == "slab":
            c2, h, r, t, ch = sp.core_width / 2, sp.slab_thickness, sp.cantilever_root, sp.cantilever_tip, sp.chamfer
            return np.array([[-c2, -h], [c2, -h], [c2 + ch, -r], [w2, -t], [w2, 0.0], [-w2, 0.0],
                             [-w2, -t], [-c2 - ch, -r]])
        return rectangle_polygon(sp.width, sp.slab_thickness) - np.array([0.0, sp.slab_thickness / 2])

    def soffit_v(self, n) -> np.ndarray:
        """Slab soffit below the top surface at offset ``n`` (negative numbers)."""
        sp = self.spec
        n = np.asarray(n, dtype=np.float64)
        if sp.kind != "slab":
            return np.full(n.shape, -sp.slab_thickness)
        c2, w2, ch = sp.core_width / 2, sp.width / 2, sp.chamfer
        xs = [-w2, -c2 - ch, -c2, c2, c2 + ch, w2]
        vs = [-sp.cantilever_tip, -sp.cantilever_root, -sp.slab_thickness, -sp.slab_thickness,
              -sp.cantilever_root, -sp.cantilever_tip]
        return np.interp(n, xs, vs)

    def soffit_z(self, xy) -> np.ndarray:
        s, n = self.al.station_offset(xy)
        return self.al.top_z(s, n) + self.soffit_v(n)

    def sweep(self, poly: np.ndarray, s0: float, s1: float) -> Mesh:
        """Sweep a (u, v) section along the alignment between stations (skewed ends)."""
        ds = self.al.sweep_step(MESH_TOLERANCE)
        k = max(2, int(np.ceil((s1 - s0) / ds)) + 1)
        st = np.linspace(s0, s1, k)[:, None] + poly[None, :, 0] * self.tan_skew
        u = np.broadcast_to(poly[None, :, 0], st.shape)
        v = np.broadcast_to(poly[None, :, 1], st.shape)
        xy = self.al.point(st, u)
        z = self.al.top_z(st, u) + v
        return tube(np.concatenate([xy, z[..., None]], axis=-1), poly)

    # ------------------------------------------------------------ components
    def add(self, name, label, mesh, **truth):
        self.components.append(Component(name, label, mesh, truth))

    def slab(self):
        sp = self.spec
        poly = self.section_polygon()
        mesh = self.sweep(poly, 0.0, self.al.length)
        self.add("slab_deck", "slab", mesh, kind=sp.kind, width=sp.width, thickness=sp.slab_thickness,
                 section=poly.tolist(), alignment=self.al.to_dict(), span_lengths=list(map(float, sp.spans)),
                 skew_deg=sp.skew_deg,
                 section_note="(u, v): u offset left of the centreline, v below the top surface "
                              "before cross slope; the top surface is z(s) + cross_slope * u")

    def girders(self):
        sp = self.spec
        ng = sp.n_girders
        offsets = (np.arange(ng) - (ng - 1) / 2) * sp.girder_spacing
        for k in range(len(sp.spans)):
            s_a, s_b = self.support_s[k], self.support_s[k + 1]
            da = self._end_clear(k, start=True)
            db = self._end_clear(k + 1, start=False)
            for j, n in enumerate(offsets):
                pa = self.al.point(s_a + da + n * self.tan_skew, n)
                pb = self.al.point(s_b - db + n * self.tan_skew, n)
                name = f"girder_s{k + 1}_g{j + 1}"
                self._girder(name, k, j, float(n), pa, pb)

    def _end_clear(self, support: int, start: bool) -> float:
        """Horizontal distance from a support line to the girder end."""
        sp = self.spec
        last = len(sp.spans)
        if support == 0 or support == last:
            return 0.25
        sup = sp.supports[support - 1]
        if sup.diaphragm:
            g = float(self.al.grade_at(self.support_s[support]))
            return sup.diaphragm.get("width", 1.2) / 2 / np.sqrt(1 + g * g)
        return sp.girder_end_gap

    def _girder(self, name, span, j, n, pa, pb):
        sp = self.spec
        g = self.shapes[span]
        d = pb - pa
        length_h = float(np.linalg.norm(d))
        dh = d / length_h
        lat = np.array([-dh[1], dh[0]])
        hw = g.flange_half

        def required_top(q):                       # lowest slab soffit above the top flange
            z1 = self.soffit_z(q + hw * lat)
            z2 = self.soffit_z(q - hw * lat)
            return np.minimum(z1, z2)
        t = np.linspace(0, 1, 81)
        q = pa[None, :] + t[:, None] * d[None, :]
        req = required_top(q)
        line = req[0] + t * (req[-1] - req[0])
        shift = min(0.0, float((req - line).min()))
        za = req[0] + shift - g.depth
        zb = req[-1] + shift - g.depth
        a3 = np.array([pa[0], pa[1], za])
        b3 = np.array([pb[0], pb[1], zb])
        lat3 = np.array([lat[0], lat[1], 0.0])
        mesh = prism(g.profile - np.array([0.0, g.profile[:, 1].min()]), a3, lat3, Z, b3 - a3)
        length = float(np.linalg.norm(b3 - a3))
        extra = {} if g.exact else dict(exact=False, variant=g.variant, variant_of=g.name)
        # a variant's section is the one it is a variant of (its shape), not the nearest in depth
        self.add(name, "girder", mesh, section=g.name,
                 family=g.family,
                 depth=g.depth, span=span + 1, index=j + 1, offset=n, **extra,
                 start_bottom_centre=a3.tolist(), end_bottom_centre=b3.tolist(), length=length,
                 slope=float((zb - za) / length_h), span_length=float(sp.spans[span]))
        # soffit samples near both ends, for the cap / abutment seats
        for sup, p0, inward in ((span, a3, 1.0), (span + 1, b3, -1.0)):
            axis = (b3 - a3) / length * inward
            pts = []
            for dist in (0.0, 0.5, 1.0):
                c = p0 + axis * dist
                for side in (-1.0, 1.0):
                    pts.append(c + side * g.bottom_half * lat3)
            self.girder_ends.setdefault(sup, []).append(np.array(pts))

    def supports_(self):
        sp = self.spec
        pier_no = 0
        for k, sup in enumerate(sp.supports, start=1):
            s = float(self.support_s[k])
            c, a, b3 = self.support_frame(s)
            top_fn = self.soffit_z
            if sup.cap:
                top_fn = self._cap(k, s, c, a, b3, sup.cap)
            elif sup.diaphragm:
                top_fn = self._diaphragm(k, s, c, a, b3, sup.diaphragm)
            for p in sup.piers:
                pier_no += 1
                self._pier(f"pier_{pier_no}", k, p, c, a, top_fn)

    def _frame_coords(self, pts, c, a, b3):
        """World points -> (u along a, w along b3, z above the plane through c spanned by a, b3)."""
        m = np.array([[a[0], b3[0]], [a[1], b3[1]]])
        uw = np.linalg.solve(m, (pts[:, :2] - c).T).T
        return uw[:, 0], uw[:, 1], pts[:, 2] - uw[:, 1] * b3[2]

    def _cap(self, k, s, c, a, b3, cap):
        sp = self.spec
        length, depth, width = cap["length"], cap["depth"], cap["width"]
        ch, drop = cap.get("end_chamfer", 0.0), cap.get("end_drop", 0.0)
        pts = np.concatenate(self.girder_ends.get(k, [])) if k in self.girder_ends else None
        if pts is not None:
            u, w, zl = self._frame_coords(pts, c, a, b3)
            a1 = float(np.polyfit(u, zl, 1)[0])
            a0 = float((zl - a1 * u).min() - sp.bearing_gap)
        else:                                       # no girders: under the slab soffit
            uu = np.linspace(-length / 2, length / 2, 21)
            q = c[None, :] + uu[:, None] * a[None, :2]
            zl = self.soffit_z(q)
            a1 = float(np.polyfit(uu, zl, 1)[0])
            a0 = float((zl - a1 * uu).min())
        top = lambda u: a0 + a1 * u          # noqa: E731
        if pts is not None and np.abs(u).max() > length / 2 - 1e-6:
            raise ValueError(f"piercap_{k}: the girders' bottom flanges reach {np.abs(u).max():.3f} m from "
                             f"the cap centre but the cap top only {length / 2:.3f} m; lengthen the cap")
        zb = min(top(-length / 2), top(length / 2)) - depth
        poly = np.array([[-length / 2 + ch, zb], [length / 2 - ch, zb], [length / 2, zb + drop],
                         [length / 2, top(length / 2)], [-length / 2, top(-length / 2)],
                         [-length / 2, zb + drop]])
        if ch == 0 and drop == 0:
            poly = poly[[0, 1, 3, 4]]
        origin = np.array([c[0], c[1], 0.0]) - width / 2 * b3
        mesh = prism(poly, origin, a, Z, width * b3)
        centre = np.array([c[0], c[1], (zb + top(0.0)) / 2])
        style = {"style": cap["style"]} if "style" in cap else {}
        self.add(f"piercap_{k}", "piercap", mesh, type="cap", **style, support=k, station=s, length=length,
                 depth_at_centre=float(top(0.0) - zb), width=width, top_slope=a1, soffit_z=float(zb),
                 centre=centre.tolist(), axis=a.tolist(), end_chamfer=ch, end_drop=drop)
        p0 = np.array([c[0], c[1], zb])
        return _plane_z(p0, a, b3)

    def _diaphragm(self, k, s, c, a, b3, dia):
        sp = self.spec
        width = dia.get("width", 1.2)
        cphi = np.cos(np.radians(sp.skew_deg))
        span_n = (sp.n_girders - 1) * sp.girder_spacing + 2 * self.bottom_half + 2 * dia.get("overhang", 0.15)
        length = span_n / cphi
        uu = np.linspace(-length / 2, length / 2, 21)
        q = c[None, :] + uu[:, None] * a[None, :2]
        zl = self.soffit_z(q)
        a1, a0 = (float(v) for v in np.polyfit(uu, zl, 1))
        # deep enough to cover the girder end faces: the girders' bottoms are level across, the
        # diaphragm soffit follows the cross slope, so the downhill bottom corners set the depth
        depth = self.girder_depth + abs(self.al.cross_slope) * (self.flange_half + self.bottom_half)
        top = lambda u: a0 + a1 * u          # noqa: E731
        poly = np.array([[-length / 2, top(-length / 2) - depth], [length / 2, top(length / 2) - depth],
                         [length / 2, top(length / 2)], [-length / 2, top(-length / 2)]])
        origin = np.array([c[0], c[1], 0.0]) - width / 2 * b3
        mesh = prism(poly, origin, a, Z, width * b3)
        self.add(f"piercap_{k}", "piercap", mesh, type="upstand_diaphragm", support=k, station=s,
                 length=float(length), depth=float(depth), width=width, top_slope=a1,
                 centre=[float(c[0]), float(c[1]), float(a0 - depth / 2)], axis=a.tolist(),
                 note="upstand diaphragm at girder level (an embedded pier cap)")
        p0 = np.array([c[0], c[1], a0 - depth])
        return _plane_z(p0, a + a1 * Z, b3)

    def _pier(self, name, k, p: PierSpec, c, a, top_fn: Callable):
        e1 = a[:2]
        e2 = np.array([-e1[1], e1[0]])
        centre = c + p.offset * e1
        zb = self.ground_z
        zt = float(top_fn(centre[None, :])[0])
        shape = p.shape
        prm = p.params
        info = dict(pier_class=PIER_CLASSES[shape], shape=shape, support=k, offset=p.offset,
                    width=p.width, depth=p.depth, bottom_z=zb, height=zt - zb,
                    bottom_centre=[float(centre[0]), float(centre[1]), zb])
        shift_fn = None
        if shape in ("circular", "inclined"):
            r = p.width / 2
            info.update(diameter=p.width)
            if shape == "inclined":
                lean = np.radians(prm.get("lean_deg", 4.0))
                az = np.radians(prm.get("lean_azimuth_deg", 90.0))
                ld = np.cos(az) * e1 + np.sin(az) * e2
                ell = circle_polygon(r, rx=r / np.cos(lean))          # ellipse, long axis along x
                rot = np.array([[np.cos(az), -np.sin(az)], [np.sin(az), np.cos(az)]])
                poly = ell @ rot.T
                shift_fn = lambda z: np.tan(lean) * (z - zb)[..., None] * ld   # noqa: E731
                axis = np.array([*(np.sin(lean) * ld), np.cos(lean)])
                info.update(lean_deg=float(np.degrees(lean)), axis=axis.tolist(),
                            note="horizontal sections are ellipses; the section normal to the axis "
                                 "is a circle of the given diameter")
            else:
                poly = circle_polygon(r)
            levels = [(zb, poly), (zt, poly)]
        elif shape in ("rectangular", "wall"):
            poly = rectangle_polygon(p.width, p.depth)
            levels = [(zb, poly), (zt, poly)]
        elif shape == "rounded":
            levels = [(zb, stadium_polygon(p.width, p.depth)), (zt, stadium_polygon(p.width, p.depth))]
        elif shape == "octagonal":
            chamfer = prm.get("chamfer", 0.25 * min(p.width, p.depth))
            info.update(chamfer=chamfer)
            poly = octagon_polygon(p.width, p.depth, chamfer)
            levels = [(zb, poly), (zt, poly)]
        elif shape == "tapered":
            tw, td = prm.get("top_width", 0.8 * p.width), prm.get("top_depth", 0.8 * p.depth)
            info.update(top_width=tw, top_depth=td)
            levels = [(zb, rectangle_polygon(p.width, p.depth)), (zt, rectangle_polygon(tw, td))]
        elif shape == "tapered_circular":
            rt = prm.get("top_diameter", 0.8 * p.width) / 2
            poly = circle_polygon(max(p.width / 2, rt))       # one vertex count for both rings
            poly = poly * (p.width / 2 / np.abs(poly).max())
            info.update(diameter=p.width, top_diameter=2 * rt)
            levels = [(zb, poly), (zt, poly * (2 * rt / p.width))]
        elif shape == "flared":
            tw, fh = prm.get("top_width", 1.6 * p.width), prm.get("flare_height", 1.5)
            info.update(top_width=tw, flare_height=fh)
            z1 = zt - fh
            levels = [(zb, rectangle_polygon(p.width, p.depth)), (z1, rectangle_polygon(p.width, p.depth))]
            for f in np.linspace(0, 1, 7)[1:]:
                levels.append((z1 + f * fh, rectangle_polygon(p.width + (tw - p.width) * f * f, p.depth)))
        elif shape == "hammerhead":
            hw_, hh, fh = prm.get("head_width", 3 * p.width), prm.get("head_height", 1.8), prm.get("flare_height", 1.2)
            info.update(head_width=hw_, head_height=hh, flare_height=fh)
            z1 = zt - hh
            levels = [(zb, rectangle_polygon(p.width, p.depth)), (z1, rectangle_polygon(p.width, p.depth))]
            for f in np.linspace(0, 1, 7)[1:]:
                w = p.width + (hw_ - p.width) * (1 - np.sqrt(1 - f * f))
                levels.append((z1 + f * fh, rectangle_polygon(w, p.depth)))
            levels.append((zt, rectangle_polygon(hw_, p.depth)))
        else:
            raise ValueError(f"unknown pier shape {shape!r}")
        rings = []
        for i, (z, poly) in enumerate(levels):
            xy = centre + poly[:, :1] * e1 + poly[:, 1:2] * e2
            zz = np.full(len(poly), z)
            if shift_fn is not None:
                xy = xy + shift_fn(zz)
            if i == len(levels) - 1:                 # top follows the supported surface
                base = centre + poly[:, :1] * e1 + poly[:, 1:2] * e2
                for _ in range(3):
                    zz = top_fn(xy)
                    xy = base + (shift_fn(zz) if shift_fn is not None else 0.0)
            rings.append(np.column_stack([xy, zz]))
        _check_top_on_support(name, rings[-1], levels[0][1], top_fn)
        mesh = tube(np.stack(rings), levels[0][1])
        top_c = centre + (shift_fn(np.array(zt)) if shift_fn is not None else 0.0)
        info.update(top_centre=[float(top_c[0]), float(top_c[1]), zt], plan_axis=e1.tolist())
        info.setdefault("axis", (np.array([*(top_c - centre), zt - zb]) / np.linalg.norm([*(top_c - centre), zt - zb])).tolist())
        self.add(name, "pier", mesh, **info)

    def abutments(self):
        sp = self.spec
        cphi = np.cos(np.radians(sp.skew_deg))
        if sp.kind == "slab":
            along = sp.core_width / cphi
        else:
            along = ((sp.n_girders - 1) * sp.girder_spacing + 2 * self.bottom_half + 0.6) / cphi
        last = len(sp.spans)
        for i, (sup, sgn) in enumerate(((0, 1.0), (last, -1.0)), start=1):
            s = float(self.support_s[sup])
            c, a, b3 = self.support_frame(s)
            t = self.al.tangent(s)
            if sp.kind == "slab":
                top_fn = self.soffit_z
            else:
                pts = np.concatenate(self.girder_ends[sup])
                u, w, zl = self._frame_coords(pts, c, a, b3)
                a1 = float(np.polyfit(u, zl, 1)[0])
                a0 = float((zl - a1 * u).min() - sp.bearing_gap)
                top_fn = _plane_z(np.array([c[0], c[1], a0]), a + a1 * Z, b3)
            d = sp.abutment_seat
            corners = np.array([[-along / 2, 0.0], [along / 2, 0.0], [along / 2, d], [-along / 2, d]])
            if sgn < 0:
                corners = corners[::-1] * np.array([1.0, -1.0])
            xy = c + corners[:, :1] * a[:2] + corners[:, 1:2] * t
            bottom = np.column_stack([xy, np.full(4, self.ground_z)])
            topr = np.column_stack([xy, top_fn(xy)])
            local = np.column_stack([corners[:, 0], corners[:, 1]])
            mesh = tube(np.stack([bottom, topr]), local)
            self.add(f"abutment_{i}", "abutment", mesh, station=s, note="not fitted (other label)")

    def occluder(self, i: int, occ: dict):
        """Something on the ground that hides parts of the bridge from the scanner (vehicles,
        vegetation, stockpiles): scanned, but labelled ``occluder``, which the twin skips."""
        mesh = _occluder_mesh(occ["xy"], occ["size"], occ.get("yaw", 0.0), self.ground_z)
        self.add(f"occluder_{i}", "occluder", mesh, note="not fitted (other label)")

    def parapets(self):
        sp = self.spec
        w2, pw, ph = sp.width / 2, sp.parapet_width, sp.parapet_height
        for name, u0 in (("parapet_n", w2 - pw), ("parapet_s", -w2)):
            poly = np.array([[u0, 0.0], [u0 + pw, 0.0], [u0 + pw, ph], [u0, ph]])
            self.add(name, "parapet", self.sweep(poly, 0.0, self.al.length), note="not fitted (other label)")


def _occluder_mesh(xy, size, yaw: float, ground_z: float) -> Mesh:
    """A box standing on the ground: plan centre ``xy``, ``size`` (a, b, height), ``yaw`` radians."""
    ax = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    ay = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    return prism(rectangle_polygon(size[0], size[1]), [xy[0], xy[1], ground_z], ax, ay, [0.0, 0.0, size[2]])


def _check_top_on_support(name: str, ring: np.ndarray, polygon: np.ndarray, top_fn: Callable,
                          tol: float = 2 * MESH_TOLERANCE) -> None:
    """Raise if the flat top faces of a pier (``ring`` closed like ``polygon``) leave ``top_fn``.

    The ring's vertices are on the supporting surface by construction; its faces are only if that
    surface is planar over the whole footprint (a footprint reaching past a soffit kink, e.g. into
    a solid slab's chamfer, would give a twisted top that cuts into the slab).
    """
    tri = ring[triangulate_polygon(polygon)]                       # (T, 3, 3)
    w = np.array([[1, 1, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1]], dtype=np.float64)
    w /= w.sum(axis=1, keepdims=True)                              # centroids and edge midpoints
    q = np.einsum("bk,tkd->tbd", w, tri).reshape(-1, 3)
    dev = np.abs(q[:, 2] - top_fn(q[:, :2]))
    if dev.max() > tol:
        raise ValueError(f"{name}: its top leaves the supporting surface by {dev.max():.3f} m (the "
                         "surface is not planar over the footprint); make the pier fit under the flat "
                         "part of the slab soffit, cap or diaphragm")


def _plane_z(p0: np.ndarray, d1: np.ndarray, d2: np.ndarray) -> Callable:
    """z(xy) of the plane through ``p0`` spanned by ``d1`` and ``d2``."""
    n = np.cross(d1, d2)
    if n[2] < 0:
        n = -n

    def z(xy):
        xy = np.asarray(xy, dtype=np.float64)
        return p0[2] - ((xy[..., 0] - p0[0]) * n[0] + (xy[..., 1] - p0[1]) * n[1]) / n[2]
    return z


def _stations(b: _Builder, rng: np.random.Generator) -> list:
    sp, sc, al = b.spec, b.spec.scan, b.al
    out = []
    h = sc.station_height
    w2 = sp.width / 2
    for k in range(len(sp.spans)):
        s0, s1 = b.support_s[k], b.support_s[k + 1]
        for i, off in enumerate(sc.under_offsets):
            s = 0.5 * (s0 + s1) + rng.uniform(-0.1, 0.1) * (s1 - s0)
            n = off + rng.uniform(-0.3, 0.3)
            xy = al.point(s + n * b.tan_skew, n)
            out.append(Station(f"under_s{k + 1}_{i + 1}", np.array([xy[0], xy[1], b.ground_z + h]), "under"))
    for side in sc.beside_sides:
        sgn = 1.0 if side == "left" else -1.0
        for i in range(sc.beside_per_side):
            s = al.length * (i + 0.5) / sc.beside_per_side + rng.uniform(-2, 2)
            n = sgn * (w2 + sc.beside_distance + rng.uniform(-1, 1))
            xy = al.point(s, n)
            out.append(Station(f"beside_{side}_{i + 1}", np.array([xy[0], xy[1], b.ground_z + h]), "beside"))
    for i in range(sc.deck_stations):
        s = al.length * (i + 0.5) / sc.deck_stations + rng.uniform(-1, 1)
        n = rng.uniform(-0.5, 0.5)
        xy = al.point(s, n)
        out.append(Station(f"deck_{i + 1}", np.array([xy[0], xy[1], float(al.top_z(s, n)) + h]), "deck"))
    return out
