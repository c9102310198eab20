"""The shipped girder catalogue: every section sourced, every profile a valid soffit-centred outline."""

import json

import numpy as np
import pytest
from shapely.geometry import Polygon

from bridgetwin_core.catalogue import (
    CATALOGUE_PATH, families, get_section, load_catalogue, profiled_sections,
)


def test_every_section_has_source_confidence_and_dimensions():
    secs = load_catalogue()
    assert len(secs) == len(json.loads(CATALOGUE_PATH.read_text())["sections"])
    assert len({s.name.lower() for s in secs}) == len(secs)
    for s in secs:
        assert s.source and s.confidence and s.family
        assert 0.3 < s.depth < 3.0


@pytest.mark.parametrize("sec", profiled_sections(), ids=lambda s: s.name)
def test_profiles_are_valid_soffit_centred_outlines(sec):
    ring = sec.profile
    poly = Polygon(ring)
    assert poly.is_valid and poly.exterior.is_ccw
    assert ring[:, 1].min() == pytest.approx(0.0, abs=1e-9)
    assert ring[:, 1].max() == pytest.approx(sec.depth, abs=1e-4)
    assert ring[:, 0].max() == pytest.approx(-ring[:, 0].min(), abs=1e-6)     # symmetric
    assert poly.centroid.x == pytest.approx(0.0, abs=1e-6)
    if sec.bottom_flange_width is not None:
        low = ring[ring[:, 1] <= 0.03]
        assert np.ptp(low[:, 0]) == pytest.approx(sec.bottom_flange_width, abs=0.06)
        assert np.abs(ring[:, 0]).max() * 2 >= sec.bottom_flange_width - 1e-4
    raw = next(x for x in json.loads(CATALOGUE_PATH.read_text())["sections"] if x["name"] == sec.name)
    if raw.get("published_area_m2"):
        assert poly.area == pytest.approx(raw["published_area_m2"], rel=0.05)


def test_families_the_matcher_needs_are_present():
    fams = families()
    for fam in ("AASHTO I-beam", "AASHTO-PCI bulb-tee", "WSDOT wide-flange girder",
                "Y beam (IE/UK)", "SY beam (IE/UK)"):
        assert fam in fams
        assert any(s.family == fam for s in profiled_sections())


def test_get_section_is_case_insensitive_and_rejects_unknown_names():
    assert get_section("aashto type iv").name == "AASHTO Type IV"
    assert get_section(" wf50g ").depth == pytest.approx(1.27)
    with pytest.raises(KeyError, match="no girder section"):
        get_section("Type XI")
