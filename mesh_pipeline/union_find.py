"""Union-find over integer ids (compiled with numba), shared by the run-length
mask components (runs.py) and the mesh components (clean.py)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def find_root(parent, i):
    """Root of i in a union-find forest (parent[root] == root), compressing the path on the way."""
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:
        nxt = parent[i]
        parent[i] = root
        i = nxt
    return root


@njit(cache=True, nogil=True)
def _face_roots(faces, n):
    parent = np.arange(n, dtype=np.int64)
    for i in range(len(faces)):
        a = find_root(parent, faces[i, 0])
        for j in (1, 2):
            b = find_root(parent, faces[i, j])
            if a != b:
                # The smaller id stays the root.
                lo, hi = min(a, b), max(a, b)
                parent[hi] = lo
                a = lo
    # Number the components by their root, the smallest vertex id in each.
    out = np.empty(len(faces), np.int64)
    for i in range(len(faces)):
        out[i] = find_root(parent, faces[i, 0])
    ids = np.full(n, -1, np.int64)
    for i in range(len(faces)):
        ids[out[i]] = 0
    count = 0
    for v in range(n):
        if ids[v] == 0:
            ids[v] = count
            count += 1
    for i in range(len(faces)):
        out[i] = ids[out[i]]
    return out


def face_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Component id per face, 0 .. k-1 in order of their smallest vertex id; faces
    sharing a vertex are connected."""
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if len(f) == 0:
        return np.zeros(0, np.int64)
    return _face_roots(f, n_vertices)
