"""Marching cubes on a binary mask (compiled with numba): one watertight,
edge-manifold, consistently wound surface, in z slabs on threads.

On a mask every surface vertex is the midpoint of a cube edge whose two voxels
differ, which is where Lewiner's marching cubes at level 0.5 puts it too, so
the two share their vertices. The triangles come from a case table built here
from one rule on every cube face: where a face has two inside corners on a
diagonal, the inside is joined across it (the body is seen 18-connected). Two
cubes sharing a face then always cut it alike, so the surface has no cracks and
every edge has exactly two faces; Lewiner's table, which decides ambiguous faces
by a saddle value that a mask leaves at a tie, puts a few vertices inside
ambiguous cubes and leaves a few edges with four faces (docs/mesh-pipeline.md).

Vertices are (z, y, x) in voxel units, as scikit-image gives them; faces wind as
scikit-image's do (surface.to_trimesh turns both into metres and outward normals)."""

from __future__ import annotations

import itertools
import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

from scan2sim.progress import tqdm

_BIT = (4, 2, 1)
"""Corner k of a cube sits at (k >> 2 & 1, k >> 1 & 1, k & 1) in (z, y, x); axis a flips bit _BIT[a]."""


def _corner(k: int) -> np.ndarray:
    return np.array([k >> 2 & 1, k >> 1 & 1, k & 1], float)


def _edges() -> list[tuple[int, int]]:
    """The 12 cube edges as (lower corner, axis)."""
    return [(k, a) for k in range(8) for a in range(3) if not k & _BIT[a]]


