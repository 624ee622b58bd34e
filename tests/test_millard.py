"""Millard 2012 muscles against OpenSim 4.6's Millard2012EquilibriumMuscle: its four
curves for default and other parameters, forces and fibre velocity state by state, a
.osim round trip of the curve parameters, and TugOfWar with Millard muscles simulated
forward."""

import shutil

import numpy as np
import pytest
from lxml import etree

from scan2sim.exporters.formats import write_model
from scan2sim.exporters.osim_read import read_osim
from scan2sim.headless import hill, millard

from test_muscle_sim import tug_against_opensim
from test_osim import osim_path

THELEN_ONLY = ("FmaxTendonStrain", "FmaxMuscleStrain", "KshapeActive", "KshapePassive", "Af", "Flen",
               "fv_linear_extrap_threshold")
OTHER = {"ActiveForceLengthCurve": {"min_norm_active_fiber_length": 0.5, "transition_norm_fiber_length": 0.8,
                                    "max_norm_active_fiber_length": 1.7, "shallow_ascending_slope": 0.6,
                                    "minimum_value": 0.05},
         "ForceVelocityCurve": {"concentric_slope_at_vmax": 0.05, "concentric_slope_near_vmax": 0.3,
                                "isometric_slope": 4.0, "eccentric_slope_at_vmax": 0.02,
                                "eccentric_slope_near_vmax": 0.2, "max_eccentric_velocity_force_multiplier": 1.6,
                                "concentric_curviness": 0.5, "eccentric_curviness": 0.7},
         "FiberForceLengthCurve": {"strain_at_zero_force": 0.05, "strain_at_one_norm_force": 0.6,
                                   "stiffness_at_low_force": 0.3, "stiffness_at_one_norm_force": 3.5,
                                   "curviness": 0.6},
         "TendonForceLengthCurve": {"strain_at_one_norm_force": 0.06, "stiffness_at_one_norm_force": 30.0,
                                    "norm_force_at_toe_end": 0.6, "curviness": 0.4}}
DOMAINS = {"ActiveForceLengthCurve": (0.2, 2.1), "ForceVelocityCurve": (-1.3, 1.3),
           "FiberForceLengthCurve": (0.8, 1.9), "TendonForceLengthCurve": (0.98, 1.12)}


def millard_tug(tmp_path, curves: dict | None = None, rigid: bool = False, damping: float | None = None):
    """TugOfWar with its Thelen muscles made Millard muscles (OpenSim's defaults, or the
    given curve properties and fibre damping), as a file both OpenSim and scan2sim read."""
    tree = etree.parse(str(osim_path("TugOfWar")))
    for el in tree.iter("Thelen2003Muscle"):
        el.tag = "Millard2012EquilibriumMuscle"
        for tag in THELEN_ONLY:
            for child in el.findall(tag):
                el.remove(child)
        flag = el.find("ignore_tendon_compliance")
        if flag is None:
            flag = etree.SubElement(el, "ignore_tendon_compliance")
        flag.text = "true" if rigid else "false"
        if damping is not None:
            etree.SubElement(el, "fiber_damping").text = repr(damping)
        for curve, props in (curves or {}).items():
            c = etree.SubElement(el, curve, name=curve)
            for k, v in props.items():
                etree.SubElement(c, k).text = repr(v)
    out = tmp_path / "tug_millard.osim"
    tree.write(str(out))
    for f in osim_path("TugOfWar").parent.iterdir():
        if f.is_dir() and not (tmp_path / f.name).exists():
            shutil.copytree(f, tmp_path / f.name)
    return out


@pytest.mark.parametrize("given, rigid, damping", [(None, False, None), (OTHER, False, None), (OTHER, False, 0.0),
                                                   (OTHER, True, 0.0)],
                         ids=["defaults", "other", "other-undamped", "other-rigid-undamped"])
