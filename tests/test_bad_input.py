"""Every user mistake of the issue's section 3 gives an InputError/FitError whose message names the
file and says what is wrong and what to do."""

from __future__ import annotations

import numpy as np
import pytest

from bridgetwin_core.errors import BridgeTwinError, FitError, InputError
from bridgetwin_core.formats.ply import read_ply, read_ply_mesh, write_ply
from bridgetwin_core.loading import load_clusters, read_points

from clouds import box, write_las as _las


def test_missing_path(tmp_path):
    with pytest.raises(InputError) as err:
        load_clusters(tmp_path / "nowhere")
    assert "nowhere" in str(err.value) and "no such file or folder" in str(err.value)
    with pytest.raises(InputError, match="nope.ply.*not found"):
        load_clusters([tmp_path / "nope.ply"])


def test_empty_folder(tmp_path):
    with pytest.raises(InputError) as err:
        load_clusters(tmp_path)
    msg = str(err.value)
    assert str(tmp_path) in msg and "empty" in msg and "<label>_<anything>" in msg


def test_folder_without_point_files(tmp_path):
    (tmp_path / "readme.md").write_text("x")
    (tmp_path / "meta.json").write_text("{}")
    (tmp_path / "clouds").mkdir()
    with pytest.raises(InputError) as err:
        load_clusters(tmp_path)
    msg = str(err.value)
    assert "no point files" in msg and "readme.md" in msg and "clouds/" in msg and ".ply" in msg


def test_no_recognisable_cluster_lists_files_and_convention(tmp_path):
    write_ply(tmp_path / "abutment_1.ply", box([0, 0, 0], [1, 10, 5]))
    write_ply(tmp_path / "scan_2024.ply", box([0, 0, 0], [1, 10, 5]))
    with pytest.raises(InputError) as err:
        load_clusters(tmp_path)
    msg = str(err.value)
    assert "no recognisable cluster" in msg
    assert "abutment_1.ply" in msg and "scan_2024.ply" in msg
    assert "<label>_<anything>" in msg and "slab" in msg and "girder" in msg and "--labels" in msg


def test_truncated_binary_ply(tmp_path):
    p = write_ply(tmp_path / "pier_1.ply", box([0, 0, 0], [1, 1, 5]))
    data = p.read_bytes()
    p.write_bytes(data[:len(data) - 100])
    with pytest.raises(InputError) as err:
        load_clusters(tmp_path)
    msg = str(err.value)
    assert "pier_1.ply" in msg and "shorter than its header says" in msg and "vertex" in msg


def test_truncated_ply_faces_and_header(tmp_path):
    p = write_ply(tmp_path / "m.ply", box([0, 0, 0], [1, 1, 1], 10), faces=[[0, 1, 2]] * 5)
    data = p.read_bytes()
    p.write_bytes(data[:-7])
    with pytest.raises(InputError, match=r"m\.ply.*shorter than its header says.*face"):
        read_ply_mesh(p)
    p.write_bytes(data[:30])
    with pytest.raises(InputError, match=r"m\.ply.*end_header"):
        read_ply(p)
    p.write_bytes(b"solid ascii stl\n")
    with pytest.raises(InputError, match=r"m\.ply.*not a PLY file"):
        read_ply(p)


def test_ply_face_index_out_of_range(tmp_path):
    p = write_ply(tmp_path / "m.ply", np.eye(3), faces=[[0, 1, 7]])
    with pytest.raises(InputError, match=r"m\.ply.*vertex 7.*3 vertices"):
        read_ply_mesh(p)


def test_ascii_ply_non_numeric_line(tmp_path):
    p = write_ply(tmp_path / "pier_1.ply", box([0, 0, 0], [1, 1, 5], 50), binary=False)
    lines = p.read_text().splitlines()
    k = lines.index("end_header") + 5                    # the 5th vertex
    lines[k] = "0.5 oops 1.0"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as err:
        read_points(p)
    msg = str(err.value)
    assert "pier_1.ply" in msg and f"line {k + 1}" in msg and "not numeric" in msg


def test_corrupt_las(tmp_path):
    p = _las(tmp_path / "pier_1.las", box([0, 0, 0], [1, 1, 5]))
    data = p.read_bytes()
    (tmp_path / "pier_1.las").write_bytes(data[:400])
    with pytest.raises(InputError) as err:
        load_clusters(tmp_path)
    assert "pier_1.las" in str(err.value)
    assert "truncated" in str(err.value) or "corrupt" in str(err.value)
    (tmp_path / "pier_1.las").write_bytes(b"this is not a las file" * 20)
    with pytest.raises(InputError, match=r"pier_1\.las.*cannot read this LAS/LAZ file"):
        load_clusters(tmp_path)


