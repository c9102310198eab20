"""Writing output files safely: nothing half-written is ever left behind.

Every writer of the core (IFC, meshes, PLY, JSON, Markdown, PNG) writes to a temporary file beside
the target and moves it into place only when it is complete.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path

import numpy as np

from .errors import InputError


@contextlib.contextmanager
def atomic_target(path, *, what: str = "file"):
    """Yield a temporary path beside ``path`` (same suffix); move it onto ``path`` on success.

    On any exception the temporary file is removed and ``path`` is left untouched.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise InputError(f"cannot write the {what}: folder {str(path.parent)!r} does not exist",
                         where=str(path), hint="create the folder or choose another output path")
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_bytes_atomic(path, data: bytes, *, what: str = "file") -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_target(path, what=what) as tmp:
        Path(tmp).write_bytes(data)
    return Path(path)


def plain(value):
    """A JSON-safe copy of ``value``: numpy arrays and scalars become Python lists and numbers,
    tuples lists, keys strings, and NaN/inf become None."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    return value


def write_json_atomic(data, path, *, what: str = "JSON file") -> Path:
    """``plain(data)`` as indented JSON, written atomically."""
    text = json.dumps(plain(data), indent=2) + "\n"
    return write_bytes_atomic(path, text.encode("utf-8"), what=what)