def _case_table(join: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(triangles as edge indices, (256, 12, 3) padded with -1; triangle count per case).
    join: two inside corners on a face diagonal are joined across it; else the outside
    ones are (the table a neighbouring class uses, so the two cut the face alike)."""
    edges = _edges()
    edge_of = {}
    for e, (k, a) in enumerate(edges):
        edge_of[frozenset((k, k | _BIT[a]))] = e
    mid = [(_corner(k) + _corner(k | _BIT[a])) / 2 for k, a in edges]
    faces = []
    for d, s in itertools.product(range(3), (0, 1)):
        u, v = [a for a in range(3) if a != d]
        ring = []
        for bu, bv in ((0, 0), (1, 0), (1, 1), (0, 1)):
            k = (_BIT[d] if s else 0) | (_BIT[u] if bu else 0) | (_BIT[v] if bv else 0)
            ring.append(k)
        normal = np.zeros(3)
        normal[d] = 1.0 if s else -1.0
        faces.append((ring, normal))
    face_edges = [{edge_of[frozenset((r[i], r[(i + 1) % 4]))] for i in range(4)} for r, _ in faces]
    table = np.full((256, 12, 3), -1, np.int8)
    count = np.zeros(256, np.int8)
    for case in range(256):
        inside = [bool(case >> k & 1) for k in range(8)]
        following = {}
        for ring, normal in faces:
            f = [inside[k] for k in ring]
            cross = [i for i in range(4) if f[i] != f[(i + 1) % 4]]
            side_edge = [edge_of[frozenset((ring[i], ring[(i + 1) % 4]))] for i in range(4)]
            if len(cross) == 2:
                segments = [(side_edge[cross[0]], side_edge[cross[1]], ring[(cross[0] + 1) % 4])]
            elif len(cross) == 4:
                # Two inside corners on a diagonal: cut off each outside corner.
                segments = [(side_edge[(j - 1) % 4], side_edge[j], ring[j]) for j in range(4) if f[j] != join]
            else:
                segments = []
            for p, q, corner in segments:
                # Orient so the inside lies on the left, seen from outside the cube: the
                # neighbour sharing this face sees it from the other side and runs it backwards.
                left = np.dot(np.cross(mid[q] - mid[p], _corner(corner) - mid[p]), normal) > 0
                if left != inside[corner]:
                    p, q = q, p
                following[p] = q
        seen: set[int] = set()
        tris = []
        for start in sorted(following):
            if start in seen:
                continue
            loop = [start]
            while following[loop[-1]] != start:
                loop.append(following[loop[-1]])
            seen.update(loop)
            tris += _triangulate(loop, face_edges)
        count[case] = len(tris)
        if tris:
            table[case, :len(tris)] = tris
    return table, count


def _triangulate(loop: list[int], face_edges: list[set[int]]) -> list[tuple[int, int, int]]:
    """Triangles over a loop of edge indices whose inner edges never join two cube
    edges of one face: such an edge would lie on the face, where the neighbouring
    cube may draw it too (four faces on one edge)."""
    n = len(loop)

    def allowed(i: int, j: int) -> bool:
        if (j - i) % n in (1, n - 1):
            return True
        return not any(loop[i] in s and loop[j] in s for s in face_edges)

    memo: dict[tuple[int, int], list | None] = {}

    def solve(i: int, j: int):
        if j - i < 2:
            return []
        if (i, j) not in memo:
            memo[i, j] = None
            for k in range(i + 1, j):
                if allowed(i, k) and allowed(k, j):
                    a, b = solve(i, k), solve(k, j)
                    if a is not None and b is not None:
                        memo[i, j] = a + b + [(loop[i], loop[k], loop[j])]
                        break
        return memo[i, j]

    tris = solve(0, n - 1)
    if tris is None:
        raise RuntimeError(f"no face-free triangulation of loop {loop}")
    # Wind each triangle as the loop runs (i < k < j along it).
    return tris


TABLES = {True: _case_table(True), False: _case_table(False)}
_EDGES = np.array(_edges(), np.int64)


@njit(cache=True, nogil=True)
def _grow(a):
    out = np.empty((a.shape[0] * 2, a.shape[1]), a.dtype)
    out[:a.shape[0]] = a
    return out


@njit(cache=True, nogil=True)
def _bound(x0, x1, k):
    """Boundary k of a row's runs: run k // 2 starts (k even) or ends (k odd) there."""
    return x0[k >> 1] if k & 1 == 0 else x1[k >> 1]


@njit(cache=True, nogil=True)
def _xor(x0, x1, a0, a1, b0, b1, out):
    """Intervals [s, e) where row A (runs a0..a1-1) and row B differ, into out (s, e, and
    1 where A is the row inside there); their count."""
    ia, ea, ib, eb = 2 * a0, 2 * a1, 2 * b0, 2 * b1
    sa, sb, n, start, a_inside = 0, 0, 0, 0, 0
    big = 1 << 30
    while ia < ea or ib < eb:
        pa = _bound(x0, x1, ia) if ia < ea else big
        pb = _bound(x0, x1, ib) if ib < eb else big
        p = min(pa, pb)
        before = sa ^ sb
        if pa == p:
            sa ^= 1
            ia += 1
        if pb == p:
            sb ^= 1
            ib += 1
        after = sa ^ sb
        if before and (not after or sa != a_inside):
            # An interval ends where the rows agree again or swap (one run ends where the other's begins).
            out[n, 0], out[n, 1], out[n, 2] = start, p, a_inside
            n += 1
        if after and (not before or sa != a_inside):
            # The rows keep their values up to the next event: the one inside now stays inside.
            start, a_inside = p, sa
    return n


@njit(cache=True, nogil=True)
def _row(offsets, z, y, nz, ny):
    """Run range of row (z, y); empty outside the volume."""
    if z < 0 or z >= nz or y < 0 or y >= ny:
        return 0, 0
    r = z * ny + y
    return offsets[r], offsets[r + 1]


@njit(cache=True, nogil=True)
def _add(verts, nv, z, y, x):
    if nv == verts.shape[0]:
        verts = _grow(verts)
    verts[nv, 0], verts[nv, 1], verts[nv, 2] = z, y, x
    return verts, nv + 1


@njit(cache=True, nogil=True)
def _threshold(levels, z, y, x):
    if levels[2] <= z < levels[3] and levels[4] <= y < levels[5] and levels[6] <= x < levels[7]:
        return levels[1]
    return levels[0]


@njit(cache=True, nogil=True)
def _cross(grey, levels, inside_a, za, ya, xa, zb, yb, xb, shape):
    """Where on the edge from voxel a to voxel b (one inside the mask, one outside) the
    surface crosses, as a fraction of it: 0.5 on a mask, else where the signed field
    (surface.signed_field: grey minus the threshold, kept positive inside the mask and
    negative outside) interpolates to 0; 0.5 across the virtual border, whose voxels
    mirror the border ones as -|f|. In a band (a tissue class below the next one's
    threshold) the threshold crossed is the one the outside voxel lies beyond."""
    nz, ny, nx = shape
    if grey.shape[0] == 0:
        return 0.5
    if not (0 <= za < nz and 0 <= ya < ny and 0 <= xa < nx and 0 <= zb < nz and 0 <= yb < ny and 0 <= xb < nx):
        return 0.5
    ga, gb = np.float32(grey[za, ya, xa]), np.float32(grey[zb, yb, xb])
    if np.isnan(ga) or np.isnan(gb):
        return 0.5
    go = gb if inside_a else ga
    if go >= np.float32(levels[8]):
        # Beyond the band: the outside voxel's class begins at the highest threshold it reaches.
        thr = np.float32(levels[8])
        for k in range(10, 10 + int(levels[9])):
            if go >= np.float32(levels[k]):
                thr = np.float32(levels[k])
        fa, fb = thr - ga, thr - gb
    else:
        # Each voxel against its own threshold, as binarize.threshold_map gives it.
        fa = ga - np.float32(_threshold(levels, za, ya, xa))
        fb = gb - np.float32(_threshold(levels, zb, yb, xb))
    eps = np.float32(1e-3)
    if inside_a:
        fa, fb = max(fa, eps), min(fb, -eps)
    else:
        fa, fb = min(fa, -eps), max(fb, eps)
    return np.float64(fa) / (np.float64(fa) - np.float64(fb))


@njit(cache=True, nogil=True)
def _plane(offsets, x0, x1, z, shape, sh, X, Y, verts, nv, zrel, buf, grey, levels):
    """Vertices on the x and y edges of plane z whose voxels differ; ids into X and Y
    (indices shifted by sh, 1 where the volume is closed by a virtual border)."""
    nz, ny, nx = shape
    if z < 0 or z >= nz:
        return verts, nv
    for y in range(ny):
        a0, a1 = _row(offsets, z, y, nz, ny)
        for k in range(a0, a1):
            if x0[k] > 0 or sh:
                X[y + sh, x0[k] - 1 + sh] = nv
                t = _cross(grey, levels, False, z, y, x0[k] - 1, z, y, x0[k], shape)
                verts, nv = _add(verts, nv, zrel, y, x0[k] - 1 + t)
            if x1[k] < nx or sh:
                X[y + sh, x1[k] - 1 + sh] = nv
                t = _cross(grey, levels, True, z, y, x1[k] - 1, z, y, x1[k], shape)
                verts, nv = _add(verts, nv, zrel, y, x1[k] - 1 + t)
    for y in range(-sh, ny - 1 + sh):
        a0, a1 = _row(offsets, z, y, nz, ny)
        b0, b1 = _row(offsets, z, y + 1, nz, ny)
        m = _xor(x0, x1, a0, a1, b0, b1, buf)
        for i in range(m):
            for x in range(buf[i, 0], buf[i, 1]):
                Y[y + sh, x + sh] = nv
                t = _cross(grey, levels, buf[i, 2] == 1, z, y, x, z, y + 1, x, shape)
                verts, nv = _add(verts, nv, zrel, y + t, x)
    return verts, nv


@njit(cache=True, nogil=True)
def _cube_row(x0, x1, rows, nx, sh, spread, cubes):
    """The cubes of one cube row that the surface crosses, with their cases, into
    cubes (x, case); their count. Rows 0..3 (run ranges) are (z, y), (z, y + 1),
    (z + 1, y), (z + 1, y + 1); between run boundaries the four rows are constant."""
    idx = np.empty(4, np.int64)
    end = np.empty(4, np.int64)
    for r in range(4):
        idx[r], end[r] = 2 * rows[r, 0], 2 * rows[r, 1]
    big = 1 << 30
    lo_x, hi_x = -sh, nx - 2 + sh
    bits, prev, n = 0, -sh, 0
    while True:
        p = big
        for r in range(4):
            if idx[r] < end[r]:
                p = min(p, _bound(x0, x1, idx[r]))
        if p == big:
            break
        before = bits
        for r in range(4):
            if idx[r] < end[r] and _bound(x0, x1, idx[r]) == p:
                bits ^= 1 << r
                idx[r] += 1
        if 0 < before < 15:
            same = spread[before] | spread[before] << 1
            for x in range(max(prev, lo_x), min(p - 1, hi_x + 1)):
                cubes[n, 0], cubes[n, 1] = x, same
                n += 1
        if lo_x <= p - 1 <= hi_x:
            cubes[n, 0], cubes[n, 1] = p - 1, spread[before] | spread[bits] << 1
            n += 1
        prev = p
    return n


@njit(cache=True, nogil=True)
def _slab(offsets, x0, x1, shape, closed, z0, z1, table, count, edges, spread, grey, levels):
    """Surface of the cubes between planes z0 and z1 (vertex z relative to z0)."""
    nz, ny, nx = shape
    sh = 1 if closed else 0
    # Edge ids by voxel index + sh. A closed volume's cubes reach voxel n (the virtual
    # border), and each cube reads all its 12 edges, crossed or not: up to index n + 1.
    X = np.empty((2, ny + 2, nx + 2), np.int32)
    Y = np.empty((2, ny + 2, nx + 2), np.int32)
    Z = np.empty((ny + 2, nx + 2), np.int32)
    buf = np.empty((nx + 2, 3), np.int64)
    cubes = np.empty((nx + 2, 2), np.int64)
    rows = np.empty((4, 2), np.int64)
    verts = np.empty((1 << 16, 3), np.float64)
    faces = np.empty((1 << 17, 3), np.int32)
    nv, nf = 0, 0
    verts, nv = _plane(offsets, x0, x1, z0, shape, sh, X[0], Y[0], verts, nv, 0.0, buf, grey, levels)
    p = 0
    ids = np.empty(12, np.int32)
    for z in range(z0, z1):
        q = 1 - p
        verts, nv = _plane(offsets, x0, x1, z + 1, shape, sh, X[q], Y[q], verts, nv, z + 1.0 - z0, buf,
                           grey, levels)
        for y in range(ny):
            a0, a1 = _row(offsets, z, y, nz, ny)
            b0, b1 = _row(offsets, z + 1, y, nz, ny)
            m = _xor(x0, x1, a0, a1, b0, b1, buf)
            for i in range(m):
                for x in range(buf[i, 0], buf[i, 1]):
                    Z[y + sh, x + sh] = nv
                    t = _cross(grey, levels, buf[i, 2] == 1, z, y, x, z + 1, y, x, shape)
                    verts, nv = _add(verts, nv, z + t - z0, y, x)
        for y in range(-sh, ny - 1 + sh):
            rows[0, 0], rows[0, 1] = _row(offsets, z, y, nz, ny)
            rows[1, 0], rows[1, 1] = _row(offsets, z, y + 1, nz, ny)
            rows[2, 0], rows[2, 1] = _row(offsets, z + 1, y, nz, ny)
            rows[3, 0], rows[3, 1] = _row(offsets, z + 1, y + 1, nz, ny)
            m = _cube_row(x0, x1, rows, nx, sh, spread, cubes)
            for i in range(m):
                x, case = cubes[i, 0], cubes[i, 1]
                n = count[case]
                for e in range(12):
                    k, axis = edges[e, 0], edges[e, 1]
                    dz, dy, dx = k >> 2 & 1, k >> 1 & 1, k & 1
                    if axis == 2:
                        ids[e] = X[p if dz == 0 else q, y + dy + sh, x + sh]
                    elif axis == 1:
                        ids[e] = Y[p if dz == 0 else q, y + sh, x + dx + sh]
                    else:
                        ids[e] = Z[y + dy + sh, x + dx + sh]
                for t in range(n):
                    if nf == faces.shape[0]:
                        faces = _grow(faces)
                    faces[nf, 0] = ids[table[case, t, 0]]
                    faces[nf, 1] = ids[table[case, t, 1]]
                    faces[nf, 2] = ids[table[case, t, 2]]
                    nf += 1
        p = q
    return verts[:nv].copy(), faces[:nf].copy()


_SPREAD = np.array([sum(((b >> r) & 1) << (2 * r) for r in range(4)) for b in range(16)], np.int64)
"""Row bits (z, y), (z, y + 1), (z + 1, y), (z + 1, y + 1) at x as the cube's corner bits at dx = 0."""


def _slab_surface(runs, closed: bool, z0: int, z1: int, grey, levels, join: bool):
    table, count = TABLES[join]
    v, f = _slab(runs.offsets, runs.x0, runs.x1, runs.shape, closed, z0, z1, table, count, _EDGES, _SPREAD,
                 grey, levels)
    v[:, 0] += z0
    return v, f.astype(np.int64)


def grey_levels(threshold: float, second: float | None = None, box=None, above=()) -> np.ndarray:
    """The thresholds mask_surface reads grey values against: `threshold`, or `second`
    inside `box` ((z0, z1), (y0, y1), (x0, x1), voxels), as binarize.threshold_map. With
    `above` (the thresholds of the tissue classes above this one), a band: toward a
    voxel of a higher class the surface lies where the grey value crosses that class's
    threshold, where that class's own surface lies too."""
    (bz0, bz1), (by0, by1), (bx0, bx1) = box if (box is not None and second is not None) else ((0, 0),) * 3
    up = sorted(float(t) for t in above)
    below = up[0] if up else np.inf
    return np.array([threshold, threshold if second is None else second, bz0, bz1, by0, by1, bx0, bx1, below,
                     len(up), *up], float)


def mask_surface(mask: np.ndarray | None, slabs: int = 8, workers: int = 2, progress: bool = True,
                 closed: bool = False, runs=None, grey: np.ndarray | None = None,
                 levels: np.ndarray | None = None, join: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (z, y, x, voxel units) and faces of the boundary of `mask`, with the
    vertices skimage's marching cubes at level 0.5 gives. Open where the mask meets
    the volume's border, as skimage's is, or closed there (`closed`: the volume is
    seen inside a border of background, and vertices may lie half a voxel outside it).
    `runs`: the mask's runs of True (runs.find_runs), if already found; the kernel
    reads only those, so with them `mask` may be None (its memory freed before).

    With `grey` (the scan, same shape) and its `levels` (grey_levels), each vertex
    moves along its edge to where surface.signed_field crosses 0, as Lewiner's on that
    field puts it: the mask decides the topology, the grey values the position.
    `join`: the case table's rule on faces with a diagonal of inside corners; a part
    meshed beside another (tissue classes) takes the opposite rule to its neighbour's,
    so the two cut those faces alike."""
    from .runs import find_runs
    from .slabs import slab_bounds, weld
    if runs is None:
        if mask is None or mask.ndim != 3:
            raise ValueError("mask_surface needs a 3-D mask or its runs")
        runs = find_runs(mask, True)
    shape = runs.shape
    if grey is None:
        grey, levels = np.zeros((0, 0, 0), np.uint8), grey_levels(0.0)
    elif grey.shape != shape or levels is None:
        raise ValueError("grey values need the mask's shape and their levels (grey_levels)")
    else:
        grey = np.asarray(grey)
        if not grey.dtype.isnative:
            # A big-endian scan (an ImageJ TIFF, a .npy written so): numba reads native order only.
            grey = grey.astype(grey.dtype.newbyteorder("="))
    sh = 1 if closed else 0
    planes = shape[0] + 2 * sh
    if planes < 2 or len(runs) == 0:
        return np.empty((0, 3)), np.empty((0, 3), np.int64)
    bounds = [(a - sh, b - sh) for a, b in slab_bounds(planes, slabs)]
    with ThreadPoolExecutor(max(1, workers)) as pool:
        futures = [pool.submit(_slab_surface, runs, closed, a, b, grey, levels, join) for a, b in bounds]
        parts = [f.result() for f in tqdm(futures, desc="marching cubes (mask)", unit="slab",
                                           file=sys.stderr, disable=not progress)]
    return weld(parts, [a for a, _ in bounds[1:]])
