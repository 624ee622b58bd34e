"""Making a part watertight, consistently oriented and of positive volume.

Local repair first, on the mesh itself: faces with a repeated vertex and
coincident face pairs are dropped, non-manifold edges (four or six faces on one
edge, where marching cubes or decimation lets two sheets touch) are split by
pairing the faces around the edge in angular order, vertices where several fans
meet are split likewise, and small holes are closed by a fan to their centroid.
Only a part still not closed after that goes through pymeshfix, and a part that
cannot be closed either way fails with an error naming it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from scan2sim.errors import UserError


class PartError(UserError):
    """A part cannot be turned into a valid closed body."""


HOLE_EDGES = 64
"""Boundary loops up to this many edges are closed locally; larger ones are left to pymeshfix."""
SPLIT_SHIFT = 0.01
"""Split copies of a vertex move this fraction of their fan's mean edge length into their own
solid, so that writing and re-reading the mesh (STL merges equal positions) keeps them apart."""


@dataclass
class RepairReport:
    degenerate: int = 0
    nonmanifold_edges: int = 0
    split_vertices: int = 0
    double_edges: int = 0
    holes_filled: int = 0
    pymeshfix: bool = False


def is_closed(mesh: trimesh.Trimesh) -> bool:
    """Watertight, consistently wound (every edge has exactly two faces, running it in
    opposite directions) and of positive volume."""
    return closed(np.asarray(mesh.vertices), np.asarray(mesh.faces))


def closed(verts: np.ndarray, faces: np.ndarray) -> bool:
    """is_closed on arrays: each directed edge once, its reverse once (so every edge
    has two faces of opposite sense), and a positive signed volume."""
    if len(faces) < 4:
        return False
    f = faces.astype(np.int64)
    a, b = f.ravel(), np.roll(f, -1, axis=1).ravel()
    n = int(f.max()) + 1
    fwd = np.sort(a * n + b)
    if np.any(fwd[1:] == fwd[:-1]) or not np.array_equal(fwd, np.sort(b * n + a)):
        return False
    return signed_volume(verts, f) > 0


def signed_volume(verts: np.ndarray, faces: np.ndarray) -> float:
    """Volume enclosed by the faces (positive for outward winding), summed in blocks
    so a surface of millions of faces needs no triangle array of its own size."""
    verts, faces = np.asarray(verts), np.asarray(faces)
    total = 0.0
    for k in range(0, len(faces), 1 << 19):
        tri = verts[faces[k:k + (1 << 19)]]
        total += float(np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])))
    return total / 6.0


def _distinct_in_float32(verts: np.ndarray) -> bool:
    """No two vertices equal once written as float32 (an STL reader would weld them)."""
    v = np.ascontiguousarray(np.asarray(verts, np.float32))
    return len(np.unique(v.view(np.dtype((np.void, 12))).ravel())) == len(v)


def _row_keys(rows: np.ndarray) -> np.ndarray:
    """One integer per row of three vertex indices (equal rows, equal keys)."""
    n = int(rows.max()) + 1 if len(rows) else 1
    if n ** 3 < 2 ** 63:
        r = rows.astype(np.int64)
        return (r[:, 0] * n + r[:, 1]) * n + r[:, 2]
    return np.unique(rows, axis=0, return_inverse=True)[1].ravel()


def _drop_degenerate(faces: np.ndarray) -> np.ndarray:
    """Faces with a repeated vertex, and both faces of every coincident pair (a
    zero-volume sliver seen from both sides), removed; exact duplicates kept once."""
    f = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    key = _row_keys(np.sort(f, axis=1))
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    single = counts[inverse] == 1
    if single.all():
        return f
    out = [f[single]]
    for g in np.nonzero(counts > 1)[0]:
        members = np.nonzero(inverse == g)[0]
        # Same winding: duplicates (keep one); opposite windings cancel pairwise.
        rolled = [tuple(np.roll(f[i], -int(np.argmin(f[i])))) for i in members]
        kinds: dict[tuple, list[int]] = {}
        for i, r in zip(members, rolled):
            kinds.setdefault(r, []).append(i)
        groups = list(kinds.values())
        if len(groups) == 1:
            out.append(f[groups[0][:1]])
        elif len(groups[0]) != len(groups[1]):
            out.append(f[(groups[0] if len(groups[0]) > len(groups[1]) else groups[1])[:1]])
    return np.concatenate(out)


def _pair_half_edges(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """For each half-edge (face f, slot j: F[f,j] -> F[f,j+1]) the index of its
    opposite half-edge, or -1. Edges with more than two faces are paired in angular
    order around the edge, each face with its neighbour of opposite direction."""
    nf = len(faces)
    a = faces.ravel()
    b = np.roll(faces, -1, axis=1).ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo.astype(np.int64) * (int(faces.max()) + 1) + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    starts = np.r_[0, np.nonzero(np.diff(ks))[0] + 1]
    counts = np.diff(np.r_[starts, len(ks)])
    partner = np.full(3 * nf, -1, np.int64)
    two = starts[counts == 2]
    h0, h1 = order[two], order[two + 1]
    opposite = a[h0] != a[h1]
    partner[h0[opposite]] = h1[opposite]
    partner[h1[opposite]] = h0[opposite]
    many = np.nonzero(counts > 2)[0]
    for g in many:
        hs = order[starts[g]:starts[g] + counts[g]]
        p, q = verts[lo[hs[0]]], verts[hi[hs[0]]]
        axis = q - p
        axis /= np.linalg.norm(axis) or 1.0
        e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        third = faces.ravel()[(hs // 3) * 3 + (hs % 3 + 2) % 3]
        w = verts[third] - p
        ang = np.arctan2(w @ e2, w @ e1)
        hs = hs[np.argsort(ang)]
        for i, j in _match_around(a[hs] == lo[hs]):
            partner[hs[i]], partner[hs[j]] = hs[j], hs[i]
    return partner, len(many)


def _match_around(up: np.ndarray) -> list[tuple[int, int]]:
    """Pairs (i, j) of faces around one edge, in counter-clockwise order, each a
    hi -> lo face (`up` False) with an lo -> hi one. A face running lo -> hi has its
    outward normal counter-clockwise about lo -> hi, so the sector from a hi -> lo face
    to the next face counter-clockwise is inside; matching like brackets ('(' for
    hi -> lo, ')' for lo -> hi) from a start where no ')' goes unmatched pairs each
    face with the nearest one closing its solid, without crossings: solids that touch
    along the edge part. Faces left over (an odd count) stay unpaired."""
    n = len(up)
    depth = np.cumsum(np.where(up, -1, 1))
    start = (int(np.argmin(depth)) + 1) % n
    pairs, stack = [], []
    for k in range(n):
        i = (start + k) % n
        if not up[i]:
            stack.append(i)
        elif stack:
            pairs.append((stack.pop(), i))
    return pairs


def _inward(verts: np.ndarray, faces: np.ndarray, which: np.ndarray) -> np.ndarray:
    """A step for vertices `which` into the solid their own faces bound: against
    their fan's area-weighted normal, SPLIT_SHIFT of their mean edge length long."""
    # Orientation of the whole (its signed volume), so that "inward" is inward either way.
    sense = 1.0 if signed_volume(verts, faces) >= 0 else -1.0
    pick = np.zeros(len(verts), bool)
    pick[which] = True
    near = faces[pick[faces].any(axis=1)]
    tri = verts[near]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    edge = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)
    n = np.zeros((len(verts), 3))
    length = np.zeros(len(verts))
    count = np.zeros(len(verts))
    for k in range(3):
        idx = near[:, k]
        for d in range(3):
            n[:, d] += np.bincount(idx, normal[:, d], len(verts))
        length += np.bincount(idx, edge[:, k] + edge[:, (k + 1) % 3], len(verts))
        count += np.bincount(idx, None, len(verts)) * 2.0
    nw = n[which]
    nw /= np.maximum(np.linalg.norm(nw, axis=1, keepdims=True), 1e-300)
    return -sense * SPLIT_SHIFT * (length[which] / np.maximum(count[which], 1))[:, None] * nw


