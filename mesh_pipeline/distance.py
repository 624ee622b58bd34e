"""Surface-to-surface distance (Hausdorff and mean, both ways). `sampled_distance` is
fast enough for multi-million-face meshes: area samples (and optionally vertices) of
one surface, exact point-to-triangle distance to the k triangles of the other whose
centroids are nearest (scipy cKDTree). Missing the true closest triangle can only
overestimate, so both figures are upper bounds; with k = 16 on marching-cubes meshes
they match `exact_distance` (trimesh's closest point on the whole surface) to rounding
(tests/test_mesh_binned.py)."""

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


def _one_way(a: trimesh.Trimesh, b: trimesh.Trimesh, samples: int, seed: int, k: int, batch: int,
             vertices: bool = False) -> np.ndarray:
    from scipy.spatial import cKDTree
    pts = trimesh.sample.sample_surface(a, samples, seed=seed)[0]
    if vertices:
        pick = np.random.default_rng(seed).choice(len(a.vertices), min(samples, len(a.vertices)), replace=False)
        pts = np.concatenate([np.asarray(a.vertices)[pick], pts])
    tri = np.asarray(b.triangles)
    k = min(k, len(tri))
    _, near = cKDTree(tri.mean(axis=1)).query(pts, k=k, workers=-1)
    near = near.reshape(len(pts), k)
    out = np.empty(len(pts))
    for s in range(0, len(pts), batch):
        idx = near[s:s + batch]
        p = np.repeat(pts[s:s + batch], k, axis=0)
        closest = trimesh.triangles.closest_point(tri[idx.ravel()], p)
        out[s:s + batch] = np.linalg.norm(closest - p, axis=1).reshape(-1, k).min(axis=1)
    return out


def sampled_distance(a: trimesh.Trimesh, b: trimesh.Trimesh, samples: int = 100_000, seed: int = 0,
                     k: int = 16, batch: int = 20_000, vertices: bool = False) -> SurfaceError:
    """Hausdorff and mean distance (mesh units) over `samples` area samples on each surface
    (plus as many of its vertices with `vertices`), both ways."""
    d = np.concatenate([_one_way(a, b, samples, seed, k, batch, vertices),
                        _one_way(b, a, samples, seed + 1, k, batch, vertices)])
    return SurfaceError(float(d.max()), float(d.mean()))


def _exact_one_way(a: trimesh.Trimesh, b: trimesh.Trimesh, samples: int, seed: int) -> np.ndarray:
    pts = np.concatenate([a.vertices[np.random.default_rng(seed).choice(len(a.vertices), min(samples, len(a.vertices)), replace=False)],
                          trimesh.sample.sample_surface(a, samples, seed=seed)[0]])
    _, dist, _ = trimesh.proximity.closest_point(b, pts)
    return dist


def exact_distance(a: trimesh.Trimesh, b: trimesh.Trimesh, samples: int = 1000, seed: int = 0) -> SurfaceError:
    """Sampled symmetric distance between two surfaces (vertices plus area samples)."""
    d = np.concatenate([_exact_one_way(a, b, samples, seed), _exact_one_way(b, a, samples, seed + 1)])
    return SurfaceError(float(d.max()), float(d.mean()))
