"""Hill muscles against OpenSim 4.6: Thelen 2003 forces and fibre velocity for the same
state, and TugOfWar simulated forward with the same excitations in both engines."""

import h5py
import numpy as np
import pytest

from scan2sim.exporters.formats import write_model
from scan2sim.exporters.osim_read import read_osim
from scan2sim.headless import hill
from scan2sim.headless.config import run_config
from scan2sim.headless.runner import simulate

from test_osim import osim_path

EXCITATIONS = {"muscle1": 0.5, "muscle2": 0.2}


def test_thelen_matches_opensim_state_by_state():
    osim = pytest.importorskip("opensim")
    path = osim_path("TugOfWar")
    model = read_osim(path)
    om = osim.Model(str(path))
    state = om.initSystem()
    coordinate = om.getCoordinateSet().get("block_tz")
    checked = 0
    for mu in model.muscles:
        ref = osim.Thelen2003Muscle.safeDownCast(om.getMuscles().get(mu.name))
        for q in np.linspace(-0.1, 0.1, 5):
            coordinate.setValue(state, float(q))
            for a in (0.05, 0.6, 1.0):
                for fiber in np.linspace(0.06, 0.15, 7):
                    ref.setActivation(state, a)
                    ref.setFiberLength(state, float(fiber))
                    om.realizeDynamics(state)
                    s = hill.evaluate(mu, hill.MuscleState(a, float(fiber), mtu_length=ref.getLength(state)))
                    expected = (ref.getTendonForce(state), ref.getActiveFiberForce(state),
                                ref.getPassiveFiberForce(state), ref.getFiberVelocity(state))
                    got = (s.tendon_force, s.active_fiber_force, s.passive_fiber_force, s.fiber_velocity)
                    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)
                    checked += 1
    assert checked == 210


def opensim_forward(path, excitations, times):
    """OpenSim's forward simulation of a TugOfWar file under constant excitations: the
    block's position at `times`."""
    osim = pytest.importorskip("opensim")
    om = osim.Model(str(path))
    ctrl = osim.PrescribedController()
    for name, u in excitations.items():
        ctrl.addActuator(om.getMuscles().get(name))
        ctrl.prescribeControlForActuator(name, osim.Constant(u))
    om.addController(ctrl)
    state = om.initSystem()
    om.equilibrateMuscles(state)
    manager = osim.Manager(om)
    manager.setIntegratorAccuracy(1e-8)
    manager.initialize(state)
    out = []
    for t in times:
        state = manager.integrate(float(t))
        out.append(om.getCoordinateSet().get("block_tz").getValue(state))
    return np.array(out)


def tug_against_opensim(path, engine, tmp_path, excitations=EXCITATIONS):
    """A TugOfWar file read, written for `engine`, run 1 s under the excitations: the
    block's position and OpenSim's at 20 times from 0.05 s."""
    model = read_osim(path)
    target = write_model(model, tmp_path / ("tug.xml" if engine == "mujoco" else "model"))
    # The reader turns OpenSim's y-up ground z-up, so gravity acts across the slider as there.
    spec = {"model": str(target), "out": str(tmp_path / "run.h5"), "engine": engine, "duration": 1.0,
            "scene": {"kind": "flat", "hold_tether": False}, "physics": {"timestep": 5e-4},
            "controller": {"kind": "muscles", "excitations": excitations}, "progress": False}
    assert simulate(run_config(spec)).status == "finished"
    with h5py.File(tmp_path / "run.h5") as f:
        names = [n.decode() if isinstance(n, bytes) else n for n in f["joints/names"][:]]
        times, z = f["times"][:], f["joints/position"][:, names.index("block_tz")]
        assert f["muscles/tendon_force"].shape == (len(times), len(model.muscles))
    sample = np.linspace(0.05, 1.0, 20)
    return np.interp(sample, times, z), opensim_forward(path, excitations, sample)


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["mujoco", "pybullet"])
def test_tug_of_war_follows_opensim(engine, tmp_path):
    pytest.importorskip("opensim")
    ours, ref = tug_against_opensim(osim_path("TugOfWar"), engine, tmp_path)
    assert ref[-1] < -0.03  # the stronger-driven muscle wins
    assert np.abs(ours - ref).max() <= 0.02 * np.abs(ref).max()
