"""Meshes -> one label volume: every voxel whose centre lies inside a part gets
that part's id.

Published meshes are often not closed (holes, edges shared by four faces, loose
islands), so the inside test does not trust any single ray. Along each of the
three axes, every triangle is rasterised onto the voxel columns it covers and
counted +1 where the column enters the surface and -1 where it leaves (its
normal's sign); the running sum along the column is the winding number of the
voxel centres on it. A column whose sum does not come back to zero crossed a
hole, or a patch wound against the rest of the mesh, and casts no vote. Such
patches (NeuroMechFly's wings have some) are turned round first: the ones whose
turning brings the most columns through them back to zero (_orient_patches).
The voxel is inside when most of the valid axes say so;
where the valid axes tie or none is valid, the generalized winding number
(Jacobson et al. 2013: the solid angle of the whole mesh seen from the point,
over 4 pi) decides.

Parts that overlap keep their overlap: a voxel inside several parts gets an
overlap id whose names-table entry lists them all ("A3+A4", see labels.py).
Surface thinner than a voxel (a wing's membrane) holds no voxel centre, so the
voxels it passes through with no inside voxel around them are marked too and the
sheet survives one voxel thick."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scan2sim.progress import tqdm

from scan2sim.errors import UserError

_CHUNK = 4_000_000
"""Candidate (triangle, column) pairs rasterised at once: bounds the memory."""


@dataclass(frozen=True)
class InsideReport:
    """How the inside test went for one part."""

    name: str
    closed: bool
    """Watertight and consistently wound after merging duplicate vertices."""
    boundary_edges: int
    """Edges with one face: the holes."""
    nonmanifold_edges: int
    """Edges with more than two faces."""
    voxels: int
    """Voxels inside the part (before neighbours claimed any)."""
    disputed: int
    """Voxels where the valid axes did not all agree."""
    winding_fallback: int
    """Voxels decided by the generalized winding number (tie or no valid axis)."""
    thin: int = 0
    """Voxels added for surface thinner than a voxel (included in `voxels`)."""
    shared: int = 0
    """Voxels also inside another part (they carry an overlap id)."""
    turned: int = 0
    """Faces turned round before the test: patches wound against the rest (see _orient_patches)."""


@dataclass
class LabelVolume:
    labels: np.ndarray
    """(z, y, x) segment ids, 0 = background."""
    names: dict[int, str]
    spacing: tuple[float, float, float]
    """Voxel size (z, y, x), metres."""
    origin: tuple[float, float, float]
    """Model-frame position (x, y, z, metres) of the centre of voxel (0, 0, 0)."""
    reports: dict[str, InsideReport] = field(default_factory=dict)


def _edges_report(mesh: trimesh.Trimesh) -> tuple[bool, int, int]:
    m = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    _, counts = np.unique(m.edges_sorted, axis=0, return_counts=True)
    closed = bool(m.is_watertight and m.is_winding_consistent)
    return closed, int((counts == 1).sum()), int((counts > 2).sum())


ACROSS = ((1, 2), (2, 0), (0, 1))
"""For columns along axis x, y, z: the two axes across them (p, q)."""


def _owns(e0: np.ndarray, e1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Top-left rule for a point exactly on an edge (w == 0) of a counter-clockwise
    triangle, so two triangles sharing that edge count the column once, not twice."""
    dp, dq = e1[..., 0] - e0[..., 0], e1[..., 1] - e0[..., 1]
    return (w > 0) | ((w == 0) & ((dq < 0) | ((dq == 0) & (dp > 0))))


