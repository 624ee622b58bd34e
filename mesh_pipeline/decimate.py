"""Decimation (fast-simplification, quadric) to a ratio or a face count, with the
surface error it caused: Hausdorff and mean distance, both ways."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh


@dataclass(frozen=True)
class SurfaceError:
    hausdorff: float
    """Largest distance between the two surfaces (m), over samples both ways."""
    mean: float
    """Mean distance (m), samples both ways."""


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


def _one_way(a: trimesh.Trimesh, b: trimesh.Trimesh, samples: int, seed: int) -> np.ndarray:
    pts = np.concatenate([a.vertices[np.random.default_rng(seed).choice(len(a.vertices), min(samples, len(a.vertices)), replace=False)],
                          trimesh.sample.sample_surface(a, samples, seed=seed)[0]])
    _, dist, _ = trimesh.proximity.closest_point(b, pts)
    return dist


def surface_error(a: trimesh.Trimesh, b: trimesh.Trimesh, samples: int = 1000, seed: int = 0) -> SurfaceError:
    """Sampled symmetric distance between two surfaces (vertices plus area samples)."""
    d = np.concatenate([_one_way(a, b, samples, seed), _one_way(b, a, samples, seed + 1)])
    return SurfaceError(float(d.max()), float(d.mean()))
