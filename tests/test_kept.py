"""Nothing silently dropped: what a foreign file holds that the Model cannot (sensors,
equality constraints, cameras, lights, keyframes, plugins, transmissions, ...) is kept
in the metadata block, listed in one warning, and written back to the same format,
which its own simulator then compiles as the original."""

from __future__ import annotations

import json
import warnings

import mujoco
import numpy as np
import pytest
from lxml import etree

from scan2sim.cli import main
from scan2sim.exporters import kept
from scan2sim.exporters.formats import read_model, write_model
from scan2sim.exporters.model import ModelError
from scan2sim.exporters.sdf_native import scan

from reference import check_urdf, libsdformat_check

MJCF = """<mujoco model="k">
  <compiler angle="degree" eulerseq="zyx"/>
  <option timestep="0.002" integrator="RK4"/>
  <default><camera fovy="60"/><default class="c"><light diffuse="0.5 0.5 0.5"/></default></default>
  <asset><texture name="grid" type="2d" builtin="checker" width="64" height="64"/>
    <material name="m" texture="grid" rgba="1 1 1 1"/></asset>
  <worldbody>
    <light name="top" pos="0 0 3"/>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="a" pos="0 0 1">
      <freejoint/>
      <geom name="ag" type="sphere" size="0.1" mass="1"/>
      <camera name="eye" pos="0 0 0.2" euler="30 90 10"/>
      <frame pos="0.1 0 0" euler="0 0 90"><site name="tip" pos="0.05 0 0" size="0.01"/></frame>
      <body name="b" pos="0.3 0 0" childclass="c">
        <joint name="hj" type="hinge" axis="0 1 0" range="-45 45"/>
        <geom name="bg" type="capsule" fromto="0 0 0 0.2 0 0" size="0.03" mass="0.2"/>
        <light name="bl" pos="0 0 0.1"/>
      </body>
    </body>
  </worldbody>
  <tendon><fixed name="ft"><joint joint="hj" coef="1"/></fixed></tendon>
  <actuator><position name="p" joint="hj" kp="10"/></actuator>
  <equality><joint name="eq" joint1="hj" polycoef="0 1 0 0 0" active="false"/></equality>
  <sensor><framepos name="s" objtype="site" objname="tip"/><jointpos joint="hj"/></sensor>
  <contact><exclude body1="a" body2="b"/></contact>
  <keyframe><key name="k0" qpos="0 0 1 1 0 0 0 0.1" ctrl="0.1"/></keyframe>
</mujoco>
"""

COUNTS = ("nq", "nv", "nu", "neq", "nsensor", "ncam", "nlight", "ntex", "ntendon", "nexclude", "nkey", "nsite")


def _kept(model) -> list[tuple[str, str, str]]:
    return sorted((e["format"], e["parent"], e["tag"]) for e in model.meta.get(kept.KEY, []))


def test_mjcf_extras_come_back_as_mujoco_compiles_them(tmp_path):
    src = tmp_path / "k.xml"
    src.write_text(MJCF)
    model = read_model(src)
    assert _kept(model) == sorted([
        ("mjcf", "", "option"), ("mjcf", "", "equality"), ("mjcf", "", "sensor"), ("mjcf", "", "contact"),
        ("mjcf", "", "keyframe"), ("mjcf", "asset", "texture"), ("mjcf", "worldbody", "light"),
        ("mjcf", "worldbody", "geom"), ("mjcf", "body:a", "camera"), ("mjcf", "body:a", "site"),
        ("mjcf", "body:b", "light"), ("mjcf", "actuator", "position"), ("mjcf", "tendon", "fixed")])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every one goes back
        out = write_model(model, tmp_path / "out" / "k.xml")
    a, b = mujoco.MjModel.from_xml_path(str(src)), mujoco.MjModel.from_xml_path(str(out))
    assert [getattr(b, n) for n in COUNTS] == [getattr(a, n) for n in COUNTS]
    assert b.opt.timestep == a.opt.timestep and b.opt.integrator == a.opt.integrator
    # Classes, degrees, the Euler sequence and the enclosing frame resolved as MuJoCo resolves them.
    for kind in ("camera", "site", "light"):
        for name in {"camera": ["eye"], "site": ["tip"], "light": ["top", "bl"]}[kind]:
            ea, eb = getattr(a, kind)(name), getattr(b, kind)(name)
            assert np.allclose(ea.pos, eb.pos, atol=1e-12), (kind, name)
            if kind != "light":
                assert np.allclose(ea.quat, eb.quat, atol=1e-12), (kind, name)
    assert np.isclose(b.camera("eye").fovy[0], 60.0) and np.allclose(b.light("bl").diffuse, 0.5)
    da, db = mujoco.MjData(a), mujoco.MjData(b)
    mujoco.mj_resetDataKeyframe(a, da, 0)
    mujoco.mj_resetDataKeyframe(b, db, 0)
    mujoco.mj_forward(a, da)
    mujoco.mj_forward(b, db)
    assert np.allclose(da.sensordata, db.sensordata, atol=1e-9)
    # Read again, the file gives the same list (the writer's own <option> is not taken for a foreign one).
    assert read_model(out).meta[kept.KEY] == model.meta[kept.KEY]


