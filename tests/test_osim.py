"""OpenSim models in: the .osim reader, the Model's muscles in model.json, and the
kinematics against OpenSim 4.6 itself (skipped where it is not installed)."""

from pathlib import Path

import numpy as np
import pytest

from scan2sim.exporters.checks import model_problems
from scan2sim.exporters.model import ModelError
from scan2sim.exporters.model_json import read_model_json, write_model_json
from scan2sim.exporters.osim_read import read_osim

from conftest import SHARED

OPENSIM = SHARED / "data" / "opensim"
MODELS = {"TugOfWar": "TugOfWar/tugofwar.osim", "Arm26": "Arm26/arm26.osim",
          "Leg6Dof9Musc": "Leg6Dof9Musc/leg6dof9musc.osim"}


def osim_path(name: str) -> Path:
    p = OPENSIM / MODELS[name]
    if not p.exists():
        pytest.skip(f"OpenSim models not found at {OPENSIM}")
    return p


def opensim_pose(om, state, coordinates, name: str, q: float) -> None:
    """OpenSim's model `om` in `state` with every coordinate at its default and `name` at `q`."""
    coords = om.getCoordinateSet()
    for other in coordinates:
        coords.get(other.name).setValue(state, other.default, False)
    coords.get(name).setValue(state, float(q), False)
    om.assemble(state)
    om.realizePosition(state)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_reads_valid_model(name):
    m = read_osim(osim_path(name))
    assert model_problems(m) == []
    assert m.muscles and all(len(mu.points) >= 2 for mu in m.muscles)


def test_leg_keeps_coupled_knee_and_all_point_kinds():
    m = read_osim(osim_path("Leg6Dof9Musc"))
    knee = m.joint("knee_r")
    assert [d.name for d in m.coordinates] == ["pelvis_tx", "pelvis_ty", "pelvis_tilt", "hip_flexion_r",
                                               "knee_angle_r", "ankle_angle_r"]
    coupled = [d for d in knee.dofs if d.coupling]
    assert {d.type for d in coupled} == {"slide"} and all(d.coupling.coordinate == "knee_angle_r" for d in coupled)
    # The patella follows the knee through the coordinate coupler.
    assert all(d.coupling.coordinate == "knee_angle_r" for d in m.joint("tib_pat_r").dofs)
    kinds = {p.kind for mu in m.muscles for p in mu.points}
    assert kinds == {"fixed", "conditional", "moving"}
    assert m.dof("knee_angle_r").default == pytest.approx(-0.6469763)


def test_arm_wraps():
    m = read_osim(osim_path("Arm26"))
    shapes = sorted({w.shape for w in m.wrap_surfaces})
    assert shapes == ["cylinder", "ellipsoid"]
    assert [w.surface for w in next(mu for mu in m.muscles if mu.name == "TRIlong").wraps] == \
        ["TRI", "TRIlonghh", "TRIlongglen"]
    assert m.wrap_surface("TRIlongglen").quadrant == "+x"


@pytest.mark.parametrize("name", sorted(MODELS))
def test_model_json_round_trip_keeps_muscles(name, tmp_path):
    m = read_osim(osim_path(name))
    out = write_model_json(m, tmp_path / "model")
    back = read_model_json(out)
    assert back.muscles == m.muscles
    assert back.wrap_surfaces == m.wrap_surfaces
    assert [j.dofs for j in back.joints] == [j.dofs for j in m.joints]


def test_model_json_refuses_a_coupling_to_nothing(tmp_path):
    m = read_osim(osim_path("Leg6Dof9Musc"))
    m.joint("knee_r").dofs[0].coupling.coordinate = "no_such_dof"
    with pytest.raises(ModelError, match="no_such_dof"):
        write_model_json(m, tmp_path / "model")


