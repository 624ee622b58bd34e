"""Chunked parallel marching cubes equals one scikit-image call; surfaces are in
metres with outward normals; labelled parts share their boundaries."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

from scan2sim.mesh_pipeline.surface import (marching_cubes_chunked, mask_field, part_surfaces, slab_bounds,
                                            to_trimesh)


def _same_vertex_set(a: np.ndarray, b: np.ndarray, tol: float = 1e-5) -> bool:
    if len(a) != len(b):
        return False
    d, idx = cKDTree(b).query(a)
    return bool(d.max() < tol and len(np.unique(idx)) == len(b))


def _face_keys(v, f, ref):
    # Faces as sets of matched vertex ids in the reference numbering.
    _, idx = cKDTree(ref).query(v)
    return {tuple(sorted(t)) for t in idx[f]}


@pytest.mark.parametrize("slabs,workers", [(2, 2), (5, 2), (7, 1)])
def test_chunked_equals_one_call_on_a_smooth_field(slabs, workers):
    rng = np.random.default_rng(slabs)
    field = ndimage.gaussian_filter(rng.random((61, 47, 39)), 2).astype(np.float32)
    # A level equal to a voxel value puts a vertex on a voxel corner, which
    # skimage itself emits more than once; keep clear of that.
    level = float(np.median(field)) + 1.234e-6
    assert not np.any(field == np.float32(level))
    v1, f1, _, _ = marching_cubes(field, level, method="lewiner")
    v2, f2 = marching_cubes_chunked(field, level, slabs=slabs, workers=workers, progress=False)
    assert len(f2) == len(f1)
    assert _same_vertex_set(v1, v2)
    assert _face_keys(v2, f2, v1) == {tuple(sorted(t)) for t in f1}


def test_chunked_equals_one_call_on_a_binary_mask():
    # Binary masks make Lewiner's non-manifold edges; the stitching must keep them too.
    rng = np.random.default_rng(1)
    mask = ndimage.gaussian_filter(rng.random((40, 30, 30)), 1.5) > 0.5
    field = mask.astype(np.float32)
    v1, f1, _, _ = marching_cubes(field, 0.5, method="lewiner")
    v2, f2 = marching_cubes_chunked(field, 0.5, slabs=4, workers=2, progress=False)
    assert len(f2) == len(f1) and _same_vertex_set(v1, v2)


def test_slab_bounds_share_one_plane_and_cover_all_cubes():
    b = slab_bounds(100, 7)
    assert b[0][0] == 0 and b[-1][1] == 99
    assert all(x[1] == y[0] for x, y in zip(b, b[1:]))


def test_physical_units_and_orientation():
    # A 20-voxel-radius ball at 3.27683 um, anisotropic z: volume in m^3, positive.
    spacing = (2e-6, 3.27683e-6, 3.27683e-6)
    z, y, x = np.mgrid[:60, :40, :40]
    r = np.sqrt(((z - 30) * spacing[0]) ** 2 + ((y - 20) * spacing[1]) ** 2 + ((x - 20) * spacing[2]) ** 2)
    R = 15 * spacing[1]
    v, f = marching_cubes_chunked((R - r).astype(np.float32), 0.0, slabs=3, workers=1, progress=False)
    mesh = to_trimesh(v, f, spacing)
    assert mesh.is_watertight and mesh.volume > 0
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * R ** 3, rel=0.01)
    # x of the mesh is the array's last axis.
    assert mesh.extents[2] == pytest.approx(2 * R, rel=0.05)


def test_label_parts_share_their_boundary():
    labels = np.zeros((30, 30, 40), np.int16)
    labels[5:25, 5:25, 5:20] = 1
    labels[5:25, 5:25, 20:35] = 2
    parts = part_surfaces(mask_field(labels > 0), labels, {1: "a", 2: "b"}, (1e-5,) * 3, workers=1, progress=False)
    a, b = parts["a"], parts["b"]
    assert a.is_watertight and b.is_watertight
    # The faces where they meet coincide: the vertices on the interface plane match.
    plane = 19.5e-5
    va = a.vertices[np.isclose(a.vertices[:, 0], plane)]
    vb = b.vertices[np.isclose(b.vertices[:, 0], plane)]
    assert len(va) > 100 and _same_vertex_set(va, vb, tol=1e-12)
    assert a.volume + b.volume == pytest.approx(to_trimesh(*marching_cubes_chunked(
        mask_field(labels > 0), 0.0, 1, 1, False), (1e-5,) * 3).volume, rel=1e-9)
