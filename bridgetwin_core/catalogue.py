"""Precast girder catalogues (reference data in ``data/girder_catalogue.json``, sources per section)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np


#: The shipped catalogue (read beside this module, so it works however the package was installed).
CATALOGUE_PATH = Path(__file__).resolve().parent / "data" / "girder_catalogue.json"


@dataclass(frozen=True)
class GirderSection:
    """One published precast section; ``profile`` is its outline (soffit centre origin, y up, CCW)."""

    name: str
    family: str
    depth: float
    bottom_flange_width: float | None
    top_flange_width: float | None
    web_width: float | None
    profile: np.ndarray | None      # (M, 2) metres, or None when only dimensions are published
    source: str
    confidence: str

    @property
    def has_profile(self) -> bool:
        return self.profile is not None


@lru_cache(maxsize=1)
def load_catalogue() -> tuple[GirderSection, ...]:
    """Every section of the shipped catalogue, in file order."""
    text = CATALOGUE_PATH.read_text("utf-8")
    out = []
    for s in json.loads(text)["sections"]:
        pts = s.get("profile_points")
        out.append(GirderSection(
            name=s["name"], family=s["family"], depth=float(s["depth"]),
            bottom_flange_width=s.get("bottom_flange_width"),
            top_flange_width=s.get("top_flange_width"), web_width=s.get("web_width"),
            profile=None if pts is None else np.asarray(pts, dtype=np.float64),
            source=s.get("source", ""), confidence=s.get("confidence", ""),
        ))
    return tuple(out)


def get_section(name: str) -> GirderSection:
    """The section called ``name`` (case-insensitive), e.g. "AASHTO Type IV", "WF50G", "SY2"."""
    key = name.strip().lower()
    for s in load_catalogue():
        if s.name.lower() == key:
            return s
    raise KeyError(f"no girder section named {name!r} in the catalogue")


def profiled_sections() -> tuple[GirderSection, ...]:
    """The sections that have a profile polygon (the ones template matching can use)."""
    return tuple(s for s in load_catalogue() if s.has_profile)


def families() -> tuple[str, ...]:
    """The section families in the catalogue, in file order."""
    seen: dict[str, None] = {}
    for s in load_catalogue():
        seen.setdefault(s.family, None)
    return tuple(seen)
