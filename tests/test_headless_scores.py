"""Scores against hand labels and FicTrac, with files whose answers are known, and the
ball fit on paths whose ball is known."""

import json

import numpy as np
import pytest

from scan2sim.errors import UserError
from scan2sim.headless.scores import read_fictrac, read_labels, rank_correlation, stance_agreement
from scan2sim.headless.treadmill import fit_ball, pitched_gravity


def square(n, period, duty, shift=0):
    return ((np.arange(n) - shift) % period) < duty * period


def test_identical_stance_agrees_fully():
    s = square(400, 40, 0.7)
    assert stance_agreement(s, s) == 1.0
    assert stance_agreement(s, s, pad=1) == 1.0


@pytest.mark.parametrize("shift", [1, 2, 3])
def test_shifted_stance_scores_two_edges_per_cycle(shift):
    n, period = 400, 40
    a, b = square(n, period, 0.7), square(n, period, 0.7, shift)
    # Each cycle has two edges; a shift of k frames disagrees on k frames at each.
    assert stance_agreement(a, b) == pytest.approx(1 - 2 * shift / period, abs=1e-9)
    # Padding by one frame forgives one frame at each edge.
    assert stance_agreement(a, b, pad=1) == pytest.approx(1 - 2 * (shift - 1) / period, abs=1e-9)


def test_monotone_transform_correlates_perfectly():
    t = np.arange(2000) * 1e-3
    v = np.sin(2 * np.pi * 1.3 * t) + 0.3 * t
    assert rank_correlation(v, np.exp(3 * v) - 5, t) == pytest.approx(1.0)
    assert rank_correlation(v, -v, t) == pytest.approx(-1.0)


def write_labels(path, times, legs):
    rows = ["time_s," + ",".join(legs)]
    rows += [f"{t:.6f}," + ",".join(str(int(legs[k][i])) for k in legs) for i, t in enumerate(times)]
    path.write_text("\n".join(rows) + "\n")


def write_fictrac(path, times, forward):
    data = np.zeros((len(times), 25))
    data[:, 0] = np.arange(1, len(times) + 1)
    data[:, 19] = np.cumsum(forward) * np.gradient(times)
    data[:, 21] = 1.7e12 + times * 1e3  # ms since the epoch
    np.savetxt(path, data, delimiter=", ", fmt="%.12g")


def test_files_read_back(tmp_path):
    t = np.arange(0, 1, 0.01)
    legs = {leg: square(len(t), 10, 0.6, k) for k, leg in enumerate(["LF", "LM", "LH", "RF", "RM", "RH"])}
    write_labels(tmp_path / "s.csv", t, legs)
    times, read = read_labels(tmp_path / "s.csv")
    np.testing.assert_allclose(times, t, atol=1e-6)
    assert all((read[k] == legs[k]).all() for k in legs)
    write_fictrac(tmp_path / "f.dat", t, 2 + np.sin(t))
    ft, fv = read_fictrac(tmp_path / "f.dat")
    np.testing.assert_allclose(ft, t, atol=1e-6)
    assert rank_correlation(fv, 2 + np.sin(t), t) == pytest.approx(1.0)


def test_bad_label_files_get_one_sentence(tmp_path):
    p = tmp_path / "s.csv"
    p.write_text("time_s,LF,XX\n0,1,0\n")
    with pytest.raises(UserError, match="not a leg"):
        read_labels(p)
    p.write_text("time_s,LF\n0,1\n0.1,2\n")
    with pytest.raises(UserError, match="stance is 0 or 1"):
        read_labels(p)
    (tmp_path / "f.dat").write_text("1, 2, 3\n")
    with pytest.raises(UserError, match="columns"):
        read_fictrac(tmp_path / "f.dat")


def rolling_paths(centre, radius, rng, legs=6, n=200):
    """Tips that roll on a known sphere in stance (moving rearwards) and lift in swing."""
    paths = {}
    for k in range(legs):
        phase = np.arange(n) / 40.0 + k / legs
        s = phase % 1.0
        stance = s < 0.7
        x = np.where(stance, 0.4e-3 - s / 0.7 * 0.8e-3, -0.4e-3 + (s - 0.7) / 0.3 * 0.8e-3)
        y = (k % 3 - 1) * 0.8e-3 * (1 if k < 3 else -1)
        base = np.column_stack([centre[0] + x + (k % 3 - 1) * 1e-3, centre[1] + np.full(n, y)])
        z = centre[2] + np.sqrt(radius ** 2 - ((base - centre[:2]) ** 2).sum(1))
        lift = np.where(stance, 0.0, np.sin(np.pi * (s - 0.7) / 0.3) * 0.3e-3)
        paths[f"L{k}"] = np.column_stack([base, z + lift]) + rng.normal(0, 2e-6, (n, 3))
    return paths


