"""Z slabs for meshing a volume in parts (marching cubes in processes, the mask
surface on threads): their bounds, sharing one voxel plane, and the weld of the
vertices each pair of neighbours computes on that plane."""

from __future__ import annotations

import numpy as np


def slab_bounds(nz: int, slabs: int) -> list[tuple[int, int]]:
    """[(z0, z1)] cube ranges: slab k holds voxel planes z0..z1 inclusive, neighbours share z1."""
    slabs = max(1, min(slabs, nz - 1))
    edges = np.linspace(0, nz - 1, slabs + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def weld(parts: list[tuple[np.ndarray, np.ndarray]], planes: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate slab meshes and merge vertices lying on the shared planes."""
    verts, faces = concatenate(parts)
    if len(verts) == 0:
        return verts, faces
    on_plane = np.isin(verts[:, 0], np.asarray(planes, dtype=float))
    return merge_equal(verts, faces, np.nonzero(on_plane)[0])


def concatenate(parts: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """One mesh of several (vertices, faces) pieces, each piece's face indices offset."""
    if not parts:
        return np.empty((0, 3)), np.empty((0, 3), int)
    offsets = np.cumsum([0] + [len(p[0]) for p in parts])
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] + o for p, o in zip(parts, offsets[:-1])])


def merge_equal(verts: np.ndarray, faces: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge the vertices among `idx` that have equal coordinates, and drop the ones no face uses."""
    remap = np.arange(len(verts))
    if len(idx):
        _, first, inverse = np.unique(verts[idx], axis=0, return_index=True, return_inverse=True)
        remap[idx] = idx[first][inverse.ravel()]
    faces = remap[faces]
    used = np.zeros(len(verts), bool)
    used[faces.ravel()] = True
    return verts[used], (np.cumsum(used) - 1)[faces]
