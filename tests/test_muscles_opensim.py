"""`scan2sim muscles` against OpenSim 4.6: muscle-tendon lengths and moment arms
(OpenSim's computeMomentArm) at the same coordinate values, on the three shared models."""

import csv

import numpy as np
import pytest

from scan2sim.cli import main
from scan2sim.exporters.osim_read import read_osim
from scan2sim.headless.moment_arms import curves

from test_osim import MODELS, opensim_pose, osim_path

SAMPLES = 15


def opensim_curves(path, model):
    """(muscle, coordinate) -> (values, lengths, moment arms) from OpenSim, every pair
    with a moment arm above 1e-7 m somewhere on the range."""
    osim = pytest.importorskip("opensim")
    om = osim.Model(str(path))
    state = om.initSystem()
    coords = om.getCoordinateSet()
    out = {}
    for d in model.coordinates:
        lo, hi = (d.lower, d.upper) if d.limited else (-np.pi, np.pi)
        qs = np.linspace(lo, hi, SAMPLES)
        rows = {mu.name: ([], []) for mu in model.muscles}
        for q in qs:
            opensim_pose(om, state, model.coordinates, d.name, q)
            for mu in model.muscles:
                m = om.getMuscles().get(mu.name)
                rows[mu.name][0].append(m.getLength(state))
                rows[mu.name][1].append(m.computeMomentArm(state, coords.get(d.name)))
        for name, (lengths, arms) in rows.items():
            if np.abs(arms).max() > 1e-7:
                out[(name, d.name)] = (qs, np.array(lengths), np.array(arms))
    return out


@pytest.fixture(scope="module")
def comparison():
    """Per pair: (max relative length error, RMS moment-arm error / peak |r|)."""
    errors = {}
    for name in sorted(MODELS):
        path = osim_path(name)
        model = read_osim(path)
        ref = opensim_curves(path, model)
        ours = {(c.muscle, c.coordinate): c for c in curves(model, SAMPLES)}
        assert set(ours) == set(ref), f"{name}: pairs differ: {set(ours) ^ set(ref)}"
        for key, (qs, lengths, arms) in ref.items():
            c = ours[key]
            np.testing.assert_allclose(c.values, qs)
            errors[(name, *key)] = (float(np.abs(c.lengths / lengths - 1).max()),
                                    float(np.sqrt(np.mean((c.moment_arms - arms) ** 2)) / np.abs(arms).max()))
    return errors


@pytest.mark.slow
def test_moment_arms_match_opensim(comparison):
    rms = np.array([e[1] for e in comparison.values()])
    assert len(rms) == 23
    assert np.median(rms) <= 0.01
    assert np.percentile(rms, 95) <= 0.03


@pytest.mark.slow
def test_lengths_match_opensim(comparison):
    # TRIlong over the shoulder wraps over a cylinder and an ellipsoid at once; OpenSim's
    # alternating passes settle elsewhere than ours (docs/muscles.md).
    bad = {k: v[0] for k, v in comparison.items() if v[0] > 0.002}
    assert set(bad) <= {("Arm26", "TRIlong", "r_shoulder_elev")}, bad
    assert all(v[0] < 0.015 for v in comparison.values())


def test_cli_writes_tables(tmp_path):
    out = tmp_path / "arms"
    assert main(["muscles", str(osim_path("TugOfWar")), "--out", str(out), "--samples", "5", "--no-progress"]) == 0
    rows = list(csv.DictReader(open(out / "moment_arms.csv")))
    assert {r["muscle"] for r in rows} == {"muscle1", "muscle2"}
    assert list(rows[0]) == ["muscle", "coordinate", "value", "length_m", "moment_arm_m"]
    # The block slides along z: muscle1 pulls it towards -z, so lengthening z shortens... the other.
    r1 = [float(r["moment_arm_m"]) for r in rows if r["muscle"] == "muscle1"]
    r2 = [float(r["moment_arm_m"]) for r in rows if r["muscle"] == "muscle2"]
    assert np.allclose(r1, -1.0) and np.allclose(r2, 1.0)
    assert (out / "moment_arms_block_tz.png").stat().st_size > 1000
    assert (out / "sensitivity.csv").exists() and (out / "muscle_moments.csv").exists()
    # A second run into the same folder needs --force.
    assert main(["muscles", str(osim_path("TugOfWar")), "--out", str(out), "--no-progress"]) == 2


