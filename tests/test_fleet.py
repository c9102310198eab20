"""``bridgetwin batch`` end to end on thinned "mini" bridges: real child processes, a real Dask
cluster on 127.0.0.1, real files read back, and the fleet index in a real headless Chromium."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bridgetwin_core.errors import InputError
from clouds import thin_clusters, thinned_copy

REPO = Path(__file__).resolve().parent.parent


def batch(*args, timeout=600, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bridgetwin_core", "batch", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=str(REPO), **kw)


def _rows(outdir: Path) -> dict[str, dict]:
    with open(outdir / "summary.csv", newline="") as fh:
        return {r["name"]: r for r in csv.DictReader(fh)}


def _no_partials(outdir: Path) -> None:
    assert not [p.name for p in outdir.iterdir() if p.name.startswith(".")]


@pytest.fixture(scope="module")
def bridges(mini, tmp_path_factory):
    """Two mini bridges (seeds 0 and 2) with every 4th point: the same bridges, a quarter of
    the work; and a broken one."""
    from bridgetwin_core import synth
    root = tmp_path_factory.mktemp("stock")
    a = thinned_copy(mini, root / "bridge_a", every=4)
    synth.generate("mini", root / "bridge_b", seed=2)
    b = thin_clusters(root / "bridge_b", every=4)
    broken = root / "broken"
    broken.mkdir()
    (broken / "slab_1.ply").write_text("this is not a PLY file\n")
    listing = root / "stock.lst"
    listing.write_text("# the stock\nbridge_a\n\nbridge_b   # second\nbroken\n")
    return {"root": root, "a": a, "b": b, "broken": broken, "list": listing}


@pytest.fixture(scope="module")
def stock(bridges):
    """One local run over the list file (two bridges and a broken one), two workers."""
    out = bridges["root"] / "out"
    t0 = time.monotonic()
    res = batch(bridges["list"], "-o", out, "--workers", "2")
    first = bridges["root"] / "first"            # as the first run left it (reruns change out/)
    shutil.copytree(out, first)
    return {"out": out, "first": first, "res": res, "seconds": time.monotonic() - t0}


def test_stock_writes_every_bridge_and_records_the_broken_one(stock):
    out, res = stock["out"], stock["res"]
    assert res.returncode == 1, res.stderr[-3000:]              # one bridge failed
    assert "Traceback" not in res.stderr + res.stdout
    rows = _rows(out)
    assert list(rows) == ["bridge_a", "bridge_b", "broken"]
    assert rows["broken"]["status"] == "failed"
    assert "slab_1.ply" in rows["broken"]["error"] and "\n" not in rows["broken"]["error"]
    assert not (out / "broken").exists()
    _no_partials(out)
    import ifcopenshell
    from PIL import Image
    for name in ("bridge_a", "bridge_b"):
        r = rows[name]
        assert r["status"] == "ok" and int(r["points"]) > 10_000
        folder = out / name
        rec = json.loads((folder / "bridge.json").read_text())
        for f in rec["outputs"].values():
            assert (folder / f).stat().st_size > 0, f
        f = ifcopenshell.open(str(folder / f"{name}.ifc"))
        assert len([e for e in f.by_type("IfcElement") if not e.Decomposes]) == int(r["elements"]) > 0
        ev = json.loads((folder / f"{name}_evaluation.json").read_text())
        assert float(r["c2c"]) == pytest.approx(ev["c2c_quadric"]["c2c"])
        assert float(r["exact_real_to_model"]) == pytest.approx(ev["exact"]["real_to_model_mesh"]["mean"])
        assert 0 < float(r["model_to_truth"]) < 0.05                # a twin within 5 cm of the truth
        assert "Table" in (folder / f"{name}_evaluation.md").read_text()
        assert json.loads((folder / f"{name}_twin.json").read_text())["points"] == int(r["points"])
        img = np.asarray(Image.open(folder / f"{name}_qa.png").convert("RGB"), dtype=np.int32)
        assert img.shape[0] >= 500 and img.shape[1] >= 800
        blue = (img[..., 2] > 150) & (img[..., 0] < 80) & (img[..., 1] < 120)
        assert blue.sum() > 2000                                      # points within ~1 cm: blue
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["bridges"], summary["ok"], summary["failed"]) == (3, 2, 1)
    # progress: done of N, failures so far, time left
    assert "[3/3]" in res.stderr and "1 failed" in res.stderr and "left" in res.stderr


def test_rerun_skips_unchanged_and_force_redoes(stock, bridges):
    out = stock["out"]
    stamp = (out / "bridge_a" / "bridge.json").stat().st_mtime_ns
    res = batch(bridges["a"], bridges["b"], "-o", out, "--workers", "2")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "2 unchanged (skipped)" in res.stderr
    assert (out / "bridge_a" / "bridge.json").stat().st_mtime_ns == stamp
    assert {r["status"] for r in _rows(out).values()} == {"skipped"}

    os.utime(bridges["b"] / "metadata.json")                     # one input changed
    res = batch(bridges["a"], bridges["b"], "-o", out, "--workers", "2", "--no-evaluate")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "0 unchanged" in res.stderr                           # parameters changed for both
    res = batch(bridges["a"], bridges["b"], "-o", out, "--workers", "2", "--no-evaluate")
    assert "2 unchanged" in res.stderr
    res = batch(bridges["a"], "-o", out, "--no-evaluate", "--force")
    assert res.returncode == 0 and "0 unchanged" in res.stderr
    assert (out / "bridge_a" / "bridge.json").stat().st_mtime_ns != stamp
    assert not (out / "bridge_a" / "bridge_a_evaluation.json").exists()   # replaced, not merged
    _no_partials(out)


def _bridge_children(pid: int):
    import psutil
    return [c for c in psutil.Process(pid).children(recursive=True)
            if "bridgetwin_core.fleet.isolate" in " ".join(c.cmdline())]


def _wait_for_child(proc, deadline=120.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < deadline:
        kids = _bridge_children(proc.pid)
        if kids:
            return kids[0]
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    raise AssertionError("no bridge child process started")


def test_a_killed_bridge_process_fails_alone(bridges, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "bridgetwin_core", "batch", str(bridges["a"]),
                             str(bridges["b"]), "-o", str(out), "--workers", "1", "--no-evaluate"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(REPO))
    _wait_for_child(proc).kill()                      # what the kernel's OOM killer does
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 1, stderr[-2000:]
    rows = _rows(out)
    failed = [r for r in rows.values() if r["status"] == "failed"]
    assert len(failed) == 1 and "killed by SIGKILL" in failed[0]["error"]
    assert [r["status"] for r in rows.values()].count("ok") == 1
    assert not (out / failed[0]["name"]).exists()
    _no_partials(out)


def test_timeout_and_memory_limit_fail_the_bridge_not_the_stock(bridges, tmp_path):
    out = tmp_path / "out"
    t0 = time.monotonic()
    res = batch(bridges["a"], "-o", out, "--timeout", "0.5")
    assert time.monotonic() - t0 < 60
    assert res.returncode == 1 and "Traceback" not in res.stderr
    assert "timed out after 0.5 s" in _rows(out)["bridge_a"]["error"]
    # 50 MB beyond the libraries: too little for the evaluation; how a C library reports the
    # failed allocation varies, that the bridge fails alone does not
    res = batch(bridges["a"], "-o", out, "--memory-limit", "0.05")
    assert res.returncode == 1 and "Traceback" not in res.stderr
    assert _rows(out)["bridge_a"]["status"] == "failed" and _rows(out)["bridge_a"]["error"]
    assert not (out / "bridge_a").exists()
    _no_partials(out)


def test_sigterm_leaves_only_complete_bridge_folders(bridges, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "bridgetwin_core", "batch", str(bridges["a"]),
                             str(bridges["b"]), "-o", str(out), "--workers", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(REPO))
    child = _wait_for_child(proc)
    time.sleep(1.0)                                      # the child is writing its partial folder
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr[-2000:]
    assert not child.is_running() or child.status() == "zombie"
    _no_partials(out)
    for folder in (p for p in out.iterdir() if p.is_dir()):
        rec = json.loads((folder / "bridge.json").read_text())
        assert all((folder / f).is_file() for f in rec["outputs"].values())
    rows = _rows(out)
    assert "not run: interrupted" in {r["error"] for r in rows.values()}


def test_batch_on_a_dask_cluster(bridges, tmp_path):
    from distributed import LocalCluster
    out = tmp_path / "out"
    with LocalCluster(n_workers=1, threads_per_worker=2, host="127.0.0.1", processes=True,
                      dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        res = batch(bridges["a"], bridges["broken"], "-o", out, "--scheduler",
                    cluster.scheduler_address, "--no-evaluate")
    assert res.returncode == 1, res.stderr[-2000:]
    assert cluster.status.name == "closed"
    rows = _rows(out)
    assert rows["bridge_a"]["status"] == "ok" and rows["broken"]["status"] == "failed"
    assert (out / "bridge_a" / "bridge_a.ifc").stat().st_size > 0
    assert "tcp://127.0.0.1:" in res.stderr


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _chromium_run(tmp_path, *args) -> subprocess.CompletedProcess:
    return subprocess.run([_chromium(), "--headless", "--no-sandbox", "--disable-gpu",
                           "--disable-quic", "--no-first-run", "--disable-background-networking",
                           "--disable-component-update", "--disable-sync",
                           f"--user-data-dir={tmp_path / 'chromium-profile'}",
                           "--virtual-time-budget=5000", *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.skipif(_chromium() is None, reason="chromium not installed (make chromium)")
def test_index_html_renders_and_sorts_in_chromium(stock, tmp_path):
    import re
    index = (stock["first"] / "index.html").resolve()
    for key, desc in (("points", True), ("name", False), ("c2c", False), ("error", True)):
        res = _chromium_run(tmp_path, "--dump-dom", f"{index.as_uri()}#sort={'-' if desc else ''}{key}")
        assert res.returncode == 0, res.stderr[-2000:]
        dom = res.stdout
        assert f'data-sorted="{"-" if desc else ""}{key}"' in dom        # the page's script ran
        rows = re.findall(r'<tr title="[^"]*">(.*?)</tr>', dom, flags=re.S)
        assert len(rows) == 3
        col = [c["key"] for c in _columns()].index(key) + 1              # after the QA column
        values = [re.findall(r'<td[^>]*data-v="([^"]*)"', r)[col - 1] for r in rows]
        filled = [v for v in values if v != ""]
        num = key not in ("name", "error")
        keyed = [float(v) for v in filled] if num else filled
        assert keyed == sorted(keyed, reverse=desc), (key, values)
        assert values[len(filled):] == [""] * (len(values) - len(filled))  # blanks last
    shot = tmp_path / "index.png"
    res = _chromium_run(tmp_path, "--window-size=1400,900", f"--screenshot={shot}", index.as_uri())
    assert res.returncode == 0 and shot.is_file(), res.stderr[-2000:]
    from PIL import Image
    img = np.asarray(Image.open(shot).convert("RGB"), dtype=np.int32)
    blue = (img[..., 2] > 150) & (img[..., 0] < 80) & (img[..., 1] < 120)
    assert blue.sum() > 200                  # the QA thumbnails (blue points) are on screen


def _columns():
    from bridgetwin_core.fleet.summary import COLUMNS
    return [{"key": c.key} for c in COLUMNS]


def test_inputs_from_list_files(tmp_path):
    from bridgetwin_core.fleet.inputs import bridge_inputs
    (tmp_path / "a").mkdir()
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "a").mkdir()
    cloud = tmp_path / "cloud.txt"
    cloud.write_text("0 0 0 1\n1 0 0 1\n")
    lst = tmp_path / "bridges.txt"
    lst.write_text("a\nsub/a  # the same name again\n\ncloud.txt\n")
    got = bridge_inputs([str(lst), str(tmp_path / "a")])
    assert [b.name for b in got] == ["a", "a-2", "cloud"]              # unique names, no repeats
    assert got[2].path == str(cloud.resolve())                          # a .txt of numbers is a cloud
    lst.write_text("a\nmissing\n")
    with pytest.raises(InputError, match=r"bridges.txt:2"):
        bridge_inputs([str(lst)])


def test_user_errors_are_one_line_and_exit_2(bridges, tmp_path):
    from bridgetwin_core.cli import main
    assert main(["batch", str(bridges["a"]), "-o", str(tmp_path / "o"), "--workers", "0"]) == 2
    assert main(["batch", str(tmp_path / "nowhere"), "-o", str(tmp_path / "o")]) == 2
    # an output folder inside the input it would replace
    assert main(["batch", str(bridges["a"]), "-o", str(bridges["a"].parent)]) == 2
    res = batch(bridges["a"], "-o", tmp_path / "o", "--scheduler", "tcp://127.0.0.1:1")
    assert res.returncode == 2 and "cannot reach the Dask scheduler" in res.stderr
    assert "Traceback" not in res.stderr
