"""The randomised bridge family: ``random_spec(seed)`` draws a whole :class:`~.bridge.BridgeSpec`.

The presets are bridges the fitters were developed on; this family is for measuring how they
generalise.  Every aspect is drawn from a wide, realistic range (issue 12's table), and the seed
fixes every draw (``numpy`` ``SeedSequence([seed, 3, attempt])``).  A draw the builder rejects (a
pier top reaching past the flat part of a soffit, a cap too short for its girders) is redrawn
with the next ``attempt``, so ``(seed)`` still fixes the bridge.

Scanning layouts: under-deck stations in every span, plus ground stations beside the bridge on
both sides, on one side, or none ("deck only": the deck-top stations are then the only others),
near (3-6 m from the deck edge) or far (10-20 m).  Point counts are kept modest (the angular step
grows with the bridge's size) so a few dozen bridges run in minutes on a 2-core machine.
"""

from __future__ import annotations

import numpy as np

from ..catalogue import profiled_sections
from .alignment import Alignment
from .bridge import BridgeSpec, PierSpec, ScanSpec, SupportSpec

#: Catalogue families the random girders come from (those with profile polygons).
GIRDER_FAMILIES = ("AASHTO I-beam", "AASHTO-PCI bulb-tee", "WSDOT wide-flange girder", "Y beam (IE/UK)",
                   "SY beam (IE/UK)")
PIER_SHAPES = ("circular", "rectangular", "rounded", "wall", "octagonal", "tapered", "tapered_circular",
               "flared", "inclined")
CAP_STYLES = ("rectangular", "chamfered", "dropped-end", "hammerhead", "integral")
#: Redraws before giving up on a seed (each one is a new, independent draw).
MAX_ATTEMPTS = 40


def family_rng(seed: int, attempt: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), 3, int(attempt)]))


def random_spec(rng: np.random.Generator) -> BridgeSpec:
    """One random bridge; see the module docstring for the ranges."""
    kind = "slab" if rng.random() < 0.4 else "beam-slab"
    n_spans = int(rng.choice([1, 2, 3, 4, 5], p=[0.15, 0.3, 0.3, 0.15, 0.1]))
    lo, hi = (8.0, 24.0) if kind == "slab" else (12.0, 45.0)
    spans = [round(float(rng.uniform(lo, hi)), 2) for _ in range(n_spans)]
    total = sum(spans)
    skew = 0.0 if rng.random() < 0.45 else float(rng.uniform(5.0, 45.0))
    alignment = _alignment(rng, total)
    fam: dict = {"skew_deg": skew}
    if kind == "slab":
        spec = _slab_deck(rng, spans, skew, alignment, fam)
    else:
        spec = _beam_slab_deck(rng, spans, skew, alignment, fam)
    spec.scan = _scan(rng, spec, fam)
    spec.occluders = _occluders(rng, Alignment(length=total, **alignment), spec.width / 2)
    spec.family = fam
    return spec


def _alignment(rng, total: float) -> dict:
    al = dict(bearing=float(rng.uniform(0, 2 * np.pi)), z0=float(rng.uniform(4.0, 30.0)))
    if rng.random() < 0.4:
        al["radius"] = float(rng.choice([-1, 1]) * rng.uniform(150.0, 800.0))
    g1 = float(rng.uniform(0.0, 0.06) * rng.choice([-1, 1]))
    al["grade"] = g1
    if rng.random() < 0.5 and total > 20:
        g2 = float(np.clip(g1 + rng.uniform(-0.07, 0.07), -0.06, 0.06))
        al.update(grade2=g2, vc_station=float(total * rng.uniform(0.3, 0.7)),
                  vc_length=float(total * rng.uniform(0.3, 1.0)))
    if "radius" in al:               # superelevation: the outer edge up
        al["cross_slope"] = float(-np.sign(al["radius"]) * rng.uniform(0.02, 0.06))
    else:                            # cross-fall one way (one-way fall is common on slab decks)
        al["cross_slope"] = float(rng.choice([-1, 1]) * rng.uniform(0.01, 0.03))
    return al


