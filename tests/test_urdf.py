"""URDF writer and reader: real check_urdf (urdfdom) and PyBullet on what we write,
exact round trips, a hand-written foreign URDF, and hostile files."""

from __future__ import annotations

import dataclasses
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pybullet
import pybullet_data
import pytest
from lxml import etree

from scan2sim.exporters.checks import check_model, model_problems
from scan2sim.exporters.formats import read_model, write_model
from scan2sim.exporters.model import (WORLD, Box, Capsule, Collision, Cylinder, Dof, Inertial, Joint, Material,
                                      Mesh, Model, ModelError, Sphere, Visual)
from scan2sim.exporters.sidecar import sidecar_path
from scan2sim.exporters.transforms import Pose, axis_angle_matrix
from scan2sim.exporters.units import MM_G, SI, to_units
from scan2sim.exporters.urdf import read_urdf, write_urdf

from modelcompare import assert_models_equal

CHECK_URDF = shutil.which("check_urdf") or "/usr/bin/check_urdf"
UNITS = [SI, MM_G]
RTOL = 1e-9


def _rot(axis, angle) -> Pose:
    return Pose.from_matrix(np.block([[axis_angle_matrix(axis, angle), np.zeros((3, 1))], [np.zeros((1, 3)), 1.0]]))


def variant(model: Model, base: str) -> Model:
    """The sample (conftest.py) with what it lacks: joint frames that differ from link frames
    (rotated and offset), a full inertia tensor, every geometry kind, non-uniform mesh
    scale, unlimited hinges and slides, missing effort/velocity, and a fixed or
    tethered base."""
    m = dataclasses.replace(model, links=[dataclasses.replace(lk) for lk in model.links],
                            joints=[dataclasses.replace(j, dofs=[dataclasses.replace(d) for d in j.dofs])
                                    for j in model.joints])
    for k, j in enumerate(m.joints):
        j.pose = Pose((1e-5 * (k % 3), -2e-5, 3e-5 * (k % 2)), _rot((1, 2 - k % 3, 0.5), 0.3 + 0.1 * k).quat)
    thorax, head, abdomen = m.link("Thorax"), m.link("Head"), m.link("Abdomen")
    thorax.inertial = thorax.inertial.rotated(_rot((1, 1, 0), 0.4).rotation)
    mesh = thorax.visuals[0].geometry
    thorax.visuals = [Visual("Thorax_visual", Mesh(mesh.path, (1.0, 1.1, 0.9)), _rot((0, 0, 1), 0.2),
                             Material("cuticle", (0.5, 0.3, 0.2, 0.9))),
                      Visual("Thorax_marker", Cylinder(2e-5, 1e-4), Pose((0, 0, 2e-4), _rot((1, 0, 0), 0.7).quat))]
    head.visuals = [Visual("Head_box", Box((1e-4, 2e-4, 3e-4)), Pose((1e-5, 0, 0)))]
    abdomen.collisions = [Collision("Abdomen_ball", Sphere(2e-4), Pose((-3e-4, 0, 0)), friction=0.4),
                          Collision("Abdomen_tip", Capsule(5e-5, 1e-4), Pose((-6e-4, 0, 0)), friction=None)]
    neck = m.joint("Neck")
    neck.dofs[0] = dataclasses.replace(neck.dofs[0], lower=None, upper=None, effort=None, stiffness=2e-9,
                                       spring_reference=0.1)
    neck.dofs[1] = dataclasses.replace(neck.dofs[1], velocity=None, armature=3e-13)
    if base == "fixed":
        m.joints.append(Joint("anchor", WORLD, "Thorax", [], Pose((1e-4, 0, -2e-4), _rot((0, 1, 0), 0.2).quat)))
    elif base == "tethered":
        m.joints.insert(0, Joint("tether", WORLD, "Thorax", [
            Dof("tether_x", "slide", (1, 0, 0), damping=1e-7),
            Dof("tether_z", "slide", (0, 0, 1), -1e-3, 1e-3, effort=1e-3, velocity=0.1),
            Dof("tether_pitch", "hinge", (0, 1, 0), velocity=5.0)], Pose((0, 0, 1e-4))))
    return check_model(m)


# --- comparing models --------------------------------------------------------------------------------------


def _close(a, b, where: str, atol: float) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, f"{where}: {a} vs {b}"
    assert np.allclose(a, b, rtol=RTOL, atol=atol), f"{where}: {a.tolist()} != {b.tolist()}"


def _pose(a: Pose, b: Pose, where: str, length: float) -> None:
    _close(a.xyz, b.xyz, f"{where}.xyz", RTOL * length)
    _close(a.rotation, b.rotation, f"{where}.rotation", RTOL)


