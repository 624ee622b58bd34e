"""MJCF writer and reader, checked against MuJoCo's own compiler and kinematics."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings

mujoco = pytest.importorskip("mujoco")

from modelcompare import assert_models_equal  # noqa: E402
from reference import mujoco_compile_and_step  # noqa: E402
from strategies import models  # noqa: E402

from scan2sim.exporters.checks import model_problems  # noqa: E402
from scan2sim.exporters.mjcf import read_mjcf, write_mjcf  # noqa: E402
from scan2sim.exporters.model import (WORLD, Box, Collision, Cylinder, Dof, Inertial, Joint, Link,  # noqa: E402
                                      Material, Mesh, Model, ModelError, Sphere, Visual)
from scan2sim.exporters.sample import sample_model  # noqa: E402
from scan2sim.exporters.sdf import read_sdf  # noqa: E402
from scan2sim.exporters.transforms import IDENTITY, Pose, axis_angle_matrix, quat_to_matrix  # noqa: E402
from scan2sim.exporters.units import MM_G, SI, Units, to_units  # noqa: E402

BIG = Units("x100", 100.0, 1e6)
"""The sample insect scaled 100 times at the same density: a 30 cm animal MuJoCo accepts in SI."""


@pytest.fixture(scope="module")
def insect(tmp_path_factory) -> Model:
    return sample_model(tmp_path_factory.mktemp("sample_meshes"))


@pytest.fixture(scope="module")
def big_insect(insect) -> Model:
    return to_units(insect, BIG)


def _world_poses(model: Model, q: dict[str, float] | None = None) -> dict[str, Pose]:
    """The Model's forward kinematics, written from its definition: DoFs act in order,
    parent side first, about the joint frame (given relative to the child link)."""
    q = q or {}
    out: dict[str, Pose] = {}
    for lk in model.topological_links():
        j = model.parent_joint(lk.name)
        if j is None:
            out[lk.name] = lk.pose
            continue
        parent_now = IDENTITY if j.parent == WORLD else out[j.parent]
        parent_zero = IDENTITY if j.parent == WORLD else model.link(j.parent).pose
        motion = np.eye(4)
        for d in j.dofs:
            step = np.eye(4)
            axis = np.asarray(d.axis) / np.linalg.norm(d.axis)
            if d.type == "hinge":
                step[:3, :3] = axis_angle_matrix(axis, q.get(d.name, 0.0))
            else:
                step[:3, 3] = axis * q.get(d.name, 0.0)
            motion = motion @ step
        offset = parent_zero.inverse() @ lk.pose
        out[lk.name] = parent_now @ offset @ j.pose @ Pose.from_matrix(motion) @ j.pose.inverse()
    return out


def _mujoco_poses(mj, qpos) -> dict[str, Pose]:
    data = mujoco.MjData(mj)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(mj, data)
    return {mj.body(i).name: Pose(tuple(data.xpos[i]), tuple(data.xquat[i])) for i in range(1, mj.nbody)}


def _scale(m) -> float:
    """The length rounding errors of world poses scale with: the body's extent, or a
    joint frame's offset where that is larger (links all at one point, joints apart)."""
    return max([m.extent()] + [float(np.linalg.norm(j.pose.xyz)) for j in m.joints])


def _assert_poses_close(expected: dict[str, Pose], actual: dict[str, Pose], length: float, tol: float = 1e-9):
    assert sorted(expected) == sorted(actual)
    for name, p in expected.items():
        a = actual[name]
        assert np.linalg.norm(np.subtract(p.xyz, a.xyz)) <= tol * length, (name, p, a)
        assert np.abs(p.rotation - a.rotation).max() <= tol, (name, p, a)


def _qpos(mj, q: dict[str, float]) -> np.ndarray:
    qpos = mj.qpos0.copy()
    for name, value in q.items():
        qpos[mj.joint(name).qposadr[0]] = value
    return qpos


def _check_compiled(path: Path, model: Model, units: Units):
    """Compile, step, and compare MuJoCo's masses, inertias and zero-pose frames with the Model's."""
    mj, _ = mujoco_compile_and_step(path)
    m = to_units(model, units)
    assert mj.nbody == len(m.links) + 1
    for lk in m.links:
        b = mj.body(lk.name)
        assert math.isclose(b.mass[0], lk.inertial.mass, rel_tol=1e-9), lk.name
        r = quat_to_matrix(b.iquat)
        tensor = r @ np.diag(b.inertia) @ r.T
        scale = np.abs(np.linalg.eigvalsh(lk.inertial.tensor)).max()
        assert np.abs(tensor - lk.inertial.tensor).max() <= 1e-9 * scale, lk.name
        assert np.linalg.norm(b.ipos - np.asarray(lk.inertial.com)) <= 1e-9 * m.extent(), lk.name
    data = mujoco.MjData(mj)
    mujoco.mj_forward(mj, data)
    zero = _world_poses(m)
    for lk in m.links:
        i = mj.body(lk.name).id
        assert np.linalg.norm(data.xpos[i] - np.asarray(zero[lk.name].xyz)) <= 1e-9 * m.extent(), lk.name
    return mj


def test_sample_insect_in_mm_g_compiles_steps_and_matches(insect, tmp_path, capfd):
    path = write_mjcf(insect, tmp_path / "insect.xml", MM_G)
    mj = _check_compiled(path, insect, MM_G)
    printed = capfd.readouterr()
    assert "warning" not in (printed.out + printed.err).lower()
    assert np.allclose(mj.opt.gravity, (0.0, 0.0, -9810.0))
    # The folder's marker (scan2sim.outputs) is hidden; the meshes are what a user sees.
    assert sorted(p.name for p in (tmp_path / "meshes").iterdir() if not p.name.startswith(".")) == \
        ["Abdomen.stl", "Head.stl", "Thorax.stl"]
    text = path.read_text()
    assert 'file="meshes/Thorax.stl"' in text and str(tmp_path) not in text


