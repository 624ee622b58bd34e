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
    with its cavities (inward-facing shells, of negative enclosed volume), each cavity
    the smallest shell's whose box holds it: a hollow part keeps its inner surface."""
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
    # Each cavity belongs to the smallest shell whose box holds its box.
    owner = np.full(n, -1)
    owner[shells] = shells
    size = np.prod(hi - lo, axis=1)
    for c in np.nonzero(volume < 0)[0]:
        around = shells[np.all(lo[shells] <= lo[c], axis=1) & np.all(hi[shells] >= hi[c], axis=1)]
        if len(around):
            owner[c] = around[np.argmin(size[around])]
    body_faces = np.bincount(owner[owner >= 0], weights=counts[owner >= 0], minlength=n)
    body_volume = np.bincount(owner[owner >= 0], weights=volume[owner >= 0], minlength=n)
    order = shells[np.lexsort((-body_faces[shells], -body_volume[shells]))]
    if keep > 0:
        order = order[:keep]
    largest = body_faces[shells].max() if len(shells) else 0
    order = [b for b in order if body_faces[b] >= min_faces and body_faces[b] >= min_fraction * largest]
    kept = np.nonzero(np.isin(owner, order))[0]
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
