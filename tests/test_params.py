"""TwinParameters: one declaration, from the command lines to model.parameters and the IFC's
run property set and back."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import ifcopenshell
import ifcopenshell.util.element
import numpy as np
import pytest

from bridgetwin_core.cli import build_parser, main
from bridgetwin_core.clusters import Cluster, ClusterSet
from bridgetwin_core.errors import InputError
from bridgetwin_core.fit import twin
from bridgetwin_core.fleet.step import BridgeJob, BridgeParams
from bridgetwin_core.ifc import write_ifc
from bridgetwin_core.params import (LoadParameters, TwinParameters, max_edge_from_ui,
                                    max_edge_to_ui)

REPO = Path(__file__).resolve().parent.parent
RUN_PSET = "BridgeTwin_Parameters"


def _run_pset(path) -> dict:
    f = ifcopenshell.open(str(path))
    (project,) = f.by_type("IfcProject")
    props = ifcopenshell.util.element.get_psets(project)[RUN_PSET]
    props.pop("id")
    return props


def _twin_batch_module():
    spec = importlib.util.spec_from_file_location("twin_batch_for_params",
                                                  REPO / "scripts" / "twin_batch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _pier(seed: int = 0) -> ClusterSet:
    """A scanned 1.2 m x 0.8 m rectangular pier, 5 m high: one quick cluster to twin."""
    rng = np.random.default_rng(seed)
    n = 6000
    t = rng.uniform(0.0, 4.0, n)
    z = rng.uniform(0.0, 5.0, n)
    x = np.select([t < 1, t < 2, t < 3], [t * 1.2, np.full(n, 1.2), (3 - t) * 1.2], np.zeros(n))
    y = np.select([t < 1, t < 2, t < 3], [np.zeros(n), (t - 1) * 0.8, np.full(n, 0.8)], (4 - t) * 0.8)
    pts = np.column_stack([x, y, z]) + rng.normal(0.0, 0.002, (n, 3))
    return ClusterSet([Cluster("pier", "pier_1", pts)], source="test")


@pytest.fixture(scope="module")
def mini(tmp_path_factory):
    out = tmp_path_factory.mktemp("mini")
    assert main(["-q", "synth", "mini", "-o", str(out)]) == 0
    return out


def test_cli_options_to_model_parameters_and_back_from_the_ifc(mini, tmp_path):
    ifc_path, rep = tmp_path / "m.ifc", tmp_path / "r.json"
    code = main(["-q", "twin", str(mini), "-o", str(ifc_path), "--report", str(rep), "--slices", "6",
                 "--pier-slices", "5", "--girder-slices", "4", "--alpha", "0.25", "--seed", "3",
                 "--sample-fraction", "0.2"])
    assert code == 0
    want = TwinParameters(slices=6, pier_slices=5, girder_slices=4, max_edge=0.25, seed=3,
                          sample_fraction=0.2)
    report = json.loads(rep.read_text())
    assert report["parameters"] == want.to_dict()
    assert TwinParameters.from_dict(_run_pset(ifc_path)) == want
    deck = next(e for e in report["elements"] if e["kind"] == "slab")
    assert deck["solids"] == 6
    given = next(c for c in report["chosen"] if c["parameter"] == "slices")
    assert (given["value"], given["source"]) == (6, "user")
    assert next(c for c in report["chosen"] if c["parameter"] == "max_edge")["source"] == "user"


def test_slice_count_and_hull_length_from_the_data_are_reported_with_why(mini, tmp_path):
    ifc_path, rep = tmp_path / "m.ifc", tmp_path / "r.json"
    assert main(["-q", "twin", str(mini), "-o", str(ifc_path), "--report", str(rep)]) == 0
    report = json.loads(rep.read_text())
    assert report["parameters"]["slices"] is None and report["parameters"]["max_edge"] is None
    chosen = {(c["element"], c["parameter"]): c for c in report["chosen"]}
    deck = next(e for e in report["elements"] if e["kind"] == "slab")
    slices = chosen[(deck["name"], "slices")]
    assert slices["source"] == "data" and slices["value"] == len(deck["slices"]) >= 8
    assert "from the data" in slices["reason"] and "points" in slices["reason"]
    hull = chosen[(deck["name"], "max_edge")]
    assert hull["source"] == "data" and 0.005 < hull["value"] < 1.0 and "spacing" in hull["reason"]
    import ifcopenshell
    import ifcopenshell.util.element
    f = ifcopenshell.open(str(ifc_path))
    props = ifcopenshell.util.element.get_psets(next(e for e in f.by_type("IfcSlab") if e.Name == deck["name"]))
    assert props["BridgeTwin_Slab"]["SliceCountReason"] == slices["reason"]
    assert props["BridgeTwin_Slab"]["SliceCountSource"] == "data"
    assert "slices" not in _run_pset(ifc_path)            # None: from the data, as max_edge


def test_adaptive_hull_is_none_in_the_model_and_absent_from_the_run_pset(tmp_path):
    model = twin(_pier(), TwinParameters(pier_slices=4, remove_outliers=False))
    assert model.parameters["max_edge"] is None and model.parameters["remove_outliers"] is False
    props = _run_pset(write_ifc(model, tmp_path / "p.ifc"))
    assert "max_edge" not in props and props["remove_outliers"] is False
    back = TwinParameters.from_dict(props)
    assert back == TwinParameters(pier_slices=4, remove_outliers=False) and back.max_edge is None


def test_max_edge_and_its_paper_alias_are_one_option():
    parser = build_parser()
    for flag in ("--max-edge", "--alpha"):
        args = parser.parse_args(["twin", "in", "-o", "m.ifc", flag, "0.07"])
        assert TwinParameters.from_args(args).max_edge == 0.07
        args = parser.parse_args(["batch", "in", "-o", "out", flag, "0.07"])
        assert BridgeParams(twin=TwinParameters.from_args(args)).twin.max_edge == 0.07
    args = parser.parse_args(["twin", "in", "-o", "m.ifc"])
    assert TwinParameters.from_args(args) == TwinParameters()
    assert LoadParameters.from_args(args) == LoadParameters()


def test_twin_batch_options_are_the_ones_the_scene_holds():
    batch = _twin_batch_module()
    args = batch.parse_args(["in", "-o", "out", "--alpha", "0.3", "--girder-slices", "7",
                             "--units", "feet"])
    params = batch._params(args)
    assert params.twin == TwinParameters(max_edge=0.3, girder_slices=7)
    assert params.load.units == "ft"
    assert batch._params(batch.parse_args(["in", "-o", "out"])) == BridgeParams()
    with pytest.raises(SystemExit):              # the add-on's scene has no seed
        batch.parse_args(["in", "-o", "out", "--seed", "4"])


@pytest.mark.parametrize("argv, words", [
    (["--girder-slices", "0"], ["--girder-slices", "at least 1"]),
    (["--slices", "2.5"], ["--slices", "whole number"]),
    (["--max-edge", "-1"], ["--max-edge", "positive"]),
    (["--alpha", "inf"], ["--alpha", "positive"]),
    (["--sample-fraction", "1.5"], ["--sample-fraction", "at most 1"]),
    (["--units", "yards"], ["--units", "unknown units 'yards'"]),
])
def test_bad_values_are_one_line_before_any_work(argv, words, tmp_path, capsys):
    out = tmp_path / "m.ifc"
    assert main(["twin", str(tmp_path / "missing"), "-o", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and all(w in err for w in words), err
    assert not out.exists()


@pytest.mark.parametrize("kwargs, where", [
    (dict(slices=0), "--slices"), (dict(girder_slices=3.0), "--girder-slices"),
    (dict(max_edge=0.0), "--max-edge"), (dict(max_edge="0.1"), "--max-edge"),
    (dict(seed=-1), "--seed"), (dict(sample_fraction=0.0), "--sample-fraction"),
    (dict(remove_outliers="yes"), "--remove-outliers"),
])
def test_values_given_in_code_are_checked_as_on_the_command_line(kwargs, where):
    with pytest.raises(InputError) as err:
        TwinParameters(**kwargs)
    assert err.value.where == where
    with pytest.raises(InputError):
        LoadParameters(gap=0.0)


def test_fleet_job_keeps_its_parameters_through_json():
    params = BridgeParams(load=LoadParameters(units="ft", gap=0.5), schema="IFC4",
                          twin=TwinParameters(max_edge=0.2, girder_slices=9), evaluate=False)
    job = BridgeJob("b", "/in/b", "/out", params, "key")
    again = BridgeJob.from_dict(json.loads(json.dumps(job.to_dict())))
    assert again == job and again.params.load_options()["gap"] == 0.5


def test_blender_float32_length_reads_back_as_typed():
    for typed in (0.4, 0.05, 1.7, 0.123):
        stored = float(np.float32(typed))            # what a FloatProperty gives back
        assert stored != typed
        assert max_edge_from_ui(False, stored) == typed
        assert max_edge_from_ui(*max_edge_to_ui(typed)) == typed
    assert max_edge_from_ui(True, 0.4) is None and max_edge_from_ui(False, 0.0) is None
    assert max_edge_to_ui(None) == (True, 0.0)