def _slab_deck(rng, spans, skew, alignment, fam) -> BridgeSpec:
    width = float(rng.uniform(7.0, 14.0))
    core = float(width * rng.uniform(0.5, 0.75))
    thick = float(rng.uniform(0.45, 1.2))
    root = float(min(thick - 0.1, rng.uniform(0.3, 0.55)))
    tip = float(min(root - 0.05, rng.uniform(0.15, 0.3)))
    chamfer = float(rng.uniform(0.15, 0.6))
    spec = BridgeSpec(kind="slab", spans=spans, width=width, alignment=alignment, skew_deg=skew,
                      clearance=float(rng.uniform(4.0, 12.0)), slab_thickness=thick, core_width=core,
                      cantilever_root=root, cantilever_tip=tip, chamfer=chamfer)
    phi = np.radians(skew)
    usable = core / 2 - 0.15                        # piers and caps stay under the flat core
    for _ in spans[1:]:
        integral = rng.random() < 0.3
        n_cols = int(rng.integers(1, 4))
        shape = str(rng.choice(PIER_SHAPES))
        if integral:                                # a crosshead cast with the slab, on columns
            depth = float(rng.uniform(0.5, 1.0))
            cwidth = float(rng.uniform(0.8, 1.6))
            length = 2 * (usable - cwidth / 2 * np.sin(phi)) / np.cos(phi) - 0.1
            cap = _cap_dims(rng, "integral", length, depth, cwidth)
            piers = _columns(rng, shape, n_cols, 0.8 * length / 2, max_width=min(cwidth - 0.1, 1.4))
            spec.supports.append(SupportSpec(piers=piers, cap=cap))
        else:
            piers = _columns(rng, shape, n_cols, usable, max_width=1.6, skew=phi)
            spec.supports.append(SupportSpec(piers=piers))
        fam.setdefault("supports", []).append(dict(cap="integral" if integral else None, shape=shape,
                                                   n_columns=n_cols))
    return spec


def _beam_slab_deck(rng, spans, skew, alignment, fam) -> BridgeSpec:
    family = str(rng.choice(GIRDER_FAMILIES))
    secs = sorted((s for s in profiled_sections() if s.family == family), key=lambda s: s.depth)
    one_type = rng.random() < 0.7
    longest = max(spans)
    names = []
    for L in spans:                                 # span/depth about 15-25
        target = (longest if one_type else L) / rng.uniform(15.0, 25.0)
        names.append(min(secs, key=lambda s: abs(s.depth - target)).name)
    if one_type:
        names = [names[0]] * len(spans)
    top_flange = max(s.top_flange_width for s in secs if s.name in names)
    spacing = float(rng.uniform(max(1.2, top_flange + 0.1), 3.5))
    width = float(rng.uniform(7.0, 16.0))
    overhang = float(rng.uniform(0.5, 1.4))
    n_girders = max(2, int(round((width - 2 * overhang) / spacing)) + 1)
    width = (n_girders - 1) * spacing + 2 * overhang
    variant = None
    if rng.random() < 0.25:                         # a manufacturer's variant of the section
        deeper = rng.random() < 0.5
        variant = dict(depth_scale=float(rng.uniform(1.04, 1.1) if deeper else rng.uniform(0.9, 0.96)),
                       width_scale=float(rng.uniform(0.94, 1.06)))
    spec = BridgeSpec(kind="beam-slab", spans=spans, width=width, alignment=alignment, skew_deg=skew,
                      clearance=float(rng.uniform(4.5, 12.0)), slab_thickness=float(rng.uniform(0.18, 0.3)),
                      girder_section=names[0], span_sections=None if one_type else names,
                      girder_variant=variant, n_girders=n_girders, girder_spacing=spacing,
                      bearing_gap=float(rng.uniform(0.04, 0.12)), parapets=bool(rng.random() < 0.4))
    phi = np.radians(skew)
    bottom = max(s.bottom_flange_width for s in secs if s.name in names)
    need = ((n_girders - 1) * spacing + bottom) / np.cos(phi)
    for _ in spans[1:]:
        style = str(rng.choice(CAP_STYLES))
        shape = str(rng.choice(PIER_SHAPES))
        if style == "integral":                     # an upstand diaphragm at girder level
            spec.supports.append(SupportSpec(piers=_columns(rng, shape, int(rng.integers(1, 4)),
                                                            0.35 * need, max_width=1.2),
                                             diaphragm=dict(width=float(rng.uniform(1.0, 1.8)),
                                                            overhang=float(rng.uniform(0.1, 0.3)))))
            fam.setdefault("supports", []).append(dict(cap=style, shape=shape))
            continue
        n_cols = 1 if style == "hammerhead" else int(rng.integers(1, 5))
        length = need + 2 * float(rng.uniform(0.3, 0.9))
        depth = float(rng.uniform(0.8, 1.8))
        cwidth = float(rng.uniform(1.2, 2.4))
        cap = _cap_dims(rng, style, length, depth, cwidth)
        reach = 0.15 * length if n_cols == 1 else 0.38 * length
        piers = _columns(rng, shape, n_cols, reach, max_width=min(cwidth - 0.1, 1.8))
        spec.supports.append(SupportSpec(piers=piers, cap=cap))
        fam.setdefault("supports", []).append(dict(cap=style, shape=shape, n_columns=n_cols))
    return spec


def _cap_dims(rng, style: str, length: float, depth: float, width: float) -> dict:
    if style in ("rectangular", "integral"):
        ch = drop = 0.0
    elif style == "chamfered":
        ch = drop = float(rng.uniform(0.1, 0.3))
    elif style == "dropped-end":
        ch, drop = float(rng.uniform(0.3, 1.0)), float(rng.uniform(0.3, 0.6) * depth)
    else:                                           # hammerhead: long tapering cantilevers
        ch, drop = float(rng.uniform(0.25, 0.4) * length), float(rng.uniform(0.4, 0.7) * depth)
    return dict(length=float(length), depth=float(depth), width=float(width), end_chamfer=ch,
                end_drop=drop, style=style)


