"""Real meshes through the pipeline: NeuroMechFly's published segments voxelized at
the published voxel size (3.27683 um) into one label volume, meshed back, cleaned
and repaired, and compared with the originals. The inside test for the (not
closed) published meshes and the VTK backend are checked on shapes with a known
answer first."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree

from scan2sim.mesh_pipeline.surface import marching_cubes_chunked, mask_field, part_surfaces, to_trimesh
from scan2sim.mesh_pipeline.voxelize import inside_voxels, model_meshes, roundtrip, voxelize_parts

VOXEL = 3.27683e-6
# A leg from coxa to the last tarsus (the smallest segments, ~13 voxels across),
# the head (82 k faces, eyes and antennae are separate parts) and a wing (a few voxels thick).
SUBSET = [f"RF{s}" for s in ("Coxa", "Femur", "Tibia", "Tarsus1", "Tarsus2", "Tarsus3", "Tarsus4", "Tarsus5")] + \
    ["Head", "RWing"]


def _grid_centres(origin, shape_zyx, h):
    z, y, x = np.indices(shape_zyx)
    return np.stack([x, y, z], -1).reshape(-1, 3) * h + np.asarray(origin)


def test_inside_test_ignores_holes_and_matches_the_closed_mesh():
    ball = trimesh.creation.icosphere(3, radius=10.3)
    origin, shape = np.full(3, -11.63), (24, 24, 24)
    closed, rep = inside_voxels(ball, "ball", origin, 1.0, shape)
    assert rep.closed and rep.winding_fallback == 0
    pts = _grid_centres(origin, shape, 1.0)
    truth = ball.contains(pts).reshape(shape)
    assert np.array_equal(closed, truth)
    # Knock out faces: every ray through a hole is discarded and the others vote;
    # where none is left, the winding number decides.
    holed = trimesh.Trimesh(ball.vertices, ball.faces[10:], process=False)
    mask, rep = inside_voxels(holed, "holed", origin, 1.0, shape)
    assert not rep.closed and rep.boundary_edges > 0 and rep.winding_fallback > 0
    assert np.array_equal(mask, truth)
    # A hole of 3 % of the surface: points just inside it are "half inside" (winding ~0.47).
    holed = trimesh.Trimesh(ball.vertices, ball.faces[40:], process=False)
    mask, rep = inside_voxels(holed, "holed", origin, 1.0, shape)
    assert np.count_nonzero(mask != truth) <= 0.005 * truth.sum()


def test_overlapping_parts_give_shared_voxels_to_the_smaller():
    big = trimesh.creation.box((40e-6, 40e-6, 40e-6))
    small = trimesh.creation.box((10e-6, 10e-6, 10e-6))
    small.apply_translation((20e-6, 0, 0))
    for m in (big, small):  # faces between voxel centres, so the counts are exact
        m.apply_translation((0.5e-6, 0.5e-6, 0.5e-6))
    vol = voxelize_parts({"big": big, "small": small}, 1e-6, progress=False)
    rb, rs = vol.reports["big"], vol.reports["small"]
    assert rs.given == 0 and rs.labelled == rs.voxels == 1000
    assert rb.given == 500 and rb.labelled == rb.voxels - 500 == 64000 - 500
    assert np.count_nonzero(vol.labels == 2) == 1000


def test_vtk_backend_has_lewiners_vertices_and_orientation():
    pytest.importorskip("vtkmodules.vtkFiltersCore")
    rng = np.random.default_rng(3)
    field = ndimage.gaussian_filter(rng.random((41, 37, 29)), 2).astype(np.float32)
    level = float(np.median(field)) + 1.234e-6
    v1, f1 = marching_cubes_chunked(field, level, slabs=1, workers=1, progress=False)
    v2, f2 = marching_cubes_chunked(field, level, workers=2, progress=False, backend="vtk")
    # Every flying-edges vertex is a Lewiner vertex; Lewiner adds a few inside ambiguous cubes.
    d, idx = cKDTree(v1).query(v2)
    assert d.max() < 1e-5 and len(np.unique(idx)) == len(v2) and 0 <= len(v1) - len(v2) < 0.01 * len(v1)
    assert abs(len(f1) - len(f2)) < 0.01 * len(f1)
    z, y, x = np.mgrid[:40, :30, :50]
    ball = (12.3 - np.sqrt((z - 20) ** 2 + ((y - 15) * 1.3) ** 2 + (x - 22) ** 2)).astype(np.float32)
    a = to_trimesh(*marching_cubes_chunked(ball, 0.0, 1, 1, False), (1, 1, 1))
    b = to_trimesh(*marching_cubes_chunked(ball, 0.0, 1, 1, False, backend="vtk"), (1, 1, 1))
    assert b.is_watertight and b.volume == pytest.approx(a.volume, rel=1e-6)
    assert np.allclose(a.bounds, b.bounds, atol=1e-5), "same axis order as scikit-image (z, y, x in, x, y, z out)"


def test_vtk_backend_label_parts_share_their_boundary():
    pytest.importorskip("vtkmodules.vtkFiltersCore")
    labels = np.zeros((30, 30, 40), np.uint8)
    labels[5:25, 5:25, 5:20] = 1
    labels[5:25, 5:25, 20:35] = 2
    ref = part_surfaces(mask_field(labels > 0), labels, {1: "a", 2: "b"}, (1e-5,) * 3, workers=1, progress=False)
    vtk = part_surfaces(None, labels, {1: "a", 2: "b"}, (1e-5,) * 3, workers=2, progress=False, backend="vtk")
    for name in ("a", "b"):
        assert vtk[name].is_watertight and vtk[name].volume == pytest.approx(ref[name].volume, rel=1e-9)


@pytest.fixture(scope="module")
def nmf_subset(nmf_model):
    meshes = model_meshes(nmf_model, SUBSET)
    return meshes, roundtrip(meshes, VOXEL, workers=2, progress=False)


@pytest.mark.slow
def test_neuromechfly_segments_come_back_within_two_voxels_and_three_percent(nmf_subset):
    meshes, (vol, parts, comparisons) = nmf_subset
    assert vol.spacing == (VOXEL,) * 3 and set(vol.names.values()) == set(SUBSET)
    # None of the published meshes is closed; the inside test had to cope.
    assert not any(vol.reports[n].closed for n in SUBSET)
    for c in comparisons:
        assert c.watertight and parts[c.name].is_winding_consistent and parts[c.name].volume > 0, c.name
        # Nothing comes back that was not there ...
        assert c.hausdorff_back <= 2.0, f"{c.name}: recovered surface {c.hausdorff_back:.2f} voxels off"
        # ... and what was there comes back within 2 voxels, but for surface thinner than a
        # voxel (the wing's tip membrane: ~0.02 % of its samples, up to 9 voxels away).
        assert c.far_fraction <= 1e-3, f"{c.name}: {c.far_fraction:.2%} of the original farther than 2 voxels"
        assert abs(c.held_ratio - 1) <= 0.03, f"{c.name}: volume {c.held_ratio:.4f} of what the label volume holds"
        given = c.inside.given / c.inside.voxels
        assert abs(c.volume_ratio - 1) <= 0.03 + given, f"{c.name}: volume {c.volume_ratio:.4f} of the original"
    # Voxel counts track the meshes' own volumes: the inside test is not off by a shell.
    for name in SUBSET:
        r = vol.reports[name]
        assert r.voxels * VOXEL ** 3 == pytest.approx(meshes[name].volume, rel=0.02), name

def test_voxelize_refuses_a_part_smaller_than_a_voxel():
    from scan2sim.errors import UserError
    tiny = trimesh.creation.box((0.2e-6, 0.2e-6, 0.2e-6))
    tiny.apply_translation((0.5e-6, 0.5e-6, 0.5e-6))
    with pytest.raises(UserError, match="holds no voxel centre"):
        voxelize_parts({"tiny": tiny}, 1e-6, progress=False)

