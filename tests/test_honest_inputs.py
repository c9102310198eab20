"""No input vanishes in silence and no header is believed blindly (issue 14): label mappings,
folder entries that are not files, lying headers, float32 and corrupt coordinates."""

from __future__ import annotations

import json
import os
import struct

import numpy as np
import pytest

from bridgetwin_core.errors import InputError
from bridgetwin_core.formats.ply import write_ply
from bridgetwin_core.loading import content_identity, load_clusters, parse_label_mapping

from clouds import box, write_las as _las


def _deck_and_piers():
    """A labelled cloud: code 1 a deck, code 2 two piers."""
    deck = box([0, 0, 6], [20, 4, 6.5], 3000)
    piers = np.vstack([box([4, 1, 0], [5, 2, 6], 800, 1), box([14, 1, 0], [15, 2, 6], 800, 2)])
    return np.vstack([deck, piers]), np.r_[np.full(len(deck), 1), np.full(len(piers), 2)]


# ---- label mappings ---------------------------------------------------------------------------

@pytest.mark.parametrize("labels", ["1=slab,1=pier", "1=slab;2=pier;1.0=girder", {1: "slab", "1": "pier"}])
def test_a_repeated_code_is_an_error(labels):
    with pytest.raises(InputError, match=r"code 1 is given twice"):
        parse_label_mapping(labels)


def test_a_repeated_code_in_a_json_mapping_is_an_error(tmp_path):
    js = tmp_path / "map.json"
    js.write_text('{"1": "slab", "2": "pier", "1": "girder"}')
    with pytest.raises(InputError, match=r"map\.json.*'1' is given twice"):
        parse_label_mapping(str(js))


def test_an_unknown_class_name_lists_the_known_ones_and_the_closest(tmp_path):
    xyz, cls = _deck_and_piers()
    p = _las(tmp_path / "scan.las", xyz, cls)
    with pytest.raises(InputError) as err:
        load_clusters(p, labels="1=slab,2=peir")
    msg = str(err.value)
    assert "'peir'" in msg and "did you mean 'pier'" in msg
    for known in ("slab", "deck", "column", "piercap", "crosshead", "girder", "beam", "abutment"):
        assert known in msg
    # a known class we do not fit is accepted and its points are listed as skipped
    cs = load_clusters(p, labels="1=slab,2=abutment", gap=0.5)
    assert [c.name for c in cs] == ["slab_1"]
    assert [(s.label, s.n_points) for s in cs.skipped] == [("abutment", 1600)]


def test_several_codes_to_one_label_warn(tmp_path):
    xyz, cls = _deck_and_piers()
    p = _las(tmp_path / "scan.las", xyz, cls)
    cs = load_clusters(p, labels="1=slab,2=slab", gap=0.5)
    assert any("codes 1, 2 all map to slab" in w for w in cs.warnings)
    cs = load_clusters(p, labels="1=slab,2=pier", gap=0.5)
    assert not any("all map to" in w for w in cs.warnings)


def test_a_las_without_classification_says_so(tmp_path):
    xyz, _ = _deck_and_piers()
    p = _las(tmp_path / "scan.las", xyz)                  # classification left at 0
    for labels in ("1=slab,2=pier", None):
        with pytest.raises(InputError) as err:
            load_clusters(p, labels=labels)
        msg = str(err.value)
        assert "scan.las" in msg and "classification field is empty" in msg
        assert "<label>_<anything>" in msg and "e.g. pier_1.ply" not in msg


# ---- folder entries that are not point files --------------------------------------------------

def _folder(tmp_path):
    d = tmp_path / "clusters"
    d.mkdir()
    write_ply(d / "slab_deck.ply", box([0, 0, 6], [20, 4, 6.5], 1000))
    write_ply(d / "pier_2.ply", box([4, 1, 0], [5, 2, 6], 500))
    return d


@pytest.mark.parametrize("make, words", [
    (lambda d: os.symlink(d / "gone.ply", d / "pier_1.ply"), ["pier_1.ply", "dangling symlink", "gone.ply"]),
    (lambda d: os.symlink(d / "pier_1.ply", d / "pier_1.ply"), ["pier_1.ply", "loops"]),
    (lambda d: (d / "pier_1.ply").mkdir(), ["pier_1.ply", "is a folder"]),
])
def test_an_entry_named_like_a_cluster_that_is_no_file_is_an_error(tmp_path, make, words):
    d = _folder(tmp_path)
    make(d)
    with pytest.raises(InputError) as err:
        load_clusters(d)
    for w in words:
        assert w in str(err.value)


# ---- headers against file sizes ---------------------------------------------------------------

