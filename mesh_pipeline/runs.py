"""Connected components of a 3-D mask through its runs along x (compiled with numba).

A row (z, y) of the mask is a few runs of equal value, so the components are
found by joining runs of neighbouring rows whose x ranges meet, with a
union-find over runs instead of over voxels. Memory follows the number of runs
(a few per row), not the volume, and one pass over the voxels finds them.

Connectivity is that of scikit-image and cc3d: 6 (faces) or 26 (faces, edges
and corners). Hole filling sees the background 6-connected and the body
26-connected, as fill_voids and scipy's binary_fill_holes do."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .union_find import find_root


@dataclass(frozen=True)
class Runs:
    """The runs of one value in a (z, y, x) mask: row r = z * ny + y holds runs
    offsets[r] .. offsets[r + 1] - 1, each covering x0[k] <= x < x1[k]."""
    shape: tuple[int, int, int]
    offsets: np.ndarray
    x0: np.ndarray
    x1: np.ndarray

    def __len__(self) -> int:
        return len(self.x0)

    @property
    def lengths(self) -> np.ndarray:
        return (self.x1 - self.x0).astype(np.int64)


@njit(cache=True, nogil=True)
def _count(mask, value, r0, r1, counts):
    _, ny, nx = mask.shape
    for r in range(r0, r1):
        row = mask[r // ny, r % ny]
        c = 0
        prev = False
        for x in range(nx):
            cur = row[x] == value
            if cur and not prev:
                c += 1
            prev = cur
        counts[r + 1] = c


@njit(cache=True, nogil=True)
def _collect(mask, value, offsets, x0, x1, r0, r1):
    _, ny, nx = mask.shape
    for r in range(r0, r1):
        row = mask[r // ny, r % ny]
        k = offsets[r]
        prev = False
        for x in range(nx):
            cur = row[x] == value
            if cur and not prev:
                x0[k] = x
            elif prev and not cur:
                x1[k] = x
                k += 1
            prev = cur
        if prev:
            x1[k] = nx


THREADS = 2
"""Threads for the row kernels (they release the GIL). Not numba's own parallel
layer: its OpenMP threads make the forked workers of the later steps abort."""


def _by_rows(kernel, rows: int, *args) -> None:
    """kernel(*args, r0, r1) over row blocks on THREADS threads."""
    from concurrent.futures import ThreadPoolExecutor
    edges = np.linspace(0, rows, 4 * THREADS + 1).astype(np.int64)
    blocks = [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]
    if len(blocks) <= 1 or rows < 4096:
        for a, b in blocks:
            kernel(*args, a, b)
        return
    with ThreadPoolExecutor(THREADS) as pool:
        for f in [pool.submit(kernel, *args, a, b) for a, b in blocks]:
            f.result()


def _as_bytes(mask: np.ndarray) -> np.ndarray:
    if mask.ndim != 3:
        raise ValueError(f"expected a 3-D mask, got shape {mask.shape}")
    m = np.ascontiguousarray(mask)
    return m.view(np.uint8) if m.dtype == bool else (m != 0).view(np.uint8)


def find_runs(mask: np.ndarray, value: bool = True) -> Runs:
    """The runs of `value` in `mask`, row by row."""
    m = _as_bytes(mask)
    v = np.uint8(1 if value else 0)
    rows = m.shape[0] * m.shape[1]
    counts = np.zeros(rows + 1, np.int64)
    _by_rows(lambda a, b: _count(m, v, a, b, counts), rows)
    offsets = np.cumsum(counts)
    x0 = np.empty(offsets[-1], np.int32)
    x1 = np.empty(offsets[-1], np.int32)
    _by_rows(lambda a, b: _collect(m, v, offsets, x0, x1, a, b), rows)
    return Runs(tuple(m.shape), offsets, x0, x1)


@njit(cache=True, nogil=True)
def _link(parent, x0, x1, a0, a1, b0, b1, reach):
    """Join the runs a0..a1-1 of one row with the runs b0..b1-1 of a neighbour row
    that meet them (share an x, or with reach 1 come within one voxel of it)."""
    i, j = a0, b0
    while i < a1 and j < b1:
        if x0[i] < x1[j] + reach and x0[j] < x1[i] + reach:
            ri, rj = find_root(parent, i), find_root(parent, j)
            # The smaller index stays the root, so a root is its component's first run.
            if ri < rj:
                parent[rj] = ri
            elif rj < ri:
                parent[ri] = rj
        if x1[i] < x1[j]:
            i += 1
        else:
            j += 1


@njit(cache=True, nogil=True)
def _label(offsets, x0, x1, ny, nz, full, planar):
    """Component of each run (0 .. n-1, numbered by first run) and n; planar: each
    z plane on its own."""
    n = len(x0)
    parent = np.arange(n, dtype=np.int64)
    reach = 1 if full else 0
    for r in range(nz * ny):
        z, y = r // ny, r % ny
        a0, a1 = offsets[r], offsets[r + 1]
        if a0 == a1:
            continue
        if y > 0:
            _link(parent, x0, x1, a0, a1, offsets[r - 1], offsets[r], reach)
        if z > 0 and not planar:
            q = r - ny
            _link(parent, x0, x1, a0, a1, offsets[q], offsets[q + 1], reach)
            if full:
                if y > 0:
                    _link(parent, x0, x1, a0, a1, offsets[q - 1], offsets[q], reach)
                if y < ny - 1:
                    _link(parent, x0, x1, a0, a1, offsets[q + 1], offsets[q + 2], reach)
    labels = np.empty(n, np.int32)
    count = 0
    for k in range(n):
        root = find_root(parent, k)
        if root == k:
            labels[k] = count
            count += 1
        else:
            labels[k] = labels[root]
    return labels, count


def label_runs(runs: Runs, connectivity: int = 26, planar: bool = False) -> tuple[np.ndarray, int]:
    """(component of each run, number of components) under 6- or 26-connectivity
    (planar: within each z plane, 4- or 8-connectivity)."""
    if connectivity not in (6, 26):
        raise ValueError(f"connectivity {connectivity} is not supported; use 6 or 26")
    nz, ny, _ = runs.shape
    return _label(runs.offsets, runs.x0, runs.x1, ny, nz, connectivity == 26, planar)


@njit(cache=True, nogil=True)
def _paint(mask, offsets, x0, x1, chosen, value, r0, r1):
    _, ny, _ = mask.shape
    for r in range(r0, r1):
        row = mask[r // ny, r % ny]
        for k in range(offsets[r], offsets[r + 1]):
            if chosen[k]:
                row[x0[k]:x1[k]] = value


def paint(mask: np.ndarray, runs: Runs, chosen: np.ndarray, value: bool) -> None:
    """Set the voxels of the chosen runs (a flag per run) to `value`, in place."""
    if not mask.flags.c_contiguous or mask.dtype != bool:
        raise ValueError("paint needs a C-contiguous bool mask")
    m = mask.view(np.uint8)
    _by_rows(lambda a, b: _paint(m, runs.offsets, runs.x0, runs.x1, chosen, np.uint8(value), a, b),
             m.shape[0] * m.shape[1])


def sizes(runs: Runs, labels: np.ndarray, n: int) -> np.ndarray:
    """Voxels per component."""
    return np.bincount(labels, weights=runs.lengths, minlength=n).astype(np.int64)


def touches_border(runs: Runs, labels: np.ndarray, n: int, planar: bool = False) -> np.ndarray:
    """Per component: has a voxel on the volume's boundary (planar: on its plane's edge)."""
    nz, ny, nx = runs.shape
    row = np.repeat(np.arange(nz * ny), np.diff(runs.offsets))
    z, y = row // ny, row % ny
    edge = (y == 0) | (y == ny - 1) | (runs.x0 == 0) | (runs.x1 == nx)
    if not planar:
        edge |= (z == 0) | (z == nz - 1)
    out = np.zeros(n, bool)
    out[labels[edge]] = True
    return out


def _components(mask: np.ndarray, value: bool, connectivity: int, planar: bool = False):
    """(runs of `value`, component of each run, count, voxels per component), or None for
    no run; `mask` is changed in place later, so it must be a C-contiguous bool array."""
    if not mask.flags.c_contiguous or mask.dtype != bool:
        raise ValueError("the mask is changed in place: pass a C-contiguous bool array")
    runs = find_runs(mask, value)
    if len(runs) == 0:
        return None
    labels, n = label_runs(runs, connectivity, planar)
    return runs, labels, n, sizes(runs, labels, n)


def _set(mask: np.ndarray, runs: Runs, labels: np.ndarray, chosen: np.ndarray, value: bool) -> int:
    """Set the voxels of the chosen components to `value`; how many components."""
    if chosen.any():
        paint(mask, runs, chosen[labels], value)
    return int(chosen.sum())


def fill_enclosed(mask: np.ndarray, max_voxels: float | None = None, planar: bool = False) -> int:
    """Fill, in place, every background cavity that cannot reach the volume's border
    (6-connected background), or only those of at most `max_voxels`; planar: each z
    plane on its own (4-connected background, as scipy's binary_fill_holes in 2-D).
    Returns the number of cavities filled."""
    found = _components(mask, False, 6, planar)
    if found is None:
        return 0
    runs, labels, n, voxels = found
    fill = ~touches_border(runs, labels, n, planar)
    if max_voxels is not None:
        fill &= voxels <= max_voxels
    return _set(mask, runs, labels, fill, True)


def remove_small(mask: np.ndarray, min_voxels: int, connectivity: int = 26) -> int:
    """Clear, in place, the components of fewer than `min_voxels` voxels. Returns how many."""
    found = _components(mask, True, connectivity)
    if found is None:
        return 0
    runs, labels, _, voxels = found
    return _set(mask, runs, labels, voxels < min_voxels, False)


def keep_largest(mask: np.ndarray, k: int, connectivity: int = 26) -> None:
    """Keep, in place, only the `k` largest components (ties: the one met first in z, y, x order)."""
    found = _components(mask, True, connectivity)
    if found is None:
        return
    runs, labels, n, voxels = found
    drop = np.ones(n, bool)
    drop[np.argsort(-voxels, kind="stable")[:k]] = False
    _set(mask, runs, labels, drop, False)
