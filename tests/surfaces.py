"""Test surfaces shared by tests and benches."""

from __future__ import annotations

import trimesh


def touching_boxes(n: int = 18) -> trimesh.Trimesh:
    """n x n pairs of unit boxes touching along an edge or at a corner (non-manifold
    edges and vertices), subdivided three times: about 500 k faces for n = 18."""
    boxes = []
    for i in range(n):
        for j in range(n):
            b = trimesh.creation.box((1.0, 1.0, 1.0))
            b.apply_translation((3.0 * i, 3.0 * j, 0.0))
            c = trimesh.creation.box((1.0, 1.0, 1.0))
            # Alternate: along an edge, or at a corner.
            c.apply_translation((3.0 * i + 1.0, 3.0 * j + 1.0, 1.0 if (i + j) % 2 else 0.0))
            boxes += [b, c]
    m = trimesh.util.concatenate(boxes)
    m.merge_vertices()
    for _ in range(3):
        v, f = trimesh.remesh.subdivide(m.vertices, m.faces)
        m = trimesh.Trimesh(v, f, process=True)
    return m
