"""The shared fly-1 walk replayed on the fitted treadmill in PyBullet (SDF) and MuJoCo
(MJCF), default settings: what issue 11 asks of the physics. Items that do not hold yet
are strict xfails with the figure measured (docs/simulation.md, Known limits)."""

import json

import numpy as np
import pytest

from conftest import NMF
from scan2sim.cli import main
from scan2sim.headless.gait import gait
from scan2sim.headless.controllers.replay import Replay
from scan2sim.exporters.runlog import read_log
from scan2sim.headless.runner import RunConfig, simulate
from scan2sim.headless.scene import Physics, Scene
from scan2sim.headless.scores import between_engines, forward_turn, peak_contact_force, tracking

SDF = NMF / "sdf" / "neuromechfly_noLimits.sdf"
ANGLES = NMF / "walking_fly1_joint_angles.csv"
pytestmark = [pytest.mark.skipif(not SDF.exists(), reason="NeuroMechFly data not present"), pytest.mark.slow]


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    out = {}
    tmp = tmp_path_factory.mktemp("treadmill")
    for engine in ("pybullet", "mujoco"):
        path = tmp / f"{engine}.h5"
        simulate(RunConfig(str(SDF), str(path), Replay(ANGLES), engine=engine, units="mm-g", allow_outside_paths=True,
                           scene=Scene("treadmill"), progress=False))
        out[engine] = read_log(path)
    return out


def weight(log):
    return log.attrs["total_mass"] * 9.81


def test_ball_fit_is_recorded_and_the_same_in_both_engines(logs):
    fits = [log.attrs["ball"]["fit"] for log in logs.values()]
    for fit, log in zip(fits, logs.values()):
        assert set(fit) >= {"centre", "pitch", "residual", "stance", "touching", "tolerance"}
        np.testing.assert_allclose(log.attrs["ball"]["position"], fit["centre"])
        # The log's scene is the scene as run: it places the same ball again.
        np.testing.assert_allclose(Scene(**log.attrs["scene"]).ball.position, fit["centre"])
        assert abs(fit["pitch"]) < 0.5 and fit["residual"] < 1e-3
        # The kinematic stance of a walking fly: 65-80 % of the cycle.
        assert all(0.6 < v < 0.85 for v in fit["stance"].values())
    np.testing.assert_allclose(fits[0]["centre"], fits[1]["centre"], atol=1e-7)


def test_pybullet_duty_factors_are_those_of_walking(logs):
    duty = gait(logs["pybullet"]).duty_factors
    assert all(0.55 <= v <= 0.9 for v in duty.values()), duty


@pytest.mark.xfail(strict=True, reason="MuJoCo LH duty 0.47 (the others 0.60-0.77)")
def test_mujoco_duty_factors_are_those_of_walking(logs):
    duty = gait(logs["mujoco"]).duty_factors
    assert all(0.55 <= v <= 0.9 for v in duty.values()), duty


def test_engines_mostly_agree_on_stance(logs):
    agree = between_engines(logs["pybullet"], logs["mujoco"])["stance_agreement"]
    assert min(agree.values()) >= 0.85, agree


@pytest.mark.xfail(strict=True, reason="LH 0.88 and RH 0.90 (the others 0.91-0.93)")
def test_engines_agree_on_stance_on_every_leg(logs):
    agree = between_engines(logs["pybullet"], logs["mujoco"])["stance_agreement"]
    assert min(agree.values()) >= 0.9, agree


def test_mujoco_actuators_never_exceed_their_caps_and_held_joints_are_welded(logs):
    log = logs["mujoco"]
    replayed = set(log.attrs["controller"]["dofs"])
    tau = log.data["joints/torque"]
    cap = weight(log) * 5.06e-3 * 1.0001  # TORQUE_CAP x M g x extent
    for k, name in enumerate(log.dof_names):
        if name in replayed:
            assert np.abs(tau[:, k]).max() <= cap, name
        else:  # welded: still at its start, no torque computed
            q = log.data["joints/position"][:, k]
            assert np.ptp(q) == 0 and np.isnan(tau[:, k]).all(), name