def _split_fans(verts: np.ndarray, faces: np.ndarray, partner: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """One vertex per fan of faces joined through paired edges around it: a vertex
    where several fans meet (after edge splitting, or a pinch) becomes several."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    nc = 3 * len(faces)
    h = np.nonzero(partner >= 0)[0]
    g = partner[h]
    # Half-edge h = (f, j) runs F[f,j] -> F[f,j+1]; its partner (g, k) runs back, so
    # corner (f, j) is the same vertex as corner (g, k+1).
    src = h
    dst = (g // 3) * 3 + (g % 3 + 1) % 3
    graph = coo_matrix((np.ones(len(src), np.int8), (src, dst)), shape=(nc, nc))
    n, fan = connected_components(graph, directed=False)
    corner_vertex = faces.ravel()
    fan_vertex = np.empty(n, np.int64)
    fan_vertex[fan] = corner_vertex
    fans_per_vertex = np.bincount(fan_vertex, minlength=len(verts))
    new_faces = fan.reshape(-1, 3)
    new_verts = verts[fan_vertex].copy()
    split = np.nonzero(fans_per_vertex[fan_vertex] > 1)[0]
    if len(split):
        new_verts[split] += _inward(new_verts, new_faces, split)
    return new_verts, new_faces, int(np.count_nonzero(fans_per_vertex > 1))


def _split_double_edges(verts: np.ndarray, faces: np.ndarray, partner: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Where two sheets touch along an edge whose end vertices each still have one fan,
    the edge is two edges with the same vertex pair. The second (and any further) face
    pair on it is split at a new midpoint vertex, moved slightly into its own solid."""
    a = faces.ravel()
    b = np.roll(faces, -1, axis=1).ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo.astype(np.int64) * (len(verts) + 1) + hi
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    bad = np.nonzero((counts[inverse.ravel()] > 2) & (partner >= 0))[0]
    if len(bad) == 0:
        return verts, faces, 0
    groups: dict[int, list[int]] = {}
    for h in bad.tolist():
        if h < partner[h]:
            groups.setdefault(int(key[h]), []).append(h)
    new_v, faces = list(verts), faces.copy()
    extra, touched, split = [], set(), 0
    for pairs in groups.values():
        for h in pairs[1:]:
            g = int(partner[h])
            fh, fg = h // 3, g // 3
            if fh in touched or fg in touched:
                continue
            touched.update((fh, fg))
            p, q = faces[fh, h % 3], faces[fh, (h % 3 + 1) % 3]
            rh, rg = faces[fh, (h % 3 + 2) % 3], faces[fg, (g % 3 + 2) % 3]
            m = len(new_v)
            new_v.append((verts[p] + verts[q]) / 2)
            # Face h runs p -> q -> rh; its partner runs q -> p -> rg.
            faces[fh] = (p, m, rh)
            extra.append((m, q, rh))
            faces[fg] = (q, m, rg)
            extra.append((m, p, rg))
            split += 1
    if not split:
        return verts, faces, 0
    verts = np.asarray(new_v)
    faces = np.vstack([faces, np.asarray(extra, faces.dtype)])
    mids = np.arange(len(verts) - split, len(verts))
    verts[mids] += _inward(verts, faces, mids)
    return verts, faces, split


def _fill_holes(verts: np.ndarray, faces: np.ndarray, partner: np.ndarray,
                max_edges: int = HOLE_EDGES) -> tuple[np.ndarray, np.ndarray, int]:
    """Close boundary loops of at most `max_edges` edges by a fan to their centroid."""
    open_h = np.nonzero(partner < 0)[0]
    if len(open_h) == 0:
        return verts, faces, 0
    a = faces.ravel()[open_h]
    b = np.roll(faces, -1, axis=1).ravel()[open_h]
    nxt: dict[int, int] = {}
    crossing: set[int] = set()
    for s, e in zip(a.tolist(), b.tolist()):
        if s in nxt:
            crossing.add(s)  # a vertex on two loops: not a simple hole, left to pymeshfix
        nxt[s] = e
    new_v, new_f, filled = [], [], 0
    seen: set[int] = set()
    for start in list(nxt):
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen and v in nxt:
            seen.add(v)
            loop.append(v)
            v = nxt[v]
        if v != start or len(loop) > max_edges or len(loop) < 3 or crossing.intersection(loop):
            continue
        c = len(verts) + len(new_v)
        new_v.append(verts[loop].mean(axis=0))
        for i in range(len(loop)):
            # The open half-edge runs loop[i] -> loop[i+1]; the patch runs back.
            new_f.append((loop[(i + 1) % len(loop)], loop[i], c))
        filled += 1
    if not filled:
        return verts, faces, 0
    return np.vstack([verts, new_v]), np.vstack([faces, np.asarray(new_f, faces.dtype)]), filled


def repair_local(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, RepairReport]:
    """Degenerate faces, non-manifold edges and vertices, small holes: fixed where
    they are, the rest of the surface untouched."""
    report = RepairReport()
    verts = np.asarray(mesh.vertices, np.float64)
    faces = np.asarray(mesh.faces, np.int64)
    kept = _drop_degenerate(faces)
    report.degenerate = len(faces) - len(kept)
    faces = kept
    if len(faces) == 0:
        return trimesh.Trimesh(verts, faces, process=False), report
    partner, report.nonmanifold_edges = _pair_half_edges(verts, faces)
    verts, faces, report.holes_filled = _fill_holes(verts, faces, partner)
    if report.holes_filled:
        partner, _ = _pair_half_edges(verts, faces)
    verts, faces, report.split_vertices = _split_fans(verts, faces, partner)
    verts, faces, report.double_edges = _split_double_edges(verts, faces, partner)
    if len(faces) and signed_volume(verts, faces) < 0:
        faces = faces[:, ::-1]
    out = trimesh.Trimesh(verts, faces, process=False)
    out.remove_unreferenced_vertices()
    return out, report


def _fix_pieces(m: trimesh.Trimesh) -> trimesh.Trimesh:
    """pymeshfix on each piece that is not closed, the closed ones kept as they are:
    pymeshfix keeps only the largest piece of what it is given, which would drop a
    part's islands (a one-voxel wing tip, a loose bristle) that are already closed.
    Where the pieces do not come out closed together, pymeshfix on the whole."""
    pieces = m.split(only_watertight=False)
    out = []
    for p in pieces:
        if not (p.is_watertight and p.is_winding_consistent) and len(p.faces) >= 4:
            fixed = _pymeshfix(p)
            # Keep the piece's sense: a cavity's shell stays inward.
            if fixed.is_watertight and np.sign(fixed.volume) != np.sign(p.volume):
                fixed.invert()
            p = fixed
        if len(p.faces) >= 4:
            out.append(p)
    joined = trimesh.Trimesh(*trimesh.util.append_faces([p.vertices for p in out], [p.faces for p in out]),
                             process=True) if out else m
    return joined if is_closed(joined) else _pymeshfix(m)


def _pymeshfix(m: trimesh.Trimesh) -> trimesh.Trimesh:
    import pymeshfix
    v, f = pymeshfix.clean_from_arrays(np.asarray(m.vertices, float), np.asarray(m.faces, np.int32))
    return trimesh.Trimesh(v, f, process=True)


def repair(mesh: trimesh.Trimesh, name: str, report: RepairReport | None = None) -> trimesh.Trimesh:
    """A watertight copy with outward normals. Raises PartError naming the part.
    `report`, if given, is filled in with what was done."""
    # Parts are written as STL, whose float32 corners are merged where equal when read:
    # repair the surface that will be read back (at 0.3 m from the origin float32 steps
    # are 3e-8 m, coarser than the gap between some marching-cubes vertices).
    m = trimesh.Trimesh(np.asarray(mesh.vertices, np.float32).astype(np.float64), mesh.faces, process=True)
    if not is_closed(m):
        m, r = repair_local(m)
        if report is not None:
            report.__dict__.update(r.__dict__)
    if not is_closed(m) or not _distinct_in_float32(m.vertices):
        m = _fix_pieces(trimesh.Trimesh(m.vertices, m.faces, process=True))
        if report is not None:
            report.pymeshfix = True
    if len(m.faces) >= 4 and signed_volume(m.vertices, m.faces) < 0 and m.is_watertight:
        m.invert()
    if not is_closed(m):
        raise PartError(f"part {name!r} cannot be made watertight ({len(mesh.faces)} faces in, "
                        f"{len(m.faces)} after repair); it is too thin or too small at this voxel size: "
                        "merge it into its neighbour, lower the threshold, or drop it from the names table")
    return m
