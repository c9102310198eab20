"""The fitted model and the clusters' fingerprint as text a .blend keeps (no bpy in here).

:func:`encode` walks any ``bridgetwin_core`` dataclass generically over its fields, so a field
added to the model later needs no change here; numpy arrays travel as their raw bytes and Python
floats as their shortest exact repr, so :func:`decode` rebuilds the model bit for bit.  Decoding
sets the fields directly (no ``__init__``/``__post_init__``): normalising an axis again could move
its last bit.
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import importlib
import json
import zlib

import numpy as np

FORMAT = "bridgetwin-model/1"
_CORE = "bridgetwin_core"


def _enc(value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        cls = type(value)
        return {"dataclass": f"{cls.__module__}:{cls.__qualname__}",
                "fields": {f.name: _enc(getattr(value, f.name)) for f in dataclasses.fields(value)}}
    if isinstance(value, (np.ndarray, np.generic)):
        a = np.asarray(value)
        return {"ndarray": a.dtype.str, "shape": list(a.shape), "scalar": isinstance(value, np.generic),
                "data": base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")}
    if isinstance(value, dict):
        return {"dict": [[_enc(k), _enc(v)] for k, v in value.items()]}
    if isinstance(value, tuple):
        return {"tuple": [_enc(v) for v in value]}
    if isinstance(value, list):
        return [_enc(v) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"cannot store a {type(value).__name__} of the model in a .blend")


def _class(path: str):
    module, _, name = path.partition(":")
    if module != _CORE and not module.startswith(_CORE + "."):
        raise ValueError(f"not a bridgetwin_core class: {path}")
    cls = importlib.import_module(module)
    for part in name.split("."):
        cls = getattr(cls, part)
    if not dataclasses.is_dataclass(cls):
        raise ValueError(f"not a dataclass: {path}")
    return cls


def _dec(value):
    if isinstance(value, list):
        return [_dec(v) for v in value]
    if not isinstance(value, dict):
        return value
    if "dataclass" in value:
        cls = _class(value["dataclass"])
        obj = cls.__new__(cls)
        for name, v in value["fields"].items():
            object.__setattr__(obj, name, _dec(v))
        return obj
    if "ndarray" in value:
        a = np.frombuffer(base64.b64decode(value["data"]), dtype=np.dtype(value["ndarray"]))
        a = a.reshape(value["shape"]).copy()
        return a[()] if value.get("scalar") else a
    if "dict" in value:
        return {_dec(k): _dec(v) for k, v in value["dict"]}
    if "tuple" in value:
        return tuple(_dec(v) for v in value["tuple"])
    raise ValueError(f"unknown stored value {sorted(value)}")


def encode(obj) -> str:
    """``obj`` (a dataclass of bridgetwin_core, e.g. a BridgeModel) as compact ASCII text."""
    text = json.dumps({"format": FORMAT, "value": _enc(obj)}, separators=(",", ":"))
    return base64.b64encode(zlib.compress(text.encode("utf-8"), 6)).decode("ascii")


def decode(text: str):
    """The object :func:`encode` wrote, rebuilt exactly."""
    data = json.loads(zlib.decompress(base64.b64decode(text)).decode("utf-8"))
    if data.get("format") != FORMAT:
        raise ValueError(f"unknown stored model format {data.get('format')!r}")
    return _dec(data["value"])


def fingerprint(clusters) -> str:
    """A digest of a ClusterSet's labels, names, exact float64 points and origin: a stored model
    belongs to the clusters with the same fingerprint."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(clusters.origin, dtype=np.float64).tobytes())
    for c in clusters.clusters:
        h.update(f"{c.label}\0{c.name}\0{c.points.shape}\0".encode())
        h.update(np.ascontiguousarray(c.points, dtype=np.float64).tobytes())
    return h.hexdigest()