def test_corrupt_npy_npz_e57(tmp_path):
    (tmp_path / "a.npy").write_bytes(b"\x93NUMPY garbage")
    (tmp_path / "b.npz").write_bytes(b"PK not a zip")
    (tmp_path / "c.e57").write_bytes(b"ASTM-E57 broken" * 100)
    for name in ("a.npy", "b.npz", "c.e57"):
        with pytest.raises(InputError) as err:
            read_points(tmp_path / name)
        assert name in str(err.value)
    np.save(tmp_path / "d.npy", np.zeros((5, 2)))
    with pytest.raises(InputError, match=r"d\.npy.*shape \(5, 2\).*\(N, 3\)"):
        read_points(tmp_path / "d.npy")


@pytest.mark.parametrize("content,line,what", [
    ("1 2 3\n4 5 6\n7 8 x9\n10 11 12\n", 3, "not numeric"),
    ("x,y,z\n1,2,3\n4,5\n", 3, "has 2 values"),
    ("# comment\nx y z\n1 2 3\n4 5 6\n\n7 8 9 10\n", 6, "has 4 values"),
])
def test_text_bad_rows_give_line_numbers(tmp_path, content, line, what):
    p = tmp_path / "pier_1.xyz"
    p.write_text(content)
    with pytest.raises(InputError) as err:
        load_clusters(tmp_path)
    msg = str(err.value)
    assert "pier_1.xyz" in msg and f"line {line}" in msg and what in msg


def test_text_without_numbers(tmp_path):
    p = tmp_path / "pier_1.csv"
    p.write_text("a,b,c\nd,e,f\n")
    with pytest.raises(InputError, match=r"pier_1\.csv.*no line with three numeric values"):
        load_clusters(tmp_path)


def test_binary_file_with_text_extension(tmp_path):
    p = tmp_path / "pier_1.txt"
    p.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(InputError, match=r"pier_1\.txt.*binary file"):
        load_clusters(tmp_path)


def test_nan_points_dropped_with_warning_or_rejected(tmp_path):
    pts = box([0, 0, 0], [1, 1, 5], 1000)
    pts[:5, 0] = np.nan
    pts[5, 2] = np.inf
    write_ply(tmp_path / "pier_1.ply", pts)
    cs = load_clusters(tmp_path)
    assert cs.get("pier_1").n_points == 994
    assert any("pier_1.ply" in w and "dropped 6 of 1000" in w and "NaN" in w for w in cs.warnings)
    pts[:50, 1] = np.nan
    write_ply(tmp_path / "pier_1.ply", pts)
    with pytest.raises(InputError) as err:
        load_clusters(tmp_path)
    msg = str(err.value)
    assert "pier_1.ply" in msg and "50 of 1000" in msg and "NaN or infinite" in msg and "1 %" in msg
    cs = load_clusters(tmp_path, max_invalid_fraction=0.1)
    assert cs.get("pier_1").n_points == 950


def test_too_few_points(tmp_path):
    write_ply(tmp_path / "slab_1.ply", box([0, 0, 5], [30, 10, 5.5], 500))
    write_ply(tmp_path / "pier_7.ply", box([0, 0, 0], [1, 1, 5], 12))
    with pytest.raises(FitError) as err:
        load_clusters(tmp_path)
    msg = str(err.value)
    assert "pier_7.ply" in msg and "12 points" in msg and "at least 30" in msg
    assert isinstance(err.value, BridgeTwinError)
    cs = load_clusters(tmp_path, min_points=10)
    assert cs.get("pier_7").n_points == 12


def test_empty_cluster_file(tmp_path):
    write_ply(tmp_path / "girder_1.ply", np.zeros((0, 3)))
    with pytest.raises(FitError, match=r"girder_1\.ply.*0 points"):
        load_clusters(tmp_path)


@pytest.mark.parametrize("shape,words", [("plane", "lie in a plane"), ("line", "lie on a line")])
def test_degenerate_cluster(tmp_path, shape, words):
    write_ply(tmp_path / "slab_1.ply", box([0, 0, 5], [30, 10, 5.5], 500))
    pts = box([0, 0, 0], [1, 1, 5], 300)
    # a tilted face (or line): flat in its own principal frame, not along an axis
    if shape == "plane":
        pts[:, 1] = 0.3 * pts[:, 0] + 1e-4 * pts[:, 1]
    else:
        pts[:, :2] = pts[:, 2:3] * [0.2, 0.1]
    write_ply(tmp_path / "Column_2.ply", pts)
    with pytest.raises(FitError) as err:
        load_clusters(tmp_path)
    msg = str(err.value)
    assert "Column_2.ply" in msg and "pier_2" in msg and words in msg and "volume" in msg


