"""The README demo's insect driven by Hill muscles: a flexor and an extensor on each
leg DoF (exporters.muscle_pairs), excited by the tripod network's oscillators; the log
holds every muscle's states and the analysis its afferent estimates."""

import csv

import numpy as np
import pytest

from scan2sim.cli import main
from scan2sim.exporters.formats import read_model, write_model
from scan2sim.exporters.muscle_pairs import antagonist_pairs, pair_names
from scan2sim.exporters.runlog import read_log
from scan2sim.headless.config import run_config
from scan2sim.headless.controllers.tripod import tripod_network_for
from scan2sim.headless.cpg import excitation_network
from scan2sim.headless.runner import simulate


@pytest.mark.slow
def test_hill_muscle_driven_demo_insect_logs_muscle_states(insect, tmp_path):
    model = read_model(insect)
    network = tripod_network_for(model)
    dofs = sorted({m["dof"] for m in network["muscles"]})
    muscled = antagonist_pairs(model, dofs)
    target = write_model(muscled, tmp_path / "model")
    spec = {"model": str(target), "out": str(tmp_path / "run.h5"), "engine": "mujoco", "duration": 0.2,
            "scene": {"kind": "flat"}, "controller": {"kind": "muscles", "excitations": excitation_network(network)},
            "progress": False}
    assert simulate(run_config(spec)).status == "finished"
    log = read_log(tmp_path / "run.h5")
    names = log.attrs["controller"]["muscles"]
    assert len(names) == 2 * len(dofs) and set(names) == {n for d in dofs for n in pair_names(d)}
    n = len(log.times)
    for field in ("activation", "excitation", "fiber_length", "fiber_velocity", "mtu_length", "mtu_velocity",
                  "tendon_force", "active_fiber_force", "passive_fiber_force"):
        data = log.data[f"muscles/{field}"]
        assert data.shape == (n, len(names)) and np.isfinite(data).all(), field
    # Each pair is excited in antiphase (one oscillator's flexor and extensor drives, whose
    # sum is its amplitude) and its activation follows.
    u, a = log.data["muscles/excitation"], log.data["muscles/activation"]
    late = slice(n // 2, None)
    for d in dofs:
        f, e = (names.index(x) for x in pair_names(d))
        pull = u[late, f] - u[late, e]
        assert pull.max() > 0.2 and pull.min() < -0.2, d
        assert np.ptp(u[late, f] + u[late, e]) < 0.15, d
        assert np.ptp(a[late, f]) > 0.05, d
    assert (log.data["muscles/tendon_force"][n // 2:] > 0).any(axis=0).all()
    # The legs move with the muscles.
    q = np.column_stack([log.joint(d) for d in dofs])
    assert np.ptp(q, axis=0).max() > 0.05
    assert main(["analyze", str(tmp_path / "run.h5"), "--out", str(tmp_path / "analysis")]) == 0
    with open(tmp_path / "analysis" / "afferents.csv") as fh:
        header = next(csv.reader(fh))
    assert {f"{names[0]}_Ia", f"{names[0]}_Ib", f"{names[0]}_II"} <= set(header)
