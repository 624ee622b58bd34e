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


def area_samples(mesh: trimesh.Trimesh, count: int, seed: int = 0) -> np.ndarray:
    """`count` points uniform over the surface's area (faces picked by area, points
    uniform in the triangle), without trimesh's cached per-face arrays."""
    v, f = np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
    rng = np.random.default_rng(seed)
    v0 = v[f[:, 0]]
    e1, e2 = v[f[:, 1]] - v0, v[f[:, 2]] - v0
    cumulative = np.cumsum(np.linalg.norm(np.cross(e1, e2), axis=1))
    pick = np.minimum(np.searchsorted(cumulative, rng.random(count) * cumulative[-1], side="right"), len(f) - 1)
    u, w = rng.random((2, count))
    # Points of the parallelogram's far half fold back into the triangle.
    out = u + w > 1
    u[out], w[out] = 1 - u[out], 1 - w[out]
    return v0[pick] + u[:, None] * e1[pick] + w[:, None] * e2[pick]


def _points(a: trimesh.Trimesh, samples: int, seed: int, vertices: bool) -> np.ndarray:
    pts = area_samples(a, samples, seed)
    if vertices:
        pick = np.random.default_rng(seed).choice(len(a.vertices), min(samples, len(a.vertices)), replace=False)
        pts = np.concatenate([np.asarray(a.vertices)[pick], pts])
    return pts


def _one_way(a: trimesh.Trimesh, b: trimesh.Trimesh, samples: int, seed: int, k: int, batch: int,
             vertices: bool = False) -> np.ndarray:
    from scipy.spatial import cKDTree
    pts = _points(a, samples, seed, vertices)
    v, f = np.asarray(b.vertices, float), np.asarray(b.faces)
    centroids = (v[f[:, 0]] + v[f[:, 1]] + v[f[:, 2]]) / 3.0
    k = min(k, len(f))
    # An unbalanced tree builds several times faster on a multi-million-face surface and queries as fast.
    tree = cKDTree(centroids, balanced_tree=False, compact_nodes=False)
    del centroids
    _, near = tree.query(pts, k=k, workers=-1)
    near = near.reshape(len(pts), k)
    out = np.empty(len(pts))
    for s in range(0, len(pts), batch):
        idx = near[s:s + batch]
        p = np.repeat(pts[s:s + batch], k, axis=0)
        closest = trimesh.triangles.closest_point(v[f[idx.ravel()]], p)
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
    _, dist, _ = trimesh.proximity.closest_point(b, _points(a, samples, seed, True))
    return dist


def exact_distance(a: trimesh.Trimesh, b: trimesh.Trimesh, samples: int = 1000, seed: int = 0) -> SurfaceError:
    """Sampled symmetric distance between two surfaces (vertices plus area samples)."""
    d = np.concatenate([_exact_one_way(a, b, samples, seed), _exact_one_way(b, a, samples, seed + 1)])
    return SurfaceError(float(d.max()), float(d.mean()))
