"""Contact properties in the Model: read from each format as its simulator reads them,
kept through every format (native fields where the format has them, the metadata
block where not), and used by both engines."""

from __future__ import annotations

import mujoco
import numpy as np
import pybullet as pb
import pytest

from scan2sim.exporters.formats import read_model, write_model
from scan2sim.exporters.model import Contact, ModelError, contact_from_dict
from scan2sim.exporters.sdf_native import scan
from scan2sim.exporters.units import MM_G

from reference import check_urdf, libsdformat_check

MJCF = """<mujoco model="c">
  <default>
    <geom friction="0.7 0.01"/>
    <default class="leg"><geom contype="0" conaffinity="0" group="3" condim="4"/></default>
  </default>
  <worldbody>
    <body name="a" pos="0 0 1"><freejoint/>
      <geom name="ag" type="sphere" size="0.1" mass="1" solref="0.01 0.8" solimp="0.8 0.9 0.002 0.5 2"
            margin="0.001" condim="6" friction="0.9 0.02 0.0003"/>
      <geom name="look" type="sphere" size="0.11" contype="0" conaffinity="0" mass="0"/>
      <body name="b" pos="0.3 0 0">
        <joint name="hj" type="hinge" axis="0 1 0"/>
        <geom name="bg" class="leg" type="capsule" fromto="0 0 0 0.2 0 0" size="0.03" mass="0.2"/>
        <geom name="bg2" type="box" size="0.02 0.02 0.02" contype="2" conaffinity="5" mass="0.1"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

GEOM_FIELDS = ("friction", "solref", "solimp", "condim", "margin", "contype", "conaffinity")


def _collision_geoms(m) -> dict[str, list[tuple]]:
    """Per body name, the contact fields of the geoms a contact can use (a collision
    group or a non-zero mask), in order."""
    out = {}
    for i in range(m.ngeom):
        g = m.geom(i)
        if g.contype[0] or g.conaffinity[0] or g.group[0] > 2:
            out.setdefault(m.body(int(m.geom_bodyid[i])).name, []).append(
                tuple(tuple(np.round(np.atleast_1d(getattr(g, f)), 12)) for f in GEOM_FIELDS))
    return out


def _contacts(model) -> list:
    return [(lk.name, c.name, c.friction, c.contact) for lk in model.links for c in lk.collisions]


def test_mjcf_contacts_compile_as_the_original(tmp_path):
    src = tmp_path / "c.xml"
    src.write_text(MJCF)
    model = read_model(src)
    ag, bg, bg2 = (c for lk in model.links for c in lk.collisions)
    assert ag.contact == Contact(1, 1, 0.02, 0.0003, solref=(0.01, 0.8), solimp=(0.8, 0.9, 0.002, 0.5, 2.0),
                                 condim=6, margin=0.001)
    assert not bg.contact.collides and bg.contact.condim == 4 and bg.friction == 0.7  # class defaults apply
    assert (bg2.contact.contype, bg2.contact.conaffinity, bg2.contact.torsional) == (2, 5, 0.01)
    assert [v.name for v in model.link("a").visuals] == ["ag", "look"]  # a shape that never collides is a visual
    out = write_model(model, tmp_path / "out" / "c.xml")
    assert _collision_geoms(mujoco.MjModel.from_xml_path(str(out))) == _collision_geoms(
        mujoco.MjModel.from_xml_path(str(src)))


def test_contacts_survive_every_format_and_unit_system(tmp_path):
    (tmp_path / "c.xml").write_text(MJCF)
    model = read_model(tmp_path / "c.xml")
    a = model.link("a").collisions[0].contact
    a.restitution, a.stiffness, a.damping = 0.3, 1e4, 10.0
    want = _contacts(model)
    for name, units in (("c.sdf", None), ("c.urdf", None), ("model", None), ("c2.xml", None), ("mm.sdf", MM_G),
                        ("mm.urdf", MM_G), ("mm.xml", MM_G)):
        out = write_model(model, tmp_path / name.replace(".", "_") / name, **({"units": units} if units else {}))
        got = _contacts(read_model(out))
        assert [(n, c, f) for n, c, f, _ in got] == [(n, c, f) for n, c, f, _ in want], name
        for (_, _, _, g), (_, _, _, w) in zip(got, want):
            assert g.contype == w.contype and g.conaffinity == w.conaffinity and g.condim == w.condim, name
            for field in ("torsional", "rolling", "restitution", "stiffness", "damping", "margin"):
                assert (getattr(g, field) is None) == (getattr(w, field) is None), (name, field)
                if getattr(w, field) is not None:
                    assert getattr(g, field) == pytest.approx(getattr(w, field), rel=1e-12), (name, field)
            for field in ("solref", "solimp"):
                assert (getattr(g, field) is None) == (getattr(w, field) is None), (name, field)
                if getattr(w, field) is not None:
                    assert np.allclose(getattr(g, field), getattr(w, field), rtol=1e-12), (name, field)
        if name.endswith(".sdf"):
            libsdformat_check(out)
        if name.endswith(".urdf"):
            check_urdf(out)


SDF = """<?xml version='1.0'?>
<sdf version='1.8'>
  <model name='robot'>
    <link name='base'>
      <inertial><mass>1</mass><inertia><ixx>0.01</ixx><iyy>0.01</iyy><izz>0.01</izz></inertia></inertial>
      <collision name='c'>
        <geometry><box><size>0.1 0.1 0.1</size></box></geometry>
        <surface>
          <bounce><restitution_coefficient>0.4</restitution_coefficient></bounce>
          <friction><torsional><coefficient>0.03</coefficient></torsional>
            <ode><mu>0.8</mu></ode><bullet><friction>0.6</friction><rolling_friction>0.002</rolling_friction></bullet>
          </friction>
          <contact><collide_bitmask>3</collide_bitmask><ode><kp>20000</kp><kd>50</kd></ode></contact>
        </surface>
      </collision>
    </link>
  </model>
