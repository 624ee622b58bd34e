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


def test_pairs_have_opposite_moment_arms_of_the_set_size(sample):
    from scan2sim.exporters.model import ModelError
    from scan2sim.exporters.muscle_path import MusclePaths
    hinges = [d.name for j in sample.joints if j.parent != "world" for d in j.dofs if d.type == "hinge"]
    arm = 0.02 * sample.extent()
    model = antagonist_pairs(sample, hinges[:8], arm=arm)
    paths = MusclePaths(model)
    h = 1e-6
    for d in hinges[:8]:
        for sign, name in zip((1, -1), pair_names(d)):
            mu = next(m for m in model.muscles if m.name == name)
            r = -(paths.length(mu, {d: h}) - paths.length(mu, {d: -h})) / (2 * h)
            assert r == pytest.approx(sign * arm, rel=1e-6), name
    every = antagonist_pairs(sample)
    assert not any(m.name.startswith(j.dofs[0].name) for j in sample.joints if j.parent == "world" and j.dofs
                   for m in every.muscles)
    with pytest.raises(ModelError, match="no DoF named 'nope'"):
        antagonist_pairs(sample, ["nope"])
    with pytest.raises(ModelError, match="already has a muscle named"):
        antagonist_pairs(model, hinges[:1])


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
    # The legs move the way the muscles pull: each DoF's velocity follows its pair's net
    # activation (flexor minus extensor), the flexor turning it positive.
    qd = np.column_stack([log.joint(d, "velocity") for d in dofs])
    net = np.column_stack([a[:, names.index(pair_names(d)[0])] - a[:, names.index(pair_names(d)[1])] for d in dofs])
    follows = [np.corrcoef(qd[late, k], net[late, k])[0, 1] for k in range(len(dofs))]
    assert np.median(follows) > 0.3, follows
    assert main(["analyze", str(tmp_path / "run.h5"), "--out", str(tmp_path / "analysis")]) == 0
    with open(tmp_path / "analysis" / "afferents.csv") as fh:
        header = next(csv.reader(fh))
    assert {f"{names[0]}_Ia", f"{names[0]}_Ib", f"{names[0]}_II"} <= set(header)