def test_kept_elements_travel_through_every_format(tmp_path):
    (tmp_path / "k.xml").write_text(MJCF)
    model = read_model(tmp_path / "k.xml")
    path = tmp_path / "k.xml"
    for i, name in enumerate(("k.sdf", "k.urdf", "model", "k2.xml")):
        target = tmp_path / f"step{i}" / name
        write_model(model, target)
        path = target
        model = read_model(path)
        assert _kept(model) == _kept(read_model(tmp_path / "k.xml")), name
    a = mujoco.MjModel.from_xml_path(str(tmp_path / "k.xml"))
    b = mujoco.MjModel.from_xml_path(str(path))
    assert [getattr(b, n) for n in COUNTS] == [getattr(a, n) for n in COUNTS]


SDF = """<?xml version='1.0'?>
<sdf version='1.8'>
  <model name='robot'>
    <static>false</static>
    <plugin name='ctrl' filename='libcontroller.so'><gain>2</gain></plugin>
    <link name='base'>
      <inertial><mass>1</mass><inertia><ixx>0.01</ixx><iyy>0.01</iyy><izz>0.01</izz></inertia></inertial>
      <collision name='c'><geometry><box><size>0.1 0.1 0.1</size></box></geometry></collision>
      <sensor name='imu' type='imu'><always_on>true</always_on><update_rate>100</update_rate></sensor>
    </link>
    <link name='arm'>
      <pose>0 0 0.2 0 0 0</pose>
      <inertial><mass>0.5</mass><inertia><ixx>0.001</ixx><iyy>0.001</iyy><izz>0.001</izz></inertia></inertial>
      <light name='lamp' type='point'><diffuse>1 1 1 1</diffuse></light>
    </link>
    <joint name='shoulder' type='revolute'>
      <parent>base</parent><child>arm</child>
      <axis><xyz>0 1 0</xyz><limit><lower>-1</lower><upper>1</upper></limit></axis>
      <physics><ode><cfm_damping>true</cfm_damping></ode></physics>
    </joint>
  </model>
</sdf>
"""


def test_sdf_extras_come_back_in_place_and_libsdformat_reads_them(tmp_path):
    src = tmp_path / "robot.sdf"
    src.write_text(SDF)
    assert scan(src.read_bytes()) is None  # the scanner leaves such files to the element reader
    model = read_model(src)
    assert _kept(model) == sorted([("sdf", "", "static"), ("sdf", "", "plugin"), ("sdf", "link:base", "sensor"),
                                   ("sdf", "link:arm", "light"), ("sdf", "joint:shoulder", "physics")])
    out = write_model(model, tmp_path / "out" / "robot.sdf")
    libsdformat_check(out)
    tree = etree.parse(str(out))
    assert tree.find("model/plugin/gain").text == "2"
    assert tree.find("model/link[@name='base']/sensor").get("name") == "imu"
    assert tree.find("model/link[@name='arm']/light/diffuse").text == "1 1 1 1"
    assert tree.find("model/joint[@name='shoulder']/physics/ode/cfm_damping").text == "true"
    assert read_model(out).meta[kept.KEY] == model.meta[kept.KEY]


URDF = """<?xml version="1.0"?>
<robot name="r">
  <link name="base">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="arm">
    <inertial><mass value="0.5"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="arm"/><origin xyz="0 0 0.2"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="5" velocity="2"/>
    <calibration rising="0.1"/><safety_controller soft_lower_limit="-0.9" soft_upper_limit="0.9" k_velocity="10"/>
  </joint>
  <transmission name="t"><type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="motor"><mechanicalReduction>50</mechanicalReduction></actuator></transmission>
  <gazebo reference="arm"><material>Gazebo/Red</material></gazebo>
</robot>
"""


def test_urdf_extras_come_back_and_check_urdf_reads_them(tmp_path):
    src = tmp_path / "r.urdf"
    src.write_text(URDF)
    model = read_model(src)
    assert _kept(model) == sorted([("urdf", "", "transmission"), ("urdf", "", "gazebo"),
                                   ("urdf", "joint:shoulder", "calibration"),
                                   ("urdf", "joint:shoulder", "safety_controller")])
    out = write_model(model, tmp_path / "out" / "r.urdf")
    check_urdf(out)
    tree = etree.parse(str(out))
    assert tree.find("transmission/actuator/mechanicalReduction").text == "50"
    assert tree.find("joint[@name='shoulder']/safety_controller").get("k_velocity") == "10"
    assert read_model(out).meta[kept.KEY] == model.meta[kept.KEY]


