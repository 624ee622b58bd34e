"""Hole filling that respects shells, and local repair of non-manifold surfaces."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from scan2sim.cli import main
from scan2sim.mesh_pipeline.binarize import BinarizeOptions, clean_mask, fill_holes
from scan2sim.mesh_pipeline.distance import sampled_distance
from scan2sim.mesh_pipeline.repair import RepairReport, is_closed, repair
from surfaces import touching_boxes


def _ball(shape, centre, r):
    zz, yy, xx = np.indices(shape)
    return (zz - centre[0]) ** 2 + (yy - centre[1]) ** 2 + (xx - centre[2]) ** 2 <= r ** 2


def _shells():
    """A closed spherical shell (a cavity enclosed in 3-D), a tube open at both
    ends of the volume (rings in every slice, open in 3-D), and a 2-voxel pore."""
    shape = (40, 60, 60)
    closed = _ball(shape, (20, 15, 15), 10) & ~_ball(shape, (20, 15, 15), 7)
    zz, yy, xx = np.indices(shape)
    rr = (yy - 40) ** 2 + (xx - 40) ** 2
    tube = (rr <= 64) & (rr > 25)
    pore = _ball(shape, (20, 45, 15), 5)
    pore[20, 45, 15:17] = False
    return closed, tube, pore


def test_3d_filling_closes_enclosed_cavities_only():
    closed, tube, pore = _shells()
    mask = closed | tube | pore
    filled = fill_holes(mask.copy(), "3d")
    assert filled[20, 15, 15] and filled[20, 45, 15]           # cavity and pore filled
    assert not filled[20, 40, 40]                             # the open tube stays hollow
    sliced = fill_holes(mask.copy(), "slices")
    assert sliced[20, 40, 40]                                 # per slice: the tube is filled
    assert np.array_equal(fill_holes(mask.copy(), "none"), mask)


def test_fill_holes_max_fills_small_pores_and_keeps_big_cavities():
    closed, tube, pore = _shells()
    mask = closed | tube | pore
    cavity = int((fill_holes(closed.copy(), "3d") & ~closed).sum())
    out = fill_holes(mask.copy(), "3d", max_voxels=10)
    assert out[20, 45, 15] and out[20, 45, 16] and not out[20, 15, 15]
    assert fill_holes(mask.copy(), "3d", max_voxels=cavity)[20, 15, 15]
    # In m^3 through the options, with the voxel size.
    voxel = (1e-5, 1e-5, 1e-5)
    out = clean_mask(mask.copy(), BinarizeOptions(fill_holes_max=10 * 1e-15, min_component=1), voxel)
    assert out[20, 45, 15] and not out[20, 15, 15]


def test_fill_holes_options_on_the_command_line(tmp_path, capsys):
    closed, tube, _ = _shells()
    grey = np.where(closed | tube, 200, 20).astype(np.uint8)
    np.savez(tmp_path / "scan.npz", volume=grey, spacing=np.array([1e-5, 1e-5, 1e-5]))
    volumes = {}
    for mode in ("3d", "slices", "none"):
        out = tmp_path / mode
        assert main(["mesh", str(tmp_path / "scan.npz"), "--threshold", "100", "--fill-holes", mode,
                     "--keep-components", "0", "--out", str(out)]) == 0
        volumes[mode] = trimesh.load(out / "body.stl").volume
    assert volumes["none"] < volumes["3d"] < volumes["slices"]
    assert main(["mesh", str(tmp_path / "scan.npz"), "--threshold", "100", "--fill-holes-max", "0.000001",
                 "--keep-components", "0", "--out", str(tmp_path / "max")]) == 0
    assert trimesh.load(tmp_path / "max" / "body.stl").volume == pytest.approx(volumes["none"], rel=1e-6)
    assert main(["mesh", str(tmp_path / "scan.npz"), "--fill-holes-max", "-1", "--out", str(tmp_path / "x")]) != 0
    assert "--fill-holes-max" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_help_states_the_risk_of_per_slice_filling(capsys):
    with pytest.raises(SystemExit):
        main(["mesh", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "slices" in text and "RISK" in text and "hollow" in text


def test_local_repair_of_a_500k_face_surface_with_non_manifold_edges():
    mesh = touching_boxes()
    assert len(mesh.faces) > 450_000 and not mesh.is_watertight
    report = RepairReport()
    fixed = repair(mesh, "blobs", report)
    assert not report.pymeshfix and report.nonmanifold_edges > 0 and report.split_vertices > 0
    assert is_closed(fixed)
    assert fixed.volume == pytest.approx(2 * 18 * 18, rel=1e-3)
    voxel = 1.0 / 8  # the boxes' edge length after subdivision
    assert sampled_distance(mesh, fixed, 20_000).hausdorff <= voxel
    # Written and read back as STL (which merges equal positions), still closed.
    back = trimesh.Trimesh(np.asarray(fixed.vertices, np.float32), fixed.faces, process=True)
    assert is_closed(back)


def test_repair_closes_a_small_hole_locally():
    sphere = trimesh.creation.icosphere(4)
    faces = np.delete(sphere.faces, sphere.face_adjacency[0], axis=0)  # two faces sharing an edge
    report = RepairReport()
    fixed = repair(trimesh.Trimesh(sphere.vertices, faces), "ball", report)
    assert report.holes_filled == 1 and not report.pymeshfix and is_closed(fixed)
    assert fixed.volume == pytest.approx(sphere.volume, rel=1e-3)
