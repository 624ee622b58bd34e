"""Convex hulls with Blender's own bmesh (Blender ships no scipy/qhull), and a
split into loose parts for a simple convex decomposition."""

from __future__ import annotations

import bmesh
import numpy as np


def loose_parts(tris: np.ndarray, n_verts: int) -> list[np.ndarray]:
    """Vertex index arrays of the connected parts (label propagation, vectorised)."""
    labels = np.arange(n_verts)
    if len(tris) == 0:
        return [labels]
    while True:
        tri_min = labels[tris].min(axis=1)
        new = labels.copy()
        np.minimum.at(new, tris.ravel(), np.repeat(tri_min, 3))
        new = new[new]
        if np.array_equal(new, labels):
            break
        labels = new
    used = np.unique(tris)
    return [used[labels[used] == lab] for lab in np.unique(labels[used])]


def convex_hull(verts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    bm = bmesh.new()
    try:
        for v in verts:
            bm.verts.new(tuple(float(c) for c in v))
        bm.verts.index_update()
        result = bmesh.ops.convex_hull(bm, input=bm.verts[:], use_existing_faces=False)
        # A point inside the hull can be listed as both interior and unused; delete it once.
        doomed = list({g.index: g for g in result["geom_interior"] + result["geom_unused"]
                       if isinstance(g, bmesh.types.BMVert)}.values())
        bmesh.ops.delete(bm, geom=doomed, context="VERTS")
        bmesh.ops.triangulate(bm, faces=bm.faces[:])
        bm.verts.index_update()
        hv = np.array([v.co[:] for v in bm.verts], dtype=float)
        ht = np.array([[v.index for v in f.verts] for f in bm.faces], dtype=np.int64).reshape(-1, 3)
        return hv, ht
    finally:
        bm.free()


def convex_hull_parts(verts: np.ndarray, tris: np.ndarray, split: bool) -> list[tuple[np.ndarray, np.ndarray]]:
    if not split:
        return [convex_hull(verts)]
    return [convex_hull(verts[idx]) for idx in loose_parts(tris, len(verts)) if len(idx) >= 4]
