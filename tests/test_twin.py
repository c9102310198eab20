"""twin(): a small synthetic bridge (curved deck on two pier caps, piers, girders) end to end."""

import time

import numpy as np
import pytest

from bridgetwin_core.clusters import Cluster, ClusterSet
from bridgetwin_core.errors import Cancelled, FitError
from bridgetwin_core.fit import twin
from bridgetwin_core.fit.twin import girder_context
from bridgetwin_core.model import BridgeModel
from test_fit_piercap import box_cap
from test_fit_slab import BOX_SECTION, Deck

try:
    from bridgetwin_core.fit import fit_pier  # noqa: F401
    HAVE_PIER = True
except ImportError:
    HAVE_PIER = False


def cylinder(n, rng, centre, radius, z0, z1, sigma=0.003):
    th = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(z0, z1, n)
    p = np.column_stack([centre[0] + radius * np.cos(th), centre[1] + radius * np.sin(th), z])
    return p + rng.normal(0, sigma, p.shape)


@pytest.fixture(scope="module")
def bridge():
    """A 40 m straight deck (grade 2 %) on pier caps at stations 13 and 27 with round piers."""
    rng = np.random.default_rng(21)
    heading = np.radians(20.0)
    deck = Deck(BOX_SECTION, radius=None, length=40.0, grade=0.02, heading=heading,
                start=(0.0, 0.0), z0=10.0)
    d = np.array([np.cos(heading), np.sin(heading)])
    clusters = [Cluster("slab", "slab_deck", deck.scan(150000, rng), "bridge/slab_deck.ply")]
    for i, st in enumerate((13.0, 27.0), start=1):
        c = st * d
        top = 10.0 + 0.02 * st - 0.5
        cap, _ = box_cap(15000, rng, length=7.0, width=1.6, height=1.2, centre=c, bottom=top - 1.2,
                         angle=heading + np.pi / 2)
        clusters.append(Cluster("piercap", f"piercap_{i}", cap, f"bridge/piercap_{i}.ply"))
        clusters.append(Cluster("pier", f"pier_{i}", cylinder(8000, rng, c, 0.6, 0.0, top - 1.2),
                                f"bridge/pier_{i}.ply"))
    return ClusterSet(clusters, origin=np.array([500000.0, 4000000.0, 50.0]), source="bridge")


def test_twin_small_bridge(bridge):
    seen = []
    model = twin(bridge, slices=10, progress=lambda st, f: seen.append((st, f)))
    assert isinstance(model, BridgeModel)
    assert np.allclose(model.origin, bridge.origin)
    assert model.name == "bridge" and model.source == "bridge"
    kinds = sorted(e.kind for e in model.elements)
    if HAVE_PIER:
        assert kinds == ["pier", "pier", "piercap", "piercap", "slab"]
    else:
        assert kinds == ["piercap", "piercap", "slab"]
        assert any("pier fitter" in w for w in model.warnings)
    slab = model.by_kind("slab")[0]
    assert len(slab.solids) == 10 and slab.cluster == "slab_deck"
    caps = model.by_kind("piercap")
    for cap in caps:
        assert cap.psets["Pset_PierCapProperties"]["Area"] == pytest.approx(7.0 * 1.6, rel=0.03)
        assert cap.psets["Pset_PierCapProperties"]["Height"] == pytest.approx(1.2, abs=0.03)
    assert model.parameters["slices"] == 10 and model.parameters["alpha"] == "adaptive"
    assert set(model.timings) >= {"slab", "piercap", "total"}
    assert model.timings["total"] >= model.timings["slab"] > 0
    assert seen[-1] == ("twin", 1.0) and all(st == "twin" for st, _ in seen)
    assert all(b[1] >= a[1] - 1e-12 for a, b in zip(seen, seen[1:]))


def test_girder_context(bridge):
    """The context for the girder matcher: spans between the supports, soffit height, slope."""
    from bridgetwin_core.fit.slab import fit_slab_with_alignment
    from bridgetwin_core.fit.twin import slab_context

    slab = bridge.get("slab_deck")
    el, al, profiles = fit_slab_with_alignment(slab, slices=10)
    ctx = slab_context(el, al, profiles, bridge.by_label("piercap") + bridge.by_label("pier"))
    assert ctx["span_lengths"] == pytest.approx([13.0, 14.0, 13.0], abs=0.1)
    assert ctx["slab_slope"] == pytest.approx(0.02, abs=0.002)
    heading = np.radians(20.0)
    xy = np.array([[20 * np.cos(heading), 20 * np.sin(heading)], [1000.0, 1000.0]])
    z = ctx["slab_soffit"](xy)
    assert z[0] == pytest.approx(10.0 + 0.02 * 20 - 0.5, abs=0.01)
    assert np.isnan(z[1])
    # a girder under the deck in the middle span, 1.0 m deep below the soffit
    rng = np.random.default_rng(3)
    s = rng.uniform(14, 26, 4000)
    d = np.array([np.cos(heading), np.sin(heading)])
    pts = np.column_stack([s[:, None] * d + rng.uniform(-0.3, 0.3, (4000, 1)) * [-d[1], d[0]],
                           10.0 + 0.02 * s - 1.5 + rng.normal(0, 0.002, 4000)])
    g = girder_context(Cluster("girder", "girder_s2_g1", pts), ctx)
    assert g["span_length"] == pytest.approx(14.0, abs=0.1)
    assert g["depth"] == pytest.approx(1.0, abs=0.02)


def test_twin_errors_name_the_cluster(bridge):
    bad = ClusterSet(list(bridge.clusters[:1]) + [
        Cluster("piercap", "piercap_9", np.random.default_rng(0).uniform(size=(4, 3)), "bridge/piercap_9.ply")],
        source="bridge")
    with pytest.raises(FitError) as info:
        twin(bad, slices=5)
    text = str(info.value)
    assert "piercap_9" in text and "bridge/piercap_9.ply" in text
    with pytest.raises(FitError, match="no clusters"):
        twin(ClusterSet([], source="empty"))

    def cancel(stage, fraction):
        if fraction > 0.2:
            raise Cancelled()

    with pytest.raises(Cancelled):
        twin(bridge, slices=5, progress=cancel)


def test_twin_speed_floor(bridge):
    """Generous guard (measured ~1-2 s per million points on one core)."""
    t = time.perf_counter()
    model = twin(bridge, slices=20)
    elapsed = time.perf_counter() - t
    assert elapsed < 15.0 * max(bridge.n_points / 1e6, 0.2)
    assert model.timings["total"] <= elapsed + 1e-6