@pytest.mark.parametrize("centre", [(0.2e-3, 0.0, -5.0e-3), (-0.3e-3, 0.1e-3, -4.7e-3)])
def test_ball_fit_finds_the_ball_the_tips_roll_on(centre):
    centre, r = np.array(centre), 4.98e-3
    paths = rolling_paths(centre, r, np.random.default_rng(1))
    com = np.array([0.0, 0.0, 1e-3])
    fit = fit_ball(paths, r, com, tolerance=10e-6)
    np.testing.assert_allclose(fit.centre, centre, atol=10e-6)
    assert fit.residual < 5e-6
    assert all(0.6 < v < 0.8 for v in fit.stance.values())
    assert fit.pitch == pytest.approx(np.arctan2(centre[0] - com[0], com[2] - centre[2]), abs=1e-3)
    # With its pitch given, the fit along that direction finds the same ball.
    again = fit_ball(paths, r, com, tolerance=10e-6, pitch=fit.pitch)
    np.testing.assert_allclose(again.centre, centre, atol=10e-6)
    assert json.loads(json.dumps(fit.to_dict()))["centre"] == list(fit.centre)


def test_pitched_gravity_points_from_the_body_to_the_ball():
    g = pitched_gravity(np.array([0, 0, -9.81]), 0.2)
    np.testing.assert_allclose(g / 9.81, [np.sin(0.2), 0, -np.cos(0.2)], atol=1e-12)


def test_negative_e_notation_numbers_are_values_not_options():
    from scan2sim.cli import VerbParser
    from scan2sim.errors import UserError
    from scan2sim.headless.cli import _simulate_args, simulate_spec
    p = VerbParser(prog="scan2sim simulate")
    _simulate_args(p)
    a = p.parse_args(["m.sdf", "--out", "r.h5", "--scene", "treadmill", "--ball-position", "-7.1e-05", "1E-4",
                      "-4.9e-3", "--tether-pitch", "-1.5e-1", "--timestep", "2.5e-4"])
    assert a.ball_position == [-7.1e-05, 1e-4, -4.9e-3] and a.tether_pitch == -0.15
    ball = simulate_spec(a)["scene"]["ball"]
    assert ball["position"] == [-7.1e-05, 1e-4, -4.9e-3] and ball["pitch"] == -0.15
    with pytest.raises(UserError, match="expected 3 arguments"):  # a real option is still an option
        p.parse_args(["m.sdf", "--out", "r.h5", "--ball-position", "-1e-3", "--scene"])


def test_forward_turn_follows_the_world_spin_not_the_hinge_angle(tmp_path):
    # The ball's x hinge at pi turns its y hinge upside down: a forward spin (omega_y = -2
    # rad/s in the world) then winds the y hinge angle up, as if the ball turned backwards.
    from scan2sim.exporters.runlog import read_log
    from scan2sim.headless.engines.base import Observation
    from scan2sim.headless.log import Header, LogWriter
    from scan2sim.headless.scores import forward_turn
    header = Header("mujoco", 1e-3, "m", ["a"], ["L0"], {"kind": "x"}, {"kind": "treadmill"}, {"timestep": 1e-3},
                    ball={"radius": 0.005, "mass": 5e-5})
    path = tmp_path / "spin.h5"
    with LogWriter(path, header) as w:
        for k in range(1001):
            t = k * 1e-3
            w.append(Observation(t, np.zeros(1), np.zeros(1), np.zeros(1), np.zeros((1, 3)),
                                 np.array([[1.0, 0, 0, 0]]), np.zeros((1, 3)), np.zeros((1, 3)),
                                 np.full((1, 3), np.nan), np.zeros(3), np.array([np.pi, 2 * t, 0.0]),
                                 np.array([0.0, -2.0, 0.0])))
    log = read_log(path)
    assert log.data["ball/rotation"][-1, 1] == pytest.approx(2.0)
    assert forward_turn(log) == pytest.approx(2.0)