def test_si_export_of_a_big_animal_compiles_steps_and_matches(big_insect, tmp_path):
    path = write_mjcf(big_insect, tmp_path / "big.xml")
    mj = _check_compiled(path, big_insect, SI)
    assert np.allclose(mj.opt.gravity, (0.0, 0.0, -9.81))


def test_si_export_of_the_insect_is_refused_with_the_fix(insect, tmp_path):
    with pytest.raises(ModelError, match="mm-g") as e:
        write_mjcf(insect, tmp_path / "out" / "insect.xml")
    assert "LFCoxa" in str(e.value) or "Head" in str(e.value)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_joint_motion_matches_the_model(insect, tmp_path):
    """Several hinges in one body move the links as the Model's DoFs do."""
    path = write_mjcf(insect, tmp_path / "insect.xml", MM_G)
    mj = mujoco.MjModel.from_xml_path(str(path))
    rng = np.random.default_rng(1)
    q = {d.name: float(rng.uniform(-0.5, 0.5)) for d in insect.dofs}
    m = to_units(insect, MM_G)
    _assert_poses_close(_world_poses(m, q), _mujoco_poses(mj, _qpos(mj, q)), _scale(m))


@pytest.mark.parametrize("units", [MM_G, SI], ids=["mm-g", "si"])
def test_round_trip(insect, big_insect, tmp_path, units):
    model = insect if units == MM_G else big_insect
    back = read_mjcf(write_mjcf(model, tmp_path / "m.xml", units))
    assert_models_equal(model, back)
    assert back.name == model.name
    assert [j.name for j in back.joints] == [j.name for j in model.joints]
    assert [lk.name for lk in back.links] == [lk.name for lk in model.links]
    assert back.meta["source_units"] == units.name and back.meta["generator"] == model.meta["generator"]
    for lk, other in zip(model.links, back.links):
        assert [(v.name, v.material) for v in lk.visuals] == [(v.name, v.material) for v in other.visuals]
        assert [(c.name, c.friction) for c in lk.collisions] == [(c.name, c.friction) for c in other.collisions]


def _odd_model(tmp_path: Path) -> Model:
    """A tethered base, a rotated joint frame, a slide, primitives, clashing names."""
    def inertial(mass):
        return Inertial(mass, (0.01, -0.02, 0.03), (0.02 * mass, 0.03 * mass, 0.04 * mass, 0.001 * mass, 0.0, 0.0))

    red, other_red = Material("paint", (1, 0, 0, 1)), Material("paint", (0.5, 0, 0, 1))
    base = Link("base", Pose.from_rpy((0.1, 0.2, 0.3), (0.3, -0.2, 0.1)), inertial(2.0),
                [Visual("shape", Box((0.2, 0.1, 0.05)), Pose((0, 0, 0.01)), red)],
                [Collision("shape", Box((0.2, 0.1, 0.05)), Pose((0, 0, 0.01)))])
    arm = Link("arm", Pose.from_rpy((0.3, 0.2, 0.3), (0.0, 0.5, 0.0)), inertial(0.5),
               [Visual("shape", Cylinder(0.02, 0.3), Pose.from_rpy((0, 0, -0.15), (0.2, 0, 0)), other_red)],
               [Collision("shape", Sphere(0.03), friction=0.4)])
    tiny = tmp_path / "tiny.stl"
    trimesh.creation.icosphere(radius=1e-6).export(tiny)
    hand = Link("hand", Pose((0.3, 0.3, 0.1)), inertial(0.1), [Visual("speck", Mesh(str(tiny)))])
    joints = [
        Joint("tether", WORLD, "base", [Dof("tx", "slide", (1, 0, 0), effort=0.0),
                                        Dof("tz", "slide", (0, 0, 1), -0.1, 0.1),
                                        Dof("yaw", "hinge", (0, 0, 1), stiffness=1.5, spring_reference=0.2)],
              Pose.from_rpy((0.05, 0.0, 0.0), (0.0, 0.0, 0.4))),
        Joint("shoulder", "base", "arm", [Dof("sh1", axis=(1, 0, 0), lower=-1, upper=1, effort=3.0, velocity=4.0,
                                              damping=0.1, armature=0.01, friction=0.02),
                                          Dof("sh2", axis=(0, 1, 0), lower=0.3, upper=0.3),
                                          Dof("ext", "slide", (0, 0, 1), 0.0, 0.05)],
              Pose.from_rpy((0.0, 0.0, 0.02), (0.4, -0.3, 0.2))),
        Joint("wrist_weld", "arm", "hand", [], Pose.from_rpy((0.01, 0, 0), (0, 0, 0.1))),
    ]
    return Model("odd", [base, arm, hand], joints)


