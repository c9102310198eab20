"""Sparse voxel grids: occupied cells as sorted integer keys, and their connected components.

Shared by the instance splitting of labelled clouds (loading) and the stray-point filter (fit).
A key is ``(i * dims[1] + j) * dims[2] + k`` for cell indices offset by one, so that the 26
neighbours of a cell never wrap around an edge of the grid.
"""

from __future__ import annotations

import numpy as np

#: The 13 neighbour offsets that, with their mirror images, make the 26-neighbourhood.
HALF_NEIGHBOURS = np.array([(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)
                            if (dx, dy, dz) > (0, 0, 0)], dtype=np.int64)


def occupied_components(uniq: np.ndarray, dims) -> np.ndarray:
    """Connected components (26-neighbourhood) of the occupied voxels ``uniq`` (sorted unique keys).

    Returns the component index of every key, numbered by scipy in key order.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m = len(uniq)
    rows, cols = [np.arange(m)], [np.arange(m)]
    for dx, dy, dz in HALF_NEIGHBOURS:          # half is enough: the graph is undirected
        nk = uniq + (dx * dims[1] + dy) * dims[2] + dz
        pos = np.minimum(np.searchsorted(uniq, nk), m - 1)
        hit = uniq[pos] == nk
        rows.append(np.flatnonzero(hit))
        cols.append(pos[hit])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), dtype=np.int8), (r, c)), shape=(m, m)).tocsr()
    return connected_components(graph, directed=False)[1]
