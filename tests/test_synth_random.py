"""The randomised bridge family: the seed fixes the bridge, meshes are closed, truths complete."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bridgetwin_core.catalogue import get_section
from bridgetwin_core.cli import main
from bridgetwin_core.synth import PIER_CLASSES, RANDOM, build_bridge

SEEDS = range(12)


@pytest.fixture(scope="module")
def bridges():
    return {s: build_bridge(RANDOM, s) for s in SEEDS}


def test_same_seed_same_bridge(bridges):
    again = build_bridge(RANDOM, 3)
    b = bridges[3]
    assert [c.name for c in again.components] == [c.name for c in b.components]
    for c1, c2 in zip(again.components, b.components):
        np.testing.assert_array_equal(c1.mesh.vertices, c2.mesh.vertices)
    assert [st.position.tolist() for st in again.stations] == [st.position.tolist() for st in b.stations]
    assert build_bridge(RANDOM, 4).spec.to_dict() != b.spec.to_dict()


def test_meshes_closed_and_truths_complete(bridges):
    for seed, b in bridges.items():
        for c in b.components:
            assert c.mesh.is_closed(), (seed, c.name)
            assert c.mesh.volume > 0, (seed, c.name)
            if c.label == "pier":
                assert c.truth["pier_class"] == PIER_CLASSES[c.truth["shape"]]
            if c.label == "girder":
                sec = get_section(c.truth["section"])
                exact = c.truth.get("exact", True)
                # an exact section has the catalogue depth; a variant differs from it
                assert (abs(c.truth["depth"] - sec.depth) < 1e-3) == exact, (seed, c.name)
                # a variant is named after the section it is a variant of, not the nearest in depth
                assert exact or c.truth["section"] == c.truth["variant_of"], (seed, c.name)


def test_family_is_varied(bridges):
    specs = [b.spec for b in bridges.values()]
    assert {s.kind for s in specs} == {"slab", "beam-slab"}
    assert len({len(s.spans) for s in specs}) >= 3
    assert any(s.skew_deg > 0 for s in specs) and any(s.skew_deg == 0 for s in specs)
    shapes = {c.truth["shape"] for b in bridges.values() for c in b.by_label("pier")}
    assert len(shapes) >= 5
    for s in specs:
        assert all(8.0 <= L <= 45.0 for L in s.spans) and 1 <= len(s.spans) <= 5
        r = s.alignment.get("radius", 0.0)
        assert r == 0.0 or abs(r) >= 150.0
        assert abs(s.alignment["grade"]) <= 0.06 and 0 <= s.skew_deg <= 45


def test_cli_writes_random_bridge(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["synth", RANDOM, "--seed", "1", "-o", str(out)]) == 0
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["preset"] == RANDOM and meta["seed"] == 1
    assert meta["parameters"]["family"]["attempt"] >= 0
    for c in meta["components"]:
        assert (out / c["truth"]).exists()
        if c["file"]:
            assert (out / c["file"]).stat().st_size > 0