def _column_crossings(tri: np.ndarray, axis: int, shape_pqd: tuple[int, int, int]):
    """Yield (ip, iq, first voxel after the crossing, +1 enter / -1 leave, triangle) for
    all voxel-centre columns along `axis` crossing the triangles `tri` (grid units, x y z)."""
    p_ax, q_ax = ACROSS[axis]
    A, B, C = tri[:, 0], tri[:, 1], tri[:, 2]
    P = tri[:, :, [p_ax, q_ax]]
    area = ((P[:, 1, 0] - P[:, 0, 0]) * (P[:, 2, 1] - P[:, 0, 1])
            - (P[:, 1, 1] - P[:, 0, 1]) * (P[:, 2, 0] - P[:, 0, 0]))
    keep = area != 0
    kept = np.nonzero(keep)[0]
    P, area, A, B, C = P[keep], area[keep], A[keep], B[keep], C[keep]
    # Normals with a positive component along the ray mean the ray leaves the body there.
    sign = np.where(area > 0, -1, 1).astype(np.int16)
    flip = area < 0
    P[flip] = P[flip][:, [0, 2, 1]]
    B2, C2 = np.where(flip[:, None], C, B), np.where(flip[:, None], B, C)
    depth = np.stack([A[:, axis], B2[:, axis], C2[:, axis]], 1)
    area = np.abs(area)
    lo = np.ceil(P.min(1)).astype(np.int64)
    hi = np.floor(P.max(1)).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, np.array(shape_pqd[:2]) - 1)
    n = np.clip(hi - lo + 1, 0, None)
    count = n[:, 0] * n[:, 1]
    start = 0
    while start < len(count):
        stop = start + max(1, int(np.searchsorted(np.cumsum(count[start:]), _CHUNK)))
        stop = min(stop, len(count))
        cnt = count[start:stop]
        t = np.repeat(np.arange(start, stop), cnt)
        if len(t) == 0:
            start = stop
            continue
        local = np.arange(len(t)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        ip = lo[t, 0] + local % n[t, 0]
        iq = lo[t, 1] + local // n[t, 0]
        pt = np.stack([ip, iq], 1).astype(np.float64)
        v0, v1, v2 = P[t, 0], P[t, 1], P[t, 2]
        w0 = (v2[:, 0] - v1[:, 0]) * (pt[:, 1] - v1[:, 1]) - (v2[:, 1] - v1[:, 1]) * (pt[:, 0] - v1[:, 0])
        w1 = (v0[:, 0] - v2[:, 0]) * (pt[:, 1] - v2[:, 1]) - (v0[:, 1] - v2[:, 1]) * (pt[:, 0] - v2[:, 0])
        w2 = (v1[:, 0] - v0[:, 0]) * (pt[:, 1] - v0[:, 1]) - (v1[:, 1] - v0[:, 1]) * (pt[:, 0] - v0[:, 0])
        inside = _owns(v1, v2, w0) & _owns(v2, v0, w1) & _owns(v0, v1, w2)
        t, ip, iq = t[inside], ip[inside], iq[inside]
        w = np.stack([w0[inside], w1[inside], w2[inside]], 1) / area[t, None]
        d = (w * depth[t]).sum(1)
        k = np.clip(np.floor(d).astype(np.int64) + 1, 0, shape_pqd[2])
        yield ip, iq, k, sign[t], kept[t]
        start = stop


def _crossings(tri: np.ndarray, axis: int, shape_pqd: tuple[int, int, int]):
    """All of _column_crossings at once: (ip, iq, k, sign, triangle), compact dtypes."""
    parts = list(zip(*_column_crossings(tri, axis, shape_pqd))) or [[np.zeros(0, np.int64)]] * 5
    dtypes = (np.int32, np.int32, np.int32, np.int8, np.int32)
    return tuple(np.concatenate(p).astype(d) for p, d in zip(parts, dtypes))


def _patches(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Patch id of every face: faces joined across edges they share with exactly one
    other face that runs the edge the other way (consistently wound manifold pieces)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    m = trimesh.Trimesh(vertices, faces, process=True)
    if len(m.faces) != len(faces):
        return np.arange(len(faces))
    pairs, edges = m.face_adjacency, m.face_adjacency_edges
    f = m.faces

    def forward(face):
        a, b = f[face], np.roll(f[face], -1, axis=1)
        return np.any((a == edges[:, :1]) & (b == edges[:, 1:]), axis=1)

    pairs = pairs[forward(pairs[:, 0]) != forward(pairs[:, 1])]
    n = len(faces)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _orient_patches(patch: np.ndarray, crossings, shape_xyz) -> np.ndarray:
    """Which faces to turn round: whole patches, chosen greedily while turning one
    brings columns' signed crossing sums back toward zero (sum over the columns it
    crosses of |sum| before minus after, > 0). A patch wound against the rest (the
    published wings have some, joined to the rest across edges of three or four
    faces) leaves every column through it at +-2 instead of 0, and the generalized
    winding number near it near 1 outside the body; a column through a hole or an
    interior wall is one column of many through its patch and does not turn it.
    Each turn lowers the total of |sum| over all columns, so the loop ends."""
    keys, signs = [], []
    offset = 0
    for axis, (ip, iq, _k, s, f) in enumerate(crossings):
        p_ax, q_ax = ACROSS[axis]
        n_q = shape_xyz[q_ax]
        keys.append(np.stack([patch[f], offset + ip.astype(np.int64) * n_q + iq], 1))
        signs.append(s.astype(np.int64))
        offset += shape_xyz[p_ax] * n_q
    turn = np.zeros(int(patch.max(initial=-1)) + 1, bool)
    keys, signs = np.concatenate(keys), np.concatenate(signs)
    _, column = np.unique(keys[:, 1], return_inverse=True)
    total = np.bincount(column, signs)
    pc, inv = np.unique(np.stack([keys[:, 0], column], 1), axis=0, return_inverse=True)
    share = np.bincount(inv.ravel(), signs, minlength=len(pc))
    # A patch entering and leaving a column (share 0) is not changed by turning round there.
    P, C, share = pc[share != 0, 0], pc[share != 0, 1], share[share != 0]
    while len(P):
        gain = np.bincount(P, np.abs(total[C]) - np.abs(total[C] - 2 * share), minlength=len(turn))
        best = int(np.argmax(gain))
        if gain[best] <= 0:
            break
        sel = P == best
        np.subtract.at(total, C[sel], 2 * share[sel])
        share[sel] = -share[sel]
        turn[best] = ~turn[best]
    return turn[patch]


def _axis_votes(crossings, turned: np.ndarray, shape_xyz: tuple[int, int, int], axis: int):
    """(winding number != 0 at each voxel centre, column valid, column crosses the surface)
    for rays along `axis`, as (x, y, z) arrays, the `turned` faces counted the other way
    round. A column that crosses nothing is not counted valid: in an open seam (mirrored
    halves that do not quite meet) it would outvote the one axis that runs across the
    seam through the body."""
    p_ax, q_ax = ACROSS[axis]
    n_p, n_q, n_d = shape_xyz[p_ax], shape_xyz[q_ax], shape_xyz[axis]
    ip, iq, k, s, f = crossings
    counts = np.zeros((n_p, n_q, n_d + 1), np.int16)
    np.add.at(counts, (ip, iq, k), np.where(turned[f], -s, s).astype(np.int16))
    crossed = np.zeros((n_p, n_q), bool)
    crossed[ip, iq] = True
    np.cumsum(counts, axis=2, out=counts)
    valid = (counts[:, :, -1] == 0) & crossed
    inside = counts[:, :, :-1] != 0
    # Back to (x, y, z) axis order.
    order = np.argsort([p_ax, q_ax, axis])
    return (inside.transpose(order), np.expand_dims(valid, 2).transpose(order),
            np.expand_dims(crossed, 2).transpose(order))


def winding_number(mesh_vertices: np.ndarray, faces: np.ndarray, points: np.ndarray,
                   chunk: int = 2_000_000) -> np.ndarray:
    """Generalized winding number of `points` (n, 3) for a triangle soup (Van Oosterom
    and Strackee's solid angle, summed over the faces, over 4 pi)."""
    tri = mesh_vertices[faces]
    out = np.zeros(len(points))
    step = max(1, chunk // max(1, len(faces)))
    for s in range(0, len(points), step):
        p = points[s:s + step, None, :]
        a, b, c = tri[None, :, 0] - p, tri[None, :, 1] - p, tri[None, :, 2] - p
        la, lb, lc = (np.sqrt(np.einsum("ijk,ijk->ij", x, x)) for x in (a, b, c))
        det = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ijk,ijk->ij", a, b) * lc
               + np.einsum("ijk,ijk->ij", b, c) * la + np.einsum("ijk,ijk->ij", c, a) * lb)
        out[s:s + step] = np.arctan2(det, den).sum(1) / (2 * np.pi)
    return out


_NUDGE = np.array([3.1e-5, 4.7e-5, 5.9e-5])
"""Voxel units: far below any distance that matters, and not a multiple of a round step."""


def inside_voxels(mesh: trimesh.Trimesh, name: str, origin, h: float, shape_zyx,
                  thin_sheets: bool = False) -> tuple[np.ndarray, InsideReport]:
    """Boolean (z, y, x) mask of the voxel centres `origin + index * h` inside `mesh`;
    with `thin_sheets`, plus the voxels of surface thinner than a voxel (see _mark_thin)."""
    # A tiny shift keeps voxel centres off planes the mesh is built on: published
    # halves mirrored at the sagittal plane meet in open seams there, and a ray run
    # exactly along such a seam misses both halves.
    g = (np.asarray(mesh.vertices, float) - np.asarray(origin, float)) / h - _NUDGE
    faces = np.asarray(mesh.faces)
    tri = g[faces]
    shape_xyz = tuple(int(v) for v in shape_zyx[::-1])
    crossings = [_crossings(tri, axis, tuple(shape_xyz[a] for a in (*ACROSS[axis], axis))) for axis in range(3)]
    turned = _orient_patches(_patches(g, faces), crossings, shape_xyz)
    votes = np.zeros(shape_xyz, np.uint8)
    valid = np.zeros(shape_xyz, np.uint8)
    empty = np.zeros(shape_xyz, bool)
    for axis in range(3):
        ins, ok, hit = _axis_votes(crossings[axis], turned, shape_xyz, axis)
        votes += ins & ok
        valid += ok
        empty |= ~hit
    del crossings
    faces = np.where(turned[:, None], faces[:, ::-1], faces)
    inside = 2 * votes > valid
    disputed = int(((votes > 0) & (votes < valid)).sum())
    # A tie: one valid axis each way, or every column through the voxel crossed a
    # hole. Where no column that meets the surface is valid but one meets nothing,
    # the voxel is outside (inside stays False).
    idx = np.nonzero((2 * votes == valid) & ((valid > 0) | ~empty))
    del empty
    if len(idx[0]):
        pts = np.stack(idx, 1).astype(float)
        w = winding_number(g, faces, pts)
        inside[idx] = np.abs(w) > 0.5
    thin = _mark_thin(g, faces, inside) if thin_sheets else 0
    closed, boundary, nonmanifold = _edges_report(mesh)
    mask = inside.transpose(2, 1, 0)
    return mask, InsideReport(name, closed, boundary, nonmanifold, int(mask.sum()), disputed, len(idx[0]), thin,
                              turned=int(turned.sum()))


def surface_grid(vertices: np.ndarray, faces: np.ndarray, radius: float, chunk: int = 2_000_000):
    """Yield (triangle index, points) chunks covering every triangle with a
    barycentric grid fine enough that each point of the surface lies within
    `radius` of a grid point: a triangle with longest edge L split n times into
    n^2 copies of itself scaled 1/n has every point within L / (n sqrt 3) of a
    corner (min_i |p - v_i|^2 <= sum_i l_i |p - v_i|^2 = sum_{i<j} l_i l_j |v_i - v_j|^2 <= L^2 / 3)."""
    tri = vertices[faces]
    longest = np.sqrt(np.max([((tri[:, i] - tri[:, (i + 1) % 3]) ** 2).sum(1) for i in range(3)], 0))
    n_t = np.maximum(1, np.ceil(longest / (np.sqrt(3) * radius))).astype(np.int64)
    for n in np.unique(n_t):
        sel = np.nonzero(n_t == n)[0]
        i, j = np.nonzero(np.add.outer(np.arange(n + 1), np.arange(n + 1)) <= n)
        w = np.stack([n - i - j, i, j], 1) / n
        step = max(1, chunk // len(w))
        for s in range(0, len(sel), step):
            t = sel[s:s + step]
            yield t, np.einsum("mk,tkd->tmd", w, tri[t])


_AROUND = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij")).reshape(3, -1).T


def _mark_thin(g: np.ndarray, faces: np.ndarray, inside: np.ndarray, reach: float = 1.25) -> int:
    """Set `inside` (x, y, z) for the voxels holding a point of the surface (grid
    units) with no inside voxel centre within `reach`; returns how many. 1.25 > the
    sqrt(1.5) a point on a flat face can be from the nearest centre inside it, so a
    well-resolved part gains nothing; a sheet thinner than a voxel gains one voxel."""
    shape = np.array(inside.shape)
    add = np.zeros(inside.shape, bool)
    for _, pts in surface_grid(g, faces, 0.3):
        p = pts.reshape(-1, 3)
        v = np.clip(np.round(p).astype(np.int64), 0, shape - 1)
        # A point in an inside voxel is within sqrt(3) / 2 of its centre: settled.
        rest = ~inside[tuple(v.T)]
        p, v = p[rest], v[rest]
        near = np.zeros(len(p), bool)
        for off in _AROUND:
            c = v + off
            ok = np.all((c >= 0) & (c < shape), 1)
            c = np.clip(c, 0, shape - 1)
            near |= ok & inside[tuple(c.T)] & (((c - p) ** 2).sum(1) <= reach ** 2)
        add[tuple(v[~near].T)] = True
    add &= ~inside
    inside |= add
    return int(add.sum())


def voxelize_parts(meshes: dict[str, trimesh.Trimesh], voxel_size: float, pad: int = 2,
                   progress: bool = True, thin_sheets: bool = True) -> LabelVolume:
    """One label volume on a common grid of cubic voxels of `voxel_size` (m)
    covering all `meshes` (model frame, metres): ids 1..n for the parts in the
    order given, then one overlap id per set of parts that share voxels (published
    segments overlap where they meet: a coxa's head sits inside the thorax's
    socket), named by labels.overlap_name. 8-bit while the ids fit, else 16-bit."""
    from scan2sim.mesh_pipeline.labels import SEP
    if not meshes:
        raise UserError("voxelize: no mesh given")
    bad = [n for n in meshes if SEP in n]
    if bad:
        raise UserError(f"voxelize: part name {bad[0]!r} contains {SEP!r}, which the names table reserves "
                        "for overlapping parts; rename the part")
    h = float(voxel_size)
    lo = np.min([m.bounds[0] for m in meshes.values()], axis=0)
    hi = np.max([m.bounds[1] for m in meshes.values()], axis=0)
    origin = (np.floor(lo / h) - pad) * h
    shape_xyz = (np.ceil((hi - origin) / h) + pad + 1).astype(int)
    labels = np.zeros(tuple(shape_xyz[::-1]), np.uint8 if len(meshes) < 255 else np.uint16)
    sets = [frozenset(range(k, k + 1)) for k in range(len(meshes) + 1)]
    sets[0] = frozenset()
    index = {m: k for k, m in enumerate(sets)}
    reports = {}
    for k, (name, mesh) in enumerate(tqdm(meshes.items(), desc="voxelize", unit="part", file=sys.stderr,
                                          disable=not progress), start=1):
        if len(mesh.faces) == 0:
            raise UserError(f"voxelize: part {name!r} has no faces")
        a = np.maximum(np.floor((mesh.bounds[0] - origin) / h).astype(int) - 1, 0)
        b = np.minimum(np.ceil((mesh.bounds[1] - origin) / h).astype(int) + 2, shape_xyz)
        mask, rep = inside_voxels(mesh, name, origin + a * h, h, tuple((b - a)[::-1]), thin_sheets)
        if rep.voxels == 0:
            raise UserError(f"voxelize: part {name!r} holds no voxel centre at {h * 1e6:g} um; "
                            "use a smaller voxel size or leave the part out")
        reports[name] = rep
        box = labels[tuple(slice(int(s), int(e)) for s, e in zip(a[::-1], b[::-1]))]
        old = box[mask]
        lut = np.zeros(len(sets), np.int64)
        for e in np.unique(old):
            key = sets[e] | {k}
            if key not in index:
                index[key] = len(sets)
                sets.append(key)
            lut[e] = index[key]
        if len(sets) > np.iinfo(labels.dtype).max + 1:
            if len(sets) > 65536:
                raise UserError("voxelize: more than 65535 parts and overlaps do not fit a 16-bit label volume")
            labels = labels.astype(np.uint16)
            box = labels[tuple(slice(int(s), int(e)) for s, e in zip(a[::-1], b[::-1]))]
        box[mask] = lut[old]
    part_names = list(meshes)
    names = {k: SEP.join(part_names[i - 1] for i in sorted(m)) for k, m in enumerate(sets) if k}
    counts = np.zeros(len(sets), np.int64)
    for z0 in range(0, labels.shape[0], 32):
        counts += np.bincount(labels[z0:z0 + 32].ravel(), minlength=len(sets))
    for k, m in enumerate(sets):
        if len(m) > 1:
            for i in m:
                r = reports[part_names[i - 1]]
                reports[r.name] = InsideReport(**{**r.__dict__, "shared": r.shared + int(counts[k])})
    return LabelVolume(labels, names, (h, h, h), tuple(float(v) for v in origin), reports)


def model_meshes(model, names=None) -> dict[str, trimesh.Trimesh]:
    """Each link's visual meshes (a scan2sim Model, SI) in the model frame, metres,
    by link name; `names` picks and orders the links (default: all with a mesh)."""
    from scan2sim.exporters.model import Mesh
    out = {}
    for link in model.links if names is None else [model.link(n) for n in names]:
        pieces = []
        for vis in link.visuals:
            if not isinstance(vis.geometry, Mesh):
                continue
            m = trimesh.load(vis.geometry.path, force="mesh", process=False)
            t = (link.pose @ vis.pose).matrix
            v = np.asarray(m.vertices, float) * np.asarray(vis.geometry.scale, float)
            pieces.append(trimesh.Trimesh(v @ t[:3, :3].T + t[:3, 3], m.faces, process=False))
        if pieces:
            out[link.name] = trimesh.util.concatenate(pieces) if len(pieces) > 1 else pieces[0]
        elif names is not None:
            raise UserError(f"link {link.name!r} has no mesh visual to voxelize")
    return out


@dataclass(frozen=True)
class Directed:
    """Directed Hausdorff distance from surface A to surface B, voxels."""

    bound: float
    """An upper bound of max over A of dist(., B): rigorous (see directed_hausdorff)."""
    worst: float
    """The largest distance found at one point of A (exact there when over the threshold)."""
    far: float
    """Share of A's vertices and grid points farther than the threshold from B (upper bounds)."""
    points: int
    """Points of A queried."""
    exact: int
    """Of those, measured exactly (point to triangle) because their bound exceeded the threshold."""
    walls: int = 0
    """Points over half the threshold left out as interior walls (see directed_hausdorff's `wall`)."""
    wall_worst: float = 0.0
    """The largest distance among them."""


def _exact(tree, owner: np.ndarray, tri: np.ndarray, pts: np.ndarray, bound: np.ndarray, cover: float) -> np.ndarray:
    """Exact distance from `pts` to the triangles `tri`, given upper bounds `bound`:
    a triangle within `bound` of a point has a grid sample within `bound + cover` of it
    (`cover` the grid's covering radius), so only the owners of those samples are measured."""
    out = bound.copy()
    step = 256
    for s in range(0, len(pts), step):
        p, r = pts[s:s + step], bound[s:s + step] + cover + 1e-9
        pairs = [(i, np.unique(owner[lst])) for i, lst in enumerate(tree.query_ball_point(p, r, workers=-1))]
        pi = np.concatenate([np.full(len(t), i) for i, t in pairs])
        ti = np.concatenate([t for _, t in pairs])
        closest = trimesh.triangles.closest_point(tri[ti], p[pi])
        d = np.linalg.norm(closest - p[pi], axis=1)
        np.minimum.at(out[s:s + step], pi, d)
    return out


def directed_hausdorff(a: trimesh.Trimesh, b: trimesh.Trimesh, radius: float = 0.1, threshold: float = 2.0,
                       max_exact: int = 200_000, wall=None) -> Directed:
    """max over the surface A of dist(p, B), bounded from above; both meshes in voxel units.

    The distance from p to the nearest of B's dense samples (vertices and a
    barycentric grid, all on B) bounds dist(p, B) from above; where that bound
    exceeds `threshold - radius` the exact point-to-triangle distance replaces it
    (at most `max_exact` points, the rest keep their bound). dist(., B) is
    1-Lipschitz, so over a triangle of A it is at most the largest bound at its
    corners plus L / sqrt 3 (L its longest edge, see surface_grid); triangles where
    that exceeds the largest corner bound plus `radius` are covered by a grid whose
    points are within `radius` of every point, and bounded by the grid's largest
    bound plus `radius`. The result is the largest of these triangle bounds: at most
    the largest distance found plus `radius` plus the 0.2 voxel of B's samples.

    `wall(points, normals) -> bool` may leave out points over `threshold / 2`
    (they count as 0; `walls` says how many): the bound then holds for A less the
    `radius`-neighbourhood of those points."""
    from scipy.spatial import cKDTree
    cover = 0.2
    vb, fb = np.asarray(b.vertices, float), np.asarray(b.faces)
    grid = [(t, p) for t, p in surface_grid(vb, fb, cover)]
    tree = cKDTree(np.concatenate([p.reshape(-1, 3) for _, p in grid]))
    owner = np.concatenate([np.repeat(t, p.shape[1]) for t, p in grid])
    del grid
    btri = vb[fb]
    budget = [max_exact]

    walls = [0, 0.0]

    def bounds(pts, normals):
        d = tree.query(pts, workers=-1)[0]
        sel = np.nonzero(d > threshold - radius)[0][:budget[0]]
        if len(sel):
            d[sel] = _exact(tree, owner, btri, pts[sel], d[sel], cover)
            budget[0] -= len(sel)
        far = np.nonzero(d > threshold / 2)[0]
        if wall is not None and len(far):
            left = far[wall(pts[far], normals[far])]
            if len(left):
                walls[0] += len(left)
                walls[1] = max(walls[1], float(d[left].max()))
                d[left] = 0.0
        return d, len(sel)

    va, fa = np.asarray(a.vertices), np.asarray(a.faces)
    dv, n_exact = bounds(va, np.asarray(a.vertex_normals))
    tri = va[fa]
    longest = np.sqrt(np.max([((tri[:, i] - tri[:, (i + 1) % 3]) ** 2).sum(1) for i in range(3)], 0))
    del tri
    tri_bound = dv[fa].max(1) + longest / np.sqrt(3)
    worst = float(dv.max(initial=0))
    n_points, n_far = len(dv), int((dv > threshold).sum())
    todo = np.nonzero(tri_bound > worst + radius)[0]
    bound = float(np.delete(tri_bound, todo).max(initial=0))
    # Coarse grids first: most triangles are settled before the finest grid.
    for r in (4 * radius, 2 * radius, radius):
        level = np.zeros(len(todo))
        normals = np.asarray(a.face_normals)[todo]
        for t, pts in surface_grid(va, fa[todo], r):
            d, e = bounds(pts.reshape(-1, 3), np.repeat(normals[t], pts.shape[1], axis=0))
            n_exact += e
            n_points += len(d)
            n_far += int((d > threshold).sum())
            level[t] = d.reshape(len(t), -1).max(1) + r
        worst = max(worst, float((level - r).max(initial=0)))
        keep = level > worst + radius if r > radius else np.zeros(len(todo), bool)
        bound = max(bound, float(level[~keep].max(initial=0)))
        todo = todo[keep]
    return Directed(bound, worst, n_far / max(1, n_points), n_points, n_exact, walls[0], walls[1])


@dataclass(frozen=True)
class PartComparison:
    """One part after mesh -> label volume -> surface -> clean -> repair, against its original."""

    name: str
    faces: int
    watertight: bool
    volume_ratio: float
    """Volume out / volume of the original mesh."""
    to_recovered: Directed
    """Original -> recovered."""
    back: Directed
    """Recovered -> original."""
    inside: InsideReport

    @property
    def hausdorff(self) -> float:
        """Two-way Hausdorff distance, voxels: an upper bound (see directed_hausdorff);
        interior walls of the original left out (`to_recovered.walls`)."""
        return max(self.to_recovered.bound, self.back.bound)


def _in_voxels(mesh: trimesh.Trimesh, origin: np.ndarray, h: float) -> trimesh.Trimesh:
    return trimesh.Trimesh((np.asarray(mesh.vertices) - origin) / h, mesh.faces, process=False)


def compare_parts(originals: dict[str, trimesh.Trimesh], recovered: dict[str, trimesh.Trimesh],
                  volume: LabelVolume, radius: float = 0.1, progress: bool = False) -> list[PartComparison]:
    """Two-way Hausdorff (directed_hausdorff both ways, voxels) and volume of every
    recovered part against its original.

    Published meshes carry interior walls (faces inside their own solid, where
    pieces were joined); no boundary of a solid can come back to them. A point of
    the original over 1 voxel from the recovered surface whose own voxel and the
    voxels one voxel out along both sides of its normal all belong to the part is
    such a wall and is left out of original -> recovered (counted in `walls`).
    Recovered -> original leaves nothing out, so a wrongly filled voxel still shows."""
    from scan2sim.mesh_pipeline.labels import part_ids
    h = volume.spacing[0]
    origin = np.asarray(volume.origin)
    ids = part_ids(volume.names)
    top = np.array(volume.labels.shape[::-1]) - 1
    out = []
    for name, orig in tqdm(originals.items(), desc="compare", unit="part", file=sys.stderr, disable=not progress):
        rec = recovered[name]
        lut = np.zeros(max(volume.names) + 1, bool)
        lut[ids[name]] = True

        def wall(pts, normals, lut=lut):
            ok = np.ones(len(pts), bool)
            for side in (-1.0, 0.0, 1.0):
                v = np.clip(np.round(pts + side * normals).astype(np.int64), 0, top)
                ok &= lut[volume.labels[v[:, 2], v[:, 1], v[:, 0]]]
            return ok

        a, b = _in_voxels(orig, origin, h), _in_voxels(rec, origin, h)
        out.append(PartComparison(name, len(rec.faces), bool(rec.is_watertight), rec.volume / orig.volume,
                                  directed_hausdorff(a, b, radius, wall=wall), directed_hausdorff(b, a, radius),
                                  volume.reports[name]))
    return out


def roundtrip(meshes: dict[str, trimesh.Trimesh], voxel_size: float, workers: int = 2, smooth: int = 0,
              progress: bool = True, backend: str = "lewiner", radius: float = 0.1
              ) -> tuple[LabelVolume, dict[str, trimesh.Trimesh], list[PartComparison]]:
    """Voxelize `meshes` into one label volume, run it back through the pipeline
    (per-label surfaces -> clean -> repair, no decimation) and compare (`radius`:
    see directed_hausdorff)."""
    from scan2sim.mesh_pipeline import surface
    from scan2sim.mesh_pipeline.pipeline import MeshOptions, finish_parts
    vol = voxelize_parts(meshes, voxel_size, progress=progress)
    parts = surface.part_surfaces(None, vol.labels, vol.names, vol.spacing, workers, progress, backend)
    for m in parts.values():
        m.apply_translation(vol.origin)
    opts = MeshOptions(keep_components=0, smooth=smooth, decimate_ratio=None, workers=workers, error_samples=50)
    done = {name: mesh for name, (mesh, *_rest) in finish_parts(parts, opts, progress).items()}
    return vol, done, compare_parts(meshes, done, vol, radius=radius, progress=progress)
