"""MuJoCo's body-scene contacts as explicit pairs (headless/engines/mujoco_scene.py):
the parameters MuJoCo itself mixes for two geoms, and the same run as with the
contact masks."""

import mujoco
import numpy as np
import pytest

from conftest import NMF
from scan2sim.exporters.runlog import read_log
from scan2sim.headless.controllers.replay import Replay
from scan2sim.headless.engines import mujoco_engine
from scan2sim.headless.engines.mujoco_scene import add_pair, pair_with_scene
from scan2sim.headless.runner import RunConfig, simulate
from scan2sim.headless.scene import Scene

SDF = NMF / "sdf" / "neuromechfly_noLimits.sdf"
ANGLES = NMF / "walking_fly1_joint_angles.csv"

GEOMS = [  # (first geom, second geom): attributes that change how MuJoCo mixes them
    ({}, {}),
    ({"friction": [0.3, 0.01, 0.002], "condim": 6}, {"friction": [0.8, 0.001, 0.0001], "condim": 3}),
    ({"solmix": 3.0, "solref": [0.004, 0.7]}, {"solmix": 1.0, "solref": [0.01, 1.3],
                                               "solimp": [0.8, 0.99, 0.002, 0.3, 3.0]}),
    ({"solmix": 0.0, "solref": [0.004, 0.7]}, {"solmix": 2.0}),
    ({"solmix": 0.0}, {"solmix": 0.0, "solimp": [0.5, 0.6, 0.01, 0.5, 2.0]}),
    ({"solref": [-2000.0, -30.0]}, {"solref": [0.01, 1.0]}),
    ({"priority": 2, "friction": [0.2, 0.1, 0.1], "condim": 1, "solref": [0.003, 1.1]},
     {"priority": 1, "friction": [0.9, 0.2, 0.2], "condim": 4}),
    ({"margin": 0.01, "gap": 0.002}, {"margin": 0.02, "gap": 0.0}),
    ({"margin": 0.004, "gap": 0.001}, {"margin": 0.01, "gap": 0.002}),
]


def _two_spheres(first, second, height, pair):
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body(pos=[0, 0, height])
    body.add_freejoint()
    masks = {} if not pair else {"contype": 0, "conaffinity": 0}
    a = body.add_geom(name="a", size=[0.05, 0, 0], **first, **masks)
    b = spec.worldbody.add_geom(name="b", size=[0.05, 0, 0], **second, **masks)
    if pair:
        add_pair(spec, a, b)
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return d


@pytest.mark.parametrize("first, second", GEOMS)
@pytest.mark.parametrize("height", [0.09, 0.105, 0.112, 0.12])
def test_pair_contacts_are_those_mujoco_mixes(first, second, height):
    """A pair of two geoms gives the contact MuJoCo's own mixing gives them, inside,
    within and beyond the margins."""
    dynamic, pair = _two_spheres(first, second, height, False), _two_spheres(first, second, height, True)
    assert (dynamic.ncon, dynamic.nefc) == (pair.ncon, pair.nefc)
    for c, p in zip(dynamic.contact, pair.contact):
        assert c.dim == p.dim and c.dist == p.dist and c.includemargin == pytest.approx(p.includemargin, abs=1e-15)
        for key in ("friction", "solref", "solimp", "solreffriction"):
            np.testing.assert_allclose(getattr(c, key), getattr(p, key), rtol=1e-12, err_msg=key)
    np.testing.assert_allclose(dynamic.efc_force, pair.efc_force, rtol=1e-9)
    if height < 0.1:  # overlapping: there is a contact to compare
        assert dynamic.ncon == 1


def _run(tmp_path, scene, tag):
    out = tmp_path / f"{tag}.h5"
    simulate(RunConfig(str(SDF), str(out), Replay(ANGLES), engine="mujoco", units="mm-g", allow_outside_paths=True,
                       scene=Scene(scene), duration=0.05, untether=scene == "flat", progress=False))
    return read_log(out)


@pytest.mark.skipif(not SDF.exists(), reason="NeuroMechFly data not present")
@pytest.mark.parametrize("scene", ["treadmill", "flat"])
def test_pairs_run_as_the_contact_masks(tmp_path, monkeypatch, scene):
    pairs = _run(tmp_path, scene, "pairs")
    monkeypatch.setattr(mujoco_engine, "pair_with_scene", lambda spec: None)
    masks = _run(tmp_path, scene, "masks")
    assert np.abs(masks.data["contacts/normal_force"]).sum() > 0  # the run touches
    for key in ("joints/position", "contacts/normal_force", "contacts/point", "com"):
        np.testing.assert_allclose(np.nan_to_num(pairs.data[key]), np.nan_to_num(masks.data[key]),
                                   rtol=1e-9, atol=1e-15, err_msg=key)


def test_scene_pairs_replace_the_broadphase():
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body(name="leg", pos=[0, 0, 0.09])
    body.add_freejoint()
    body.add_geom(name="foot", size=[0.05, 0, 0], contype=2, conaffinity=1)
    body.add_geom(size=[0.02, 0, 0], contype=0, conaffinity=0)  # a visual shape: no pair
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], contype=1, conaffinity=2)
    spec.worldbody.add_geom(name="post", size=[0.01, 0, 0], contype=2, conaffinity=1)  # welded to the world
    shy = spec.worldbody.add_body(name="shy", pos=[1, 0, 0.09])
    shy.add_freejoint()
    shy.add_geom(size=[0.05, 0, 0], contype=2, conaffinity=1)
    spec.add_exclude(bodyname1="shy", bodyname2="world")
    pair_with_scene(spec)
    m = spec.compile()
    assert not m.geom_contype.any() and not m.geom_conaffinity.any()
    # leg-floor only: post-floor are both welded to the world and shy-floor are excluded, as MuJoCo skips them
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in (m.pair_geom1[0], m.pair_geom2[0])}
    assert m.npair == 1 and names == {"foot", "floor"}


def test_unnamed_geoms_are_named_for_their_pairs():
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body(name="leg", pos=[0, 0, 0.03])
    body.add_freejoint()
    body.add_geom(size=[0.05, 0, 0], contype=0, conaffinity=0)
    body.add_geom(size=[0.05, 0, 0], contype=2, conaffinity=1)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], contype=1, conaffinity=2)
    pair_with_scene(spec)
    m = spec.compile()
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in (m.pair_geom1[0], m.pair_geom2[0])}
    assert m.npair == 1 and names == {"scan2sim_leg_geom1", "scan2sim_world_geom0"}
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert d.ncon == 1
