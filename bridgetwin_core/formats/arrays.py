"""NumPy point files: ``.npy`` (an (N, 3+) array, or a structured array with x, y, z fields) and
``.npz`` (the single array, or the one named ``points``/``xyz``; other arrays of length N become
fields, e.g. a ``label`` array for a single labelled cloud)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from ..errors import InputError

_POINT_KEYS = ("points", "xyz", "point", "pts", "vertices")


def _split_points(arr: np.ndarray, where: str, what: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(xyz, fields) of a plain (N, 3+) array or a structured array with x, y, z fields."""
    if arr.dtype.names:
        lower = {n.lower(): n for n in arr.dtype.names}
        if not all(a in lower for a in "xyz"):
            raise InputError(f"{what} is a structured array without x, y, z fields "
                             f"(fields: {', '.join(arr.dtype.names)})", where=where,
                             hint="save an (N, 3) array of x y z")
        xyz = np.column_stack([np.asarray(arr[lower[a]], dtype=np.float64).reshape(-1) for a in "xyz"])
        fields = {n: np.array(arr[n]).reshape(-1) for n in arr.dtype.names
                  if n.lower() not in ("x", "y", "z")}
        return xyz, fields
    if arr.ndim != 2 or arr.shape[1] < 3 or arr.dtype.kind not in "fiu":
        raise InputError(f"{what} has shape {arr.shape} and dtype {arr.dtype}; expected an (N, 3) "
                         "numeric array of x y z", where=where, hint="save points as an (N, 3) array")
    xyz = np.array(arr[:, :3], dtype=np.float64)
    fields = {f"column_{j + 1}": np.array(arr[:, j]) for j in range(3, arr.shape[1])}
    return xyz, fields


#: Deflate never compresses more than about 1032:1; an .npz member claiming more is corrupt.
DEFLATE_MAX_RATIO = 1100


def _npy_claim(fh) -> tuple[tuple, np.dtype, int] | None:
    """(shape, dtype, bytes of data) an .npy header claims, read from ``fh`` (left after the
    header), or None when it is not a header numpy can read (np.load then says why)."""
    try:
        version = np.lib.format.read_magic(fh)
        read = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                else np.lib.format.read_array_header_2_0)
        shape, _, dtype = read(fh)
        n = 1
        for d in shape:
            n *= int(d)
        return tuple(shape), dtype, n * dtype.itemsize
    except Exception:  # noqa: BLE001
        return None


def _lying_header(where: str, shape, dtype, needed: int, avail: int) -> InputError:
    return InputError(f"the header claims an array of shape {shape} ({dtype}, {needed:,} bytes), "
                      f"but the file holds only {avail:,} bytes of data (corrupt header or "
                      "truncated copy?)", where=where, hint="save the points again")


def _check_npy(path: Path, where: str) -> None:
    """The .npy header's shape against the file's size, before numpy allocates for it."""
    try:
        with open(path, "rb") as fh:
            claim = _npy_claim(fh)
            avail = path.stat().st_size - fh.tell()
    except OSError:
        return
    if claim is not None and claim[2] > avail:
        raise _lying_header(where, *claim, avail)


def _check_npz(path: Path, where: str) -> None:
    """Every .npz member's header against the member's size, and the member's claimed size
    against what its compressed data can hold, before numpy allocates for them."""
    try:
        with zipfile.ZipFile(path) as z:
            for info in z.infolist():
                if info.file_size > max(info.compress_size, 1) * DEFLATE_MAX_RATIO:
                    raise InputError(f"member {info.filename!r} claims {info.file_size:,} bytes, "
                                     f"more than its {info.compress_size:,} compressed bytes can "
                                     "hold (corrupt archive)", where=where,
                                     hint="save the points again")
                with z.open(info) as fh:
                    claim = _npy_claim(fh)
                    avail = info.file_size - fh.tell()
                if claim is not None and claim[2] > avail:
                    raise _lying_header(f"{where} [{info.filename}]", *claim, avail)
    except (OSError, zipfile.BadZipFile, EOFError, ValueError, RuntimeError, NotImplementedError):
        return                                    # np.load below says what is wrong


def read_npy(path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read an ``.npy`` point array (see the module docstring)."""
    where = str(Path(path))
    _check_npy(Path(path), where)
    try:
        arr = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError("file not found", where=where, hint="check the path") from None
    except MemoryError:
        raise
    except Exception as err:  # noqa: BLE001 - a corrupt header raises ValueError, SyntaxError, TokenError...
        raise InputError(f"not a readable .npy array ({err})", where=where,
                         hint="save the points with numpy.save; the file may be truncated") from None
    if not isinstance(arr, np.ndarray):
        raise InputError("the .npy file holds no array", where=where)
    return _split_points(arr, where, "the array")


def read_npz(path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read an ``.npz`` archive (see the module docstring)."""
    where = str(Path(path))
    _check_npz(Path(path), where)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise InputError("file not found", where=where, hint="check the path") from None
    except MemoryError:
        raise
    except Exception as err:  # noqa: BLE001 - corrupt members raise ValueError, BadZipFile, TokenError...
        raise InputError(f"not a readable .npz archive ({err})", where=where,
                         hint="save the points with numpy.savez; the file may be truncated") from None
    if not arrays:
        raise InputError("the .npz archive is empty", where=where, hint="save the points in it")
    if len(arrays) == 1:
        key = next(iter(arrays))
    else:
        lower = {k.lower(): k for k in arrays}
        key = next((lower[k] for k in _POINT_KEYS if k in lower), None)
        if key is None:
            raise InputError(f"the .npz archive holds {len(arrays)} arrays ({', '.join(arrays)}) and "
                             "none is named 'points' or 'xyz'", where=where,
                             hint="name the (N, 3) array 'points'")
    xyz, fields = _split_points(arrays[key], where, f"array {key!r}")
    for k, a in arrays.items():
        if k == key:
            continue
        a = np.asarray(a)
        if a.ndim == 1 and len(a) == len(xyz):
            fields[k] = a
        elif a.ndim == 2 and a.shape[0] == len(xyz) and a.shape[1] == 1:
            fields[k] = a[:, 0]
        # arrays of another length (metadata, say) are ignored
    return xyz, fields
