"""Per-part stages: repair, inertials, collision shapes, symmetry, cuts, smoothing,
decimation error, and the rig spec's errors (missing part, cycle)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
import yaml

from scan2sim.cli import main
from scan2sim.errors import UserError
from scan2sim.exporters.transforms import Pose
from scan2sim.mesh_pipeline.clean import keep_components, taubin_smooth
from scan2sim.mesh_pipeline.collision import fit_box, fit_capsule, fit_sphere
from scan2sim.mesh_pipeline.decimate import decimate
from scan2sim.mesh_pipeline.distance import exact_distance
from scan2sim.mesh_pipeline.inertials import about_point, body_inertial, in_link_frame, part_densities
from scan2sim.mesh_pipeline.repair import PartError, repair
from scan2sim.mesh_pipeline.rig import parse_rig
from scan2sim.mesh_pipeline.segment import Cut, apply_cuts, symmetrize
from scan2sim.mesh_pipeline.surface import mask_field

H = 10e-6


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A body with an arm on each side, as a label volume, meshed into parts/."""
    root = tmp_path_factory.mktemp("small")
    labels = np.zeros((24, 40, 30), np.uint8)
    labels[6:18, 14:26, 8:22] = 1  # body
    labels[9:15, 26:36, 12:18] = 2  # LArm (+y)
    labels[9:15, 4:14, 12:18] = 3  # RArm
    np.savez(root / "labels.npz", labels=labels, spacing=np.array([H] * 3),
             names=json.dumps({"1": "Body", "2": "LArm", "3": "RArm"}))
    assert main(["mesh", str(root / "labels.npz"), "--out", str(root / "parts"), "--decimate", "1"]) == 0
    rig = {"name": "small", "root": "Body", "parts": {"LArm": {"parent": "Body", "dofs": ["pitch", "yaw"]},
                                                     "RArm": {"parent": "Body", "dofs": ["roll"]}}}
    return root, labels, rig


def _build(root, rig, out, capsys):
    (root / "rig.yaml").write_text(yaml.safe_dump(rig))
    code = main(["build", str(root / "parts"), "--rig", str(root / "rig.yaml"), "--out", str(out)])
    return code, capsys.readouterr().err


def test_rig_naming_a_missing_part(small, tmp_path, capsys):
    root, _, rig = small
    bad = json.loads(json.dumps(rig))
    bad["parts"]["Wing"] = {"parent": "Body", "dofs": ["roll"]}
    code, err = _build(root, bad, tmp_path / "m", capsys)
    assert code == 2 and "Wing" in err and "parts folder does not have" in err
    assert not (tmp_path / "m").exists() and not list(tmp_path.glob(".m.*"))


def test_rig_cycle(small, tmp_path, capsys):
    root, _, rig = small
    bad = json.loads(json.dumps(rig))
    bad["parts"]["LArm"]["parent"] = "RArm"
    bad["parts"]["RArm"]["parent"] = "LArm"
    code, err = _build(root, bad, tmp_path / "m", capsys)
    assert code == 2 and "cycle" in err and "LArm" in err and err.strip().count("\n") == 0
    assert not (tmp_path / "m").exists()


def test_rig_unknown_dof_and_unrigged_part(small, tmp_path, capsys):
    root, _, rig = small
    with pytest.raises(UserError, match="not one of roll, pitch, yaw"):
        parse_rig({"root": "Body", "parts": {"LArm": {"parent": "Body", "dofs": ["twist"]}}})
    bad = json.loads(json.dumps(rig))
    del bad["parts"]["RArm"]
    code, err = _build(root, bad, tmp_path / "m", capsys)
    assert code == 2 and "RArm" in err and "not rigged" in err


def test_small_build_frames_and_axes(small, tmp_path, capsys):
    from scan2sim.exporters.formats import read_model
    root, _, rig = small
    code, _ = _build(root, rig, tmp_path / "m", capsys)
    assert code == 0
    model = read_model(tmp_path / "m")
    # LArm meets Body on the plane y = 25.5 voxels; its bone axis points to +y.
    arm = model.link("LArm")
    assert arm.pose.xyz[1] == pytest.approx(25.5 * H, abs=0.5 * H)
    assert arm.pose.rotation[:, 0] @ np.array([0, 1, 0]) == pytest.approx(1.0, abs=1e-6)
    assert [d.name for d in model.joint("Body_LArm").dofs] == ["Body_LArm_pitch", "Body_LArm_yaw"]
    # Masses by density, volumes of the voxel boxes.
    assert model.link("Body").inertial.mass == pytest.approx(12 * 12 * 14 * H ** 3 * 1000, rel=0.03)


def test_repair_names_the_part():
    sheet = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(PartError, match="'LWing'"):
        repair(sheet, "LWing")
    box = trimesh.creation.box((1e-4, 2e-4, 3e-4))
    box.invert()
    fixed = repair(box, "box")
    assert fixed.is_watertight and fixed.volume > 0