def test_duplicate_cluster_names(tmp_path):
    write_ply(tmp_path / "pier_1.ply", box([0, 0, 0], [1, 1, 5]))
    np.save(tmp_path / "Column_1.npy", box([5, 0, 0], [6, 1, 5]))
    with pytest.raises(InputError) as err:
        load_clusters(tmp_path)
    msg = str(err.value)
    assert "pier_1.ply" in msg and "Column_1.npy" in msg and "same cluster name 'pier_1'" in msg
    assert "rename" in msg


@pytest.mark.parametrize("scale,units,suggest", [(1000.0, "m", "mm"), (1.0, "mm", "m"),
                                                 (1000.0, "ft", "mm")])
def test_implausible_units_suggest_the_right_ones(tmp_path, scale, units, suggest):
    """A 30 m bridge written in mm but read as m (and the reverse) is rejected with a suggestion."""
    write_ply(tmp_path / "slab_1.ply", box([0, 0, 5], [30, 10, 5.5], 500) * scale)
    write_ply(tmp_path / "pier_1.ply", box([5, 4, 0], [6, 5, 5]) * scale)
    with pytest.raises(InputError) as err:
        load_clusters(tmp_path, units=units)
    msg = str(err.value)
    assert f"--units {suggest}" in msg and "spans" in msg and units in msg
    cs = load_clusters(tmp_path, units=suggest)
    assert 29 < cs.get("slab_1").extent[0] < 30.01


def test_unknown_units_and_bad_mapping(tmp_path):
    write_ply(tmp_path / "pier_1.ply", box([0, 0, 0], [1, 1, 5]))
    with pytest.raises(InputError, match=r"unknown units 'yards'.*mm, cm, m, ft, usft"):
        load_clusters(tmp_path, units="yards")
    with pytest.raises(InputError, match=r"--labels.*cannot read 'slab'.*1=slab,2=pier"):
        load_clusters(tmp_path, labels="slab")
    with pytest.raises(InputError, match=r"map\.json.*not found"):
        load_clusters(tmp_path, labels=str(tmp_path / "map.json"))
    (tmp_path / "bad.json").write_text("{1: slab")
    with pytest.raises(InputError, match=r"bad\.json.*not valid JSON"):
        load_clusters(tmp_path, labels=str(tmp_path / "bad.json"))


def test_labelled_cloud_without_mapping_lists_values(tmp_path):
    pts = np.concatenate([box([0, 0, 5], [30, 10, 5.5], 500), box([5, 4, 0], [6, 5, 5], 300)])
    p = _las(tmp_path / "bridge.las", pts, np.r_[np.full(500, 6), np.full(300, 9)])
    with pytest.raises(InputError) as err:
        load_clusters(p)
    msg = str(err.value)
    assert "bridge.las" in msg and "label mapping" in msg and "classification" in msg
    assert "6 (500 points)" in msg and "9 (300 points)" in msg and "--labels 6=slab,9=pier" in msg


def test_labelled_cloud_field_problems(tmp_path):
    pts = box([0, 0, 0], [10, 10, 5], 500)
    p = write_ply(tmp_path / "cloud.ply", pts, fields={"intensity": np.ones(500)})
    with pytest.raises(InputError) as err:
        load_clusters(p, labels="1=slab")
    msg = str(err.value)
    assert "cloud.ply" in msg and "no per-point label field" in msg and "intensity" in msg
    with pytest.raises(InputError, match=r"cloud\.ply.*no per-point field 'seg'.*intensity"):
        load_clusters(p, labels="1=slab", label_field="seg")
    # a mapping whose values do not occur: nothing to fit
    p2 = write_ply(tmp_path / "cloud2.ply", pts, fields={"label": np.full(500, 3, np.uint8)})
    with pytest.raises(InputError, match=r"no recognisable cluster"):
        load_clusters(p2, labels="1=slab")


def test_unknown_extension_in_a_file_list(tmp_path):
    p = tmp_path / "pier_1.obj"
    p.write_text("v 0 0 0\n")
    with pytest.raises(InputError, match=r"pier_1\.obj.*unknown point-file kind '\.obj'.*\.ply"):
        load_clusters([p])


def test_bad_gap(tmp_path):
    p = _las(tmp_path / "c.las", box([0, 0, 0], [10, 10, 5], 500), np.full(500, 2))
    with pytest.raises(InputError, match=r"--gap.*positive"):
        load_clusters(p, labels="2=pier", gap=0)


def test_a_missing_reader_package_is_a_clear_error(tmp_path, monkeypatch):
    import sys
    from bridgetwin_core.errors import InputError
    from bridgetwin_core.loading import load_clusters
    p = tmp_path / "pier_1.las"
    p.write_bytes(b"LASF" + bytes(300))
    monkeypatch.setitem(sys.modules, "laspy", None)          # as if laspy were not installed
    with pytest.raises(InputError, match="needs the Python package laspy") as err:
        load_clusters(tmp_path)
    assert "pip install laspy" in str(err.value) and str(p) in str(err.value)