def test_convert_lists_what_is_kept_in_one_warning_and_what_it_left_out(tmp_path, capsys):
    (tmp_path / "k.xml").write_text(MJCF)
    assert main(["convert", str(tmp_path / "k.xml"), str(tmp_path / "a" / "k.xml")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "13 elements the Model cannot hold are kept in its metadata block" in err[0]
    assert "<sensor>" in err[0] and "<light> x2" in err[0] and "written back to MJCF output only" in err[0]
    # In other units the kept numbers would be wrong: left out, each named, and the file still compiles.
    assert main(["convert", str(tmp_path / "k.xml"), str(tmp_path / "b" / "k.xml"), "--units", "mm-g"]) == 0
    err = capsys.readouterr().err
    assert "13 kept elements not written" in err and "<camera> in body:a: its numbers are in si" in err
    mujoco.MjModel.from_xml_path(str(tmp_path / "b" / "k.xml"))


def test_an_element_naming_what_the_output_lacks_is_left_out_with_its_reason(tmp_path):
    (tmp_path / "k.xml").write_text(MJCF)
    model = read_model(tmp_path / "k.xml")
    model.meta[kept.KEY].append({"format": "mjcf", "parent": "", "units": "si", "tag": "sensor",
                                 "xml": '<sensor><framepos objtype="body" objname="gone"/></sensor>'})
    model.meta[kept.KEY].append({"format": "mjcf", "parent": "", "units": "si", "tag": "keyframe",
                                 "xml": '<keyframe><key qpos="0 0 1"/></keyframe>'})
    with pytest.warns(kept.LeftOut) as caught:
        out = write_model(model, tmp_path / "out" / "k.xml")
    text = str(caught[0].message)
    assert "it names objname 'gone'" in text and "its qpos has 3 numbers for the output's 8" in text
    mujoco.MjModel.from_xml_path(str(out))


def test_a_damaged_kept_list_is_one_sentence(tmp_path):
    (tmp_path / "robot.sdf").write_text(SDF)
    model = read_model(tmp_path / "robot.sdf")
    out = write_model(model, tmp_path / "out" / "robot.sdf")
    tree = etree.parse(str(out))
    block = tree.find("model/{urn:scan2sim:model:1}meta")
    data = json.loads(block.text)
    data["kept"] = [{"format": "sdf", "xml": 3}]
    block.text = json.dumps(data)
    tree.write(str(out))
    with pytest.raises(ModelError, match="list of kept elements is damaged; re-export the model"):
        read_model(out)


def test_the_engines_simulate_the_model_not_the_kept_scene(tmp_path):
    from scan2sim.headless.source import open_source
    (tmp_path / "k.xml").write_text(MJCF)
    model = read_model(tmp_path / "k.xml")
    write_model(model, tmp_path / "model")
    source = open_source(tmp_path / "model", engine="mujoco")
    compiled = mujoco.MjModel.from_xml_path(str(source.path))
    assert compiled.nsensor == 0 and compiled.nkey == 0 and compiled.ngeom == len(
        [g for lk in model.links for g in (*lk.visuals, *lk.collisions)])


def test_kept_elements_take_only_their_own_kind_of_default_and_their_materials(tmp_path):
    """A fixed tendon's <joint> takes no joint defaults (MuJoCo refuses a tendon joint with
    armature), and a material only a kept floor uses is kept with it."""
    (tmp_path / "t.xml").write_text("""<mujoco>
  <default><joint armature="0.02" damping="1"/><tendon width="0.01" stiffness="3"/><general ctrlrange="-2 2"/></default>
  <asset><material name="MatPlane" rgba="0.2 0.3 0.4 1"/></asset>
  <worldbody><geom name="floor" type="plane" size="5 5 0.1" material="MatPlane"/>
    <body name="a"><joint name="j1" axis="0 1 0"/><geom type="sphere" size="0.1" mass="1"/>
      <body name="b" pos="0.3 0 0"><joint name="j2" axis="0 1 0"/><geom type="sphere" size="0.1" mass="1"/></body>
    </body></worldbody>
  <tendon><fixed name="t"><joint joint="j1" coef="1"/><joint joint="j2" coef="-1"/></fixed></tendon>
  <actuator><motor name="m" joint="j1"/></actuator>
</mujoco>
""")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = write_model(read_model(tmp_path / "t.xml"), tmp_path / "out" / "t.xml")
    a, b = mujoco.MjModel.from_xml_path(str(tmp_path / "t.xml")), mujoco.MjModel.from_xml_path(str(out))
    assert b.tendon_stiffness[0] == a.tendon_stiffness[0] == 3 and np.allclose(b.actuator_ctrlrange, a.actuator_ctrlrange)
    assert np.allclose(b.mat_rgba[b.material("MatPlane").id], (0.2, 0.3, 0.4, 1))


def test_a_damaged_kept_list_in_model_json_is_one_sentence_when_written(tmp_path):
    (tmp_path / "k.xml").write_text(MJCF)
    model = read_model(tmp_path / "k.xml")
    model.meta[kept.KEY] = [{"format": "mjcf", "xml": "<sensor/>"}]  # no parent: as a hand-edited model.json
    with pytest.raises(ModelError, match="list of kept elements is damaged"):
        write_model(model, tmp_path / "out" / "k.xml")
    assert not (tmp_path / "out" / "k.xml").exists()