def test_tethered_rotated_frames_primitives_locked_dofs_and_name_clashes(tmp_path):
    model = _odd_model(tmp_path)
    path = write_mjcf(model, tmp_path / "odd.xml")
    mj = _check_compiled(path, model, SI)
    q = {"tx": 0.1, "tz": -0.05, "yaw": 0.3, "sh1": 0.4, "sh2": -0.7, "ext": 0.03}
    _assert_poses_close(_world_poses(model, q), _mujoco_poses(mj, _qpos(mj, q)), _scale(model))
    assert mj.njnt == 6 and mj.jnt_range[mj.joint("sh1").id].tolist() == [-1.0, 1.0]
    assert mj.jnt_actfrcrange[mj.joint("sh1").id].tolist() == [-3.0, 3.0]
    assert mj.dof_frictionloss[mj.joint("sh1").dofadr[0]] == 0.02
    assert mj.qpos_spring[mj.joint("yaw").qposadr[0]] == 0.2
    back = read_mjcf(path)
    assert_models_equal(model, back)
    assert back.joint("wrist_weld").pose == model.joint("wrist_weld").pose
    assert [v.material for v in back.link("arm").visuals] == [Material("paint", (0.5, 0, 0, 1))]
    assert back.link("arm").collisions[0].friction == 0.4 and back.link("base").collisions[0].friction is None
    assert back.dofs[4].velocity is None and back.joint("shoulder").dofs[0].velocity == 4.0
    # MuJoCo needs lower < upper and a non-empty force range: a locked DoF gets a sliver, effort 0 none.
    lo, hi = mj.jnt_range[mj.joint("sh2").id]
    assert lo < 0.3 < hi and hi - lo < 1e-8 and not mj.jnt_actfrclimited[mj.joint("tx").id]
    assert (back.dofs[4].lower, back.dofs[4].upper, back.dofs[0].effort) == (0.3, 0.3, 0.0)


def test_fixed_base(insect, tmp_path):
    fixed = copy.deepcopy(insect)
    fixed.joints.append(Joint("anchor", WORLD, "Thorax", [], Pose((0.0, 0.0, 1e-4))))
    path = write_mjcf(fixed, tmp_path / "fixed.xml", MM_G)
    mj = _check_compiled(path, fixed, MM_G)
    assert mj.nq == len(insect.dofs) and mj.body("Thorax").jntnum[0] == 0
    back = read_mjcf(path)
    assert back.base == "fixed" and back.joint("anchor").pose == Pose((0.0, 0.0, 1e-4))
    assert_models_equal(fixed, back)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(model=models())
def test_random_models_round_trip_and_compile(model, tmp_path):
    path = write_mjcf(model, tmp_path / "random.xml", MM_G, force=True)  # hypothesis rewrites it
    assert_models_equal(model, read_mjcf(path))
    mj = mujoco.MjModel.from_xml_path(str(path))
    m = to_units(model, MM_G)
    q = {}
    for k, d in enumerate(m.dofs):
        v = 0.1 * (k + 1) * (1.0 if d.type == "hinge" else 0.01)
        q[d.name] = float(np.clip(v, d.lower, d.upper)) if d.limited else v
    _assert_poses_close(_world_poses(m, q), _mujoco_poses(mj, _qpos(mj, q)), _scale(m), 1e-8)


def test_muscles_give_mujoco_the_model_fibre_and_tendon_lengths(insect, tmp_path):
    path = write_mjcf(insect, tmp_path / "insect.xml", MM_G)
    mj = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(mj)
    mujoco.mj_forward(mj, data)
    m = to_units(insect, MM_G)
    poses = _world_poses(m)
    for mu in m.muscles:
        a = mj.actuator(mu.name)
        f, l0, lt = mu.max_isometric_force, mu.optimal_fiber_length, mu.tendon_slack_length

        def gain(length):
            return mujoco.mju_muscleGain(length, 0.0, a.lengthrange, a.acc0[0], a.gainprm[:9])

        assert math.isclose(gain(lt + l0), -f, rel_tol=1e-9)          # optimal fibre length: peak force
        assert abs(gain(lt + 0.5 * l0)) <= 1e-12 * f                   # MuJoCo's lmin = 0.5 L0: no force
        assert -f < gain(lt + 0.8 * l0) < 0
        assert a.gainprm[6] == mu.max_contraction_velocity
        points = [poses[p.link].transform_point(p.position) for p in mu.points]
        length = sum(np.linalg.norm(b - c) for b, c in zip(points[1:], points[:-1]))
        assert math.isclose(data.ten_length[mj.tendon(mu.name).id], length, rel_tol=1e-9)
    back = read_mjcf(path)
    assert [(mu.name, mu.pennation_angle) for mu in back.muscles] == [(mu.name, 0.1) for mu in insect.muscles]


