"""Kinematic replay of real fly walking on NeuroMechFly (read from its SDF) on the
spherical treadmill, in PyBullet and, through MJCF, in MuJoCo."""


import numpy as np
import pytest

from conftest import NMF
from scan2sim.headless.analyze import analyze
from scan2sim.headless.gait import gait
from scan2sim.headless.controllers.replay import Replay
from scan2sim.exporters.runlog import read_log
from scan2sim.headless.runner import RunConfig, simulate
from scan2sim.headless.scene import Scene
from scan2sim.headless.scores import forward_turn, tracking

DATA = NMF
SDF = DATA / "sdf" / "neuromechfly_noLimits.sdf"
ANGLES = DATA / "walking_fly1_joint_angles.csv"
pytestmark = pytest.mark.skipif(not SDF.exists(), reason="NeuroMechFly data not present")


def replay(tmp_path, engine, scene="treadmill", duration=0.2, **settings):
    out = tmp_path / f"{engine}_{scene}_{duration}.h5"
    simulate(RunConfig(str(SDF), str(out), Replay(ANGLES), engine=engine, units="mm-g", allow_outside_paths=True,
                       scene=Scene(scene), duration=duration, progress=False, **settings))
    return read_log(out)


def weight_fraction(log) -> float:
    """Mean vertical contact force over the second half of a run, against body weight."""
    fz = log.data["contacts/normal_force"][:, :, 2].sum(1)
    return float(fz[len(fz) // 2:].mean() / (log.attrs["total_mass"] * 9.81))


@pytest.fixture(scope="module")
def pybullet_log(tmp_path_factory):
    return replay(tmp_path_factory.mktemp("pb"), "pybullet", duration=0.3)


def test_pybullet_replay_tracks_and_turns_ball_forward(pybullet_log, tmp_path):
    log = pybullet_log
    assert log.attrs["status"] == "finished" and log.attrs["units"] == "SI"
    assert log.n_steps == 601
    assert tracking(log)["all"] < 0.06
    # Forward walking pushes the ball's top backwards: rotation about -y.
    assert forward_turn(log) > 1e-3
    summary = analyze(log.path, tmp_path / "an")
    assert summary["fictive_forward_speed_m_s"] > 0
    # Row 0 is the start, at the recorded posture: the target row 1 logs (its step's start).
    names = log.attrs["controller"]["dofs"]
    start = np.array([log.joint(n)[0] for n in names])
    np.testing.assert_allclose(start, log.data["controller/target_position"][1], atol=1e-12)
    assert summary["tracking_rms"] == tracking(log)["all"] and set(summary["tracking_rms_per_dof"]) == set(names)
    header = (tmp_path / "an" / "gait.csv").read_text().splitlines()[0]
    assert header == "time_s,LF,LM,LH,RF,RM,RH"
    assert (tmp_path / "an" / "gait.png").stat().st_size > 1000
    g = gait(log)
    assert g.stance.any(0).sum() >= 4  # most legs touch the ball at some point
    assert not g.stance.all()  # and they lift off


def test_everything_logged_in_si(pybullet_log):
    log = pybullet_log
    assert log.attrs["total_mass"] == pytest.approx(1e-6, rel=0.05)  # NeuroMechFly weighs 1 mg
    assert np.ptp(log.data["links/position"][0], axis=0).max() < 5e-3  # a fly is ~3 mm long
    assert log.attrs["ball"]["radius"] == pytest.approx(4.98e-3)
    q = log.data["links/quaternion"]
    np.testing.assert_allclose(np.linalg.norm(q, axis=2), 1.0, atol=1e-6)


@pytest.mark.slow
def test_pybullet_full_replay_and_weight_on_flat_ground(tmp_path):
    log = replay(tmp_path, "pybullet", duration=1.0)
    assert tracking(log)["all"] < 0.06
    assert forward_turn(log) > 1e-2
    flat = replay(tmp_path, "pybullet", scene="flat", duration=0.3)
    assert abs(weight_fraction(flat) - 1) < 0.05


@pytest.fixture(scope="module")
def mujoco_log(tmp_path_factory):
    pytest.importorskip("scan2sim.exporters.mjcf")
    return replay(tmp_path_factory.mktemp("mj"), "mujoco", duration=0.3)


def test_mujoco_replay_through_mjcf_tracks(mujoco_log):
    log = mujoco_log
    assert log.attrs["engine"] == "mujoco" and log.attrs["status"] == "finished"
    assert tracking(log)["all"] < 0.06


def test_engines_agree(pybullet_log, mujoco_log):
    a, b = pybullet_log, mujoco_log
    assert a.dof_names == b.dof_names and a.link_names == b.link_names
    np.testing.assert_allclose(a.data["links/position"][0], b.data["links/position"][0], atol=1e-7)
    names = a.attrs["controller"]["dofs"]
    qa = np.column_stack([a.joint(n) for n in names])
    qb = np.column_stack([b.joint(n) for n in names])
    assert np.sqrt(np.mean((qa - qb) ** 2)) < 0.05
    sa, sb = gait(a).stance, gait(b).stance
    assert (sa == sb).mean() >= 0.8


def test_mujoco_ball_turns_forward(mujoco_log, tmp_path):
    # It turned backwards while the ball's centre of mass sat one ball-centre offset below
    # its hinges (a pendulum), and barely at all on MuJoCo's default 20 ms contacts.
    log = mujoco_log
    assert forward_turn(log) > 1e-2
    assert analyze(log.path, tmp_path / "an", plots=False)["fictive_forward_speed_m_s"] > 0


def test_mujoco_ball_turns_the_way_a_force_pushes_it():
    """A tangential force on the top of a lone ball turns it by the rigid-body law, about
    the axis r × F, in both engines: the ball's inertial sits at its hinges."""
    import mujoco
    import pybullet as pb
    from scan2sim.headless.engines import make_engine
    from scan2sim.headless.scene import Physics
    from scan2sim.headless.source import open_source
    steps, force = 20, 1e-6
    turned = {}
    for engine in ("pybullet", "mujoco"):
        src = open_source(SDF, engine, "mm-g", allow_outside_paths=True)
        e = make_engine(src, Scene("treadmill", contact_links=[]), Physics())
        try:
            e.build_scene(e.start_q)
            centre, r, L = np.array(e.ball["position"]), e.ball["radius"], e.u.length
            top, f = (centre + [0, 0, r]) * L, [force * e.u.force, 0, 0]
            for _ in range(steps):
                if engine == "pybullet":
                    pb.applyExternalForce(e.ball_body, 2, f, top.tolist(), pb.WORLD_FRAME, physicsClientId=e.c)
                    pb.stepSimulation(physicsClientId=e.c)
                else:
                    b = e._ball_body
                    e.d.xfrc_applied[b, :3] = f
                    e.d.xfrc_applied[b, 3:] = np.cross(top - e.d.xipos[b], f)
                    mujoco.mj_step(e.m, e.d)
            turned[engine] = e.observe().ball_rotation
        finally:
            e.close()
            src.close()
    inertia = 0.4 * e.ball["mass"] * r * r
    expected = 0.5 * (force * r / inertia) * (steps * 5e-4) ** 2 * (1 + 1 / steps)  # semi-implicit Euler
    for engine, rot in turned.items():
        assert rot[1] == pytest.approx(expected, rel=0.05), engine
        assert np.abs(rot[[0, 2]]).max() < 1e-3 * rot[1], engine


@pytest.mark.parametrize("untether", [True, False], ids=["untethered", "free-planar-tether"])
def test_mujoco_replay_carries_its_weight_on_flat_ground(tmp_path, untether):
    # Diverged at ~6 ms while MuJoCo's 20 ms contacts let the fly sink and the PD was an
    # explicit torque fighting the contacts and the soft (5 % leaking) locks.
    pytest.importorskip("scan2sim.exporters.mjcf")
    log = replay(tmp_path, "mujoco", scene="flat", duration=0.2, untether=untether)
    assert log.attrs["status"] == "finished"
    assert abs(weight_fraction(log) - 1) < 0.05
    assert tracking(log)["all"] < 0.06
    tarsi = [k for k, n in enumerate(log.link_names) if "Tarsus" in n]
    fz = log.data["contacts/normal_force"][:, :, 2]
    assert fz[:, tarsi].sum() > 0.8 * fz.sum()  # it stands on its feet, not on its belly
