"""No command overwrites what it reads, outputs are a set, options are checked before any work,
signals and closed pipes end cleanly, GlobalIds follow the content (issue 14).  The real CLI on
the small synth preset: real files written and read back."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import ifcopenshell
import pytest

from bridgetwin_core.cli import main
from bridgetwin_core.errors import InputError
from bridgetwin_core.files import OutputSet, check_outputs

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def model(mini, tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "m.ifc"
    assert main(["-q", "twin", str(mini), "-o", str(path), "--slices", "6", "--pier-slices", "4"]) == 0
    return path


def _digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


CLASHES = [
    (["twin", "{mini}", "-o", "{mini}/pier_1.ply"], ["-o", "pier_1.ply", "destroy"]),
    (["twin", "{mini}", "-o", "{tmp}/m.ifc", "--report", "{tmp}/m.ifc"], ["--report", "-o", "same file"]),
    (["twin", "{mini}", "-o", "{tmp}/m.ifc", "--mesh", "{tmp}/m.ifc"], ["--mesh", "-o", "same file"]),
    (["twin", "{mini}", "-o", "{tmp}/m.ifc", "--report", "{mini}/r.ply"], ["--report", "input folder"]),
    (["evaluate", "{model}", "--real", "{mini}", "--json", "{model}"], ["--json", "m.ifc", "destroy"]),
    (["evaluate", "{model}", "--real", "{mini}", "--ply", "{mini}/slab_deck.ply"],
     ["--ply", "slab_deck.ply", "destroy"]),
    (["evaluate", "{model}", "--real", "{mini}", "--json", "{tmp}/e.json", "--report", "{tmp}/e.json"],
     ["same file"]),
    (["twin", "{mini}", "-o", "{tmp}"], ["-o", "existing folder"]),
    (["twin", "{mini}", "-o", "/proc/m.ifc"], ["-o", "cannot write", "/proc"]),
    (["twin", "{mini}", "-o", "{tmp}/m.ifc", "--report", "{tmp}"], ["--report", "existing folder"]),
    (["twin", "{mini}", "-o", "{tmp}/m.ifc", "--mesh", "{tmp}"], ["--mesh", "existing folder"]),
    (["evaluate", "{model}", "--real", "{mini}", "--json", "{tmp}"], ["--json", "existing folder"]),
    (["twin", "{mini}", "-o", "{tmp}/m.ifc", "--mesh", "{tmp}/m.stl"], ["--mesh", ".obj or .glb"]),
    (["twin", "{mini}", "-o", ""], ["-o", "empty path"]),
    (["twin", "{mini}", "-o", "{tmp}/m.ifc", "--seed", "-5"], ["--seed", "-5"]),
    (["twin", "{mini}", "-o", "{tmp}/m.ifc", "--seed", str(2**63)], ["--seed", str(2**63)]),
    (["twin", "{mini}", "-o", "{tmp}/m.ifc", "--alpha", "nan"], ["--alpha", "nan"]),
    (["twin", "{mini}", "-o", "{tmp}/m.ifc", "--alpha", "inf"], ["--alpha", "inf"]),
    (["evaluate", "{model}", "--real", "{mini}", "--radius", "0"], ["--radius", "0"]),
    (["evaluate", "{model}", "--real", "{mini}", "--radius", "-1"], ["--radius", "-1"]),
    (["evaluate", "{model}", "--real", "{mini}", "--radius", "nan"], ["--radius", "nan"]),
    (["synth", "mini", "-o", "{mini}/pier_1.ply"], ["-o", "is a file"]),
]


@pytest.mark.parametrize("argv, words", CLASHES)
def test_a_clash_is_one_line_before_any_work_and_touches_nothing(mini, model, tmp_path, capfd, argv,
                                                                  words):
    before, model_bytes = _digest(mini), model.read_bytes()
    argv = [a.format(mini=mini, model=model, tmp=tmp_path) for a in argv]
    code = main(argv)                                # with progress: any work would print a line
    err = capfd.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("bridgetwin: error:"), err
    for w in words:
        assert w in err
    assert _digest(mini) == before and model.read_bytes() == model_bytes
    assert list(tmp_path.iterdir()) == []


def test_the_outputs_of_a_run_are_a_set(mini, tmp_path, monkeypatch):
    """A mesh writer that fails after the IFC is written leaves neither the IFC nor a temporary."""
    from bridgetwin_core import mesh

    def fail(model, path):
        Path(path).write_text("half an OBJ")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(mesh, "write_obj", fail)
    old = tmp_path / "m.ifc"
    old.write_text("the previous model")
    code = main(["-q", "twin", str(mini), "-o", str(old), "--report", str(tmp_path / "r.json"),
                 "--mesh", str(tmp_path / "m.obj"), "--slices", "4", "--pier-slices", "4"])
    assert code == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.ifc"]
    assert old.read_text() == "the previous model"


def test_output_set_moves_all_or_nothing(tmp_path):
    targets = {"a": tmp_path / "a.json", "b": tmp_path / "b.txt", "c": None}
    with pytest.raises(RuntimeError):
        with OutputSet(targets) as tmp:
            assert tmp["c"] is None and tmp["a"].name == "a.json"      # its own name, hidden
            assert tmp["a"].parent.parent == tmp_path and tmp["a"].parent.name.startswith(".")
            tmp["a"].write_text("A")
            raise RuntimeError("the second writer failed")
    assert list(tmp_path.iterdir()) == []
    with OutputSet(targets) as tmp:
        tmp["a"].write_text("A")
        tmp["b"].write_text("B")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.txt"]


def test_check_outputs_sees_through_links(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    (src / "pier_1.ply").write_text("ply")
    os.link(src / "pier_1.ply", tmp_path / "hard.ply")
    os.symlink(src / "pier_1.ply", tmp_path / "soft.ply")
    for name in ("hard.ply", "soft.ply"):
        with pytest.raises(InputError, match="is also an input"):
            check_outputs({"--ply": tmp_path / name}, [src / "pier_1.ply"])


def test_demo_with_an_unknown_preset_leaves_no_folder(tmp_path, capfd):
    assert main(["demo", "--preset", "nosuch", "-o", str(tmp_path / "d" / "demo")]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "nosuch" in err and "mini" in err
    assert list(tmp_path.iterdir()) == []


def test_twin_lists_the_skipped_labels_with_point_counts(mini, tmp_path, capsys):
    out, rep = tmp_path / "m.ifc", tmp_path / "r.json"
    assert main(["-q", "twin", str(mini), "-o", str(out), "--report", str(rep), "--slices", "4",
                 "--pier-slices", "4"]) == 0
    text = capsys.readouterr().out
    assert "skipped (not fitted): 2" in text
    for line in ("abutment_1 (label abutment,", "abutment_2 (label abutment,"):
        assert line in text and " points) from " in text.split(line, 1)[1].splitlines()[0]
    skipped = json.loads(rep.read_text())["skipped"]
    assert [s["name"] for s in skipped] == ["abutment_1", "abutment_2"]
    assert all(s["points"] > 1000 for s in skipped)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into any folder")
def test_an_unwritable_output_folder_is_found_up_front(mini, tmp_path, capfd):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    assert main(["twin", str(mini), "-o", str(locked / "m.ifc")]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "cannot write" in err and "locked" in err


def test_global_ids_and_the_project_name_follow_the_content_not_the_path(mini, tmp_path,
                                                                          monkeypatch):
    runs = {}
    for spelling, cwd in (("mini", mini.parent), (str(mini), tmp_path), (".", mini)):
        monkeypatch.chdir(cwd)
        out = tmp_path / f"m{len(runs)}.ifc"
        assert main(["-q", "twin", spelling, "-o", str(out), "--slices", "4",
                     "--pier-slices", "4"]) == 0
        f = ifcopenshell.open(str(out))
        runs[spelling] = (sorted(e.GlobalId for e in f.by_type("IfcRoot")),
                          f.by_type("IfcProject")[0].Name)
        assert f.header.file_name.name == out.name      # not the name of a temporary
    ids = [r[0] for r in runs.values()]
    assert ids[0] == ids[1] == ids[2] and len(set(ids[0])) == len(ids[0])
    assert {r[1] for r in runs.values()} == {"mini"}


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.mark.parametrize("stage", ["twin", "writing IFC"])      # while fitting, while writing
def test_sigterm_cleans_up_and_exits_143(mini, tmp_path, stage):
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "bridgetwin_core", "twin", str(mini),
                             "-o", str(out / "m.ifc"), "--report", str(out / "r.json"),
                             "--mesh", str(out / "m.obj")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    seen = []
    for line in proc.stderr:                      # progress: wait until the fit is under way
        seen.append(line)
        if stage in line:
            proc.send_signal(signal.SIGTERM)
            break
    rest = proc.stderr.read()
    proc.wait(timeout=120)
    assert proc.returncode == 143, seen + [rest]
    tail = [l for l in rest.splitlines() if not l.startswith("[")]
    assert tail == ["bridgetwin: terminated (SIGTERM); unfinished outputs removed"]
    assert list(out.iterdir()) == []


def test_a_closed_output_pipe_ends_quietly(mini):
    proc = subprocess.Popen([sys.executable, "-m", "bridgetwin_core", "-q", "inspect", str(mini)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env())
    proc.stdout.close()                           # like `| head` that has read all it wants
    err = proc.stderr.read().decode()
    proc.wait(timeout=120)
    assert proc.returncode == 141
    assert err == ""


def test_demo_writes_every_output_under_its_own_name(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["-q", "demo", "--preset", "mini", "-o", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["clusters", "mini.ifc", "mini.obj", "twin_report.json", "evaluation.json",
                            "evaluation.md", "c2c_histogram.png", "c2c_real.ply"])
    assert ifcopenshell.open(str(out / "mini.ifc")).header.file_name.name == "mini.ifc"
    for text in ((out / "evaluation.json").read_text(), (out / "evaluation.md").read_text(),
                 (out / "twin_report.json").read_text()):
        assert ".part" not in text and "bridgetwin-" not in text
    assert "mini.ifc" in (out / "evaluation.md").read_text()
