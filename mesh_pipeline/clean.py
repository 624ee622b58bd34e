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
    """The `keep` largest components by face count (0 = all), without those below
    `min_faces` or `min_fraction` of the largest."""
    if len(mesh.faces) == 0:
        return mesh
    labels = components(mesh)
    counts = np.bincount(labels)
    order = np.argsort(counts)[::-1]
    if keep > 0:
        order = order[:keep]
    order = [c for c in order if counts[c] >= min_faces and counts[c] >= min_fraction * counts.max()]
    if len(order) == len(counts):
        return mesh
    faces = mesh.faces[np.isin(labels, order)]
    out = trimesh.Trimesh(mesh.vertices, faces, process=False)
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
