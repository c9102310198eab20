"""Near-catalogue girder sections: matched to the nearest catalogue section, flagged approximate,
modelled with the variant's own (scaled) section."""

from __future__ import annotations

import numpy as np

from bridgetwin_core.catalogue import get_section
from bridgetwin_core.clusters import Cluster
from bridgetwin_core.fit.girder import fit_girder
from bridgetwin_core.model import Profile

from test_fit_girder import scan_girder


def _fit(profile, seed, depth):
    pts, _ = scan_girder(profile, 20.0, 9000, np.random.default_rng(seed), mode="full")
    return fit_girder(Cluster("girder", "g", pts), context={"depth": depth, "span_length": 20.0})


def test_variant_is_named_after_the_nearest_section_and_flagged():
    base = get_section("WF50G")
    prof = np.asarray(base.profile) * np.array([1.06, 1.0])          # 6 % wider flanges and web
    el = _fit(prof, 3, base.depth)
    p = el.psets["Pset_GirderProperties"]
    assert p["GirderType"] == "WF50G"
    assert p["SectionMatch"] == "approximate" and "girder_section_approximate" in el.flags
    assert abs(p["VariantWidthScale"] - 1.06) <= 0.021
    assert p["MatchResidual"] < p["ExactResidual"]
    # the model's section is the variant's: about 6 % wider than the catalogue one
    ring = el.solids[0].profile.points
    assert np.ptp(ring[:, 0]) > 1.03 * np.ptp(np.asarray(base.profile)[:, 0])


def test_exact_section_stays_exact():
    base = get_section("WF50G")
    el = _fit(base.profile, 4, base.depth)
    p = el.psets["Pset_GirderProperties"]
    assert p["GirderType"] == "WF50G" and p["SectionMatch"] == "exact"
    assert "girder_section_approximate" not in el.flags
    assert isinstance(el.solids[0].profile, Profile) and el.solids[0].profile.name == "WF50G"
