"""The README demo: a synthetic insect built by the mesh pipeline (sample -> mesh ->
build) walks forward on flat ground with `scan2sim simulate MODEL --oscillators tripod`,
carrying its weight on its feet."""

import numpy as np
import pytest
import yaml

from scan2sim.cli import main
from scan2sim.errors import UserError
from scan2sim.exporters.formats import read_model
from scan2sim.headless.controllers.oscillators import Oscillators
from scan2sim.headless.controllers.tripod import TRIPOD, _Leg, tripod_network_for
from scan2sim.headless.legs import leg_tips
from scan2sim.exporters.runlog import read_log


def test_tripod_network_moves_each_foot_on_a_forward_stroke(sample):
    """Pure kinematics on the exporters' sample insect: every foot of the network's
    posture path moves forward while lifted and back while down, and the legs are
    coupled in two antiphase tripods."""
    net = tripod_network_for(sample)
    assert set(net["oscillators"]) == set(TRIPOD)
    biases = {(c["from"], c["to"]): c["bias"] for c in net["couplings"]}
    assert biases[("LF", "RM")] == 0 and abs(biases[("LF", "RF")]) == pytest.approx(np.pi)
    size = sample.extent()
    for leg, tip in leg_tips([lk.name for lk in sample.links]).items():
        chain = _Leg.of(sample, leg, tip)
        mine = {m["dof"]: m for m in net["muscles"] if m["oscillator"] == leg}
        assert set(mine) == {d.name for d in chain.dofs}
        theta = np.linspace(0, 2 * np.pi, 64, endpoint=False)
        feet = np.array([chain.foot(np.array([mine[d.name]["rest"] + mine[d.name]["alpha"] / (2 * mine[d.name]["beta"])
                                              * np.cos(t + mine[d.name]["phase"]) for d in chain.dofs]))
                         for t in theta])
        x, z = feet[:, 0], feet[:, 2]
        assert np.ptp(x) > 0.05 * size  # a real stroke
        forward = np.gradient(x) > 0
        assert z[forward].mean() > z[~forward].mean() + 0.01 * size  # lifted while swinging forward
        assert np.ptp(feet[:, 1]) < 0.5 * np.ptp(x)  # not a sideways push


def test_leg_kinematics_and_jacobian_are_those_of_the_hinges(sample):
    """The foot is the built foot turned about each hinge's built axis and centre, the
    last hinge first (independent of the product-of-exponentials code), and the analytic
    Jacobian equals central differences of it."""
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(3)
    for leg, tip in leg_tips([lk.name for lk in sample.links]).items():
        chain = _Leg.of(sample, leg, tip)
        for _ in range(4):
            q = rng.normal(0, 0.6, len(chain.dofs))
            p = chain.foot0.copy()
            for k in reversed(range(len(q))):
                p = chain.centres[k] + Rotation.from_rotvec(chain.axes[k] * q[k]).apply(p - chain.centres[k])
            foot, jac = chain.pose(q)
            np.testing.assert_allclose(foot, p, rtol=0, atol=1e-12 * sample.extent())
            eps = 1e-6
            numeric = np.column_stack([(chain.foot(q + eps * e) - chain.foot(q - eps * e)) / (2 * eps)
                                       for e in np.eye(len(q))])
            np.testing.assert_allclose(jac, numeric, rtol=0, atol=1e-7 * np.abs(numeric).max())


def test_tripod_needs_six_named_legs(sample):
    import copy
    legless = copy.deepcopy(sample)
    for lk in legless.links:
        lk.name = lk.name.replace("Tarsus", "Foot")
    with pytest.raises(UserError, match="six legs"):
        tripod_network_for(legless)


@pytest.mark.slow
def test_synthetic_insect_walks_forward_in_mujoco(insect, tmp_path, capsys):
    out = tmp_path / "walk.h5"
    assert main(["simulate", str(insect / "model.xml"), "--oscillators", "tripod", "--scene", "flat",
                 "--duration", "1", "--out", str(out), "--no-progress"]) == 0
    log = read_log(out)
    assert log.attrs["engine"] == "mujoco" and log.attrs["status"] == "finished"
    assert log.attrs["controller"]["network"] == "tripod"
    com = log.data["com"]
    dx, dy = com[-1, :2] - com[0, :2]
    size = read_model(insect / "model.json").extent()
    assert dx > 0.5 * size  # half a body length forward in 1 s
    assert abs(dy) < 0.25 * dx
    fz = log.data["contacts/normal_force"][:, :, 2]
    weight = log.attrs["total_mass"] * 9.81
    assert abs(fz[len(fz) // 2:].sum(1).mean() / weight - 1) < 0.1
    feet = [log.link_index(n) for n in log.link_names if "Tarsus" in n]
    assert fz[:, feet].sum() > 0.95 * fz.sum()  # on its feet, not on its belly or back
    # The network the run used can be written out and run again from YAML.
    net = tmp_path / "tripod.yaml"
    net.write_text(yaml.safe_dump(log.attrs["controller"]["spec"]))
    assert sorted(Oscillators(net).names) == sorted(log.attrs["controller"]["oscillators"])


@pytest.mark.slow
def test_synthetic_insect_stands_in_pybullet(insect, tmp_path):
    """PyBullet's explicit joint damping made the scanned insect's legs diverge within
    three steps; capped at the DoF's inertia / dt, the insect lands and stands."""
    out = tmp_path / "stand.h5"
    assert main(["simulate", str(insect / "model.sdf"), "--scene", "flat", "--duration", "0.3", "--out", str(out),
                 "--no-progress"]) == 0
    log = read_log(out)
    assert log.attrs["status"] == "finished"
    assert log.attrs["physics"]["pybullet_damping_capped"]
    late = slice(len(log.times) // 2, None)
    assert np.abs(log.data["joints/velocity"][late]).max() < 20
    fz = log.data["contacts/normal_force"][late, :, 2].sum(1)
    assert abs(fz.mean() / (log.attrs["total_mass"] * 9.81) - 1) < 0.1
    points = log.data["contacts/point"][late].reshape(-1, 3)
    size = read_model(insect / "model.json").extent()
    assert abs(np.nanmedian(points[:, 2]) - log.attrs["ground_height"]) < 0.01 * size  # the floor the log names
