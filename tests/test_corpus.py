"""Published model files, read and written back, against their own simulators: MJCF
suites of gymnasium and of dm_control (tests/corpus, MIT and Apache-2.0; see their
LICENSE files) and pybullet_data's MJCF files compiled by MuJoCo; URDF files of
pybullet_data and of example-robot-data (tests/corpus, BSD-2) and NeuroMechFly's SDF
loaded by PyBullet. The corpus and
what it does not read yet are listed in docs/model.md."""

from __future__ import annotations

import warnings
from pathlib import Path

import mujoco
import numpy as np
import pybullet as pb
import pybullet_data
import pytest

from scan2sim.exporters.formats import read_model, write_model

CORPUS = Path(__file__).parent / "corpus"
MJCF_FILES = [f"gymnasium/{n}.xml" for n in ("ant", "half_cheetah", "humanoid", "humanoidstandup",
                                             "inverted_double_pendulum", "inverted_pendulum", "point", "swimmer")] + [
    f"dm_control/{n}.xml" for n in ("acrobot", "cartpole", "cheetah", "hopper", "pendulum", "point_mass", "reacher",
                                    "walker", "ball_in_cup", "finger")] + ["gymnasium/pusher.xml", "gymnasium/reacher.xml"]
PYBULLET_MJCF = ["ant.xml", "reacher.xml", "thrower.xml", "humanoid_symmetric_no_ground.xml",
                 "inverted_double_pendulum.xml", "hello_mjcf.xml"]
"""pybullet_data's own MJCF files (MuJoCo 1.x era suites), compared as the others."""
URDF_FILES = ["r2d2.urdf", "racecar/racecar.urdf", "a1/a1.urdf", "franka_panda/panda.urdf", "aliengo/aliengo.urdf",
              "kuka_iiwa/model.urdf", "cartpole.urdf", "pendulum5.urdf", "quadruped/minitaur.urdf",
              "quadruped/spirit40.urdf", "table/table.urdf"]


def _colliding_geom_pairs(m) -> set[tuple[tuple[int, int], tuple[int, int]]]:
    """The pairs of geoms whose masks let them collide (MuJoCo's rule), each geom named
    by its body and its rank among that body's collision geoms: the writer renames
    geoms and adds visual copies that collide with nothing."""
    rank, count = {}, {}
    for i in range(m.ngeom):
        if m.geom_contype[i] or m.geom_conaffinity[i]:
            b = int(m.geom_bodyid[i])
            rank[i] = (b, count.get(b, 0))
            count[b] = count.get(b, 0) + 1
    ids = sorted(rank)
    out = set()
    for k, i in enumerate(ids):
        for j in ids[k + 1:]:
            if rank[i][0] != rank[j][0] and (m.geom_contype[i] & m.geom_conaffinity[j]
                                             or m.geom_contype[j] & m.geom_conaffinity[i]):
                out.add(tuple(sorted((rank[i], rank[j]))))
    return out


@pytest.mark.parametrize("name", MJCF_FILES + [f"pybullet_data/{n}" for n in PYBULLET_MJCF])
def test_published_mjcf_compiles_and_moves_as_the_original(tmp_path, name):
    src = (Path(pybullet_data.getDataPath()) / "mjcf" / Path(name).name if name.startswith("pybullet_data/")
           else CORPUS / name)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing the file holds is left out on the way back
        out = write_model(read_model(src), tmp_path / "out" / Path(name).name)
    a, b = mujoco.MjModel.from_xml_path(str(src)), mujoco.MjModel.from_xml_path(str(out))
    assert [b.body(i).name for i in range(b.nbody)] == [a.body(i).name for i in range(a.nbody)]
    da, db = mujoco.MjData(a), mujoco.MjData(b)
    mujoco.mj_forward(a, da)
    mujoco.mj_forward(b, db)
    extent = float(np.abs(da.xpos).max())
    assert np.allclose(b.body_mass, a.body_mass, rtol=1e-9, atol=0)
    assert np.abs(db.xpos - da.xpos).max() <= 1e-6 * extent
    assert np.allclose(np.sort(b.body_inertia, axis=1), np.sort(a.body_inertia, axis=1), rtol=1e-6,
                       atol=1e-12 * float(a.body_inertia.max()))
    assert b.njnt == a.njnt and np.allclose(b.jnt_range, a.jnt_range)
    assert _colliding_geom_pairs(b) == _colliding_geom_pairs(a)
    assert (b.nq, b.nv, b.nu) == (a.nq, a.nv, a.nu)
    for _ in range(200):
        mujoco.mj_step(a, da)
        mujoco.mj_step(b, db)
    assert np.abs(db.qpos - da.qpos).max() <= 1e-6 * max(1.0, extent)