@pytest.mark.xfail(strict=True, reason="MuJoCo peaks at 54 x body weight at t = 0, mean 14.8 "
                                       "(its contacts stop the armature it adds to the hinges)")
def test_mujoco_contact_forces_stay_physical(logs):
    assert peak_contact_force(logs["mujoco"]) <= 20


def test_without_armature_mujoco_forces_are_physical(logs, tmp_path):
    # The default armature (5e-2 M L², ~1000 x a tarsal segment's inertia) is what the
    # contacts must stop: without it the same replay stays within a few body weights.
    path = tmp_path / "bare.h5"
    simulate(RunConfig(str(SDF), str(path), Replay(ANGLES), engine="mujoco", units="mm-g", allow_outside_paths=True,
                       scene=Scene("treadmill"), physics=Physics(armature=0.0), progress=False))
    peak = peak_contact_force(read_log(path))
    assert peak <= 5 and peak < 0.1 * peak_contact_force(logs["mujoco"])


@pytest.mark.xfail(strict=True, reason="MuJoCo's mean vertical force is 51 x PyBullet's, and PyBullet's is not "
                                       "converged (0.12-6.85 x with 10-3000 solver iterations)")
def test_engines_agree_on_mean_vertical_force(logs):
    assert between_engines(logs["pybullet"], logs["mujoco"])["vertical_force_ratio"] == pytest.approx(1, abs=0.3)


def test_both_track_and_turn_the_ball_forward(logs):
    for engine, log in logs.items():
        assert tracking(log)["all"] < 0.06, engine
        assert forward_turn(log) > 0.1, engine


@pytest.mark.xfail(strict=True, reason="0.043 in PyBullet, 0.045 in MuJoCo: the recorded stance paths lie up "
                                       "to 0.5 mm off any sphere of the ball's radius, and the ball stops the tarsi "
                                       "(PyBullet converged, 3000 iterations: 0.014, LH duty 0.30)")
def test_both_track_within_003_rad(logs):
    assert max(tracking(log)["all"] for log in logs.values()) <= 0.03


@pytest.mark.xfail(strict=True, reason="Spearman 0.29")
def test_engines_agree_on_ball_velocity(logs):
    assert between_engines(logs["pybullet"], logs["mujoco"])["spearman_forward_velocity"] >= 0.8


def test_analyze_compare_and_own_labels_give_known_answers(logs, tmp_path):
    a, b = logs["pybullet"], logs["mujoco"]
    assert main(["analyze", str(a.path), "--compare", str(b.path), "--out", str(tmp_path / "cmp")]) == 0
    cmp = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert cmp["engines"] == ["pybullet", "mujoco"] and set(cmp["stance_agreement"]) == set(gait(a).legs)
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 1000
    # The run's own stance as labels (every 4th step) and its own ball velocity, in
    # FicTrac's layout through a monotone transform: 100 % and rho = 1.
    g = gait(a)
    rows = np.arange(0, len(a.times), 4)
    labels = tmp_path / "stance.csv"
    labels.write_text("time_s," + ",".join(g.legs) + "\n" + "".join(
        f"{a.times[i]:.6f}," + ",".join(str(int(v)) for v in g.stance[i]) + "\n" for i in rows))
    v = -a.data["ball/angular_velocity"][rows, 1]
    dat = np.zeros((len(rows), 25))
    dat[:, 19] = np.cumsum(np.exp(v)) * 4 * 5e-4  # integrated forward motion of rate exp(v)
    dat[:, 21] = a.times[rows] * 1e3
    np.savetxt(tmp_path / "ft.dat", dat, delimiter=",")
    out = tmp_path / "lab"
    assert main(["analyze", str(a.path), "--labels", str(labels), "--fictrac", str(tmp_path / "ft.dat"),
                 "--out", str(out)]) == 0
    scored = json.loads((out / "labels_comparison.json").read_text())
    assert scored["mean"]["agreement"] == 1.0 and scored["mean"]["agreement_padded"] == 1.0
    assert scored["fictrac"]["spearman_forward_velocity"] > 0.99
    assert (out / "labels_comparison.png").stat().st_size > 1000
