"""PLY point clouds and triangle meshes (writer; the reader follows in this module)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

_PLY_TYPES = {
    np.dtype("float64"): "double", np.dtype("float32"): "float",
    np.dtype("uint8"): "uchar", np.dtype("int8"): "char",
    np.dtype("uint16"): "ushort", np.dtype("int16"): "short",
    np.dtype("uint32"): "uint", np.dtype("int32"): "int",
}


def write_ply(path, vertices, faces=None, fields=None, colors=None, *, binary=True,
              comments=()) -> Path:
    """Write points (and optionally triangles) as PLY, atomically.

    ``vertices`` (N, 3) are written as double; ``fields`` maps extra per-vertex property names to
    (N,) arrays (kept in their dtype when PLY has it, else as double); ``colors`` is (N, 3) uint8
    (red, green, blue); ``faces`` is (M, 3) integer vertex indices.  Binary little-endian by default
    (what CloudCompare and Blender read fastest), ASCII with ``binary=False``.
    """
    path = Path(path)
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    n = len(v)
    cols: list[tuple[str, np.ndarray]] = [("x", v[:, 0]), ("y", v[:, 1]), ("z", v[:, 2])]
    for name, arr in (fields or {}).items():
        arr = np.asarray(arr).reshape(-1)
        if arr.shape[0] != n:
            raise ValueError(f"field {name!r} has {arr.shape[0]} values for {n} vertices")
        if arr.dtype not in _PLY_TYPES:
            arr = arr.astype(np.float64)
        cols.append((name, arr))
    if colors is not None:
        c = np.asarray(colors).reshape(-1, 3)
        if c.dtype != np.uint8:
            c = np.clip(np.rint(c), 0, 255).astype(np.uint8)
        cols += [("red", c[:, 0]), ("green", c[:, 1]), ("blue", c[:, 2])]

    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0"]
    header += [f"comment {c}" for c in comments]
    header.append(f"element vertex {n}")
    header += [f"property {_PLY_TYPES[a.dtype]} {name}" for name, a in cols]
    f = None if faces is None else np.asarray(faces, dtype=np.int32).reshape(-1, 3)
    if f is not None:
        header += [f"element face {len(f)}", "property list uchar int vertex_indices"]
    header.append("end_header")
    head = ("\n".join(header) + "\n").encode("ascii")

    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(head)
            if binary:
                rec = np.empty(n, dtype=[(name, a.dtype.newbyteorder("<")) for name, a in cols])
                for name, a in cols:
                    rec[name] = a
                fh.write(rec.tobytes())
                if f is not None:
                    frec = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
                    frec["n"] = 3
                    frec["i"] = f
                    fh.write(frec.tobytes())
            else:
                fmt = " ".join("%.17g" if a.dtype.kind == "f" else "%d" for _, a in cols)
                if n:
                    table = np.empty((n, len(cols)), dtype=object)
                    for j, (_, a) in enumerate(cols):
                        table[:, j] = a
                    np.savetxt(fh, table, fmt=fmt)
                if f is not None and len(f):
                    np.savetxt(fh, np.column_stack([np.full(len(f), 3), f]), fmt="%d")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