def test_refuses_a_file_that_is_not_opensim(tmp_path):
    bad = tmp_path / "x.osim"
    bad.write_text("<mujoco/>")
    with pytest.raises(ModelError, match="OpenSimDocument"):
        read_osim(bad)
    bomb = tmp_path / "y.osim"
    bomb.write_text('<?xml version="1.0"?><!DOCTYPE a [<!ENTITY e "x">]><OpenSimDocument/>')
    with pytest.raises(ModelError, match="DOCTYPE"):
        read_osim(bomb)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_osim_round_trip_reread_by_opensim(name, tmp_path):
    """.osim -> Model -> .osim, both loaded in OpenSim: the same lengths and moment arms."""
    osim = pytest.importorskip("opensim")
    from scan2sim.exporters.osim import write_osim

    src = osim_path(name)
    model = read_osim(src)
    out = write_osim(model, tmp_path / "m.osim")
    back = read_osim(out)
    for a, b in zip(model.muscles, back.muscles):
        assert (a.name, [p.kind for p in a.points], a.wraps, a.kind) == (b.name, [p.kind for p in b.points], b.wraps, b.kind)
        np.testing.assert_allclose([p.position for p in a.points], [p.position for p in b.points], atol=1e-15)
    pair = []
    for path in (src, out):
        om = osim.Model(str(path))
        pair.append((om, om.initSystem()))
    worst = 0.0
    for d in model.coordinates:
        for q in np.linspace(d.lower, d.upper, 5):
            for om, state in pair:
                opensim_pose(om, state, model.coordinates, d.name, q)
            for mu in model.muscles:
                (a, sa), (b, sb) = pair
                ra = a.getMuscles().get(mu.name).computeMomentArm(sa, a.getCoordinateSet().get(d.name))
                rb = b.getMuscles().get(mu.name).computeMomentArm(sb, b.getCoordinateSet().get(d.name))
                la, lb = a.getMuscles().get(mu.name).getLength(sa), b.getMuscles().get(mu.name).getLength(sb)
                worst = max(worst, abs(ra - rb), abs(la - lb))
    # The leg's patella gains a coordinate and a coupler of its own; OpenSim's assembly
    # then settles it to within its tolerance.
    assert worst < 1e-4


def test_osim_writer_refuses_rotations_before_translations(tmp_path):
    from scan2sim.exporters.model import Dof
    from scan2sim.exporters.osim import write_osim

    model = read_osim(osim_path("TugOfWar"))
    j = model.joint("ground_block")
    j.dofs.insert(0, Dof("spin", "hinge", (0.0, 0.0, 1.0), -1.0, 1.0))
    with pytest.raises(ModelError, match="translations, then"):
        write_osim(model, tmp_path / "m.osim")
    assert not (tmp_path / "m.osim").exists()


@pytest.mark.parametrize("name", sorted(MODELS))
def test_kinematics_match_opensim(name):
    """Every body where OpenSim puts it, at random coordinates (its ground turned z-up)."""
    osim = pytest.importorskip("opensim")
    from scan2sim.exporters.kinematics import Kinematics
    from scan2sim.exporters.osim_read import Y_UP_TO_Z_UP

    path = osim_path(name)
    model = read_osim(path)
    kin = Kinematics(model)
    om = osim.Model(str(path))
    state = om.initSystem()
    rng = np.random.default_rng(1)
    for _ in range(4):
        for d in model.coordinates:
            om.getCoordinateSet().get(d.name).setValue(state, rng.uniform(d.lower, d.upper), False)
        om.assemble(state)
        om.realizePosition(state)
        values = {d.name: om.getCoordinateSet().get(d.name).getValue(state) for d in model.coordinates}
        ours = kin.transforms(values)
        for lk in model.links:
            x = om.getBodySet().get(lk.name).getTransformInGround(state)
            p = Y_UP_TO_Z_UP @ np.array([x.p().get(i) for i in range(3)])
            r = Y_UP_TO_Z_UP @ np.array([[x.R().get(i, j) for j in range(3)] for i in range(3)])
            np.testing.assert_allclose(ours[lk.name][:3, 3], p, atol=1e-12)
            np.testing.assert_allclose(ours[lk.name][:3, :3], r, atol=1e-12)
    assert model.meta["gravity"] == pytest.approx([0.0, 0.0, -9.80665], abs=1e-3)
