"""The synthetic bridge presets: realistic RC slab and beam-slab bridges and the paper's hard cases.

Each preset is a function ``(rng) -> BridgeSpec``; the seed jitters spans, dimensions, grades and
station positions a little (a different seed is a different but similar bridge), while the
structure (labels, pier shapes, girder section) stays what the preset promises.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .bridge import BridgeSpec, PierSpec, ScanSpec, SupportSpec


@dataclass(frozen=True)
class Preset:
    """A named synthetic bridge. ``points`` is the approximate point count at seed 0."""

    name: str
    description: str
    points: int
    kind: str                 # "slab" or "beam-slab"


def _j(rng, x, rel=0.05):
    return float(x * (1.0 + rng.uniform(-rel, rel)))


def _spans(rng, spans, rel=0.04):
    return [round(_j(rng, s, rel), 2) for s in spans]


def _mini(rng):
    return BridgeSpec(
        kind="beam-slab", spans=_spans(rng, [11.0, 11.0]), width=6.4,
        alignment=dict(bearing=_j(rng, 0.3), grade=_j(rng, 0.015), cross_slope=-0.025, z0=6.0),
        clearance=5.0, slab_thickness=0.2, girder_section="AASHTO Type I", n_girders=3, girder_spacing=2.0,
        supports=[SupportSpec(
            piers=[PierSpec("circular", offset=-1.5, width=_j(rng, 0.6)),
                   PierSpec("rectangular", offset=1.5, width=_j(rng, 0.7), depth=_j(rng, 0.5))],
            cap=dict(length=5.6, depth=0.8, width=1.0, end_chamfer=0.4, end_drop=0.35))],
        scan=ScanSpec(angular_step_deg=0.55, under_offsets=(0.0,), beside_sides=("left",),
                      beside_per_side=1, deck_stations=1, mislabel_share=0.3, max_range=50.0))


def _slab_2span(rng):
    return BridgeSpec(
        kind="slab", spans=_spans(rng, [18.0, 18.0]), width=11.0,
        alignment=dict(bearing=_j(rng, 1.1), grade=_j(rng, 0.012), cross_slope=0.025, z0=7.5),
        slab_thickness=_j(rng, 1.0), core_width=7.0, cantilever_root=0.45, cantilever_tip=0.25, chamfer=0.4,
        supports=[SupportSpec(piers=[PierSpec("circular", offset=-2.4, width=_j(rng, 1.0)),
                                     PierSpec("circular", offset=2.4, width=_j(rng, 1.0))])],
        scan=ScanSpec(angular_step_deg=0.315, under_offsets=(-1.5, 2.0), beside_per_side=2, deck_stations=2))


def _beam_slab(rng):
    pier = lambda off: PierSpec("rectangular", offset=off, width=_j(rng, 1.2), depth=_j(rng, 0.9))  # noqa: E731
    sup = lambda: SupportSpec(piers=[pier(-3.6), pier(0.0), pier(3.6)],  # noqa: E731
                              cap=dict(length=10.8, depth=1.3, width=1.8, end_chamfer=0.8, end_drop=0.6))
    return BridgeSpec(
        kind="beam-slab", spans=_spans(rng, [22.0, 26.0, 22.0]), width=12.0,
        alignment=dict(bearing=_j(rng, 0.5), grade=_j(rng, 0.02), cross_slope=-0.025, z0=9.0),
        clearance=8.0, slab_thickness=0.22, girder_section="AASHTO Type IV", n_girders=5, girder_spacing=2.3,
        supports=[sup(), sup()], parapets=True,
        scan=ScanSpec(angular_step_deg=0.34, under_offsets=(-2.3, 2.3), beside_per_side=3, deck_stations=2,
                      mislabel_share=0.3))


def _curved(rng):
    R = _j(rng, 220.0, 0.1)
    spans = _spans(rng, [20.0, 24.0, 20.0])
    total = sum(spans)
    pair = lambda: SupportSpec(piers=[PierSpec("circular", offset=-2.2, width=_j(rng, 0.9)),  # noqa: E731
                                      PierSpec("circular", offset=2.2, width=_j(rng, 0.9))])
    return BridgeSpec(
        kind="slab", spans=spans, width=10.5,
        alignment=dict(bearing=_j(rng, 0.2), radius=R, grade=_j(rng, 0.035), grade2=-_j(rng, 0.025),
                       vc_station=total * 0.5, vc_length=total * 0.7, cross_slope=0.05, z0=7.0),
        slab_thickness=_j(rng, 0.9), core_width=6.6, cantilever_root=0.42, cantilever_tip=0.25, chamfer=0.35,
        supports=[pair(), pair()],
        scan=ScanSpec(angular_step_deg=0.35, under_offsets=(-1.0, 1.5), beside_per_side=3, deck_stations=2))


def _skewed(rng):
    spans = _spans(rng, [15.0, 19.0, 15.0])
    skew = _j(rng, 30.0, 0.03)
    alignment = dict(bearing=_j(rng, 2.0), grade=_j(rng, 0.01), cross_slope=0.025, z0=6.5)
    core_width = 6.4
    phi = np.radians(skew)

    def wall():
        # the wall runs along the skewed support line under the flat core soffit: its corners stay
        # 0.1-0.3 m inside the core edges (beyond them the soffit kinks up into the chamfer)
        depth = _j(rng, 0.8)
        margin = _j(rng, 0.2, 0.5)
        width = 2 * (core_width / 2 - margin - depth / 2 * np.sin(phi)) / np.cos(phi)
        return SupportSpec(piers=[PierSpec("wall", offset=0.0, width=round(width, 3), depth=depth)])
    return BridgeSpec(
        kind="slab", spans=spans, width=10.0, skew_deg=skew, alignment=alignment,
        slab_thickness=_j(rng, 0.85), core_width=core_width, cantilever_root=0.4, cantilever_tip=0.22,
        chamfer=0.3, supports=[wall(), wall()],
        scan=ScanSpec(angular_step_deg=0.375, under_offsets=(-2.5, 2.5), beside_per_side=2, deck_stations=2))


def _sparse_slab(rng):
    spans = _spans(rng, [18.0, 22.0, 18.0])
    s0 = spans[0] + spans[1]
    rect = lambda off: PierSpec("rectangular", offset=off, width=_j(rng, 1.0), depth=_j(rng, 0.7))  # noqa: E731
    return BridgeSpec(
        kind="slab", spans=spans, width=11.0,
        alignment=dict(bearing=_j(rng, 0.8), grade=_j(rng, 0.03), grade2=-0.01, vc_station=sum(spans) * 0.45,
                       vc_length=30.0, cross_slope=-0.025, z0=7.0),
        slab_thickness=_j(rng, 1.0), core_width=7.2, cantilever_root=0.45, cantilever_tip=0.25, chamfer=0.4,
        supports=[SupportSpec(piers=[rect(-2.5), rect(2.5)]), SupportSpec(piers=[rect(-2.5), rect(2.5)])],
        scan=ScanSpec(angular_step_deg=0.262, under_offsets=(0.0,), beside_per_side=2, deck_stations=2,
                      sparse={"from": s0 + 2.0, "to": s0 + spans[2] - 2.0, "keep": 0.04}))


def _one_side_girders(rng):
    return BridgeSpec(
        kind="beam-slab", spans=_spans(rng, [24.0, 24.0]), width=11.5,
        alignment=dict(bearing=_j(rng, 1.4), grade=_j(rng, 0.015), cross_slope=0.025, z0=8.5),
        clearance=7.5, slab_thickness=0.22, girder_section="WF42G", n_girders=4, girder_spacing=2.8,
        supports=[SupportSpec(piers=[PierSpec("circular", offset=-2.8, width=_j(rng, 1.1)),
                                     PierSpec("circular", offset=2.8, width=_j(rng, 1.1))],
                              cap=dict(length=10.4, depth=1.2, width=1.8, end_chamfer=0.7, end_drop=0.5))],
        scan=ScanSpec(angular_step_deg=0.243, under_offsets=(-7.5,), beside_sides=("right",),
                      beside_per_side=3, beside_distance=6.0, deck_stations=1))


def _diaphragm(rng):
    pair = lambda: SupportSpec(piers=[PierSpec("circular", offset=-2.6, width=_j(rng, 1.0)),  # noqa: E731
                                      PierSpec("circular", offset=2.6, width=_j(rng, 1.0))],
                               diaphragm=dict(width=1.4, overhang=0.15))
    return BridgeSpec(
        kind="beam-slab", spans=_spans(rng, [18.0, 22.0, 18.0]), width=11.0,
        alignment=dict(bearing=_j(rng, 0.9), grade=_j(rng, 0.02), cross_slope=-0.025, z0=8.0),
        clearance=7.0, slab_thickness=0.22, girder_section="Y6", n_girders=7, girder_spacing=1.5,
        supports=[pair(), pair()],
        scan=ScanSpec(angular_step_deg=0.323, under_offsets=(-2.2, 2.2), beside_per_side=2, deck_stations=2,
                      mislabel_share=0.3))


def _georef(rng):
    return BridgeSpec(
        kind="beam-slab", spans=_spans(rng, [20.0, 20.0]), width=10.5,
        alignment=dict(bearing=_j(rng, 0.65), grade=_j(rng, 0.02), cross_slope=-0.025, z0=8.0),
        clearance=7.0, slab_thickness=0.22, girder_section="AASHTO Type III", n_girders=4, girder_spacing=2.5,
        supports=[SupportSpec(piers=[PierSpec("circular", offset=-2.5, width=_j(rng, 1.0)),
                                     PierSpec("circular", offset=2.5, width=_j(rng, 1.0))],
                              cap=dict(length=9.6, depth=1.1, width=1.6, end_chamfer=0.6, end_drop=0.45))],
        parapets=True, origin=(512345.0, 4312678.0, 112.0),
        scan=ScanSpec(angular_step_deg=0.324, under_offsets=(0.0,), beside_per_side=2, deck_stations=2))


def _mixed_piers(rng):
    spans = _spans(rng, [15.0, 18.0, 18.0, 15.0])
    return BridgeSpec(
        kind="slab", spans=spans, width=11.0,
        alignment=dict(bearing=_j(rng, 0.4), grade=_j(rng, 0.015), cross_slope=0.025, z0=7.5),
        slab_thickness=_j(rng, 0.95), core_width=7.4, cantilever_root=0.45, cantilever_tip=0.25, chamfer=0.4,
        supports=[
            SupportSpec(piers=[PierSpec("octagonal", offset=-2.6, width=_j(rng, 1.3), depth=_j(rng, 1.0),
                                        params=dict(chamfer=0.3)),
                               PierSpec("rounded", offset=2.6, width=_j(rng, 2.0), depth=_j(rng, 0.8))]),
            SupportSpec(piers=[PierSpec("hammerhead", offset=0.0, width=_j(rng, 1.6), depth=_j(rng, 1.2),
                                        params=dict(head_width=6.0, head_height=1.8, flare_height=1.3))]),
            SupportSpec(piers=[PierSpec("tapered", offset=-2.6, width=_j(rng, 1.4), depth=_j(rng, 1.0),
                                        params=dict(top_width=1.0, top_depth=0.75)),
                               PierSpec("inclined", offset=2.6, width=_j(rng, 0.9),
                                        params=dict(lean_deg=4.0, lean_azimuth_deg=90.0))]),
        ],
        scan=ScanSpec(angular_step_deg=0.311, under_offsets=(0.0,), beside_per_side=3, deck_stations=2))


def _large(rng):
    circ = lambda off: PierSpec("circular", offset=off, width=_j(rng, 1.4))  # noqa: E731
    sup = lambda: SupportSpec(piers=[circ(-4.4), circ(0.0), circ(4.4)],  # noqa: E731
                              cap=dict(length=14.0, depth=1.6, width=2.2, end_chamfer=1.0, end_drop=0.7))
    spans = _spans(rng, [32.0, 35.0, 35.0, 32.0])
    return BridgeSpec(
        kind="beam-slab", spans=spans, width=14.5,
        alignment=dict(bearing=_j(rng, 0.3), grade=_j(rng, 0.025), grade2=-0.015, vc_station=sum(spans) / 2,
                       vc_length=80.0, cross_slope=-0.025, z0=11.0),
        clearance=10.0, slab_thickness=0.25, girder_section="WF74G", n_girders=6, girder_spacing=2.5,
        supports=[sup(), sup(), sup()], parapets=True,
        scan=ScanSpec(angular_step_deg=0.205, under_offsets=(-3.0, 3.0), beside_per_side=4, deck_stations=3))


#: name -> (description, approximate points at seed 0, kind, spec factory)
_PRESETS: dict[str, tuple[str, int, str, Callable]] = {
    "mini": ("Test preset: tiny 2-span beam-slab bridge (AASHTO Type I girders, one cap on a circular "
             "and a rectangular pier), few stations; generates in a few seconds", 130_000, "beam-slab", _mini),
    "slab-2span": ("Straight 2-span solid slab bridge with tapering cantilevers, cross-fall and grade, "
                   "two circular piers under the slab", 900_000, "slab", _slab_2span),
    "beam-slab": ("Straight 3-span beam-slab bridge: AASHTO Type IV girders, rectangular piers on "
                  "crossheads, parapets, junction mislabelling", 1_100_000, "beam-slab", _beam_slab),
    "curved": ("3-span slab bridge on a circular alignment (R about 220 m) with a crest vertical curve "
               "and 5 % superelevation, circular pier pairs", 900_000, "slab", _curved),
    "skewed": ("3-span slab bridge skewed about 30 degrees, one wall pier per support along the skew",
               800_000, "slab", _skewed),
    "sparse-slab": ("3-span slab bridge whose third span deck is only sparsely scanned (the paper's "
                    "bridge 4), rectangular piers, vertical curve", 800_000, "slab", _sparse_slab),
    "one-side-girders": ("2-span WF42G beam-slab bridge scanned from one side only: the far girder "
                         "faces are missing (the paper's bridge 7)", 700_000, "beam-slab", _one_side_girders),
    "diaphragm": ("3-span Y-beam bridge with upstand diaphragms at girder level over the piers, "
                  "labelled piercap (the paper's bridge 10)", 1_100_000, "beam-slab", _diaphragm),
    "georef": ("2-span beam-slab bridge (AASHTO Type III) in national-grid coordinates: easting "
               "~512 km, northing ~4313 km, deck at ~120 m", 700_000, "beam-slab", _georef),
    "mixed-piers": ("4-span slab bridge with octagonal, rounded-end, hammerhead, tapered and inclined "
                    "piers", 1_000_000, "slab", _mixed_piers),
    "large": ("4-span beam-slab bridge with 32-35 m spans, WF74G girders, a vertical curve and many "
              "stations: about 4 million points, for scale", 4_000_000, "beam-slab", _large),
}


def list_presets() -> list[Preset]:
    """Every preset, in a stable order."""
    return [Preset(name, d, pts, kind) for name, (d, pts, kind, _) in _PRESETS.items()]


def preset_spec(name: str, rng: np.random.Generator) -> BridgeSpec:
    return _PRESETS[name][3](rng)


def preset_names() -> list[str]:
    return list(_PRESETS)
