"""Mesh cleanup after marching cubes: keep the main component(s), drop noise
islands, and optional Taubin smoothing rescaled to keep the enclosed volume."""

from __future__ import annotations

import numpy as np
import trimesh


def components(mesh: trimesh.Trimesh) -> np.ndarray:
    """Component id per face (faces sharing a vertex are connected; robust to the
    non-manifold edges Lewiner leaves on binary masks)."""
    from .union_find import face_components
    return face_components(mesh.faces, len(mesh.vertices))


def keep_components(mesh: trimesh.Trimesh, keep: int = 1, min_faces: int = 0,
                    min_fraction: float = 0.0) -> trimesh.Trimesh:
    """The `keep` largest bodies by enclosed volume (0 = all), without those below
    `min_faces` or `min_fraction` of the largest's faces. A body is an outward-facing shell
    with the inward-facing shells (cavities: negative enclosed volume) that lie in
    its bounding box, so a hollow part keeps its inner surface."""
    if len(mesh.faces) == 0:
        return mesh
    labels = components(mesh)
    n = int(labels.max()) + 1
    if n == 1:
        return mesh
    counts = np.bincount(labels, minlength=n)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    tri = v[f]
    volume = np.bincount(labels, weights=np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])),
                         minlength=n)
    lo = np.full((n, 3), np.inf)
    hi = np.full((n, 3), -np.inf)
    np.minimum.at(lo, labels, tri.min(axis=1))
    np.maximum.at(hi, labels, tri.max(axis=1))
    shells = np.nonzero(volume >= 0)[0]
    cavities = np.nonzero(volume < 0)[0]
    order = shells[np.lexsort((-counts[shells], -volume[shells]))]
    if keep > 0:
        order = order[:keep]
    largest = counts[shells].max() if len(shells) else 0
    order = [c for c in order if counts[c] >= min_faces and counts[c] >= min_fraction * largest]
    kept = list(order)
    for c in cavities:
        if any(np.all(lo[c] >= lo[s]) and np.all(hi[c] <= hi[s]) for s in order):
            kept.append(c)
    if len(kept) == n:
        return mesh
    out = trimesh.Trimesh(v, f[np.isin(labels, kept)], process=False)
    out.remove_unreferenced_vertices()
    return out


def taubin_smooth(mesh: trimesh.Trimesh, iterations: int = 10, lamb: float = 0.5, nu: float = 0.53) -> trimesh.Trimesh:
    """Taubin smoothing (no shrinkage to first order), then a scale about the centre
    of mass that restores the volume exactly, so masses do not drift."""
    before = mesh.volume
    out = mesh.copy()
    trimesh.smoothing.filter_taubin(out, lamb=lamb, nu=nu, iterations=iterations)
    after = out.volume
    if before > 0 and after > 0:
        c = out.center_mass
        out.vertices = (out.vertices - c) * (before / after) ** (1 / 3) + c
    return out
