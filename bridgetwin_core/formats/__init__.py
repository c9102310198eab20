"""Point-cloud and mesh file formats, one module per format.

Every reader returns ``(xyz, fields)``: an (N, 3) float64 array in the file's own units and a dict of
the other per-point fields (name -> (N,) array).  Readers raise :class:`~bridgetwin_core.errors.InputError`
for anything they cannot read, naming the file and, where it applies, the line or field.
"""

from pathlib import Path

from ..errors import InputError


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
    import importlib
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise InputError(f"reading this file needs the Python package {package} ({exc})",
                         where=str(path), hint=f"pip install {package}") from None