def test_inertials_in_link_frame_and_parallel_axis():
    box = trimesh.creation.box((1e-3, 2e-3, 3e-3))
    box.apply_translation((1e-3, 0, 0))
    world = body_inertial(box, 1000.0)
    assert world.mass == pytest.approx(6e-6)
    pose = Pose.from_rpy((1e-3, 0, 0), (0.0, 0.0, np.pi / 2))
    local = in_link_frame(world, pose)
    assert local.com == pytest.approx((0, 0, 0), abs=1e-12)
    # Rotated 90 deg about z: the link's x axis is the box's y extent.
    m = 6e-6
    assert local.inertia[0] == pytest.approx(m * (1e-6 + 9e-6) / 12, rel=1e-9)
    assert local.inertia[1] == pytest.approx(m * (4e-6 + 9e-6) / 12, rel=1e-9)
    shifted = about_point(world, (0, 0, 0))
    assert shifted[1, 1] == pytest.approx(world.tensor[1, 1] + m * 1e-6, rel=1e-9)
    dens = part_densities({"a": 1.0, "b": 3.0}, masses={"g": 8.0}, groups={"g": ["a", "b"]})
    assert dens == {"a": 2.0, "b": 2.0}
    with pytest.raises(UserError, match="names no part"):
        part_densities({"a": 1.0}, masses={"zz": 1.0})


def test_collision_fits():
    cap = trimesh.creation.capsule(height=6.0, radius=1.0, count=[32, 32])
    shape, pose = fit_capsule(cap)
    assert shape.radius == pytest.approx(1.0, rel=0.05) and shape.length == pytest.approx(6.0, rel=0.05)
    assert abs(pose.rotation[:, 2] @ np.array([0, 0, 1])) == pytest.approx(1.0, abs=1e-6)
    box, _ = fit_box(trimesh.creation.box((1, 2, 3)))
    assert sorted(box.size) == pytest.approx([1, 2, 3])
    ball, _ = fit_sphere(trimesh.creation.icosphere(4, radius=2.0))
    assert ball.radius == pytest.approx(2.0, rel=0.01)


def test_symmetrize_mirrors_right_onto_left():
    labels = np.zeros((10, 21, 10), np.int16)
    labels[3:7, 8:13, 3:7] = 1
    labels[4:6, 13:18, 4:6] = 2  # LLeg, short
    labels[4:6, 1:8, 4:6] = 3  # RLeg, longer: it wins
    field, lab, names = symmetrize(mask_field(labels > 0), labels, {1: "Body", 2: "LLeg", 3: "RLeg"}, centre=10)
    assert (lab == 2).sum() == (lab == 3).sum() == (labels == 3).sum()
    assert np.array_equal(lab[:, ::-1] == 2, lab == 3)
    assert np.array_equal(field > 0, lab > 0)


def test_symmetrize_maps_overlap_ids_by_their_parts():
    labels = np.zeros((10, 21, 10), np.int16)
    labels[3:7, 8:13, 3:7] = 1
    labels[4:6, 1:5, 4:6] = 3  # RA
    labels[4:6, 5:6, 4:6] = 5  # inside both RA and RB
    labels[4:6, 6:8, 4:6] = 4  # RB
    names = {1: "Body", 2: "LA", 3: "RA", 4: "RB", 5: "RA+RB", 6: "LB", 7: "LB+LA"}
    _, lab, _ = symmetrize(mask_field(labels > 0), labels, names, centre=10)
    assert np.array_equal(lab[:, ::-1] == 7, lab == 5) and (lab == 7).sum() == (labels == 5).sum() > 0
    assert np.array_equal(lab[:, ::-1] == 6, lab == 4) and np.array_equal(lab[:, ::-1] == 2, lab == 3)
    with pytest.raises(UserError, match="LA\\+LB"):
        symmetrize(mask_field(labels > 0), labels, {k: v for k, v in names.items() if k != 7}, centre=10)


def test_cut_splits_a_part_by_a_plane():
    labels = np.zeros((10, 10, 30), np.int16)
    labels[2:8, 2:8, 2:28] = 1
    lab, names = apply_cuts(labels, {1: "body"}, [Cut("body", (15 * H, 0, 0), (1, 0, 0), "Head", "Thorax")], (H,) * 3)
    ids = {v: k for k, v in names.items()}
    assert set(names.values()) == {"Head", "Thorax"}
    assert (lab == ids["Head"]).sum() == 6 * 6 * 13 and (lab == ids["Thorax"]).sum() == 6 * 6 * 13
    with pytest.raises(UserError, match="does not exist"):
        apply_cuts(labels, {1: "body"}, [Cut("wing", (0, 0, 0), (1, 0, 0), "a", "b")], (H,) * 3)


def test_clean_smooth_decimate():
    a = trimesh.creation.icosphere(4, radius=1.0)
    b = trimesh.creation.icosphere(1, radius=0.05)
    b.apply_translation((3, 0, 0))
    both = trimesh.util.concatenate([a, b])
    assert len(keep_components(both, keep=1).faces) == len(a.faces)
    noisy = a.copy()
    noisy.vertices += np.random.default_rng(0).normal(0, 0.01, noisy.vertices.shape)
    smooth = taubin_smooth(noisy, 10)
    assert smooth.volume == pytest.approx(noisy.volume, rel=1e-9)
    small = decimate(a, ratio=0.1)
    assert len(small.faces) <= 0.11 * len(a.faces)
    err = exact_distance(a, small, samples=300)
    assert 0 < err.mean < err.hausdorff < 0.05