HAND = """<mujoco model="hand">
  <compiler angle="degree"/>
  <default>
    <joint damping="0.5" armature="0.01"/>
    <geom rgba="1 0 0 1" friction="0.7"/>
    <default class="leg">
      <joint axis="0 1 0" range="-30 60" stiffness="2"/>
      <geom type="capsule" size="0.02"/>
      <default class="tip">
        <joint damping="0.25"/>
      </default>
    </default>
  </default>
  <asset><material name="blue" rgba="0 0 1 1"/></asset>
  <worldbody>
    <light pos="0 0 3"/>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="torso" pos="0 0 0.5" euler="90 0 0">
      <freejoint name="root"/>
      <inertial pos="0.01 0 0" mass="2" diaginertia="0.3 0.2 0.1" quat="0.7071067811865476 0 0 0.7071067811865476"/>
      <geom name="torso_geom" type="box" size="0.1 0.05 0.02" material="blue" group="3" contype="1"/>
      <body name="thigh" pos="0.1 0 0" childclass="leg">
        <joint name="hip" pos="0 0 0.01"/>
        <inertial pos="0 0 -0.1" mass="0.5" diaginertia="0.01 0.01 0.001"/>
        <geom name="thigh_geom" fromto="0 0 0 0 0 -0.2"/>
        <body name="shin" pos="0 0 -0.2" axisangle="1 0 0 30">
          <joint name="knee" class="tip" ref="10"/>
          <inertial pos="0 0 -0.1" mass="0.25" fullinertia="0.004 0.004 0.0005 0.0001 0 0"/>
          <frame pos="0 0 -0.1" zaxis="1 0 0">
            <geom name="shin_geom" type="cylinder" size="0.015 0.1" contype="0" conaffinity="0"/>
          </frame>
          <body name="foot" pos="0 0 -0.2" xyaxes="0 1 0 -1 0 0">
            <inertial pos="0 0 0" mass="0.1" diaginertia="0.001 0.001 0.001"/>
            <geom name="foot_geom" type="sphere" size="0.03" contype="0" conaffinity="0" group="1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_hand_written_mjcf_reads_as_mujoco_compiles_it(tmp_path):
    path = tmp_path / "hand.xml"
    path.write_text(HAND)
    m = read_mjcf(path)
    s = math.sqrt(0.5)
    torso, thigh, shin, foot = (m.link(n) for n in ("torso", "thigh", "shin", "foot"))
    # By hand: euler 90 0 0 in degrees is a quarter turn about x.
    assert np.allclose(torso.pose.xyz, (0, 0, 0.5)) and np.allclose(torso.pose.quat, (s, s, 0, 0))
    assert m.base == "free" and [(e["parent"], e["tag"]) for e in m.meta["kept"]] == [("worldbody", "light"), ("worldbody", "geom")]
    # diaginertia 0.3 0.2 0.1 in a frame turned a quarter about z: x and y swap.
    assert np.allclose(torso.inertial.inertia, (0.2, 0.3, 0.1, 0, 0, 0)) and torso.inertial.com == (0.01, 0, 0)
    assert np.allclose(thigh.pose.xyz, (0.1, 0, 0.5))
    hip, knee = m.joint("hip"), m.joint("knee")
    (d,) = hip.dofs
    assert (d.type, d.axis, d.damping, d.armature, d.stiffness) == ("hinge", (0, 1, 0), 0.5, 0.01, 2.0)
    assert math.isclose(d.lower, -math.pi / 6) and math.isclose(d.upper, math.pi / 3)
    assert hip.pose.xyz == (0, 0, 0.01) and hip.parent == "torso"
    assert knee.dofs[0].damping == 0.25 and knee.dofs[0].stiffness == 2.0
    # ref 10: MuJoCo's body frame is at q = 10 deg, the Model's zero pose 10 deg back.
    assert np.allclose(knee.pose.rotation, axis_angle_matrix((0, 1, 0), math.radians(10)))
    assert np.allclose(shin.pose.rotation, thigh.pose.rotation @ axis_angle_matrix((1, 0, 0), math.radians(30))
                       @ axis_angle_matrix((0, 1, 0), math.radians(-10)))
    assert m.joint("foot_fixed").parent == "shin"
    assert np.allclose(shin.inertial.inertia, (0.004, 0.004, 0.0005, 0.0001, 0, 0))
    # fromto: a capsule 0.2 long, centred halfway, z along from - to (MuJoCo's choice); class friction and colour.
    (tc,), (tv,) = thigh.collisions, thigh.visuals
    assert tc.geometry.radius == 0.02 and math.isclose(tc.geometry.length, 0.2) and tc.friction == 0.7
    assert np.allclose(tc.pose.xyz, (0, 0, -0.1)) and np.allclose(tc.pose.quat, (1, 0, 0, 0))
    assert tv.material == Material("thigh_geom_material", (1, 0, 0, 1))
    (sv,) = shin.visuals
    assert not shin.collisions and isinstance(sv.geometry, Cylinder) and np.allclose(sv.geometry.length, 0.2)
    assert np.allclose(sv.pose.xyz, (0, 0, -0.1)) and np.allclose(sv.pose.quat, (s, 0, s, 0))
    assert not torso.visuals and torso.collisions[0].geometry.size == (0.2, 0.1, 0.04)
    assert np.allclose(foot.pose.rotation @ (1, 0, 0), shin.pose.rotation @ (0, 1, 0))

    mj = mujoco.MjModel.from_xml_path(str(path))
    _assert_poses_close({lk.name: lk.pose for lk in m.links}, _mujoco_poses(mj, _qpos(mj, {"hip": 0, "knee": 0})), 1.0)
    q = {"hip": 0.4, "knee": -0.3}
    _assert_poses_close(_world_poses(m, q), _mujoco_poses(mj, _qpos(mj, q)), 1.0)
    for lk in m.links:
        b = mj.body(lk.name)
        r = quat_to_matrix(b.iquat)
        assert np.allclose(r @ np.diag(b.inertia) @ r.T, lk.inertial.tensor, rtol=0, atol=1e-12)
    data = mujoco.MjData(mj)
    data.qpos[:] = _qpos(mj, {"hip": 0, "knee": 0})
    mujoco.mj_kinematics(mj, data)
    for lk in m.links:
        for g in (*lk.visuals, *lk.collisions):
            world = lk.pose @ g.pose
            gid = mj.geom(g.name).id
            assert np.allclose(data.geom_xpos[gid], world.xyz) and np.allclose(data.geom_xmat[gid].reshape(3, 3),
                                                                                world.rotation), g.name


def test_radian_compiler_and_eulerseq(tmp_path):
    path = tmp_path / "r.xml"
    path.write_text("""<mujoco><compiler angle="radian" eulerseq="ZYX"/><worldbody>
      <body name="a" euler="0.3 -0.2 0.5"><joint type="free"/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
        <body name="b" pos="1 0 0"><joint name="j" type="slide" axis="0 0 2" range="-1 2"/>
          <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body></body></worldbody></mujoco>""")
    m = read_mjcf(path)
    mj = mujoco.MjModel.from_xml_path(str(path))
    assert m.base == "free" and [j.name for j in m.joints] == ["j"]
    assert m.joint("j").dofs[0].lower == -1 and m.joint("j").dofs[0].axis == (0, 0, 1)
    _assert_poses_close({lk.name: lk.pose for lk in m.links}, _mujoco_poses(mj, mj.qpos0), 1.0)


def _refused(tmp_path: Path, text: str, *fragments: str, **kwargs) -> str:
    sub = tmp_path / "model"
    sub.mkdir(exist_ok=True)
    path = sub / "model.xml"
    path.write_text(text)
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(ModelError) as e:
        read_mjcf(path, **kwargs)
    assert sorted(tmp_path.rglob("*")) == before
    message = str(e.value)
    assert message.startswith(str(path)) and "\n" not in message
    for f in fragments:
        assert f in message, message
    return message


BODY = '<inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>'


def test_hostile_and_bad_input_is_refused_clearly(tmp_path):
    _refused(tmp_path, '<?xml version="1.0"?><!DOCTYPE m [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
                       "<mujoco><worldbody><body name='&x;'/></worldbody></mujoco>", "DOCTYPE")
    outside = tmp_path / "secret.stl"
    outside.write_text("solid x\nendsolid x\n")
    _refused(tmp_path, f'<mujoco><asset><mesh name="m" file="../../{tmp_path.name}/secret.stl"/></asset>'
                       f'<worldbody><body name="a">{BODY}<geom type="mesh" mesh="m"/></body></worldbody></mujoco>',
             "mesh 'm'", "leaves the model directory", "--allow-outside-paths")
    _refused(tmp_path, f'<mujoco><worldbody><body name="LFCoxa">{BODY}<joint name="x" type="ball"/>'
                       "</body></worldbody></mujoco>", "body 'LFCoxa' joint 'x'", "ball joints are not supported")
    _refused(tmp_path, f'<mujoco><worldbody><body name="a" pos="0 0 1,5">{BODY}</body></worldbody></mujoco>',
             "body 'a'", "pos='0 0 1,5'", "not a list of numbers")
    _refused(tmp_path, f'<mujoco><worldbody><body name="a">{BODY}<joint name="j" range="-1 nan"/>'
                       "</body></worldbody></mujoco>", "joint 'j'", "non-finite")
    _refused(tmp_path, '<mujoco><include file="other.xml"/></mujoco>', "other.xml", "does not exist")
    _refused(tmp_path, '<mujoco><include file="/etc/hostname"/></mujoco>', "include file='/etc/hostname'", "leaves")
    _refused(tmp_path, "<mujoco><worldbody><body name='a'>", "not well-formed")
    _refused(tmp_path, "<robot/>", "not <mujoco>")
    _refused(tmp_path, '<mujoco><worldbody><geom type="plane" size="1 1 1"/></worldbody></mujoco>', "holds no body")
    _refused(tmp_path, f'<mujoco><worldbody><body name="a">{BODY}<body name="b">{BODY}'
                       '<joint name="h1" axis="1 0 0"/><joint name="h2" pos="0 0 1" axis="0 1 0"/>'
                       "</body></body></worldbody></mujoco>", "joint 'h2'", "misses the pos of joint 'h1'")
    _refused(tmp_path, f'<mujoco><worldbody><body name="a">{BODY}<geom class="nope" size="1"/>'
                       "</body></worldbody></mujoco>", "class 'nope' is not defined")
    _refused(tmp_path, f'<mujoco><worldbody><body name="a">{BODY}<body name="b">{BODY}<freejoint/></body>'
                       "</body></worldbody></mujoco>", "body 'b'", "free joint")
    _refused(tmp_path, f'<mujoco><asset><mesh name="leg" file="fit.stl"/></asset><worldbody><body name="a">{BODY}'
                       '<geom type="capsule" mesh="leg"/></body></worldbody></mujoco>',
             "body 'a' geom", "fits a capsule to mesh 'leg'", "give the capsule its size")
    (tmp_path / "model").mkdir(exist_ok=True)
    (tmp_path / "model" / "open.stl").write_text("solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n"
                                                 "vertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid x\n")
    _refused(tmp_path, '<mujoco><asset><mesh name="m" file="open.stl"/></asset><worldbody><body name="a">'
                       '<geom type="mesh" mesh="m"/></body></worldbody></mujoco>', "body 'a' geom",
             "mesh 'm' is not a closed surface", "give the body an <inertial>")
    _refused(tmp_path, f'<mujoco><worldbody><body name="a">{BODY}<site name="s1"/><body name="b">{BODY}'
                       '<joint name="j"/><site name="s2"/></body></body></worldbody>'
                       '<tendon><spatial name="t"><site site="s1"/><site site="s2"/></spatial></tendon>'
                       '<actuator><muscle name="mu" tendon="t" force="1"/></actuator></mujoco>',
             "muscle 'mu'", "lengthrange")


GEOM_MASSES = """<mujoco>
  <compiler angle="radian"/>
  <default><default class="light"><geom density="300"/></default></default>
  <asset><mesh name="ell" file="ell.stl" scale="1 2 1"/><mesh name="hull" file="ell.stl" inertia="convex"/></asset>
  <worldbody>
    <body name="thorax" pos="0.1 0 0.2" euler="0.3 0 0.2">
      <freejoint/>
      <geom type="box" size="0.02 0.01 0.005" pos="0.01 0 0" quat="0.9 0.1 0.3 0.2"/>
      <geom type="sphere" size="0.008" pos="-0.02 0.01 0" class="light"/>
      <geom type="capsule" fromto="0 0 0 0.03 0.02 -0.01" size="0.003" mass="0.004"/>
      <geom type="box" size="1 1 1" group="4" contype="0" conaffinity="0" mass="0.5"/>
      <geom type="sphere" size="1" group="6"/>
      <body name="leg" pos="0.03 0.02 -0.01">
        <joint name="hip" axis="0 1 0" ref="0.4"/>
        <geom type="cylinder" size="0.002 0.01" pos="0 0 -0.01" euler="0.2 0.1 0"/>
        <geom type="capsule" size="0.0015 0.008" pos="0.005 0 -0.02"/>
      </body>
      <body name="abdomen" pos="-0.01 -0.02 0" quat="0.8 0.2 0.1 0.3">
        <joint name="petiole" axis="0 0 1"/>
        <geom type="mesh" mesh="ell" pos="0.002 0.001 0" euler="0.4 0.5 0.6" density="1100"/>
        <geom type="mesh" mesh="hull" pos="-0.01 0 0" mass="0.0002"/>
        <geom type="sphere" size="0.002" pos="0 0 0.004"/>
      </body>
      <body name="given" pos="-0.03 0 0">
        <joint name="neck" axis="1 0 0"/>
        <inertial pos="0 0 0.001" mass="0.002" diaginertia="1e-7 2e-7 2.5e-7"/>
        <geom type="sphere" size="0.01"/>
      </body>
    </body>
  </worldbody>
