"""E57 scans through pye57: every scan, its pose (rotation, translation) applied, concatenated."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from . import require_module


def _first_line(err: Exception) -> str:
    lines = [l.strip() for l in str(err).splitlines() if l.strip()]
    return lines[0] if lines else type(err).__name__


def read_e57(path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read all scans of an E57 file: ``(xyz (N, 3) float64, fields)``.

    Points flagged invalid are left out; spherical scans are converted to Cartesian; each scan's pose
    is applied so that every point is in the file's common frame.  ``fields`` holds ``intensity``
    when every scan has it and ``scan_index`` (which scan each point came from).
    """
    pye57 = require_module("pye57", path, "pye57")

    path = Path(path)
    where = str(path)
    if not path.exists():
        raise InputError("file not found", where=where, hint="check the path")
    try:
        e57 = pye57.E57(str(path))
    except Exception as err:  # libe57 raises its own exception types
        raise InputError(f"cannot open this E57 file ({_first_line(err)})", where=where,
                         hint="the file is corrupt or truncated; export or copy it again") from None
    parts, intens, scan_ids = [], [], []
    try:
        for i in range(e57.scan_count):
            header = e57.get_header(i)
            want_intensity = "intensity" in header.point_fields
            data = e57.read_scan(i, intensity=want_intensity, transform=True,
                                 ignore_missing_fields=True)
            xyz = np.column_stack([np.asarray(data[k], dtype=np.float64)
                                   for k in ("cartesianX", "cartesianY", "cartesianZ")])
            parts.append(xyz)
            intens.append(np.asarray(data["intensity"], dtype=np.float64) if want_intensity else None)
            scan_ids.append(np.full(len(xyz), i, dtype=np.int32))
    except Exception as err:  # noqa: BLE001
        raise InputError(f"cannot read scan {i} of this E57 file ({_first_line(err)})", where=where,
                         hint="the file is corrupt or truncated; export or copy it again") from None
    finally:
        try:
            e57.close()
        except Exception:  # noqa: BLE001
            pass
    if not parts:
        return np.zeros((0, 3)), {}
    fields = {"scan_index": np.concatenate(scan_ids)}
    if all(a is not None for a in intens):
        fields["intensity"] = np.concatenate(intens)
    return np.concatenate(parts), fields
