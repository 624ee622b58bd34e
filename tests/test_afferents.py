"""Afferent estimates: the published rate laws, and a stretched-then-released muscle
simulated with Hill muscles, analysed from its log."""

import csv

import h5py
import numpy as np
import pytest

from scan2sim.exporters.formats import write_model
from scan2sim.exporters.osim_read import read_osim
from scan2sim.headless import afferents
from scan2sim.headless.analyze import analyze
from scan2sim.headless.config import run_config
from scan2sim.headless.runner import simulate

from test_osim import osim_path


def test_rate_laws():
    # At rest, unstretched, inactive: the mean rates of the models.
    assert afferents.ia_rate(0.0, 0.0, 0.0) == pytest.approx(80.0)
    assert afferents.ii_rate(0.0, 0.0) == pytest.approx(80.0)
    # 10 mm/s of stretch: 4.3 * 10^0.6 above the mean; shortening as fast lowers it as much.
    assert afferents.ia_rate(10.0, 0.0, 0.0) - 80.0 == pytest.approx(4.3 * 10 ** 0.6)
    assert afferents.ia_rate(-10.0, 0.0, 0.0) - 80.0 == pytest.approx(-4.3 * 10 ** 0.6)
    assert afferents.ia_rate(0.0, 3.0, 0.5) == pytest.approx(80.0 + 6.0 + 50.0)
    assert afferents.ii_rate(2.0, 1.0) == pytest.approx(80.0 + 27.0 + 20.0)
    assert afferents.ib_rate(500.0, 1000.0) == pytest.approx(166.5)
    # No negative firing rates.
    assert afferents.ia_rate(-1e4, -50.0, 0.0) == 0.0


@pytest.mark.slow
def test_stretch_then_release(tmp_path):
    model = read_osim(osim_path("TugOfWar"))
    xml = write_model(model, tmp_path / "tug.xml")
    table = tmp_path / "excitations.csv"
    # muscle2 pulls for 0.3 s, stretching muscle1, then lets go.
    table.write_text("time_s,muscle1,muscle2\n0,0.05,0.05\n0.2,0.05,0.05\n0.21,0.05,0.6\n0.5,0.05,0.6\n"
                     "0.51,0.05,0.05\n1.2,0.05,0.05\n")
    spec = {"model": str(xml), "out": str(tmp_path / "run.h5"), "engine": "mujoco", "duration": 1.2,
            "scene": {"kind": "flat", "hold_tether": False}, "physics": {"timestep": 5e-4},
            "controller": {"kind": "muscles", "excitations": str(table), "initial_activation": 0.05},
            "progress": False}
    assert simulate(run_config(spec)).status == "finished"
    summary = analyze(tmp_path / "run.h5", tmp_path / "analysis")
    assert summary["muscles"] == ["muscle1", "muscle2"]
    assert (tmp_path / "analysis" / "afferents.png").stat().st_size > 1000
    rows = list(csv.DictReader(open(tmp_path / "analysis" / "afferents.csv")))
    ia = np.array([float(r["muscle1_Ia"]) for r in rows])
    ib = np.array([float(r["muscle1_Ib"]) for r in rows])
    with h5py.File(tmp_path / "run.h5") as f:
        v = f["muscles/fiber_velocity"][:, 0]
        force = f["muscles/tendon_force"][:, 0]
    stretching, releasing = v > 0.1, v < -0.03
    assert stretching.sum() > 100 and releasing.sum() > 100
    # Ia follows stretch velocity: high while stretched, below its resting rate while released.
    assert ia[stretching].mean() > ia[0] + 80
    assert ia[releasing].mean() < ia[0]
    assert np.corrcoef(ia, np.sign(v) * np.abs(v) ** 0.6)[0, 1] > 0.8
    # Ib follows force.
    assert np.corrcoef(ib, force)[0, 1] > 0.999
    assert ib.max() == pytest.approx(333 * force.max() / 1000.0)


def test_muscles_controller_refuses_bad_excitations(tmp_path):
    from scan2sim.errors import UserError
    from scan2sim.headless.controllers.muscles import Excitations

    with pytest.raises(UserError, match="not a muscle"):
        Excitations({"biceps": 1.0}, ["muscle1", "muscle2"])
    table = tmp_path / "u.csv"
    table.write_text("time_s,muscle3\n0,1\n1,1\n")
    with pytest.raises(UserError, match="muscle3"):
        Excitations(str(table), ["muscle1", "muscle2"])
    ramp = tmp_path / "ramp.csv"
    ramp.write_text("time_s,muscle1\n0,0\n1,1\n")
    u = Excitations(str(ramp), ["muscle1", "muscle2"])
    assert u(0.25) == {"muscle1": 0.25, "muscle2": 0.0}
    assert u(5.0)["muscle1"] == 1.0
