"""The whole job on synthetic scans: clusters -> twin -> IFC that validates and lies on the scan.

Generous floors only: the benchmark (scripts/bench.py) measures the real figures.
"""

from __future__ import annotations

import json

import ifcopenshell
import ifcopenshell.validate
import numpy as np
import pytest

from bridgetwin_core import synth
from bridgetwin_core.evaluation import point_to_mesh_distance, triangulate_ifc
from bridgetwin_core.fit import twin
from bridgetwin_core.ifc import write_ifc
from bridgetwin_core.loading import load_clusters


@pytest.fixture(scope="module")
def mini(mini_seed3, mini_seed3_clusters, mini_seed3_model, tmp_path_factory):
    ifc_path = write_ifc(mini_seed3_model, tmp_path_factory.mktemp("mini-e2e") / "mini-e2e.ifc")
    return mini_seed3.folder, mini_seed3_clusters, mini_seed3_model, ifc_path


def test_twinned_ifc_validates_with_express_rules(mini):
    *_, ifc_path = mini
    log = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(str(ifc_path), log, express_rules=True)
    assert [s for s in log.statements if s.get("level", "").lower() == "error"] == []


def test_ifc_geometry_lies_on_the_input_clusters(mini):
    _, clusters, model, ifc_path = mini
    geom = triangulate_ifc(ifc_path)
    by_component: dict[str, list] = {}
    for el in geom.elements:
        by_component.setdefault(el.component, []).append(el)
    assert set(by_component) == {e.name for e in model.elements}
    for element in model.elements:
        parts = by_component[element.name]
        offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
        V = np.concatenate([p.vertices for p in parts])
        F = np.concatenate([p.faces + o for p, o in zip(parts, offsets)])
        pts = clusters.get(element.cluster).points
        d = point_to_mesh_distance(pts, V, F)
        assert np.median(d) < 0.01, element.name           # measured ~1-3 mm
        assert np.mean(d < 0.05) > 0.9, element.name


def test_pier_classes_and_girder_types_match_the_truth(mini):
    out, _, model, _ = mini
    meta = json.loads((out / "metadata.json").read_text())
    truth = {c["name"]: c for c in meta["components"]}
    for e in model.by_kind("pier"):
        assert e.psets["Pset_PierShape"]["ShapeClass"] == truth[e.cluster]["pier_class"]
    for e in model.by_kind("girder"):
        assert e.psets["Pset_GirderProperties"]["GirderType"] == truth[e.cluster]["section"]


def test_one_labelled_las_cloud_twins_like_the_cluster_folder(mini, tmp_path):
    """The same scan as one classified LAS file: the girders of consecutive spans, which touch
    over the caps, come out one per span as in the folder, with the same sections."""
    import laspy
    _, clusters, model, _ = mini
    code = {"slab": 1, "piercap": 2, "pier": 3, "girder": 4}
    xyz = np.concatenate([c.points for c in clusters]) + clusters.origin
    header = laspy.LasHeader(point_format=1, version="1.4")
    header.scales, header.offsets = [0.0005] * 3, np.floor(xyz.min(axis=0))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz.T
    las.classification = np.concatenate([np.full(c.n_points, code[c.label]) for c in clusters])
    las.write(tmp_path / "scan.las")
    labelled = load_clusters(tmp_path / "scan.las", labels="1=slab,2=piercap,3=pier,4=girder")
    assert {lab: len(labelled.by_label(lab)) for lab in code} == \
        {lab: len(clusters.by_label(lab)) for lab in code}
    again = twin(labelled)

    def sections(m):
        return sorted((round(float(e.psets["Pset_GirderProperties"]["Length"]), 1),
                       e.psets["Pset_GirderProperties"]["GirderType"]) for e in m.by_kind("girder"))
    got, want = sections(again), sections(model)
    assert [t for _, t in got] == [t for _, t in want]
    np.testing.assert_allclose([x for x, _ in got], [x for x, _ in want], atol=0.3)


def test_georeferenced_bridge_keeps_its_origin_in_the_ifc(tmp_path):
    bridge = synth.build_bridge("georef", 0)
    assert bridge.origin[0] > 1e5 and bridge.origin[1] > 1e6
    # the loader's origin goes to the IFC map conversion; local coordinates stay small
    from bridgetwin_core.clusters import Cluster, ClusterSet
    from bridgetwin_core.evaluation import sample_surface
    comps = [c for c in bridge.components if c.label in ("pier", "piercap")][:2]
    clusters = ClusterSet([Cluster(c.label, c.name, sample_surface(c.mesh.vertices, c.mesh.faces, 4000, seed=1))
                           for c in comps], origin=bridge.origin)
    path = write_ifc(twin(clusters), tmp_path / "geo.ifc")
    f = ifcopenshell.open(str(path))
    mc = f.by_type("IfcMapConversion")[0]
    np.testing.assert_allclose([mc.Eastings, mc.Northings, mc.OrthogonalHeight], bridge.origin)
