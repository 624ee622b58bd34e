"""Decimation (fast-simplification, quadric) to a ratio or a face count (the surface
error it causes: mesh_pipeline/distance.py)."""

from __future__ import annotations

import numpy as np
import trimesh


def decimate(mesh: trimesh.Trimesh, ratio: float | None = None, faces: int | None = None) -> trimesh.Trimesh:
    """Keep `ratio` of the faces, or about `faces` faces. A mesh already small enough is returned as is."""
    import fast_simplification
    n = len(mesh.faces)
    target = faces if faces is not None else int(round(n * (ratio if ratio is not None else 1.0)))
    if target >= n or n < 8:
        return mesh.copy()
    reduction = 1.0 - max(target, 4) / n
    v, f = fast_simplification.simplify(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64),
                                        target_reduction=reduction)
    return trimesh.Trimesh(v, f, process=False)