</sdf>
"""


def test_sdf_surface_reads_as_its_fields_say(tmp_path):
    src = tmp_path / "robot.sdf"
    src.write_text(SDF)
    assert scan(src.read_bytes()) is None  # contact properties are the element reader's
    c = read_model(src).link("base").collisions[0]
    assert c.friction == 0.8  # ode's mu before bullet's friction, as for the sliding coefficient
    assert c.contact == Contact(3, 3, torsional=0.03, rolling=0.002, restitution=0.4, stiffness=2e4, damping=50.0)


@pytest.mark.parametrize("suffix", ["sdf", "urdf"])
def test_pybullet_takes_the_contact_properties(tmp_path, suffix):
    from scan2sim.headless.engines import make_engine
    from scan2sim.headless.scene import Physics, Scene
    from scan2sim.headless.source import open_source

    (tmp_path / "robot.sdf").write_text(SDF)
    model = read_model(tmp_path / "robot.sdf")
    target = write_model(model, tmp_path / "out" / f"robot.{suffix}")
    e = make_engine(open_source(target, "pybullet"), Scene("flat"), Physics())
    try:
        e.build_scene(e.start_q)
        info = pb.getDynamicsInfo(e.body, -1, physicsClientId=e.c)
        lateral, restitution, rolling, spinning, damping, stiffness = (info[1], info[5], info[6], info[7], info[8],
                                                                       info[9])
        assert (lateral, restitution, rolling, spinning) == pytest.approx((0.8, 0.4, 0.002, 0.03))
        assert (stiffness, damping) == pytest.approx((2e4 * e.u.mass, 50.0 * e.u.mass))
    finally:
        e.close()


BALL = """<mujoco model="ball"><worldbody><body name="a" pos="0 0 0.2"><freejoint/>
  <geom name="g" type="sphere" size="0.05" mass="0.1" group="3" contype="{t}" conaffinity="{t}"/>
</body></worldbody></mujoco>
"""


@pytest.mark.parametrize("engine", ["pybullet", "mujoco"])
def test_a_shape_that_collides_with_nothing_falls_through_the_floor(tmp_path, engine):
    from scan2sim.headless.engines import make_engine
    from scan2sim.headless.scene import Physics, Scene
    from scan2sim.headless.source import open_source

    heights = []
    for t in (1, 0):
        (tmp_path / f"b{t}.xml").write_text(BALL.format(t=t))
        out = write_model(read_model(tmp_path / f"b{t}.xml"), tmp_path / f"out{t}" / "ball.sdf")
        e = make_engine(open_source(out, engine), Scene("flat"), Physics())
        try:
            e.build_scene(e.start_q)
            for _ in range(int(0.5 / e.timestep)):
                e.step()
            heights.append(float(e.observe().link_pos[0][2]))
        finally:
            e.close()
    assert heights[0] > -0.05 and heights[1] < heights[0] - 0.3, heights  # held by the floor; fallen through it


@pytest.mark.parametrize("bad, message", [
    ({"condim": 2.5}, "condim must be a whole number"), ({"solref": [1, 2, 3]}, "solref must be up to 2"),
    ({"restitution": -1}, "restitution must be a finite number >= 0"), ({"mu": 1}, "unknown contact property"),
])
def test_bad_contact_values_are_one_sentence(bad, message):
    with pytest.raises(ValueError, match=message):
        contact_from_dict(bad)


def test_mjcf_bad_condim_is_one_sentence(tmp_path):
    (tmp_path / "c.xml").write_text(MJCF.replace('condim="6"', 'condim="5"'))
    with pytest.raises(ModelError, match="condim 5 must be 1, 3, 4 or 6"):
        read_model(tmp_path / "c.xml")
