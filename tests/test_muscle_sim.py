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


NETWORK = {"oscillators": {"tug": {"frequency": 2.0, "amplitude": 1.0, "phase": 0.3}},
           "excitations": [{"muscle": "muscle1", "oscillator": "tug", "gain": 0.8, "offset": 0.05},
                           {"muscle": "muscle2", "oscillator": "tug", "role": "extensor", "gain": 0.8,
                            "offset": 0.05}]}


def test_an_oscillator_drives_a_flexor_extensor_pair(tmp_path):
    """TugOfWar's two muscles as one oscillator's flexor and extensor (a network YAML
    given to --muscles): the logged excitations are the oscillator's drives, in
    antiphase, and the block swings at the oscillator's frequency."""
    import yaml
    from scan2sim.cli import main
    target = write_model(read_osim(osim_path("TugOfWar")), tmp_path / "model")
    net = tmp_path / "net.yaml"
    net.write_text(yaml.safe_dump(NETWORK))
    out = tmp_path / "run.h5"
    assert main(["simulate", str(target), "--muscles", str(net), "--engine", "pybullet", "--scene", "flat",
                 "--free-tether", "--duration", "1", "--timestep", "5e-4", "--out", str(out), "--no-progress"]) == 0
    with h5py.File(out) as f:
        t, u = f["times"][:], f["muscles/excitation"][:]
        names = [n.decode() if isinstance(n, bytes) else n for n in f["joints/names"][:]]
        z = f["joints/position"][:, names.index("block_tz")]
    # Row i holds the excitation of the step that ended there, taken at its start.
    at = np.concatenate([[0.0], t[:-1]])
    c = np.cos(0.3 + 2 * np.pi * 2.0 * at)
    np.testing.assert_allclose(u[:, 0], 0.05 + 0.8 * (1 + c) / 2, atol=1e-9)
    np.testing.assert_allclose(u[:, 1], 0.05 + 0.8 * (1 - c) / 2, atol=1e-9)
    swing = np.abs(np.fft.rfft(z - z.mean()))
    assert np.fft.rfftfreq(len(z), t[1] - t[0])[swing.argmax()] == pytest.approx(2.0, abs=0.25)
    assert np.ptp(z) > 0.01


@pytest.mark.parametrize("change, message", [
    ({"muscle": "biceps"}, "excitation names muscle 'biceps', which is not a muscle of the model"),
    ({"oscillator": "LF"}, "names oscillator 'LF', which is not defined"),
    ({"role": "agonist"}, "role 'agonist'; use flexor or extensor"),
    ({"gain": -1}, "gain of 'muscle1'"),
])
def test_bad_network_excitations_are_one_sentence(change, message):
    from scan2sim.errors import UserError
    from scan2sim.headless.controllers.muscles import Excitations
    spec = {**NETWORK, "excitations": [{**NETWORK["excitations"][0], **change}]}
    with pytest.raises(UserError, match=message.replace("(", r"\(").replace(")", r"\)")):
        Excitations(spec, ["muscle1", "muscle2"], 5e-4)


def test_an_osim_file_simulates_as_given(tmp_path):
    """`scan2sim simulate model.osim` converts it for MuJoCo (it was a KeyError)."""
    from scan2sim.cli import main
    out = tmp_path / "run.h5"
    assert main(["simulate", str(osim_path("TugOfWar")), "--muscles", "muscle1=0.5,muscle2=0.2", "--free-tether",
                 "--duration", "0.05", "--out", str(out), "--no-progress"]) == 0
    with h5py.File(out) as f:
        assert f.attrs["engine"] == "mujoco" and f["muscles/tendon_force"].shape[1] == 2


def test_a_rigid_tendon_thelen_muscle_is_refused_with_a_sentence():
    from scan2sim.errors import UserError
    mu = read_osim(osim_path("TugOfWar")).muscles[0]
    mu.tendon = "rigid"
    with pytest.raises(UserError, match="Thelen 2003 muscle runs with an elastic tendon only"):
        hill.check_simulated(mu)
