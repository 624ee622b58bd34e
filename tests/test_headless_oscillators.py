"""A tripod network of phase oscillators driving Ekeberg muscles walks NeuroMechFly
forward on the treadmill, in PyBullet and in MuJoCo."""


import numpy as np
import pytest
import yaml

from conftest import NMF
from scan2sim.errors import UserError
from scan2sim.headless.analyze import analyze
from scan2sim.headless.controllers.oscillators import Oscillators
from scan2sim.headless.controllers.tripod import tripod_from_replay
from scan2sim.exporters.runlog import read_log
from scan2sim.headless.runner import RunConfig, simulate
from scan2sim.headless.scene import Scene
from scan2sim.headless.scores import forward_turn

DATA = NMF
SDF = DATA / "sdf" / "neuromechfly_noLimits.sdf"
pytestmark = pytest.mark.skipif(not SDF.exists(), reason="NeuroMechFly data not present")


def test_tripod_network_shape():
    net = tripod_from_replay(DATA / "walking_fly1_joint_angles.csv")
    assert set(net["oscillators"]) == {"LF", "LM", "LH", "RF", "RM", "RH"}
    assert 3 < net["frequency"] < 30
    biases = {(c["from"], c["to"]): c["bias"] for c in net["couplings"]}
    assert biases[("LF", "RM")] == 0 and abs(biases[("LF", "RF")]) == pytest.approx(np.pi)


@pytest.mark.parametrize("engine", ["pybullet", "mujoco"])
def test_tripod_walks_forward_on_treadmill(tmp_path, engine):
    if engine == "mujoco":
        pytest.importorskip("scan2sim.exporters.mjcf")
    net = tmp_path / "tripod.yaml"
    net.write_text(yaml.safe_dump(tripod_from_replay(DATA / "walking_fly1_joint_angles.csv")))
    out = tmp_path / "osc.h5"
    simulate(RunConfig(str(SDF), str(out), Oscillators(net), engine=engine, units="mm-g", allow_outside_paths=True,
                       scene=Scene("treadmill"), duration=0.3, progress=False))
    log = read_log(out)
    assert log.attrs["controller"]["kind"] == "oscillators" and log.attrs["engine"] == engine
    phase = log.data["controller/phase"]
    names = log.attrs["controller"]["oscillators"]
    lf, rf, rm = (phase[-1, names.index(n)] for n in ("LF", "RF", "RM"))
    assert abs(np.angle(np.exp(1j * (lf - rm)))) < 0.1  # tripod: LF with RM
    assert abs(abs(np.angle(np.exp(1j * (lf - rf)))) - np.pi) < 0.1  # against RF
    s = analyze(out, tmp_path / "an", plots=False)
    assert s["fictive_forward_speed_m_s"] > 2e-4
    assert forward_turn(log) > 0


def test_bad_network(tmp_path):
    p = tmp_path / "n.yaml"
    p.write_text("oscillators: {A: {}}\nmuscles: [{dof: j, oscillator: B, alpha: 1, beta: 1}]\n")
    with pytest.raises(UserError, match="oscillator 'B'"):
        Oscillators(p)
