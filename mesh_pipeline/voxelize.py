"""Meshes -> one label volume: every voxel whose centre lies inside a part gets
that part's id.

Published meshes are often not closed (holes, edges shared by four faces, loose
islands), so the inside test does not trust any single ray. Along each of the
three axes, every triangle is rasterised onto the voxel columns it covers and
counted +1 where the column enters the surface and -1 where it leaves (its
normal's sign); the running sum along the column is the winding number of the
voxel centres on it. A column whose sum does not come back to zero crossed a
hole and casts no vote. The voxel is inside when most of the valid axes say so;
where the valid axes tie or none is valid, the generalized winding number
(Jacobson et al. 2013: the solid angle of the whole mesh seen from the point,
over 4 pi) decides."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np
import trimesh
from tqdm import tqdm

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
    labelled: int = 0
    """Voxels carrying this part's id in the label volume."""
    given: int = 0
    """Voxels inside this part that went to a smaller part overlapping it."""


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


def _owns(e0: np.ndarray, e1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Top-left rule for a point exactly on an edge (w == 0) of a counter-clockwise
    triangle, so two triangles sharing that edge count the column once, not twice."""
    dp, dq = e1[..., 0] - e0[..., 0], e1[..., 1] - e0[..., 1]
    return (w > 0) | ((w == 0) & ((dq < 0) | ((dq == 0) & (dp > 0))))


def _column_crossings(tri: np.ndarray, axis: int, shape_pqd: tuple[int, int, int]):
    """Yield (ip, iq, first voxel after the crossing, +1 enter / -1 leave) for all
    voxel-centre columns along `axis` crossing the triangles `tri` (grid units, x y z)."""
    p_ax, q_ax = [(1, 2), (2, 0), (0, 1)][axis]
    A, B, C = tri[:, 0], tri[:, 1], tri[:, 2]
    P = tri[:, :, [p_ax, q_ax]]
    area = ((P[:, 1, 0] - P[:, 0, 0]) * (P[:, 2, 1] - P[:, 0, 1])
            - (P[:, 1, 1] - P[:, 0, 1]) * (P[:, 2, 0] - P[:, 0, 0]))
    keep = area != 0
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
        yield ip, iq, k, sign[t]
        start = stop


def _axis_votes(tri: np.ndarray, shape_xyz: tuple[int, int, int], axis: int):
    """(winding number != 0 at each voxel centre, column valid) for rays along `axis`, as (x, y, z) arrays."""
    p_ax, q_ax = [(1, 2), (2, 0), (0, 1)][axis]
    n_p, n_q, n_d = shape_xyz[p_ax], shape_xyz[q_ax], shape_xyz[axis]
    counts = np.zeros((n_p, n_q, n_d + 1), np.int16)
    for ip, iq, k, s in _column_crossings(tri, axis, (n_p, n_q, n_d)):
        np.add.at(counts, (ip, iq, k), s)
    np.cumsum(counts, axis=2, out=counts)
    valid = counts[:, :, -1] == 0
    inside = counts[:, :, :-1] != 0
    # Back to (x, y, z) axis order.
    order = np.argsort([p_ax, q_ax, axis])
    return inside.transpose(order), np.expand_dims(valid, 2).transpose(order)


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


def inside_voxels(mesh: trimesh.Trimesh, name: str, origin, h: float, shape_zyx) -> tuple[np.ndarray, InsideReport]:
    """Boolean (z, y, x) mask of the voxel centres `origin + index * h` inside `mesh`."""
    g = (np.asarray(mesh.vertices, float) - np.asarray(origin, float)) / h
    tri = g[np.asarray(mesh.faces)]
    shape_xyz = tuple(int(v) for v in shape_zyx[::-1])
    votes = np.zeros(shape_xyz, np.uint8)
    valid = np.zeros(shape_xyz, np.uint8)
    for axis in range(3):
        ins, ok = _axis_votes(tri, shape_xyz, axis)
        votes += ins & ok
        valid += ok
    inside = 2 * votes > valid
    disputed = int(((votes > 0) & (votes < valid)).sum())
    # A tie: one valid axis each way, or none valid at all.
    idx = np.nonzero(2 * votes == valid)
    if len(idx[0]):
        pts = np.stack(idx, 1).astype(float)
        w = winding_number(g, np.asarray(mesh.faces), pts)
        inside[idx] = np.abs(w) > 0.5
    closed, boundary, nonmanifold = _edges_report(mesh)
    mask = inside.transpose(2, 1, 0)
    return mask, InsideReport(name, closed, boundary, nonmanifold, int(mask.sum()), disputed, len(idx[0]))


def voxelize_parts(meshes: dict[str, trimesh.Trimesh], voxel_size: float, pad: int = 2,
                   progress: bool = True) -> LabelVolume:
    """One label volume (ids 1..n in the order given) on a common grid of cubic
    voxels of `voxel_size` (m) covering all `meshes` (model frame, metres).

    A voxel inside two parts goes to the smaller part: published segments overlap
    where they meet (a coxa's head sits inside the thorax's socket), and a voxel
    given away costs the small part a larger share of its volume than the big one."""
    if not meshes:
        raise UserError("voxelize: no mesh given")
    if len(meshes) > 65535:
        raise UserError("voxelize: more than 65535 parts do not fit a 16-bit label volume")
    h = float(voxel_size)
    lo = np.min([m.bounds[0] for m in meshes.values()], axis=0)
    hi = np.max([m.bounds[1] for m in meshes.values()], axis=0)
    origin = (np.floor(lo / h) - pad) * h
    shape_xyz = (np.ceil((hi - origin) / h) + pad + 1).astype(int)
    dtype = np.uint8 if len(meshes) < 255 else np.uint16
    masks = []
    for k, (name, mesh) in enumerate(tqdm(meshes.items(), desc="voxelize", unit="part", file=sys.stderr,
                                          disable=not progress), start=1):
        if len(mesh.faces) == 0:
            raise UserError(f"voxelize: part {name!r} has no faces")
        a = np.maximum(np.floor((mesh.bounds[0] - origin) / h).astype(int) - 1, 0)
        b = np.minimum(np.ceil((mesh.bounds[1] - origin) / h).astype(int) + 2, shape_xyz)
        mask, rep = inside_voxels(mesh, name, origin + a * h, h, tuple((b - a)[::-1]))
        if rep.voxels == 0:
            raise UserError(f"voxelize: part {name!r} holds no voxel centre at {h * 1e6:g} um; "
                            "use a smaller voxel size or leave the part out")
        masks.append((k, name, tuple(slice(int(s), int(e)) for s, e in zip(a[::-1], b[::-1])), mask, rep))
    labels = np.zeros(tuple(shape_xyz[::-1]), dtype)
    for k, _, box, mask, _ in sorted(masks, key=lambda t: -t[4].voxels):
        labels[box][mask] = k
    reports = {}
    for k, name, box, mask, rep in masks:
        n = int(np.count_nonzero(labels[box][mask] == k))
        reports[name] = InsideReport(**{**rep.__dict__, "labelled": n, "given": rep.voxels - n})
    names = {k: name for k, name, *_ in masks}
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
class PartComparison:
    """One part after mesh -> label volume -> surface -> clean -> repair, against its original."""

    name: str
    faces: int
    watertight: bool
    volume_ratio: float
    """Volume out / volume of the original mesh."""
    held_ratio: float
    """Volume out / the original's volume less its voxels given to an overlapping smaller part."""
    hausdorff: float
    """Symmetric Hausdorff distance (voxels) over the surface not hidden inside a neighbour."""
    hausdorff_all: float
    """The same over the whole surface, hidden parts included (voxels; an upper bound there)."""
    mean: float
    """Mean distance both ways (voxels)."""
    hausdorff_back: float
    """Largest distance (voxels) from the recovered surface, shared faces left out, to the original."""
    far_fraction: float
    """Share of the original's unhidden surface samples more than 2 voxels from the recovered surface."""
    inside: InsideReport


def _dense_points(mesh: trimesh.Trimesh, h: float, per_voxel2: float, seed: int) -> np.ndarray:
    n = int(min(5_000_000, max(1000, mesh.area / h ** 2 * per_voxel2)))
    return np.concatenate([mesh.vertices, mesh.triangles_center, trimesh.sample.sample_surface(mesh, n, seed=seed)[0]])


def _distances(a_pts: np.ndarray, b: trimesh.Trimesh, h: float, refine: np.ndarray) -> np.ndarray:
    """Distance from points to surface `b`, from above: the nearest of b's vertices,
    face centres and area samples (about 0.25 voxel apart); for the points that are
    then over 2 voxels away (where the 2-voxel verdict is decided) and `refine`
    the exact point-to-triangle distance, in batches to bound trimesh's memory."""
    from scipy.spatial import cKDTree
    d, _ = cKDTree(_dense_points(b, h, 16.0, 1)).query(a_pts, workers=-1)
    far = np.nonzero((d > 2 * h) & refine)[0]
    for s in range(0, len(far), 256):
        sel = far[s:s + 256]
        _, exact, _ = trimesh.proximity.closest_point(b, a_pts[sel])
        d[sel] = np.minimum(d[sel], exact)
    return d


def compare_parts(originals: dict[str, trimesh.Trimesh], recovered: dict[str, trimesh.Trimesh],
                  volume: LabelVolume, exact: bool = True) -> list[PartComparison]:
    """Hausdorff and volume of every recovered part against its original. Surface
    of an original that lies in voxels given to another part (overlapping meshes)
    cannot come back from one label volume; `hausdorff` leaves it out, and the
    faces a recovered part shares with a neighbour, `hausdorff_all` keeps both.
    `exact` False keeps the sampled upper bounds everywhere (much faster where
    much of a surface is far from the other)."""
    h = volume.spacing[0]
    origin = np.asarray(volume.origin)
    ids = {v: k for k, v in volume.names.items()}
    out = []
    for name, orig in originals.items():
        rec = recovered[name]
        k = ids[name]
        a = _dense_points(orig, h, 2.0, 2)
        b = _dense_points(rec, h, 2.0, 3)
        ia = np.clip(np.round((a - origin) / h).astype(int)[:, ::-1], 0, np.array(volume.labels.shape) - 1)
        lab_a = volume.labels[tuple(ia.T)]
        hidden_a = (lab_a != 0) & (lab_a != k)
        # A recovered point is on a shared face when the voxels around it hold another part.
        hidden_b = np.zeros(len(b), bool)
        for off in np.array(np.meshgrid([-0.5, 0.5], [-0.5, 0.5], [-0.5, 0.5])).T.reshape(-1, 3):
            ib = np.clip(np.round((b - origin) / h + off).astype(int)[:, ::-1], 0, np.array(volume.labels.shape) - 1)
            lab_b = volume.labels[tuple(ib.T)]
            hidden_b |= (lab_b != 0) & (lab_b != k)
        da = _distances(a, rec, h, ~hidden_a & exact) / h
        db = _distances(b, orig, h, ~hidden_b & exact) / h
        rep = volume.reports[name]
        v0 = orig.volume
        out.append(PartComparison(
            name, len(rec.faces), bool(rec.is_watertight), rec.volume / v0,
            rec.volume / (v0 * rep.labelled / rep.voxels),
            float(max(da[~hidden_a].max(initial=0), db[~hidden_b].max(initial=0))),
            float(max(da.max(), db.max())), float(np.concatenate([da, db]).mean()),
            float(db[~hidden_b].max(initial=0)), float(np.mean(da[~hidden_a] > 2.0)), rep))
    return out


def roundtrip(meshes: dict[str, trimesh.Trimesh], voxel_size: float, workers: int = 2, smooth: int = 0,
              progress: bool = True) -> tuple[LabelVolume, dict[str, trimesh.Trimesh], list[PartComparison]]:
    """Voxelize `meshes` into one label volume, run it back through the pipeline
    (per-label surfaces -> clean -> repair, no decimation) and compare."""
    from . import surface
    from .pipeline import MeshOptions, finish_parts
    vol = voxelize_parts(meshes, voxel_size, progress=progress)
    parts = surface.part_surfaces(None, vol.labels, vol.names, vol.spacing, workers, progress)
    for m in parts.values():
        m.apply_translation(vol.origin)
    opts = MeshOptions(keep_components=0, smooth=smooth, decimate_ratio=None, workers=workers, error_samples=50)
    done = {name: mesh for name, (mesh, *_rest) in finish_parts(parts, opts, progress).items()}
    return vol, done, compare_parts(meshes, done, vol)
