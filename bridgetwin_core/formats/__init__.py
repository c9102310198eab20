"""Point-cloud and mesh file formats, one module per format.

Every reader returns ``(xyz, fields)``: an (N, 3) float64 array in the file's own units and a dict of
the other per-point fields (name -> (N,) array).  Readers raise :class:`~bridgetwin_core.errors.InputError`
for anything they cannot read, naming the file and, where it applies, the line or field.
"""

import importlib
from pathlib import Path

import numpy as np

from ..errors import InputError

#: The reader of each point-file extension: (module of this package, function).
_READERS = {".ply": ("ply", "read_ply"), ".las": ("las", "read_las"), ".laz": ("las", "read_las"),
            ".xyz": ("text", "read_text"), ".txt": ("text", "read_text"), ".csv": ("text", "read_text"),
            ".asc": ("text", "read_text"), ".pts": ("text", "read_text"),
            ".npy": ("arrays", "read_npy"), ".npz": ("arrays", "read_npz"), ".e57": ("e57", "read_e57")}

#: Point-file extensions we read (lower case).
POINT_EXTENSIONS = tuple(_READERS)


def read_file_bytes(path, what: str) -> bytes:
    """The whole file as bytes, or one clear InputError (missing, a folder, unreadable).

    ``what`` names the expected kind of file in the message, e.g. "PLY file".
    """
    where = str(path)
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError("file not found", where=where, hint="check the path") from None
    except IsADirectoryError:
        raise InputError(f"is a folder, not a {what}", where=where) from None
    except OSError as err:
        raise InputError(f"cannot read the file: {err.strerror or err}", where=where) from None


def require_module(module: str, path, package: str):
    """``import module`` for reading ``path``; a missing package is an :class:`InputError` that
    says what to install, not a traceback (the Blender extension or a bare install may lack it)."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise InputError(f"reading this file needs the Python package {package} ({exc})",
                         where=str(path), hint=f"pip install {package}") from None


def read_points(path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read any supported point file: ``(xyz (N, 3) float64 in the file's units, fields)``.

    Dispatches on the extension: .ply, .las/.laz, .xyz/.txt/.csv/.asc/.pts, .npy/.npz, .e57.
    Raises :class:`InputError` naming the file when it is missing, of an unknown kind or unreadable.
    """
    path = Path(path)
    where = str(path)
    if not path.exists():
        raise InputError("file not found", where=where, hint="check the path")
    if path.is_dir():
        raise InputError("is a folder, not a point file", where=where)
    ext = path.suffix.lower()
    if ext in _READERS:
        module, reader = _READERS[ext]
        return getattr(importlib.import_module(f".{module}", __name__), reader)(path)
    raise InputError(f"unknown point-file kind {ext or '(no extension)'!r}", where=where,
                     hint="supported: " + ", ".join(POINT_EXTENSIONS))


def cheap_point_count(path: Path) -> int:
    """The point count from a file header when that is cheap (PLY, LAS, NPY), else 0."""
    ext = path.suffix.lower()
    try:
        if ext == ".ply":
            from .ply import ply_vertex_count
            return ply_vertex_count(path) or 0
        if ext in (".las", ".laz"):
            from .las import las_point_count
            return las_point_count(path) or 0
        if ext == ".npy":
            return int(np.load(path, mmap_mode="r", allow_pickle=False).shape[0])
    except Exception:  # noqa: BLE001 - only a count for the skipped list
        return 0
    return 0
