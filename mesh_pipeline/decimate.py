"""Decimation (fast-simplification, quadric) to a ratio or a face count (the surface
error it causes: mesh_pipeline/distance.py).

A surface of millions of faces is decimated in pieces on several processes: it is
cut into slabs along its longest axis, each slab is decimated with its cut edges
held (fast-simplification's preserve_border), the slabs are joined again at those
untouched vertices, and one last pass over the joined, much smaller surface
reaches the face count and removes the seams' fine triangles.

With an error bound, the part keeps the faces the bound needs: it is decimated to
the face count once, recording the order of its edge collapses, and if the
result lies further from the undecimated surface than the bound, the longest
prefix of those collapses that stays within it is found by bisection and
replayed (fast-simplification's replay). The error is the one reported per
part: distance.sampled_distance, vertices and area samples, both ways."""

from __future__ import annotations

import numpy as np
import trimesh

PIECES_FROM = 1_000_000
"""Faces from which a decimation with workers > 1 runs in pieces."""
PIECES_PER_WORKER = 2
"""Pieces each worker decimates in turn: smaller pieces hold less of fast-simplification's
memory at a time (docs/performance.md)."""
PIECE_SHARE = 1.5
"""Each piece keeps this many times its share of the final face count, for the last pass to choose from."""

_SHARED: dict = {}


def decimate(mesh: trimesh.Trimesh, ratio: float | None = None, faces: int | None = None,
             workers: int = 1) -> trimesh.Trimesh:
    """Keep `ratio` of the faces, or about `faces` faces. A mesh already small enough is returned as is."""
    n = len(mesh.faces)
    target = faces if faces is not None else int(round(n * (ratio if ratio is not None else 1.0)))
    if target >= n or n < 8:
        return mesh.copy()
    v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    if workers > 1 and n >= PIECES_FROM:
        v, f = _in_pieces(v, f, target, workers)
    v, f = _simplify(v, f, target)
    return trimesh.Trimesh(v, f, process=False)


def decimate_within(mesh: trimesh.Trimesh, max_error: float, ratio: float | None = None,
                    faces: int | None = None, samples: int = 500, finish=None) -> trimesh.Trimesh:
    """Decimate toward `ratio` or `faces`, keeping as many more faces as it takes for the
    Hausdorff distance to `mesh` to stay within `max_error` (mesh units). `finish`
    (mesh -> mesh, e.g. the repair) is applied before each measurement, as to the result."""
    import fast_simplification

    from .distance import sampled_distance
    finish = finish or (lambda m: m)
    n = len(mesh.faces)
    target = faces if faces is not None else int(round(n * (ratio if ratio is not None else 1.0)))
    if target >= n or n < 8:
        return finish(mesh.copy())
    v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    _, _, collapses = fast_simplification.simplify(v, f, target_reduction=1.0 - max(target, 4) / n,
                                                   return_collapses=True)

    def after(k: int) -> trimesh.Trimesh:
        if k == 0:
            return finish(mesh.copy())
        rv, rf, _ = fast_simplification.replay_simplification(v, f, collapses[:k])
        return finish(trimesh.Trimesh(rv, rf, process=False))

    def within(m: trimesh.Trimesh) -> bool:
        return sampled_distance(mesh, m, samples, vertices=True).hausdorff <= max_error

    best = after(len(collapses))
    if within(best):
        return best
    lo, hi, best = 0, len(collapses), after(0)
    # Largest k within the bound, taking the error as growing with k (it nearly does).
    while hi - lo > max(1, len(collapses) // 256):
        mid = (lo + hi) // 2
        m = after(mid)
        if within(m):
            lo, best = mid, m
        else:
            hi = mid
    return best


def _simplify(v: np.ndarray, f: np.ndarray, target: int, keep_border: bool = False):
    import fast_simplification
    if target >= len(f):
        return v, f
    return fast_simplification.simplify(v, f, target_reduction=1.0 - max(target, 4) / len(f),
                                        preserve_border=keep_border)


def _piece_job(k: int):
    v, f, piece, target = (_SHARED[key] for key in ("v", "f", "piece", "target"))
    mine = f[piece == k]
    used = np.zeros(len(v), bool)
    used[mine.ravel()] = True
    return _simplify(v[used], (np.cumsum(used) - 1)[mine], target[k], keep_border=True)


def _in_pieces(v: np.ndarray, f: np.ndarray, target: int, workers: int, pieces: int | None = None):
    """The surface decimated slab by slab with the cuts held, joined again."""
    from scan2sim.processes import worker_pool
    pieces = pieces or PIECES_PER_WORKER * workers
    axis = int(np.argmax(np.ptp(v, axis=0)))
    centre = v[f, axis].mean(axis=1)
    piece = np.searchsorted(np.quantile(centre, np.linspace(0, 1, pieces + 1)[1:-1]), centre)
    del centre
    counts = np.bincount(piece, minlength=pieces)
    # Vertices on a cut belong to faces of two pieces: those are held and joined.
    used = np.zeros((pieces, len(v)), bool)
    for k in range(pieces):
        used[k, f[piece == k].ravel()] = True
    on_cut = used.sum(axis=0) > 1
    cut = v[on_cut]
    # A piece keeps its share and, beyond it, about two faces per held vertex: without
    # them a narrow piece between two cuts would be squeezed far past its error.
    shares = np.ceil(PIECE_SHARE * target * counts / len(f)).astype(int) + 2 * (used & on_cut).sum(axis=1)
    del used
    _SHARED.update(v=v, f=f, piece=piece, target=shares)
    try:
        with worker_pool(workers) as pool:
            parts = list(pool.map(_piece_job, range(pieces)))
    finally:
        _SHARED.clear()
    from .slabs import concatenate
    return _join(*concatenate(parts), cut)


def _join(verts: np.ndarray, faces: np.ndarray, cut: np.ndarray):
    """Merge the copies of the held cut vertices (equal coordinates, bit for bit)."""
    from .slabs import merge_equal
    key = np.ascontiguousarray(verts).view(np.dtype((np.void, 24))).ravel()
    on_cut = np.isin(key, np.ascontiguousarray(cut).view(np.dtype((np.void, 24))).ravel())
    return merge_equal(verts, faces, np.nonzero(on_cut)[0])