def test_curves_match_opensim(given, rigid, damping, tmp_path):
    """OpenSim changes the curves for each formulation: damped or rigid (active curve to
    0 at its ends, force-velocity flat beyond vmax), elastic and undamped (invertible)."""
    osim = pytest.importorskip("opensim")
    path = millard_tug(tmp_path, given, rigid=rigid, damping=damping)
    ours = read_osim(path).muscles[0]
    om = osim.Model(str(path))  # kept: the muscle below lives in it
    om.initSystem()
    ref = osim.Millard2012EquilibriumMuscle.safeDownCast(om.getMuscles().get(ours.name))
    built = millard.curves(ours)
    refs = {"ActiveForceLengthCurve": (built.active, ref.getActiveForceLengthCurve()),
            "ForceVelocityCurve": (built.velocity, ref.getForceVelocityCurve()),
            "FiberForceLengthCurve": (built.passive, ref.getFiberForceLengthCurve()),
            "TendonForceLengthCurve": (built.tendon, ref.getTendonForceLengthCurve())}
    for name, (curve, theirs) in refs.items():
        x = np.linspace(*DOMAINS[name], 301)
        expected = np.array([theirs.calcValue(float(v)) for v in x])
        slope = np.array([theirs.calcDerivative(float(v), 1) for v in x])
        np.testing.assert_allclose(curve(x), expected, rtol=1e-9, atol=1e-11, err_msg=name)
        np.testing.assert_allclose(curve.slope(x), slope, rtol=1e-7, atol=1e-8, err_msg=name)
    # The isometric force-length curve as hill reports it (active + passive).
    ln = np.linspace(0.5, 1.6, 23)
    expected = [ref.getActiveForceLengthCurve().calcValue(float(v)) + ref.getFiberForceLengthCurve().calcValue(float(v))
                for v in ln]
    np.testing.assert_allclose(hill.active_force_length(ours, ln) + hill.passive_force_length(ours, ln), expected,
                               rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("rigid, damping", [(False, None), (False, 0.0), (True, None)],
                         ids=["elastic", "elastic-undamped", "rigid"])
def test_millard_matches_opensim_state_by_state(rigid, damping, tmp_path):
    osim = pytest.importorskip("opensim")
    path = millard_tug(tmp_path, OTHER if not rigid else None, rigid=rigid, damping=damping)
    model = read_osim(path)
    om = osim.Model(str(path))
    state = om.initSystem()
    coordinate = om.getCoordinateSet().get("block_tz")
    speed = coordinate
    checked = 0
    for mu in model.muscles:
        assert mu.kind == "millard2012" and mu.tendon == ("rigid" if rigid else "elastic")
        ref = osim.Millard2012EquilibriumMuscle.safeDownCast(om.getMuscles().get(mu.name))
        for q in np.linspace(-0.1, 0.1, 5):
            coordinate.setValue(state, float(q))
            for qd in ((-0.5, 0.0, 0.4) if rigid else (0.0,)):
                speed.setSpeedValue(state, float(qd))
                for a in (0.05, 0.6, 1.0):
                    for fiber in (np.linspace(0.06, 0.15, 7) if not rigid else (None,)):
                        ref.setActivation(state, a)
                        if fiber is not None:
                            ref.setFiberLength(state, float(fiber))
                        om.realizeDynamics(state)
                        s = hill.evaluate(mu, hill.MuscleState(
                            a, float(fiber) if fiber is not None else 0.0, mtu_length=ref.getLength(state),
                            mtu_velocity=ref.getLengtheningSpeed(state)))
                        expected = (ref.getTendonForce(state), ref.getActiveFiberForce(state),
                                    ref.getPassiveFiberElasticForce(state), ref.getFiberVelocity(state),
                                    ref.getFiberLength(state))
                        got = (s.tendon_force, s.active_fiber_force, s.passive_fiber_force, s.fiber_velocity,
                               s.fiber_length)
                        np.testing.assert_allclose(got, expected, rtol=1e-7, atol=1e-7)
                        checked += 1
    assert checked == (90 if rigid else 210)


def test_curve_parameters_survive_an_osim_round_trip(tmp_path):
    osim = pytest.importorskip("opensim")
    model = read_osim(millard_tug(tmp_path, OTHER))
    out = write_model(model, tmp_path / "back" / "tug.osim")
    again = read_osim(out)
    assert again.muscles[0].parameters == model.muscles[0].parameters
    assert model.muscles[0].parameters["ForceVelocityCurve.isometric_slope"] == 4.0
    om = osim.Model(str(out))
    om.initSystem()
    ref = osim.Millard2012EquilibriumMuscle.safeDownCast(om.getMuscles().get("muscle1"))
    assert ref.getForceVelocityCurve().get_isometric_slope() == 4.0
    assert ref.getTendonForceLengthCurve().get_strain_at_one_norm_force() == 0.06


@pytest.mark.parametrize("bad", [
    {"FiberForceLengthCurve": {"strain_at_zero_force": 0.8, "strain_at_one_norm_force": 0.6}},
    {"ActiveForceLengthCurve": {"transition_norm_fiber_length": 0.3}},
    {"TendonForceLengthCurve": {"strain_at_one_norm_force": -0.1}}], ids=["fiber", "active", "tendon"])
def test_bad_curve_parameters_are_one_sentence(bad, tmp_path):
    from scan2sim.errors import UserError
    model = read_osim(millard_tug(tmp_path, bad))
    with pytest.raises(UserError, match="muscle1.*Millard curve parameters") as e:
        hill.evaluate(model.muscles[0], hill.MuscleState(0.5, 0.1, mtu_length=0.3))
    assert "\n" not in str(e.value)


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["mujoco", "pybullet"])
def test_tug_of_war_with_millard_muscles_follows_opensim(engine, tmp_path):
    pytest.importorskip("opensim")
    ours, ref = tug_against_opensim(millard_tug(tmp_path), engine, tmp_path)
    assert ref[-1] < -0.03
    assert np.abs(ours - ref).max() <= 0.02 * np.abs(ref).max()