def _columns(rng, shape: str, n: int, reach: float, max_width: float, skew: float = 0.0) -> list:
    """``n`` columns of one shape spread over +-``reach`` along the support line."""
    offsets = [0.0] if n == 1 else list(np.linspace(-reach, reach, n) * rng.uniform(0.75, 1.0))
    gap = 2 * reach / max(n - 1, 1) if n > 1 else 2 * reach
    out = []
    for off in offsets:
        w = float(min(max_width, 0.7 * gap, rng.uniform(0.6, 1.5)))
        d = float(min(w * rng.uniform(0.55, 1.0), max_width))
        prm: dict = {}
        s = shape
        if s == "wall":
            w = float(min(max(gap * 0.7, w), 2 * reach * 0.9, 4.0)) if n == 1 else w
            d = float(rng.uniform(0.5, 0.9))
        elif s == "rounded":
            w, d = float(max(w, d * 1.6)), float(d)
            w = float(min(w, 0.8 * gap))
            d = float(min(d, 0.6 * w))
        elif s == "octagonal":
            prm = dict(chamfer=float(0.25 * min(w, d)))
        elif s == "tapered":
            prm = dict(top_width=float(w * rng.uniform(0.7, 0.9)), top_depth=float(d * rng.uniform(0.7, 0.9)))
        elif s == "tapered_circular":
            prm = dict(top_diameter=float(w * rng.uniform(0.7, 0.9)))
        elif s == "flared":
            prm = dict(top_width=float(min(w * rng.uniform(1.3, 1.8), 0.95 * gap)),
                       flare_height=float(rng.uniform(1.0, 2.0)))
        elif s == "inclined":
            prm = dict(lean_deg=float(rng.uniform(1.0, 5.0)), lean_azimuth_deg=float(rng.uniform(0, 360)))
        out.append(PierSpec(s, offset=float(off), width=w, depth=d, params=prm))
    return out


def _scan(rng, spec: BridgeSpec, fam: dict) -> ScanSpec:
    total = sum(spec.spans)
    layout = str(rng.choice(["both", "one", "deck"], p=[0.5, 0.35, 0.15]))
    far = bool(rng.random() < 0.4)
    sides = {"both": ("left", "right"), "one": (str(rng.choice(["left", "right"])),), "deck": ()}[layout]
    half = 0.5 * (spec.width - 2.0) if spec.kind == "slab" else 0.5 * (spec.n_girders - 1) * spec.girder_spacing
    n_under = 1 if rng.random() < 0.6 else 2
    under = tuple(float(v) for v in rng.uniform(-half, half, n_under))
    # the angular step grows with the bridge so point counts stay near 0.3-0.7 M
    step = float(np.clip(0.3 * np.sqrt(total * spec.width / 250.0), 0.3, 0.9) * rng.uniform(0.9, 1.15))
    sparse = None
    if rng.random() < 0.25:
        a = float(rng.uniform(0.0, 0.7) * total)
        sparse = {"from": a, "to": a + float(rng.uniform(0.1, 0.3) * total), "keep": float(rng.uniform(0.03, 0.2))}
    fam.update(scan_layout=layout, scan_far=far)
    return ScanSpec(angular_step_deg=step, under_offsets=under, beside_sides=sides,
                    beside_distance=float(rng.uniform(10.0, 20.0) if far else rng.uniform(3.0, 6.0)),
                    beside_per_side=max(1, int(np.ceil(total / 35.0))),
                    deck_stations=max(1, int(np.ceil(total / 40.0))),
                    noise_sigma=float(rng.uniform(0.0015, 0.004)),
                    mixed_fraction=float(rng.uniform(0.0005, 0.003)),
                    mislabel_share=float(rng.choice([0.0, rng.uniform(0.1, 0.4)])), sparse=sparse)


def _occluders(rng, al: Alignment, half_width: float) -> list:
    """0-3 boxes on the ground beside the deck (vehicles, vegetation, stockpiles) between it and
    the ground stations: they shadow piers and girders, and touch no component."""
    out = []
    for _ in range(int(rng.integers(0, 4))):
        s = float(rng.uniform(0.1, 0.9) * al.length)
        n = float(rng.choice([-1, 1]) * (half_width + rng.uniform(1.5, 4.0)))
        size = (float(rng.uniform(1.0, 4.0)), float(rng.uniform(1.0, 2.5)), float(rng.uniform(1.0, 2.5)))
        xy = al.point(s, n)
        out.append(dict(xy=[float(xy[0]), float(xy[1])], size=size,
                        yaw=float(al.heading(s) + rng.uniform(-0.3, 0.3))))
    return out