def _pybullet_links(path: Path) -> dict[str, tuple[float, np.ndarray]]:
    """Link name -> (mass, zero-pose position) as PyBullet loads the file."""
    c = pb.connect(pb.DIRECT)
    pb.setAdditionalSearchPath(str(CORPUS), physicsClientId=c)  # package://example-robot-data/...
    try:
        if path.suffix == ".sdf":
            bodies = pb.loadSDF(str(path), physicsClientId=c)
        else:
            bodies = [pb.loadURDF(str(path), physicsClientId=c, flags=pb.URDF_USE_INERTIA_FROM_FILE)]
        out = {}
        for body in bodies:
            base = pb.getBasePositionAndOrientation(body, physicsClientId=c)[0]
            out[pb.getBodyInfo(body, physicsClientId=c)[0].decode()] = (
                pb.getDynamicsInfo(body, -1, physicsClientId=c)[0], np.array(base))
            for i in range(pb.getNumJoints(body, physicsClientId=c)):
                name = pb.getJointInfo(body, i, physicsClientId=c)[12].decode()
                state = pb.getLinkState(body, i, computeForwardKinematics=True, physicsClientId=c)
                out[name] = (pb.getDynamicsInfo(body, i, physicsClientId=c)[0], np.array(state[4]))
        return out
    finally:
        pb.disconnect(c)


def _same_bodies(a: dict, b: dict) -> None:
    """The same bodies with the same masses and zero-pose positions; only massless links
    (merged frames; the dummy links of DoF chains, which the writers give a millionth of
    their child's mass) may differ in name or number."""
    tiny = 2e-6 * max(m for m, _ in a.values())
    assert {n for n, (m, _) in a.items() if m > tiny} == {n for n, (m, _) in b.items() if m > tiny}
    assert all(a[n][0] <= tiny for n in set(a) - set(b)) and all(b[n][0] <= tiny for n in set(b) - set(a))
    extent = max(float(np.abs(p).max()) for _, p in a.values())
    for link in set(a) & set(b):
        assert b[link][0] == pytest.approx(a[link][0], rel=1e-9, abs=1e-12), link
        assert np.abs(b[link][1] - a[link][1]).max() <= 1e-6 * extent, link


@pytest.mark.parametrize("name", URDF_FILES)
def test_published_urdf_loads_in_pybullet_as_the_original(tmp_path, name):
    src = Path(pybullet_data.getDataPath()) / name
    out = write_model(read_model(src), tmp_path / "out" / Path(name).name)
    _same_bodies(_pybullet_links(src), _pybullet_links(out))


ROBOT_DATA = CORPUS / "example-robot-data"
ROBOT_DATA_FILES = ["double_pendulum_description/urdf/double_pendulum.urdf",
                    "double_pendulum_description/urdf/double_pendulum_continuous.urdf",
                    "double_pendulum_description/urdf/double_pendulum_simple.urdf",
                    "hector_description/robots/quadrotor_base.urdf"]
"""example-robot-data 6.0.0 (Gepetto's robots for Pinocchio; BSD-2; package:// meshes)."""


@pytest.mark.parametrize("name", ROBOT_DATA_FILES)
def test_robot_data_urdf_loads_in_pybullet_as_the_original(tmp_path, name):
    src = ROBOT_DATA / "robots" / name
    out = write_model(read_model(src, model_dir=ROBOT_DATA), tmp_path / "out" / Path(name).name)
    _same_bodies(_pybullet_links(src), _pybullet_links(out))


def test_neuromechfly_sdf_loads_in_pybullet_as_the_original(tmp_path):
    """The published NeuroMechFly SDF (shared data), in mm and g as PyBullet reads its numbers."""
    from conftest import NMF_SDF
    from scan2sim.exporters.units import MM_G
    if not NMF_SDF.exists():
        pytest.skip("the shared NeuroMechFly data is not here")
    model = read_model(NMF_SDF, units=MM_G, allow_outside_paths=True)
    out = write_model(model, tmp_path / "out" / "nmf.sdf", units=MM_G, flavor="pybullet")
    _same_bodies(_pybullet_links(NMF_SDF), _pybullet_links(out))
