"""Bad input gets one clear UserError and exit 2; a diverging run stops and keeps its log."""

import numpy as np
import pytest

from conftest import NMF
from scan2sim.cli import main
from scan2sim.errors import UserError
from scan2sim.headless.controllers.replay import Replay
from scan2sim.headless.controllers.user import UserController
from scan2sim.headless.engines.base import DivergenceError
from scan2sim.exporters.runlog import read_log
from scan2sim.headless.runner import RunConfig, simulate
from scan2sim.headless.scene import Scene

DATA = NMF
SDF = DATA / "sdf" / "neuromechfly_noLimits.sdf"
pytestmark = pytest.mark.skipif(not SDF.exists(), reason="NeuroMechFly data not present")


def run(controller, out, **kw):
    return simulate(RunConfig(str(SDF), str(out), controller, units="mm-g", allow_outside_paths=True,
                              progress=False, **kw))


def test_column_naming_no_dof(tmp_path):
    csv = tmp_path / "a.csv"
    csv.write_text("time_s,joint_LFCoxa,joint_LFCoxx\n0,0.1,0.2\n0.001,0.1,0.2\n")
    with pytest.raises(UserError, match="'joint_LFCoxx' names no DoF.*did you mean 'joint_LFCoxa'"):
        run(Replay(csv), tmp_path / "r.h5")
    assert not (tmp_path / "r.h5").exists()


def test_nan_in_table(tmp_path):
    csv = tmp_path / "a.csv"
    csv.write_text("time_s,joint_LFCoxa\n0,0.1\n0.001,nan\n")
    with pytest.raises(UserError, match="NaN value in data row 2"):
        Replay(csv)


def test_model_that_fails_to_load(tmp_path, capsys):
    bad = tmp_path / "bad.sdf"
    bad.write_text("<sdf version='1.6'><model name='m'><link name='a'>")
    code = main(["simulate", str(bad), "--out", str(tmp_path / "r.h5"), "--duration", "0.01"])
    err = capsys.readouterr().err
    assert code == 2 and "error:" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r.h5").exists()


def test_controller_that_raises(tmp_path):
    f = tmp_path / "ctl.py"
    f.write_text("def step(t, obs):\n    if t > 0.002:\n        raise RuntimeError('boom')\n    return {}\n")
    with pytest.raises(UserError, match="raised RuntimeError: boom"):
        run(UserController(f"{f}:step"), tmp_path / "r.h5", duration=0.01)
    log = read_log(tmp_path / "r.h5")
    assert log.attrs["status"] == "error" and log.n_steps >= 4


def test_user_controller_drives_joints(tmp_path):
    f = tmp_path / "ctl.py"
    f.write_text("def step(t, obs):\n    return {'position': {'joint_LFTibia': 1.0}}\n")
    run(UserController(str(f)), tmp_path / "r.h5", duration=0.02, scene=Scene("tethered"))
    assert read_log(tmp_path / "r.h5").joint("joint_LFTibia")[-1] == pytest.approx(1.0, abs=0.05)


def test_divergence_stops_and_keeps_log(tmp_path):
    f = tmp_path / "ctl.py"
    f.write_text("def step(t, obs):\n    return {'torque': {'joint_LFTibia': float('nan')}}\n")
    with pytest.raises(DivergenceError, match="diverged at t ="):
        run(UserController(str(f)), tmp_path / "r.h5", duration=0.05, scene=Scene("tethered"))
    log = read_log(tmp_path / "r.h5")
    assert log.attrs["status"] == "diverged" and np.isfinite(log.data["joints/position"]).all()
