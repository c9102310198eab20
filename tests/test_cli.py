"""The command line end to end on the small synth preset: real files in, real IFC out."""

from __future__ import annotations

import json
import subprocess
import sys

import ifcopenshell
import pytest

from bridgetwin_core.cli import main


def test_synth_list(capsys):
    assert main(["synth", "--list"]) == 0
    text = capsys.readouterr().out
    for name in ("mini", "curved", "skewed", "georef", "diaphragm", "sparse-slab", "one-side-girders"):
        assert name in text


def test_inspect_lists_every_cluster(mini, capsys):
    assert main(["-q", "inspect", str(mini)]) == 0
    text = capsys.readouterr().out
    meta = json.loads((mini / "metadata.json").read_text())
    for comp in meta["components"]:
        if comp["label"] in ("slab", "pier", "piercap", "girder") and comp["n_points"]:
            assert comp["name"] in text


def test_twin_writes_ifc_report_and_mesh(mini, tmp_path, capsys):
    ifc_path, rep, obj = tmp_path / "m.ifc", tmp_path / "r.json", tmp_path / "m.obj"
    code = main(["-q", "twin", str(mini), "-o", str(ifc_path), "--report", str(rep), "--mesh", str(obj),
                 "--slices", "12"])
    assert code == 0
    out = capsys.readouterr().out
    assert "IfcSlab" in out and "pier classes" in out and "girder types" in out
    f = ifcopenshell.open(str(ifc_path))
    assert f.schema_identifier == "IFC4X3_ADD2"
    assert len(f.by_type("IfcBridge")) == 1
    report = json.loads(rep.read_text())
    kinds = {e["kind"] for e in report["elements"]}
    assert kinds == {"slab", "pier", "piercap", "girder"}
    deck = next(e for e in report["elements"] if e["kind"] == "slab")
    assert deck["solids"] == 12 and len(deck["slices"]) == 12
    assert obj.read_text().count("\no ") + obj.read_text().startswith("o ") >= len(report["elements"])


def test_twin_ifc4(mini, tmp_path):
    path = tmp_path / "m4.ifc"
    assert main(["-q", "twin", str(mini), "-o", str(path), "--schema", "IFC4"]) == 0
    assert ifcopenshell.open(str(path)).schema == "IFC4"


@pytest.mark.parametrize("argv, words", [
    (["twin", "/no/such/folder", "-o", "x.ifc"], ["/no/such/folder"]),
    (["twin", "{mini}", "-o", "/no/such/dir/x.ifc"], ["/no/such/dir", "folder"]),
    (["twin", "{mini}", "-o", "{tmp}/x.ifc", "--slices", "0"], ["--slices"]),
    (["synth", "no-such-preset", "-o", "{tmp}/s"], ["no-such-preset", "mini"]),
    (["evaluate", "{tmp}/missing.ifc", "--real", "{mini}"], ["missing.ifc"]),
])
def test_user_errors_are_one_clear_line(mini, tmp_path, capsys, argv, words):
    argv = [a.format(mini=mini, tmp=tmp_path) for a in argv]
    code = main(["-q", *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("bridgetwin: error:") and "Traceback" not in err
    for w in words:
        assert w in err
    assert not (tmp_path / "x.ifc").exists()


def test_console_script_exit_status_without_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "bridgetwin_core", "inspect", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and str(tmp_path) in proc.stderr


def test_public_api_runs_the_whole_job(mini, tmp_path):
    import bridgetwin_core as bt
    clusters = bt.load_clusters(mini)
    model = bt.twin(clusters, bt.TwinParameters(slices=8, pier_slices=6))
    path = bt.write_ifc(model, tmp_path / "api.ifc")
    assert {e.kind for e in model.elements} == {"slab", "pier", "piercap", "girder"}
    assert len(ifcopenshell.open(str(path)).by_type("IfcBridgePart")) == 2
