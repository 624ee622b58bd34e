"""The runner's two loops log the same run: an open-loop plan handed to the engine a
block at a time (MuJoCo: raw arrays decoded in the log process) and a controller
called every step with the observation."""

import numpy as np
import pytest

from conftest import NMF
from scan2sim.headless.controllers.replay import Replay
from scan2sim.headless.log import read_log
from scan2sim.headless.runner import RunConfig, simulate
from scan2sim.headless.scene import Scene

SDF = NMF / "sdf" / "neuromechfly_noLimits.sdf"
ANGLES = NMF / "walking_fly1_joint_angles.csv"
pytestmark = pytest.mark.skipif(not SDF.exists(), reason="NeuroMechFly data not present")


class StepByStep(Replay):
    """The same replay without a plan: the runner calls `step` every step."""

    def plan(self, times):
        return None


def _run(engine, controller, out):
    return simulate(RunConfig(str(SDF), str(out), controller, engine=engine, units="mm-g", allow_outside_paths=True,
                              scene=Scene("treadmill"), duration=0.06, flush_interval=0.025, progress=False))


@pytest.mark.parametrize("engine", ["mujoco", "pybullet"])
def test_planned_and_stepped_replays_log_the_same(engine, tmp_path):
    a = _run(engine, Replay(ANGLES), tmp_path / "plan.h5")
    b = _run(engine, StepByStep(ANGLES), tmp_path / "step.h5")
    assert a.status == b.status == "finished" and a.steps == b.steps == 120
    la, lb = read_log(a.out), read_log(b.out)
    assert la.n_steps == lb.n_steps == 121
    assert set(la.data) == set(lb.data)
    for key in la.data:
        x, y = la.data[key], lb.data[key]
        assert x.shape == y.shape, key
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=key)
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-15, equal_nan=True, err_msg=key)
    touching = np.abs(la.data["contacts/normal_force"]).sum() > 0
    assert touching


@pytest.mark.parametrize("block", [1, 7, 50, 500])
def test_blocks_cover_the_run_and_fit_the_shared_slots(block):
    from scan2sim.headless.runner import _block_length
    for n in (1, 7, 60, 120, 599, 600, 2000, 2101):
        left, sizes = n, []
        while left:
            b = _block_length(block, left)
            assert 1 <= b <= block
            sizes.append(b)
            left -= b
        assert sum(sizes) == n