def assert_same_model(expected: Model, actual: Model) -> None:
    """The lead's field-by-field comparison, plus what it leaves out: the order and
    names of links, joints and shapes, materials and collision friction."""
    assert_models_equal(expected, actual, rtol=RTOL)
    assert expected.name == actual.name
    assert [lk.name for lk in expected.links] == [lk.name for lk in actual.links]
    assert [(j.name, j.parent, j.child) for j in expected.joints] == [(j.name, j.parent, j.child)
                                                                     for j in actual.joints]
    for e, a in zip(expected.links, actual.links):
        assert [(v.name, v.material) for v in e.visuals] == [(v.name, v.material) for v in a.visuals], e.name
        assert [(c.name, c.friction) for c in e.collisions] == [(c.name, c.friction) for c in a.collisions], e.name
    for e, a in zip(expected.joints, actual.joints):
        for x, y in zip(e.dofs, a.dofs):
            for f in ("lower", "upper", "effort", "velocity"):
                assert (getattr(x, f) is None) == (getattr(y, f) is None), f"{x.name}.{f}"


# --- what we write, checked by real tools ------------------------------------------------------------------


@pytest.mark.parametrize("units", UNITS, ids=lambda u: u.name)
@pytest.mark.parametrize("base", ["free", "fixed", "tethered"])
def test_check_urdf_accepts(sample, tmp_path, units, base):
    path = write_urdf(variant(sample, base) if base != "free" else sample, tmp_path / "insect.urdf", units)
    run = subprocess.run([CHECK_URDF, str(path)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "Successfully Parsed XML" in run.stdout
    root = "world" if base != "free" else "Thorax"
    assert f"root Link: {root}" in run.stdout


def _file_masses(path: Path) -> dict[str, float]:
    tree = etree.parse(str(path))
    return {lk.get("name"): float(lk.find("inertial/mass").get("value"))
            for lk in tree.getroot().findall("link") if lk.find("inertial") is not None}


def _pb_pose(position, xyzw) -> Pose:
    return Pose(position, (xyzw[3], *xyzw[:3]))


def _load(client, path: Path, place: Pose) -> tuple[int, dict[str, int]]:
    body = pybullet.loadURDF(str(path), basePosition=place.xyz, baseOrientation=(*place.quat[1:], place.quat[0]),
                             flags=pybullet.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
    names = {pybullet.getBodyInfo(body, physicsClientId=client)[0].decode(): -1}
    for i in range(pybullet.getNumJoints(body, physicsClientId=client)):
        names[pybullet.getJointInfo(body, i, physicsClientId=client)[12].decode()] = i
    return body, names


@pytest.mark.parametrize("units", UNITS, ids=lambda u: u.name)
@pytest.mark.parametrize("base", ["free", "fixed", "tethered"])
def test_pybullet_loads_the_model_where_it_is(sample, tmp_path, units, base):
    model = variant(sample, base) if base != "free" else sample
    path = write_urdf(model, tmp_path / "insect.urdf", units)
    m = to_units(model, units)
    masses = _file_masses(path)
    client = pybullet.connect(pybullet.DIRECT)
    try:
        # A free base: place the root link frame at the root's model pose (docs/urdf.md).
        body, index = _load(client, path, m.root.pose if base == "free" else Pose())
        assert set(index) >= {lk.name for lk in m.links}
        length = m.extent()
        for lk in m.links:
            i = index[lk.name]
            mass, friction = pybullet.getDynamicsInfo(body, i, physicsClientId=client)[:2]
            assert mass == masses[lk.name] == pytest.approx(lk.inertial.mass, rel=1e-15)
            frictions = {c.friction for c in lk.collisions}
            if len(frictions) == 1 and None not in frictions:
                assert friction == frictions.pop(), lk.name
            j = m.parent_joint(lk.name)
            urdf_frame = lk.pose @ j.pose if j else lk.pose
            if i == -1:
                com = _pb_pose(*pybullet.getBasePositionAndOrientation(body, physicsClientId=client))
                local = _pb_pose(*pybullet.getDynamicsInfo(body, -1, physicsClientId=client)[3:5])
            else:
                s = pybullet.getLinkState(body, i, computeForwardKinematics=1, physicsClientId=client)
                com, local = _pb_pose(s[0], s[1]), _pb_pose(s[2], s[3])
                # PyBullet reports the link frame itself in single precision only.
                assert np.allclose(s[4], urdf_frame.xyz, rtol=0, atol=1e-6 * length)
            _close(com.xyz, lk.pose.transform_point(lk.inertial.com), f"{lk.name} COM", RTOL * length)
            frame = com @ local.inverse()
            _pose(frame, urdf_frame, f"{lk.name} URDF frame", length)
            _pose(frame @ j.pose.inverse() if j else frame, lk.pose, f"{lk.name} link frame", length)
            principal = np.sort(pybullet.getDynamicsInfo(body, i, physicsClientId=client)[2])
            eig = np.linalg.eigvalsh(lk.inertial.tensor)
            assert np.allclose(principal, eig, rtol=1e-9, atol=1e-9 * eig.max()), lk.name
    finally:
        pybullet.disconnect(client)


@pytest.mark.parametrize("units", UNITS, ids=lambda u: u.name)
@pytest.mark.parametrize("base", ["free", "fixed", "tethered"])
def test_pybullet_steps_on_the_ground(sample, tmp_path, units, base):
    model = variant(sample, base) if base != "free" else sample
    path = write_urdf(model, tmp_path / "insect.urdf", units)
    m = to_units(model, units)
    client = pybullet.connect(pybullet.DIRECT)
    try:
        pybullet.setGravity(0, 0, -9.81 * units.length, physicsClientId=client)
        # NeuroMechFly's time step; at PyBullet's default 1/240 s a 3 mm body is unstable.
        pybullet.setTimeStep(5e-4, physicsClientId=client)
        pybullet.loadURDF(str(Path(pybullet_data.getDataPath()) / "plane.urdf"), globalScaling=units.length,
                          physicsClientId=client)
        body, index = _load(client, path, m.root.pose if base == "free" else Pose())
        n = len(index) - 1
        pybullet.setJointMotorControlArray(body, list(range(n)), pybullet.VELOCITY_CONTROL, forces=[0.0] * n,
                                           physicsClientId=client)
        for _ in range(1000):
            pybullet.stepSimulation(physicsClientId=client)
        states = {name: pybullet.getLinkState(body, i, physicsClientId=client)[0] if i >= 0 else
                  pybullet.getBasePositionAndOrientation(body, physicsClientId=client)[0]
                  for name, i in index.items()}
        assert np.isfinite(list(states.values())).all()
        thorax = np.asarray(states["Thorax"])
        start = m.link("Thorax").pose.transform_point(m.link("Thorax").inertial.com)
        if base == "fixed":
            # the world link made a fixed base: the thorax has not moved at all
            assert np.allclose(thorax, start, rtol=0, atol=1e-12 * m.extent())
        elif units == MM_G and base == "free":
            # In mm and g the insect stands where it was put (in SI PyBullet's contact
            # tolerances are too coarse for a 3 mm body, which is why mm-g exists).
            assert np.linalg.norm((thorax - start)[:2]) < 0.5 * m.extent()
            assert 0 < thorax[2] < 3 * start[2]
    finally:
        pybullet.disconnect(client)


# --- round trips -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("units", UNITS, ids=lambda u: u.name)
@pytest.mark.parametrize("base", ["free", "fixed", "tethered"])
def test_round_trip(sample, tmp_path, units, base):
    model = variant(sample, base) if base != "free" else sample
    path = write_urdf(model, tmp_path / "out" / "insect.urdf", units)
    back = read_urdf(path)
    assert back.base == model.base
    assert back.meta["source_units"] == units.name
    assert_same_model(model, back)
    assert all(Path(p).parent == (tmp_path / "out" / "meshes").resolve() for p in back.mesh_paths())
    check_model(back)


def test_formats_dispatch_to_urdf(sample, tmp_path):
    path = write_model(sample, tmp_path / "insect.urdf", units=MM_G)
    assert_same_model(sample, read_model(path))


def test_file_layout_and_conventions(sample, tmp_path):
    model = variant(sample, "free")
    path = write_urdf(model, tmp_path / "insect.urdf")
    root = etree.parse(str(path)).getroot()
    ns = "{urn:scan2sim:model:1}"
    assert root.find(f"{ns}meta") is not None and root.find(f"{ns}root_pose") is not None
    assert root.find("link[@name='world']") is None
    joint_types = {j.get("name"): j.get("type") for j in root.findall("joint")}
    assert joint_types["joint_Head_yaw"] == "continuous" and joint_types["joint_Head"] == "revolute"
    assert joint_types["joint_Abdomen"] == "fixed"
    mesh = root.find("link[@name='Thorax']/visual/geometry/mesh")
    assert mesh.get("filename") == "meshes/Thorax.stl" and mesh.get("scale") == "1.0 1.1 0.9"
    assert (tmp_path / "meshes" / "Thorax.stl").is_file()
    leg = root.find("link[@name='LFTibia']/collision")
    cyl = leg.find("geometry/cylinder")
    cap = model.link("LFTibia").collisions[0].geometry
    assert float(cyl.get("length")) == pytest.approx(cap.length + 2 * cap.radius, rel=1e-15)
    assert leg.find(f"{ns}capsule") is not None
    assert root.find("joint[@name='joint_Head']/limit").get("velocity") == "1e+16"
    inertial = root.find("link[@name='Head']/inertial/origin")
    assert inertial.get("rpy") == "0.0 0.0 0.0"
    assert sidecar_path(path).is_file()


def test_stale_muscle_file_is_removed(sample, tmp_path):
    path = write_urdf(sample, tmp_path / "insect.urdf")
    assert sidecar_path(path).is_file()
    write_urdf(dataclasses.replace(sample, muscles=[]), path, force=True)
    assert not sidecar_path(path).exists()
    assert read_urdf(path).muscles == []


def test_clashing_urdf_joint_names_are_refused(sample, tmp_path):
    m = dataclasses.replace(sample, joints=list(sample.joints))
    m.joints[1] = dataclasses.replace(m.joints[1], name="joint_Head")  # the fixed Abdomen joint
    with pytest.raises(ModelError, match="two URDF joints would be named 'joint_Head'"):
        write_urdf(m, tmp_path / "out" / "x.urdf")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_invalid_model_writes_nothing(sample, tmp_path):
    m = dataclasses.replace(sample, links=list(sample.links))
    m.links[1] = dataclasses.replace(m.links[1], inertial=Inertial(0.0, (0, 0, 0), (1e-15, 1e-15, 1e-15, 0, 0, 0)))
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(ModelError, match="mass"):
        write_urdf(m, out / "x.urdf")
    assert list(out.iterdir()) == []


# --- a foreign URDF ----------------------------------------------------------------------------------------

FOREIGN = """<?xml version="1.0"?>
<robot name="arm">
  <material name="red"><color rgba="1 0 0 1"/></material>
  <link name="world"/>
  <link name="base">
    <inertial>
      <origin xyz="0 0 0.05"/>
      <mass value="2.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <geometry><mesh filename="package://armpkg/meshes/part.stl" scale="0.001 0.001 0.001"/></geometry>
      <material name="red"/>
    </visual>
    <collision><geometry><box size="0.1 0.2 0.3"/></geometry></collision>
    <contact><lateral_friction value="0.7"/></contact>
  </link>
  <link name="upper">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 1.5707963267948966"/>
      <mass value="1.0"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.02"/>
    </inertial>
    <collision><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.02" length="0.4"/></geometry></collision>
  </link>
  <link name="forearm">
    <inertial><mass value="0.5"/><inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.001"/></inertial>
  </link>
  <link name="wrist_gimbal"/>
  <link name="hand">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><geometry><sphere radius="0.03"/></geometry><material name="skin"><color rgba="0.9 0.8 0.7 1"/></material></visual>
  </link>
  <link name="slider">
    <inertial><mass value="0.2"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>
  </link>
  <joint name="mount" type="fixed">
    <parent link="world"/><child link="base"/>
    <origin xyz="0.5 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <joint name="shoulder" type="continuous">
    <parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.1" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <dynamics damping="0.5" friction="0.1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper"/><child link="forearm"/>
    <origin xyz="0 0 0.4"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="0.25" effort="30" velocity="3"/>
  </joint>
  <joint name="wrist_pitch" type="revolute">
    <parent link="forearm"/><child link="wrist_gimbal"/>
    <origin xyz="0 0 0.3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="5" velocity="2"/>
  </joint>
  <joint name="wrist_roll" type="revolute">
    <parent link="wrist_gimbal"/><child link="hand"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="5" velocity="2"/>
  </joint>
  <joint name="rail" type="prismatic">
    <parent link="base"/><child link="slider"/>
    <origin xyz="0 0.1 0" rpy="0 0.5 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.2" effort="100" velocity="0.5"/>
  </joint>
  <gazebo reference="base"><material>Gazebo/Red</material></gazebo>
  <transmission name="t"><type>transmission_interface/SimpleTransmission</type></transmission>
</robot>
"""


def _rx(a):
    return axis_angle_matrix((1, 0, 0), a)


def _rz(a):
    return axis_angle_matrix((0, 0, 1), a)


@pytest.fixture
def armpkg(tmp_path) -> Path:
    """A ROS package layout: armpkg/urdf/arm.urdf, armpkg/meshes/part.stl."""
    (tmp_path / "armpkg" / "urdf").mkdir(parents=True)
    (tmp_path / "armpkg" / "meshes").mkdir()
    shutil.copyfile(Path(pybullet_data.getDataPath()) / "cube.obj", tmp_path / "armpkg" / "meshes" / "part.stl")
    path = tmp_path / "armpkg" / "urdf" / "arm.urdf"
    path.write_text(FOREIGN)
    return path


def test_foreign_urdf_reads_with_correct_numbers(armpkg):
    pkg = armpkg.parent.parent
    m = read_urdf(armpkg, model_dir=pkg)
    assert m.name == "arm" and m.base == "fixed" and m.meta["source_units"] == "si"
    assert [lk.name for lk in m.links] == ["base", "upper", "forearm", "hand", "slider"]  # gimbal folded away
    assert [j.name for j in m.joints] == ["mount", "shoulder", "elbow", "wrist_roll", "rail"]
    assert all(j.pose.is_identity() for j in m.joints)

    base_pose = np.eye(4)
    base_pose[:3, :3], base_pose[:3, 3] = _rz(math.pi), (0.5, 0, 0)
    assert np.allclose(m.link("base").pose.matrix, base_pose, atol=1e-15)
    base = m.link("base")
    assert base.inertial.mass == 2.0 and base.inertial.com == (0.0, 0.0, 0.05)
    assert base.inertial.inertia == (0.02, 0.02, 0.01, 0.0, 0.0, 0.0)
    vis = base.visuals[0]
    assert Path(vis.geometry.path) == (pkg / "meshes" / "part.stl").resolve()
    assert vis.geometry.scale == (0.001, 0.001, 0.001)
    assert vis.material == Material("red", (1.0, 0.0, 0.0, 1.0))
    assert base.collisions[0].geometry == Box((0.1, 0.2, 0.3)) and base.collisions[0].friction == 0.7

    upper = m.link("upper")
    r_upper = _rz(math.pi) @ _rx(math.pi / 2)
    assert np.allclose(upper.pose.rotation, r_upper, atol=1e-15)
    assert np.allclose(upper.pose.xyz, (0.5, 0, 0.1), atol=1e-15)
    # The inertial frame is turned 90 degrees about z: ixx and iyy swap in link axes.
    assert np.allclose(upper.inertial.tensor, np.diag([0.01, 0.03, 0.02]), rtol=0, atol=1e-15)
    assert np.allclose(upper.pose.transform_point(upper.inertial.com), (0.5, 0.2, 0.1), atol=1e-15)
    assert upper.collisions[0].geometry == Cylinder(0.02, 0.4) and upper.collisions[0].friction is None

    shoulder = m.joint("shoulder")
    (d,) = shoulder.dofs
    assert (d.name, d.type, d.lower, d.upper, d.effort, d.velocity) == ("shoulder", "hinge", None, None, None, None)
    assert d.axis == (0.0, 0.0, 1.0) and (d.damping, d.friction) == (0.5, 0.1)
    # In the world the shoulder turns about -y rotated by the mount's half turn: +y.
    assert np.allclose(upper.pose.rotation @ d.axis, (0, 1, 0), atol=1e-15)

    elbow = m.joint("elbow").dofs[0]
    assert (elbow.lower, elbow.upper, elbow.effort, elbow.velocity) == (-2.0, 0.25, 30.0, 3.0)
    assert np.allclose(m.link("forearm").pose.xyz, (0.5, 0.4, 0.1), atol=1e-15)

    wrist = m.joint("wrist_roll")
    assert (wrist.parent, wrist.child) == ("forearm", "hand")
    assert [x.name for x in wrist.dofs] == ["wrist_pitch", "wrist_roll"]
    assert np.allclose(wrist.dofs[0].axis, (0, 1, 0), atol=1e-15) and np.allclose(wrist.dofs[1].axis, (1, 0, 0))
    assert np.allclose(m.link("hand").pose.xyz, (0.5, 0.7, 0.1), atol=1e-15)
    assert m.link("hand").visuals[0].material == Material("skin", (0.9, 0.8, 0.7, 1.0))

    rail = m.joint("rail").dofs[0]
    assert rail.type == "slide" and (rail.lower, rail.upper) == (0.0, 0.2)
    slider = m.link("slider").pose
    assert np.allclose(slider.rotation, _rz(math.pi) @ axis_angle_matrix((0, 1, 0), 0.5), atol=1e-15)
    assert np.allclose(slider.xyz, (0.5, -0.1, 0), atol=1e-15)
    check_model(m)

    # and a ROS package's mesh sits outside the urdf/ folder: refused unless allowed
    with pytest.raises(ModelError, match="leaves the model directory"):
        read_urdf(armpkg)
    assert read_urdf(armpkg, allow_outside_paths=True).link("base").visuals[0].geometry.path == vis.geometry.path


def test_foreign_urdf_writes_back_the_same(armpkg, tmp_path):
    m = read_urdf(armpkg, model_dir=armpkg.parent.parent)
    assert_same_model(m, read_urdf(write_urdf(m, tmp_path / "again" / "arm.urdf", MM_G)))


def test_massless_link_whose_joints_do_not_meet_stays_a_link(tmp_path):
    text = FOREIGN.replace('<joint name="wrist_roll" type="revolute">\n    <parent link="wrist_gimbal"/>',
                           '<joint name="wrist_roll" type="revolute">\n    <origin xyz="0 0 0.05"/>\n'
                           '    <parent link="wrist_gimbal"/>')
    (tmp_path / "meshes").mkdir()
    shutil.copyfile(Path(pybullet_data.getDataPath()) / "cube.obj", tmp_path / "meshes" / "part.stl")
    path = tmp_path / "arm.urdf"
    path.write_text(text.replace("package://armpkg/meshes/part.stl", "meshes/part.stl"))
    m = read_urdf(path)
    assert "wrist_gimbal" in [lk.name for lk in m.links]
    assert m.link("wrist_gimbal").inertial is None
    with pytest.raises(ModelError, match="wrist_gimbal"):
        check_model(m)


# --- hostile and broken files ------------------------------------------------------------------------------

_LINK = '<link name="{}"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'


def _robot(*parts: str) -> str:
    return '<?xml version="1.0"?>\n<robot name="r">' + "".join(parts) + "</robot>"


def _joint(name, parent, child, kind="revolute", extra='<limit lower="-1" upper="1" effort="1" velocity="1"/>'):
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<axis xyz="0 0 1"/>{extra}</joint>')


HOSTILE = {
    "xxe": ('<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
            '<robot name="&x;"><link name="a"/></robot>', "DOCTYPE"),
    "billion_laughs": ('<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol">'
                       + "".join(f'<!ENTITY lol{i} "{("&lol%s;" % (i - 1 if i > 1 else "")) * 10}">'
                                 for i in range(1, 10))
                       + ']><robot name="&lol9;"/>', "DOCTYPE"),
    "missing_link": (_robot(_LINK.format("a"), _joint("j", "a", "ghost")), "joint 'j'/child: names link 'ghost'"),
    "missing_parent": (_robot(_LINK.format("a"), _joint("j", "nobody", "a")), "joint 'j'/parent: names link 'nobody'"),
    "cycle": (_robot(_LINK.format("a"), _LINK.format("b"), _LINK.format("c"), _joint("j1", "a", "b"),
                     _joint("j2", "b", "c"), _joint("j3", "c", "b")), "child of two joints"),
    "pure_cycle": (_robot(_LINK.format("a"), _LINK.format("b"), _LINK.format("c"), _joint("j1", "b", "c"),
                          _joint("j2", "c", "b")), "cycle"),
    "two_roots": (_robot(_LINK.format("a"), _LINK.format("b")), "2 separate trees"),
    "mimic": (_robot(_LINK.format("a"), _LINK.format("b"),
                     _joint("j", "a", "b", extra='<limit lower="-1" upper="1" effort="1" velocity="1"/>'
                                                 '<mimic joint="k"/>')), "follows joint 'k', which this file does not have"),
    "planar": (_robot(_LINK.format("a"), _LINK.format("b"), _joint("j", "a", "b", "planar", "")),
               "planar joint, which scan2sim does not support"),
    "floating": (_robot(_LINK.format("a"), _LINK.format("b"), _joint("j", "a", "b", "floating", "")),
                 "floating joint"),
    "lower_above_upper": (_robot(_LINK.format("a"), _LINK.format("b"),
                                 _joint("j", "a", "b", extra='<limit lower="1" upper="-1" effort="1" velocity="1"/>')),
                          "joint 'j'/limit: lower limit 1.0 is above upper limit -1.0"),
    "no_limit": (_robot(_LINK.format("a"), _LINK.format("b"), _joint("j", "a", "b", extra="")), "has no <limit"),
    "short_vector": (_robot(_LINK.format("a"), _LINK.format("b"),
                            _joint("j", "a", "b", "fixed", '<origin xyz="1 2"/>')),
                     "joint 'j'/origin@xyz: expects 3 numbers"),
    "word_for_number": (_robot(_LINK.format("a").replace('value="1"', 'value="heavy"')),
                        "link 'a'/inertial/mass@value: 'heavy' is not a list of numbers"),
    "nan": (_robot(_LINK.format("a"), _LINK.format("b"), _joint("j", "a", "b", "fixed", '<origin rpy="nan 0 0"/>')),
            "non-finite"),
    "zero_axis": (_robot(_LINK.format("a"), _LINK.format("b"),
                         _joint("j", "a", "b", "continuous", "").replace('xyz="0 0 1"', 'xyz="0 0 0"')), "zero vector"),
    "unknown_type": (_robot(_LINK.format("a"), _LINK.format("b"), _joint("j", "a", "b", "hinge", "")),
                     "'hinge' is not a URDF joint type"),
    "duplicate_link": (_robot(_LINK.format("a"), _LINK.format("a")), "link 'a': the link name is used twice"),
    "heavy_world": (_robot(_LINK.format("world"), _LINK.format("b"), _joint("j", "world", "b", "fixed", "")),
                    "reserves 'world'"),
    "not_urdf": ('<?xml version="1.0"?><sdf version="1.8"/>', "not <robot>"),
    "xacro": ('<?xml version="1.0"?><robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">'
              '<xacro:macro name="m"/></robot>', "xacro"),
    "broken_xml": ('<robot name="r"><link name="a"></robot>', "not well-formed"),
    "no_mesh_file": (_robot(_LINK.format("a").replace("</link>", '<visual><geometry><mesh filename="nope.stl"/>'
                                                                   '</geometry></visual></link>')), None),
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_or_broken_file_gives_one_clear_error(tmp_path, case):
    text, expected = HOSTILE[case]
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    before = sorted(tmp_path.rglob("*"))
    if expected is None:
        # A missing mesh file is the model checks' business, with its path.
        with pytest.raises(ModelError, match="nope.stl does not exist"):
            check_model(read_urdf(path))
        return
    with pytest.raises(ModelError) as err:
        read_urdf(path)
    message = str(err.value)
    assert expected in message
    assert message.startswith(str(path)) and "\n" not in message
    assert sorted(tmp_path.rglob("*")) == before


def test_mesh_path_leaving_the_model_directory(tmp_path):
    secret = tmp_path / "secret.stl"
    shutil.copyfile(Path(pybullet_data.getDataPath()) / "cube.obj", secret)
    (tmp_path / "a" / "b").mkdir(parents=True)
    path = tmp_path / "a" / "b" / "bad.urdf"
    path.write_text(_robot(_LINK.format("a").replace(
        "</link>", '<visual><geometry><mesh filename="../../secret.stl"/></geometry></visual></link>')))
    with pytest.raises(ModelError, match=r"mesh path '\.\./\.\./secret\.stl' leaves the model directory"):
        read_urdf(path)
    m = read_urdf(path, allow_outside_paths=True)
    assert Path(m.links[0].visuals[0].geometry.path) == secret.resolve()


def test_zero_mass_reads_but_does_not_pass_the_checks(tmp_path):
    path = tmp_path / "light.urdf"
    # A massless moving link (a massless base is fixed to the world instead, as PyBullet fixes it).
    path.write_text(_robot(_LINK.format("a"), _LINK.format("b").replace('value="1"', 'value="0"'),
                           _joint("j", "a", "b")))
    m = read_urdf(path)
    assert m.link("b").inertial.mass == 0.0
    with pytest.raises(ModelError, match=r"links\[1\]\.inertial\.mass: must be > 0"):
        check_model(m)
    out = tmp_path / "out"
    with pytest.raises(ModelError):
        write_urdf(m, out / "light.urdf")
    assert not out.exists() or list(out.iterdir()) == []


MASSLESS_FRAMES = """<robot name="r">
  <link name="base_footprint"/>
  <joint name="fp" type="fixed"><parent link="base_footprint"/><child link="base"/><origin xyz="0 0 0.1"/></joint>
  <link name="base"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>
    </inertial><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><origin xyz="0 0 0.05"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="arm"><inertial><mass value="0.5"/><inertia ixx="0.002" iyy="0.002" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial></link>
  <joint name="cam" type="fixed"><parent link="arm"/><child link="camera"/><origin xyz="0 0 0.2" rpy="0 0.3 0"/></joint>
  <link name="camera"><visual><origin xyz="0.01 0 0"/><geometry><box size="0.02 0.02 0.02"/></geometry></visual></link>
</robot>
"""


def test_massless_links_on_fixed_joints_merge_into_their_neighbours(tmp_path):
    """A URDF's frames (a massless root on a fixed joint, a massless camera link): each
    merges into the link across its fixed joint, as URDF-to-MJCF compilers do, keeping
    its shapes where they were; the moving joint and the masses stay as they were."""
    path = tmp_path / "r.urdf"
    path.write_text(MASSLESS_FRAMES)
    m = read_urdf(path)
    assert [lk.name for lk in m.links] == ["base", "arm"] and [j.name for j in m.joints] == ["j1"]
    assert m.meta["merged_massless_links"] == {"base_footprint": "base", "camera": "arm"}
    assert m.total_mass() == pytest.approx(1.5)
    (v,) = m.link("arm").visuals
    world = (m.link("arm").pose @ v.pose).xyz
    c, s = math.cos(0.3), math.sin(0.3)
    assert np.allclose(world, (0.01 * c, 0.0, 0.1 + 0.05 + 0.2 - 0.01 * s), atol=1e-12)
    assert model_problems(m) == []
    # PyBullet, which keeps the frames as links, puts the camera's box at the same place.
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(path), physicsClientId=cid)
        names = [pybullet.getJointInfo(body, i, physicsClientId=cid)[12].decode()
                 for i in range(pybullet.getNumJoints(body, physicsClientId=cid))]
        state = pybullet.getLinkState(body, names.index("camera"), computeForwardKinematics=True,
                                      physicsClientId=cid)
        box = pybullet.multiplyTransforms(state[4], state[5], (0.01, 0.0, 0.0), (0, 0, 0, 1))[0]
        base = pybullet.getBasePositionAndOrientation(body, physicsClientId=cid)[0]
    finally:
        pybullet.disconnect(cid)
    # PyBullet places the root link (base_footprint) at the origin, as the Model does.
    assert np.allclose(np.subtract(box, base), world, atol=1e-9), (box, base, world)


def test_mimic_joints_read_as_linear_couplings_and_come_back(tmp_path):
    import mujoco
    from scan2sim.exporters.formats import read_model, write_model
    src = tmp_path / "g.urdf"
    inertial = ('<inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/>'
                '</inertial>')
    src.write_text(f"""<?xml version="1.0"?><robot name="g">
  <link name="palm">{inertial}</link><link name="f1">{inertial}</link><link name="f2">{inertial}</link>
  <joint name="j1" type="prismatic"><parent link="palm"/><child link="f1"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/></joint>
  <joint name="j2" type="prismatic"><parent link="palm"/><child link="f2"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/><mimic joint="j1" multiplier="2" offset="0.001"/></joint>
</robot>""")
    model = read_model(src)
    c = {d.name: d for d in model.dofs}["j2"].coupling
    assert c.coordinate == "j1" and c.curve.kind == "linear" and c.curve.coefficients == (2.0, 0.001)
    out = write_model(model, tmp_path / "out" / "g.urdf")
    assert subprocess.run([CHECK_URDF, str(out)], capture_output=True).returncode == 0
    back = {d.name: d for d in read_model(out).dofs}["j2"].coupling
    assert back == c
    sdf = write_model(model, tmp_path / "sdf" / "g.sdf")  # SDF has no mimic: the metadata block carries it
    assert {d.name: d for d in read_model(sdf).dofs}["j2"].coupling == c
    xml = write_model(model, tmp_path / "mjcf" / "g.xml")
    m = mujoco.MjModel.from_xml_path(str(xml))
    assert m.neq == 1 and np.allclose(m.eq_data[0][:2], (0.001, 2.0))  # MuJoCo's joint equality: polycoef


def test_a_massless_base_is_fixed_to_the_world_as_pybullet_fixes_it(tmp_path, capsys):
    import pybullet as pb
    from scan2sim.cli import main
    from scan2sim.exporters.formats import read_model, write_model
    src = tmp_path / "arm.urdf"
    src.write_text("""<?xml version="0.0"?>
<robot name="arm">
  <link name="base"><inertial><origin xyz="0 0 0.05"/><mass value="0"/>
    <inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>
  <link name="upper"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>
    </inertial></link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="5" velocity="2"/></joint>
</robot>
""")  # a declared version of "0.0", as many published URDFs have: TinyXML reads it
    model = read_model(src)
    assert model.base == "fixed" and model.link("base").inertial.mass == pytest.approx(1e-6)
    assert main(["validate", str(src)]) == 0
    assert "1 massless link at the base (base) is fixed to the world" in capsys.readouterr().err
    out = write_model(model, tmp_path / "out" / "arm.urdf")
    assert subprocess.run([CHECK_URDF, str(out)], capture_output=True).returncode == 0
    masses = []
    for path in (src, out):
        c = pb.connect(pb.DIRECT)
        body = pb.loadURDF(str(path), physicsClientId=c)
        masses.append([pb.getDynamicsInfo(body, i, physicsClientId=c)[0] for i in (-1, 0)])
        pb.disconnect(c)
    assert masses[0] == masses[1] == [0.0, 1.0]
    assert read_model(out).link("base").inertial == model.link("base").inertial