</mujoco>"""


@pytest.mark.parametrize("mode", ["auto", "true"])
def test_body_inertia_derived_from_geoms_as_mujoco_compiles_it(tmp_path, mode):
    """Bodies with mass on their geoms only (MuJoCo's inertiafromgeom): the same mass,
    centre of mass and principal moments as MuJoCo's compiler gives each body."""
    import mujoco

    # A closed L-shaped (not convex) mesh: MuJoCo integrates its solid, or its hull's.
    cells = np.zeros((3, 2, 1), bool)
    cells[:, 0, 0] = cells[0, 1, 0] = True
    ell = trimesh.voxel.VoxelGrid(cells).marching_cubes
    ell.apply_scale(0.004)
    ell.apply_translation((0.003, -0.002, 0.001))
    assert ell.is_watertight and not ell.is_convex
    ell.export(tmp_path / "ell.stl")
    path = tmp_path / "geoms.xml"
    path.write_text(GEOM_MASSES.replace("<compiler ", f'<compiler inertiafromgeom="{mode}" '))
    mj = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(mj)
    data.qpos[:] = 0.0  # the Model's zero pose: the hip's ref undone
    data.qpos[:7] = mj.qpos0[:7]
    mujoco.mj_kinematics(mj, data)
    m = read_mjcf(path)
    assert model_problems(m) == []
    for lk in m.links:
        b = mj.body(lk.name).id
        i = lk.inertial
        assert i.mass == pytest.approx(mj.body_mass[b], rel=1e-12), lk.name
        assert np.allclose(lk.pose.transform_point(i.com), data.xipos[b], atol=1e-12), lk.name
        assert np.allclose(sorted(np.linalg.eigvalsh(i.tensor)), sorted(mj.body_inertia[b]), rtol=1e-9, atol=0), lk.name
    given = m.link("given").inertial
    if mode == "auto":  # an <inertial> wins over the geoms
        assert given.mass == pytest.approx(0.002)
    else:
        assert given.mass == pytest.approx(1000 * 4 / 3 * math.pi * 0.01 ** 3)


def test_boundmass_and_boundinertia_raise_every_body_as_mujoco_does(tmp_path):
    import mujoco

    path = tmp_path / "bound.xml"
    path.write_text('<mujoco><compiler boundmass="0.5" boundinertia="0.02" inertiafromgeom="auto"/><worldbody>'
                    '<body name="light"><freejoint/>'
                    '<inertial pos="0 0 0.1" mass="0.1" fullinertia="0.01 0.03 0.05 0.001 0 0"/>'
                    '<body name="bare" pos="0 0 1"><joint name="j"/></body>'
                    '<body name="ball" pos="1 0 0"><joint name="k"/><geom type="sphere" size="0.1"/></body>'
                    '</body></worldbody></mujoco>')
    mj = mujoco.MjModel.from_xml_path(str(path))
    m = read_mjcf(path)
    for lk in m.links:
        b = mj.body(lk.name).id
        assert lk.inertial.mass == pytest.approx(mj.body_mass[b], rel=1e-12), lk.name
        assert np.allclose(sorted(np.linalg.eigvalsh(lk.inertial.tensor)), sorted(mj.body_inertia[b]),
                           rtol=1e-9, atol=1e-15), lk.name
    assert m.link("bare").inertial.mass == 0.5 and m.link("ball").inertial.mass > 4


def test_outside_mesh_allowed_when_asked(tmp_path):
    (tmp_path / "shared").mkdir()
    (tmp_path / "shared" / "m.stl").write_text("solid x\nendsolid x\n")
    (tmp_path / "model").mkdir()
    path = tmp_path / "model" / "model.xml"
    path.write_text(f'<mujoco><compiler meshdir="../shared"/><asset><mesh file="m.stl" scale="2 2 2"/></asset>'
                    f'<worldbody><body name="a">{BODY}<geom type="mesh" mesh="m"/></body></worldbody></mujoco>')
    with pytest.raises(ModelError, match="leaves the model directory"):
        read_mjcf(path)
    m = read_mjcf(path, allow_outside_paths=True)
    g = m.link("a").visuals[0].geometry
    assert Path(g.path) == (tmp_path / "shared" / "m.stl").resolve() and g.scale == (2, 2, 2)
    assert read_mjcf(path, model_dir=tmp_path).link("a").collisions[0].geometry.path == g.path


def test_invalid_model_is_refused_and_nothing_written(insect, tmp_path):
    bad = copy.deepcopy(insect)
    bad.link("Head").inertial = Inertial(-1.0, (0, 0, 0), (1, 1, 1, 0, 0, 0))
    with pytest.raises(ModelError, match="mass"):
        write_mjcf(bad, tmp_path / "out" / "bad.xml", MM_G)
    assert not any(p.is_file() for p in (tmp_path / "out").rglob("*"))


def test_units_override_and_file_units(insect, tmp_path):
    path = write_mjcf(insect, tmp_path / "insect.xml", MM_G)
    as_si = read_mjcf(path, units=SI)
    assert math.isclose(as_si.link("Head").inertial.mass, insect.link("Head").inertial.mass * 1e3, rel_tol=1e-12)
    assert read_mjcf(path, units=MM_G).meta["source_units"] == "mm-g"


def test_settotalmass_scales_masses_and_inertias_as_mujoco_does(tmp_path):
    import mujoco
    path = tmp_path / "m.xml"
    path.write_text("""<mujoco><compiler settotalmass="14" inertiafromgeom="true"/>
  <worldbody><body name="a"><freejoint/><geom type="box" size="0.1 0.2 0.3" density="500"/>
    <body name="b" pos="0.5 0 0"><joint axis="0 1 0"/><geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.05"/></body>
  </body></worldbody></mujoco>""")
    m = read_mjcf(path)
    compiled = mujoco.MjModel.from_xml_path(str(path))
    for name in ("a", "b"):
        lk, body = m.link(name), compiled.body(name)
        assert lk.inertial.mass == pytest.approx(float(body.mass[0]), rel=1e-12)
        assert np.allclose(np.sort(np.linalg.eigvalsh(lk.inertial.tensor)), np.sort(body.inertia), rtol=1e-9)
    assert m.total_mass() == pytest.approx(14.0, rel=1e-12)


def test_include_inserts_the_files_mujoco_way(tmp_path):
    import mujoco
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "legs.xml").write_text(
        '<mujoco><body name="leg" pos="0.2 0 0"><joint name="hip" axis="0 1 0"/>'
        '<geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.03" mass="0.5"/></body></mujoco>')
    (tmp_path / "parts" / "look.xml").write_text('<mujoco><visual><map force="0.2"/></visual></mujoco>')
    main = tmp_path / "main.xml"
    main.write_text('<mujoco><include file="parts/look.xml"/><worldbody><body name="torso"><freejoint/>'
                    '<geom type="sphere" size="0.1" mass="1"/><include file="parts/legs.xml"/></body></worldbody>'
                    '</mujoco>')
    m = read_mjcf(main)
    compiled = mujoco.MjModel.from_xml_path(str(main))
    assert [lk.name for lk in m.links] == ["torso", "leg"]
    assert m.link("leg").inertial.mass == pytest.approx(float(compiled.body("leg").mass[0]))
    assert [e["tag"] for e in m.meta["kept"]] == ["visual"]
    main.write_text(main.read_text().replace('<include file="parts/look.xml"/>',
                                             '<include file="parts/look.xml"/><include file="parts/look.xml"/>'))
    with pytest.raises(ModelError, match="included a second time"):
        read_mjcf(main)
    (tmp_path / "parts" / "look.xml").write_text("<robot/>")
    with pytest.raises(ModelError, match="holds <robot>, not <mujoco>"):
        read_mjcf(main)