def test_a_las_header_claiming_more_points_than_the_file_holds(tmp_path):
    p = _las(tmp_path / "pier_1.las", box([0, 0, 0], [1, 1, 5], 2000))
    data = bytearray(p.read_bytes())
    struct.pack_into("<I", data, 107, 200_000_000)        # LAS 1.2 legacy point count
    p.write_bytes(bytes(data))
    with pytest.raises(InputError) as err:
        load_clusters(p)
    msg = str(err.value)
    assert "pier_1.las" in msg and "200,000,000 points" in msg


def test_an_npy_header_claiming_a_larger_shape(tmp_path):
    p = tmp_path / "pier_1.npy"
    np.save(p, box([0, 0, 0], [1, 1, 5], 500))
    data = p.read_bytes().replace(b"(500, 3)", b"(900000000000, 3)", 1)
    assert b"900000000000" in data
    p.write_bytes(data)
    with pytest.raises(InputError) as err:
        load_clusters(p)
    msg = str(err.value)
    assert "pier_1.npy" in msg and "(900000000000, 3)" in msg and "memory" not in msg


def test_a_ply_header_claiming_more_elements_than_the_file_holds(tmp_path):
    p = write_ply(tmp_path / "pier_1.ply", box([0, 0, 0], [1, 1, 5], 500))
    data = p.read_bytes().replace(b"element vertex 500\n", b"element vertex 2000000000\n", 1)
    p.write_bytes(data)
    with pytest.raises(InputError) as err:
        load_clusters(p)
    msg = str(err.value)
    assert "pier_1.ply" in msg and "2000000000 records" in msg


# ---- coordinates --------------------------------------------------------------------------------

def test_float32_georeferenced_coordinates_are_named_as_such(tmp_path):
    pts = (box([0, 0, 0], [1.5, 1.5, 6], 800) + [0, 1e7, 0]).astype(np.float32)
    head = ("ply\nformat binary_little_endian 1.0\nelement vertex 800\nproperty float x\n"
            "property float y\nproperty float z\nend_header\n").encode()
    p = tmp_path / "pier_1.ply"
    p.write_bytes(head + pts.astype("<f4").tobytes())
    with pytest.raises(InputError) as err:
        load_clusters(p)
    msg = str(err.value)
    assert "pier_1.ply" in msg and "float32" in msg and "cannot hold" in msg
    assert "plane" not in msg


def test_a_few_corrupt_extreme_points_name_the_file_and_the_points(tmp_path):
    d = _folder(tmp_path)
    pts = box([14, 1, 0], [15, 2, 6], 500, 3)
    pts[[17, 250]] = [6e38, 0, 0], [0, -3e38, 1]
    write_ply(d / "pier_3.ply", pts)
    with pytest.raises(InputError) as err:
        load_clusters(d)
    msg = str(err.value)
    assert msg.startswith(str(d / "pier_3.ply")) and "2 of 500 points" in msg
    assert "point 17 at (6e+38" in msg and "point 250" in msg and "units" not in msg


def test_the_nan_hint_names_no_option_the_command_line_lacks(tmp_path):
    pts = box([0, 0, 0], [1, 1, 5], 1000)
    pts[:50, 1] = np.nan
    write_ply(tmp_path / "pier_1.ply", pts)
    with pytest.raises(InputError) as err:
        load_clusters(tmp_path)
    assert "max_invalid_fraction" not in str(err.value) and "NaN" in str(err.value)


# ---- identity ------------------------------------------------------------------------------------

def test_the_content_identity_follows_names_and_points_not_paths(tmp_path):
    d = _folder(tmp_path)
    a = load_clusters(d)
    b = load_clusters(str(d) + "/.")
    assert a.identity == b.identity == content_identity(a.clusters, a.origin)
    assert a.name == b.name == "clusters"
    pts = box([4, 1, 0], [5, 2, 6], 500)
    pts[0, 0] += 1e-3
    write_ply(d / "pier_2.ply", pts)
    assert load_clusters(d).identity != a.identity
    json.dumps(a.identity)                                # a plain string, for reports


def test_points_at_the_ends_of_float64_raise_no_numpy_warning(tmp_path):
    """±1.7e308 apart overflows every span; the message must come from us, not from numpy."""
    pts = box([0, 0, 0], [1, 1, 5], 500)
    pts[[3, 9]] = [1.7e308, 0, 0], [-1.7e308, 0, 0]
    write_ply(tmp_path / "pier_1.ply", pts)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InputError, match=r"pier_1\.ply.*2 of 502|pier_1\.ply.*2 of 500"):
            load_clusters(tmp_path)
        pts[:] = np.where(np.arange(len(pts))[:, None] % 2, 1.7e308, -1.7e308)
        write_ply(tmp_path / "pier_1.ply", pts)
        with pytest.raises(InputError, match=r"pier_1\.ply.*spans inf m"):
            load_clusters(tmp_path)