def ground_wrap_tug(tmp_path, kind, properties: dict):
    """TugOfWar with a wrap object `kind` (WrapTorus, WrapSphere, ...) named "ring" on
    the ground that muscle1 may wrap over."""
    import shutil
    from lxml import etree
    tree = etree.parse(str(osim_path("TugOfWar")))
    ground = tree.find(".//Ground/WrapObjectSet")
    objects = ground.find("objects")
    if objects is None:
        objects = etree.SubElement(ground, "objects")
    surface = etree.SubElement(objects, kind, name="ring")
    for tag, value in properties.items():
        etree.SubElement(surface, tag).text = value
    wraps = tree.find(".//Thelen2003Muscle[@name='muscle1']/GeometryPath/PathWrapSet/objects")
    wrap = etree.SubElement(wraps, "PathWrap", name="muscle1-ring")
    for tag, value in (("wrap_object", "ring"), ("method", "hybrid"), ("range", "-1 -1")):
        etree.SubElement(wrap, tag).text = value
    out = tmp_path / f"tug_{kind}.osim"
    tree.write(str(out))
    shutil.copytree(osim_path("TugOfWar").parent / "Geometry", tmp_path / "Geometry")
    return out


TORI = {"through the tube": ("0 0 0", "0 0.08 -0.2", 0.01, 0.03, "all"),
        "tilted": ("0.1 0.2 0.3", "0.004 0.078 -0.22", 0.012, 0.03, "all"),
        "one side": ("0.5 0.1 0.3", "0.01 0.075 -0.25", 0.015, 0.04, "-y")}


@pytest.mark.parametrize("torus", list(TORI), ids=list(TORI))
def test_paths_wrap_over_a_torus_as_in_opensim(torus, tmp_path):
    """A ground torus the muscle passes through: lengths and moment arms as OpenSim's
    (which finds the tube's nearest point with a 1e-4 tolerance), and the same after a
    round trip through the .osim writer; MJCF leaves the torus out with a note."""
    rotation, translation, inner, outer, quadrant = TORI[torus]
    path = ground_wrap_tug(tmp_path, "WrapTorus", {"xyz_body_rotation": rotation, "translation": translation,
                                                   "quadrant": quadrant, "inner_radius": repr(inner),
                                                   "outer_radius": repr(outer)})
    model = read_osim(path)
    assert [(w.link, w.shape) for w in model.wrap_surfaces] == [("world", "torus")]
    ref = opensim_curves(path, model)
    ours = {(c.muscle, c.coordinate): c for c in curves(model, SAMPLES)}
    qs, lengths, arms = ref[("muscle1", "block_tz")]
    c = ours[("muscle1", "block_tz")]
    straight = ours[("muscle2", "block_tz")].lengths[::-1]  # the mirror muscle never wraps
    assert (lengths - straight).max() > 2e-4  # it does wrap
    np.testing.assert_allclose(c.lengths, lengths, rtol=1e-6)
    assert np.sqrt(np.mean((c.moment_arms - arms) ** 2)) / np.abs(arms).max() < 5e-6
    from scan2sim.exporters.formats import write_model
    back = write_model(model, tmp_path / "back" / "tug.osim")
    again = opensim_curves(back, read_osim(back))
    np.testing.assert_allclose(again[("muscle1", "block_tz")][1], lengths, rtol=1e-6)
    from scan2sim.exporters.mjcf_muscles import plan
    assert any("torus 'ring' left out" in note for note in plan(model).notes)
    assert main(["convert", str(path), str(tmp_path / "tug.xml")]) == 0


def test_a_ground_wrap_surface_reaches_mujoco(tmp_path):
    """A wrap sphere on the ground (OpenSim's y-up ground, z-up here) is a geom of
    MuJoCo's worldbody, and MuJoCo's tendon is as long as the path OpenSim computes."""
    mujoco = pytest.importorskip("mujoco")
    path = ground_wrap_tug(tmp_path, "WrapSphere", {"translation": "0.003 0.054 -0.2", "radius": "0.02"})
    model = read_osim(path)
    ref = opensim_curves(path, model)
    assert main(["convert", str(path), str(tmp_path / "tug.xml")]) == 0
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "tug.xml"))
    assert m.geom_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ring")] == 0
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    length = d.ten_length[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, "muscle1")]
    qs, lengths, _ = ref[("muscle1", "block_tz")]
    straight = ref[("muscle2", "block_tz")][1][::-1]
    at_zero = int(np.argmin(np.abs(qs)))
    assert lengths[at_zero] - straight[at_zero] > 1e-3  # it wraps
    assert length == pytest.approx(lengths[at_zero], rel=1e-6)