def test_several_top_level_bodies_read_as_mujoco_treats_them(tmp_path):
    """A welded arm, a target moved by two slides from the world and a free ball: each a
    tree of its own, as MuJoCo compiles them; written back, the same bodies and motion."""
    import mujoco
    import warnings
    from scan2sim.exporters.formats import write_model
    path = tmp_path / "scene.xml"
    path.write_text("""<mujoco><option timestep="0.002"/><worldbody>
  <body name="arm" pos="0 0 0.1"><geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01" mass="0.2"/>
    <body name="fore" pos="0.1 0 0"><joint name="elbow" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01" mass="0.1"/></body></body>
  <body name="target" pos="0.1 0.1 0.01"><joint name="tx" type="slide" axis="1 0 0"/>
    <joint name="ty" type="slide" axis="0 1 0"/><geom type="sphere" size="0.01" mass="0.01"/></body>
  <body name="ball" pos="0 0 0.5"><freejoint/><geom type="sphere" size="0.02" mass="0.05"/></body>
</worldbody><actuator><motor joint="elbow"/></actuator></mujoco>""")
    m = read_mjcf(path)
    assert [r.name for r in m.roots] == ["arm", "target", "ball"] and m.root.name == "arm" and m.base == "fixed"
    assert [(j.name, j.parent, j.child) for j in m.joints if j.parent == "world"] == [
        ("arm_fixed", "world", "arm"), ("ty", "world", "target")]
    assert [lk.name for lk in m.topological_links()] == ["arm", "fore", "target", "ball"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = write_model(m, tmp_path / "out" / "scene.xml")
    a, b = mujoco.MjModel.from_xml_path(str(path)), mujoco.MjModel.from_xml_path(str(out))
    assert [b.body(i).name for i in range(b.nbody)] == [a.body(i).name for i in range(a.nbody)]
    assert (b.nq, b.nv, b.nu) == (a.nq, a.nv, a.nu)
    da, db = mujoco.MjData(a), mujoco.MjData(b)
    da.ctrl[:] = db.ctrl[:] = 0.01
    for _ in range(300):
        mujoco.mj_step(a, da)
        mujoco.mj_step(b, db)
    assert np.abs(da.qpos - db.qpos).max() < 1e-9
    sdf = write_model(m, tmp_path / "sdf" / "scene.sdf")  # SDF lists links flat: several trees are fine
    assert [r.name for r in read_sdf(sdf).roots] == ["arm", "target", "ball"]
    with pytest.raises(ModelError, match="URDF holds one tree of links.*3 top-level bodies, 1 of them free"):
        write_model(m, tmp_path / "urdf" / "scene.urdf")


def test_joint_refs_start_the_model_where_mujoco_starts_it(tmp_path):
    """MuJoCo starts each joint at its ref (qpos0); the Model keeps it as the DoF's
    default, and the writer writes it back as ref with the bodies where qpos0 puts them."""
    import mujoco
    from scan2sim.exporters.formats import write_model
    path = tmp_path / "r.xml"
    path.write_text("""<mujoco><worldbody><body name="base" pos="0 0 0.5">
  <geom type="box" size="0.05 0.05 0.05" mass="1"/>
  <body name="arm" pos="0.1 0 0"><joint name="shoulder" axis="0 1 0" ref="30" range="-90 90"/>
    <joint name="twist" axis="1 0 0" ref="-20"/>
    <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02" mass="0.3"/>
    <body name="slider" pos="0.2 0 0"><joint name="ext" type="slide" axis="1 0 0" ref="0.05"/>
      <geom type="sphere" size="0.03" mass="0.1"/></body></body>
</body></worldbody></mujoco>""")
    m = read_mjcf(path)
    assert {d.name: d.default for d in m.dofs} == pytest.approx(
        {"shoulder": math.radians(30), "twist": math.radians(-20), "ext": 0.05})
    out = write_model(m, tmp_path / "out" / "r.xml")
    a, b = mujoco.MjModel.from_xml_path(str(path)), mujoco.MjModel.from_xml_path(str(out))
    assert np.allclose(a.qpos0, b.qpos0)
    da, db = mujoco.MjData(a), mujoco.MjData(b)
    mujoco.mj_forward(a, da)
    mujoco.mj_forward(b, db)
    assert np.abs(da.xpos - db.xpos).max() < 1e-12 and np.abs(da.xquat - db.xquat).max() < 1e-12
    for _ in range(300):
        mujoco.mj_step(a, da)
        mujoco.mj_step(b, db)
    assert np.abs(da.qpos - db.qpos).max() < 1e-9


def test_fusestatic_fuses_jointless_bodies_as_mujoco_compiles_them(tmp_path):
    """A jointless body joins its parent (its own inertial or geoms added, its sites,
    lights and children moved along), a top-level one the world, and a body that a
    sensor names stays, as MuJoCo's compiler does with fusestatic."""
    import mujoco
    from scan2sim.exporters.formats import write_model
    path = tmp_path / "f.xml"
    path.write_text("""<mujoco><compiler fusestatic="true"/><worldbody>
<body name="top" pos="0 0 0.3"><geom size="0.1" mass="1"/><camera name="c" pos="0 0 1"/>
  <body name="arm" pos="0.2 0 0"><joint name="j0" axis="0 0 1"/>
    <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02" mass="0.3"/></body></body>
<body name="a" pos="0 0 1"><freejoint/><geom size="0.1" mass="1"/>
  <body name="s1" pos="0.2 0 0" euler="0 0 30"><geom size="0.05" mass="0.5" pos="0.01 0 0"/>
    <inertial pos="0 0.01 0" mass="0.7" diaginertia="0.001 0.002 0.003"/></body>
  <body name="s2" pos="-0.2 0 0"><geom size="0.05" mass="0.5"/><site name="t" pos="0 0 0.05"/><light name="l"/></body>
  <body name="s3" pos="0 0.2 0"><geom size="0.05" mass="0.5"/>
    <body name="m" pos="0 0.1 0"><joint axis="0 0 1"/><geom size="0.05" mass="0.5"/></body></body>
  <body name="s4" pos="0 -0.2 0"><geom size="0.05" mass="0.5"/></body>
</body></worldbody>
<sensor><framepos objtype="site" objname="t"/><framepos objtype="body" objname="s4"/></sensor></mujoco>""")
    m = read_mjcf(path)
    compiled = mujoco.MjModel.from_xml_path(str(path))
    assert [lk.name for lk in m.links] == [compiled.body(i).name for i in range(1, compiled.nbody)]
    for lk in m.links:
        body = compiled.body(lk.name)
        assert lk.inertial.mass == pytest.approx(float(body.mass[0]), rel=1e-12)
        assert np.allclose(np.sort(np.linalg.eigvalsh(lk.inertial.tensor)), np.sort(body.inertia), rtol=1e-9)
    # The fused top body's child hangs from the world by its hinge; the free body is a tree of its own.
    assert [r.name for r in m.roots] == ["arm", "a"] and m.base == "tethered" and m.parent_joint("a") is None
    out = write_model(m, tmp_path / "out" / "f.xml")
    again = mujoco.MjModel.from_xml_path(str(out))
    assert again.nbody == compiled.nbody and again.nsite == compiled.nsite and again.nlight == compiled.nlight
    assert again.ncam == compiled.ncam and again.nsensor == compiled.nsensor
