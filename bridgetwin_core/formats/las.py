"""LAS and LAZ point clouds through laspy (LAZ with the lazrs backend).

Coordinates come back scaled (float64, the file's units); the other point dimensions
(``classification``, ``intensity``, extra bytes such as CloudCompare scalar fields, ...) are fields.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from . import require_module


def read_las(path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read a LAS/LAZ file: ``(xyz (N, 3) float64, fields)``; :class:`InputError` if unreadable."""
    laspy = require_module("laspy", path, "laspy lazrs")

    path = Path(path)
    where = str(path)
    if not path.exists():
        raise InputError("file not found", where=where, hint="check the path")
    _check_point_count(laspy, path)
    try:
        las = laspy.read(path)
        x, y, z = (np.asarray(las.x, dtype=np.float64), np.asarray(las.y, dtype=np.float64),
                   np.asarray(las.z, dtype=np.float64))
    except Exception as err:  # laspy raises LaspyException, ValueError, OSError, lazrs errors...
        raise InputError(f"cannot read this LAS/LAZ file ({type(err).__name__}: {err})", where=where,
                         hint="the file is corrupt or truncated; export or copy it again") from None
    n_header = int(las.header.point_count)
    if len(x) != n_header:
        raise InputError(f"the file is shorter than its header says: {len(x)} of {n_header} points "
                         "present (truncated copy?)", where=where, hint="copy or export the file again")
    xyz = np.column_stack([x, y, z])
    fields = {}
    for name in las.point_format.dimension_names:
        if name in ("X", "Y", "Z"):
            continue
        try:
            fields[name] = np.array(las[name])
        except Exception:  # noqa: BLE001 - an exotic dimension we cannot view is simply left out
            continue
    return xyz, fields


#: A LAZ file is never this many times smaller than its points uncompressed (LASzip gives 5-15x
#: on scans): a larger claim is a corrupt header, refused before memory is allocated for it.
LAZ_MAX_RATIO = 1000


def _check_point_count(laspy, path: Path) -> None:
    """The header's point count against the file's size, before laspy allocates for it."""
    where = str(path)
    try:
        with laspy.open(path) as f:
            h = f.header
            n, size, offset = int(h.point_count), int(h.point_format.size), int(h.offset_to_point_data)
            compressed = bool(getattr(h, "are_points_compressed", path.suffix.lower() == ".laz"))
    except Exception:  # noqa: BLE001 - an unreadable header is reported by laspy.read below
        return
    avail = path.stat().st_size - offset
    limit = avail * (LAZ_MAX_RATIO if compressed else 1)
    if n * size > max(limit, 0):
        kind = "compressed into" if compressed else "in"
        raise InputError(f"the header claims {n:,} points ({n * size:,} bytes of point data), but "
                         f"they cannot fit {kind} the {max(avail, 0):,} bytes the file holds after "
                         "its header (corrupt header or truncated copy?)", where=where,
                         hint="copy or export the file again")


def las_point_count(path) -> int | None:
    """The point count in a LAS/LAZ header (cheap), or None if the header cannot be read."""
    try:
        import laspy
        with laspy.open(path) as f:
            return int(f.header.point_count)
    except Exception:  # noqa: BLE001
        return None
