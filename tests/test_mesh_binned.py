"""The binned route (`scan2sim mesh --bin N`): same body as full resolution on the
synthetic scan, mesh placed where the full-resolution mesh sits, the volume
streamed by z slabs (never read whole), morphology honoured, bad combinations
refused. Also: per-slice hole filling (fill_voids) equals scipy's, and the fast
surface distance equals trimesh's closest point."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import tifffile
import trimesh
from scipy import ndimage

from scan2sim.cli import main
from scan2sim.errors import UserError
from scan2sim.mesh_pipeline import binned
from scan2sim.mesh_pipeline.binarize import BinarizeOptions, binarize, clean_mask
from scan2sim.mesh_pipeline.distance import sampled_distance
from scan2sim.mesh_pipeline.surface import marching_cubes_chunked, mask_field, to_trimesh
from scan2sim.mesh_pipeline.volume import ROI, read_volume


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    root = tmp_path_factory.mktemp("binned")
    assert main(["sample", "--out", str(root / "sample")]) == 0
    truth = json.loads((root / "sample" / "truth.json").read_text())
    box = ",".join(f"{a}:{b}" for a, b in truth["wing_box_zyx"])
    args = [str(root / "sample" / "scan"), "--threshold", str(truth["threshold"]),
            "--second-threshold", str(truth["wing_threshold"]), "--second-box", box, "--decimate", "1"]
    return dict(root=root, truth=truth, args=args)


def _mesh(sample, name, *extra):
    out = sample["root"] / name
    assert main(["mesh", *sample["args"], "--out", str(out), *extra]) == 0
    summary = json.loads((out / "summary.json").read_text())
    return trimesh.load(out / "body.stl"), summary


def test_binned_body_matches_full_resolution(sample):
    full, _ = _mesh(sample, "full")
    mesh, summary = _mesh(sample, "bin2", "--bin", "2")
    voxel = sample["truth"]["voxel_size_m"]
    assert summary["shape_zyx"] == sample["truth"]["shape_zyx"]
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert mesh.volume / full.volume == pytest.approx(1, abs=0.02)
    err = sampled_distance(full, mesh, 20_000)
    # Within about one binned voxel (2 voxels) everywhere; the worst is at the thin wings.
    assert err.mean < 0.5 * voxel and err.hausdorff < 3 * voxel, (err.mean / voxel, err.hausdorff / voxel)


@pytest.mark.parametrize("n", [2, 3])
def test_binned_mesh_sits_where_the_full_resolution_mesh_sits(n):
    # A ball off every block boundary: a wrong block-centre offset moves it by (n-1)/2 voxels.
    shape = (48, 52, 56)
    centre = np.array([23.3, 25.8, 27.1])
    zyx = np.indices(shape).transpose(1, 2, 3, 0)
    mask = np.linalg.norm((zyx - centre) * [1.0, 1.2, 0.9], axis=-1) < 15
    data = np.where(mask, np.uint8(200), np.uint8(10))
    v, f = marching_cubes_chunked(mask_field(mask), 0.0, 2, 1, False)
    full = to_trimesh(v, f, (1.0, 1.0, 1.0))
    mesh, t = binned.binned_surface(data, (1.0, 1.0, 1.0), n, BinarizeOptions(threshold=100), workers=1,
                                    progress=False)
    assert t == 100
    assert mesh.is_watertight and mesh.volume > 0
    assert np.abs(mesh.center_mass - full.center_mass).max() < 0.05 * n
    assert np.abs(mesh.bounds - full.bounds).max() < 0.5 * n
    # Coarser sampling cuts a convex surface's corners: a little volume is lost (3 % at n = 3, radius 5 blocks).
    assert mesh.volume / full.volume == pytest.approx(1, abs=0.01 * n ** 2 / 2)


class SlabsOnly:
    """A volume that answers z slabs only, no more than `limit` planes at a time."""

    def __init__(self, data: np.ndarray, limit: int):
        self.data, self.limit = data, limit
        self.shape, self.dtype, self.ndim = data.shape, data.dtype, 3
        self.largest = 0

    def __getitem__(self, key):
        z = key[0] if isinstance(key, tuple) else key
        planes = len(range(*z.indices(self.shape[0])))
        assert planes <= self.limit, f"read {planes} planes at once"
        self.largest = max(self.largest, planes)
        return self.data[key]

    def __array__(self, *args, **kwargs):
        raise AssertionError("the whole volume was read")


def test_streaming_reads_slabs_only_and_counts_exactly(tmp_path):
    rng = np.random.default_rng(0)
    data = ndimage.gaussian_filter(rng.random((70, 45, 37)), 3)
    data = (data > np.median(data)).astype(np.uint8) * 150 + rng.integers(0, 30, data.shape).astype(np.uint8)
    np.save(tmp_path / "v.npy", data)
    mapped = read_volume(tmp_path / "v.npy", spacing=(1e-6,) * 3).data
    assert isinstance(mapped, np.memmap)
    guard = SlabsOnly(mapped, limit=16)
    box = ((10, 30), (5, 20), (0, 37))
    counts = binned.stream_counts(guard, 2, 100.0, 160.0, box, slab_blocks=4, progress=False)
    assert 0 < guard.largest <= 8
    t = np.where(np.zeros(data.shape, bool), 0, 100.0)
    t[10:30, 5:20, :] = 160.0
    m = np.pad(data >= t, ((0, 0), (0, 1), (0, 1)))
    expected = m.reshape(35, 2, 23, 2, 19, 2).sum(axis=(1, 3, 5))
    assert np.array_equal(counts.counts, expected)


def test_tiff_folder_is_streamed_lazily(tmp_path):
    data = np.zeros((20, 16, 12), np.uint8)
    data[4:16, 3:13, 2:10] = 200
    for z, img in enumerate(data):
        tifffile.imwrite(tmp_path / f"s{z:02d}.tif", img)
    vol = read_volume(tmp_path, spacing=(1e-6,) * 3, lazy=True)
    with pytest.raises(TypeError):
        np.asarray(vol.data)
    assert vol.data.shape == data.shape
    assert np.array_equal(vol.data[3:9, 2:, ::2], data[3:9, 2:, ::2])
    assert np.array_equal(vol.data[::3], data[::3])
    roi = read_volume(tmp_path, ROI.parse("2:18", "1:15,3:"), spacing=(1e-6,) * 3, lazy=True).data
    assert roi.shape == (16, 14, 9) and np.array_equal(roi[0:16], data[2:18, 1:15, 3:])
    # Otsu reads a strided subsample, never the whole stack.
    mesh, t = binned.binned_surface(vol.data, vol.spacing, 2, BinarizeOptions(threshold="otsu"), workers=1,
                                    progress=False)
    assert 0 < t <= 200
    assert np.array_equal(binarize(data, BinarizeOptions(threshold="otsu", fill_holes=False, min_component=1)),
                          data == 200)
    assert mesh.is_watertight and mesh.volume == pytest.approx(12 * 10 * 8 * 1e-18, rel=0.05)


def _shell_with_speck():
    zyx = np.indices((40, 40, 40)).transpose(1, 2, 3, 0)
    r = np.linalg.norm(zyx - 19.5, axis=-1)
    data = np.where((r > 10) & (r < 15), np.uint8(200), np.uint8(10))
    data[2:5, 2:5, 2:5] = 200  # a 27-voxel speck in a corner
    return data


def _components(counts, n=2):
    return ndimage.label(counts >= n ** 3 / 2, np.ones((3, 3, 3)))[1]


def test_binned_morphology_options_are_honoured():
    data = _shell_with_speck()
    raw = binned.stream_counts(data, 2, 100, progress=False)
    filled = binned.clean_counts(raw, BinarizeOptions(threshold=100, min_component=64))
    hollow = binned.clean_counts(raw, BinarizeOptions(threshold=100, fill_holes=False, min_component=1))
    largest = binned.clean_counts(raw, BinarizeOptions(threshold=100, fill_holes=False, min_component=1,
                                                       keep_largest=1))
    assert _components(filled) == 1 and _components(hollow) == 2 and _components(largest) == 1
    # Filled blocks become full, removed ones empty (below-half blocks were never in the mask and
    # keep their counts); untouched blocks keep theirs.
    assert np.all(filled[8:12, 8:12, 8:12] == 8) and np.all(filled[:3, :3, :3] < 4)
    assert np.all(raw.counts[:3, :3, :3].max() == 8)
    assert np.array_equal(hollow, raw.counts)
    # Closing, in full-resolution voxels, bridges a 4-voxel gap (2 blocks).
    gap = np.full((24, 24, 24), np.uint8(10))
    gap[4:20, 4:20, 4:10] = gap[4:20, 4:20, 14:20] = 200
    counts = binned.stream_counts(gap, 2, 100, progress=False)
    assert _components(binned.clean_counts(counts, BinarizeOptions(threshold=100, closing=0, fill_holes=False))) == 2
    assert _components(binned.clean_counts(counts, BinarizeOptions(threshold=100, closing=4, fill_holes=False))) == 1


def _errors(capsys, argv, out: Path) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert not out.exists() and not list(out.parent.glob(f".{out.name}*"))
    assert err.count("\n") == 0
    return err


def test_bad_combinations_are_refused(tmp_path, capsys):
    np.save(tmp_path / "s.npy", _shell_with_speck())
    np.savez(tmp_path / "l.npz", labels=(_shell_with_speck() > 100).astype(np.int16))
    base = ["mesh", str(tmp_path / "s.npy"), "--voxel-size", "1um", "--threshold", "100", "--out",
            str(tmp_path / "p")]
    for extra, words in ((["--bin", "2", "--labels", str(tmp_path / "l.npz")], "--labels"),
                         (["--bin", "2", "--symmetrize", "R"], "--symmetrize"),
                         (["--bin", "2", "--label-volume"], "label volume"),
                         (["--bin", "7"], "between 1 and 6"), (["--bin", "0"], "between 1 and 6")):
        err = _errors(capsys, base + extra, tmp_path / "p")
        assert "--bin" in err and words in err, err
    err = _errors(capsys, base[:4] + ["--threshold", "250", "--bin", "2", "--out", str(tmp_path / "p")],
                  tmp_path / "p")
    assert "keeps no voxel" in err
    with pytest.raises(UserError, match="half inside"):
        thin = np.full((8, 8, 8), np.uint8(10))
        thin[3, 3, 3] = 200
        binned.clean_counts(binned.stream_counts(thin, 2, 100, progress=False), BinarizeOptions(threshold=100))


def test_per_slice_hole_filling_equals_scipy(sample):
    data = read_volume(sample["root"] / "sample" / "scan").data
    raw = data >= sample["truth"]["threshold"]
    ours = clean_mask(raw.copy(), BinarizeOptions(fill_holes="slices", min_component=1))
    import fill_voids
    ref = raw.copy()
    for z in range(len(ref)):
        ref[z] = ndimage.binary_fill_holes(ref[z])
    ref = fill_voids.fill(ref)
    assert np.array_equal(ours, ref)
    assert ours.sum() > raw.sum()


def test_sampled_distance_equals_trimesh_closest_point():
    a = trimesh.creation.icosphere(4)
    b = trimesh.creation.box((1.5, 1.5, 1.5))
    from scan2sim.mesh_pipeline.distance import _one_way, area_samples
    pts = area_samples(a, 3000, seed=0)
    _, expected, _ = trimesh.proximity.closest_point(b, pts)
    assert np.allclose(_one_way(a, b, 3000, 0, 16, 1000), expected, atol=1e-9)
    err = sampled_distance(a, a.copy(), 2000)
    assert err.hausdorff < 1e-9
    # With vertices, the same samples as distance.exact_distance (the summary's old measure).
    from scan2sim.mesh_pipeline.decimate import decimate
    from scan2sim.mesh_pipeline.distance import exact_distance
    small = decimate(a, 0.05)
    ours, theirs = sampled_distance(a, small, 500, vertices=True), exact_distance(a, small, 500)
    assert ours.hausdorff == pytest.approx(theirs.hausdorff, rel=1e-5)
    assert ours.mean == pytest.approx(theirs.mean, rel=1e-5)


def test_grey_surface_is_lewiners_on_the_signed_field(sample):
    """The one-body route's surface (mask_surface with grey values, closed at the scan's
    faces) against one Lewiner call on the signed field padded by minus its border
    values: every vertex is a Lewiner vertex (to float32 rounding), and Lewiner adds
    only a few of its own, inside ambiguous cubes."""
    from scipy.spatial import cKDTree
    from skimage.measure import marching_cubes

    from scan2sim.mesh_pipeline.binarize import binarize, threshold_map
    from scan2sim.mesh_pipeline.mask_surface import grey_levels, mask_surface
    from scan2sim.mesh_pipeline.repair import closed, signed_volume
    from scan2sim.mesh_pipeline.surface import signed_field
    truth = sample["truth"]
    data = read_volume(sample["root"] / "sample" / "scan").data
    box = tuple(tuple(b) for b in truth["wing_box_zyx"])
    opts = BinarizeOptions(truth["threshold"], truth["wing_threshold"], box)
    mask = binarize(data, opts)
    # Cut the body by the scan's first planes, so the closing caps are exercised too.
    data, mask = np.ascontiguousarray(data[40:]), np.ascontiguousarray(mask[40:])
    shifted = ((box[0][0] - 40, box[0][1] - 40), box[1], box[2])
    field = signed_field(data, mask, threshold_map(data.shape, opts.threshold, opts.second_threshold, shifted))
    padded = -np.abs(np.pad(field, 1, mode="edge"))
    padded[1:-1, 1:-1, 1:-1] = field
    ref_v, ref_f, _, _ = marching_cubes(padded, 0.0, method="lewiner")
    v, f = mask_surface(mask, slabs=3, progress=False, closed=True, grey=data,
                        levels=grey_levels(opts.threshold, opts.second_threshold, shifted))
    d, _ = cKDTree(ref_v - 1.0).query(v)
    assert d.max() < 1e-4
    assert 0 <= len(ref_v) - len(v) < 1e-3 * len(v)
    assert closed(v, f[:, ::-1])
    assert signed_volume(v, f) == pytest.approx(signed_volume(ref_v, ref_f), rel=1e-3)
