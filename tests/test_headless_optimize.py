"""`scan2sim optimize`: the space's checks, the network a point gives, the hypervolume
against an independent computation, and on the exporters' sample insect: a run killed
in generation 3 and resumed ends with the same front as an uninterrupted one, and a
local Dask cluster gives the local executor's results bit for bit."""

import csv
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from scan2sim.cli import main
from scan2sim.errors import UserError
from scan2sim.headless.controllers.oscillators import Oscillators
from scan2sim.headless.controllers.tripod import tripod_network_for
from scan2sim.headless.optimize import hypervolume
from scan2sim.headless.optimize_space import (check_against, default_space, defaults, network_for, space_from_dict)

TINY = ["--population", "4", "--duration", "0.04", "--workers", "2", "--seed", "3", "--no-progress"]


@pytest.fixture(scope="module")
def insect_xml(tmp_path_factory):
    from scan2sim.exporters.formats import write_model
    from scan2sim.exporters.sample import sample_model
    from scan2sim.exporters.units import MM_G
    d = tmp_path_factory.mktemp("insect")
    return write_model(sample_model(d / "meshes"), d / "model.xml", fmt="mjcf", units=MM_G)


def _table(path, drop=("wall_s",)):
    with open(path) as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


@pytest.mark.parametrize("params, message", [
    ({"tripod.speed": [1, 2]}, "not a tripod fitting argument"),
    ({"legs.LF.frequency": [1, 2]}, "not a known parameter"),
    ({"muscles.*.stiffness": [1, 2]}, "FIELD one of alpha"),
    ({"tripod.frequency": [12, 3]}, "must be below the upper bound"),
    ({"tripod.frequency": [3, 3]}, "must be below the upper bound"),
    ({"tripod.frequency": [3, float("inf")]}, "give a finite number"),
    ({"tripod.frequency": [3, "fast"]}, "give a finite number"),
    ({"tripod.frequency": 3}, "as [lo, hi]"),
    ({}, "the space is empty"),
    (None, "the space is empty"),
])
def test_bad_spaces_give_one_sentence(params, message):
    with pytest.raises(UserError, match=message.replace("[", r"\[")) as e:
        space_from_dict({"parameters": params}, "space.yaml")
    assert "\n" not in str(e.value) and str(e.value).startswith("space.yaml")


def test_bad_objectives_and_keys():
    with pytest.raises(UserError, match="two or three different"):
        space_from_dict({"parameters": {"tripod.stride": [0.01, 0.1]}, "objectives": ["speed"]}, "s")
    with pytest.raises(UserError, match="unknown keys"):
        space_from_dict({"parameters": {"tripod.stride": [0.01, 0.1]}, "generations": 3}, "s")


def test_cli_refuses_bad_input(insect_xml, tmp_path, capsys):
    space = tmp_path / "space.yaml"
    space.write_text(yaml.safe_dump({"parameters": {"muscles.NoSuchDof.alpha": [0.1, 1.0]}}))
    cases = [([], "at least 4", ["--population", "3"]),
             (["--space", str(space)], "matches no muscle DoF", []),
             (["--space", str(tmp_path / "none.yaml")], "does not exist", [])]
    for extra, message, override in cases:
        out = tmp_path / "o"
        argv = ["optimize", str(insect_xml), "--out", str(out), "--generations", "1", *TINY, *extra, *override]
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
        assert not out.exists() or not any(out.iterdir())  # nothing written


def test_network_for_sets_scales_and_gives_the_fitted_tripod_back(sample):
    space = default_space()
    fitted = tripod_network_for(sample)
    x0 = defaults(space, fitted)
    assert network_for(space, x0, sample) == fitted  # the search starts at the built-in tripod
    x = x0.copy()
    x[space.names.index("tripod.frequency")] = 9.0
    assert {o["frequency"] for o in network_for(space, x, sample)["oscillators"].values()} == {9.0}
    mixed = space_from_dict({"parameters": {"couplings.L*-R*.weight": [1, 50],
                                            "muscles.*LF*.alpha": {"lo": 0.5, "hi": 2.0, "scale": True}}}, "s")
    check_against(mixed, fitted)
    net = network_for(mixed, np.array([7.0, 2.0]), fitted=fitted)
    for c in net["couplings"]:
        want = 7.0 if c["from"][0] == "L" and c["to"][0] == "R" else 20.0
        assert c["weight"] == want
    for m, m0 in zip(net["muscles"], fitted["muscles"]):
        assert m["alpha"] == pytest.approx(m0["alpha"] * (2.0 if "LF" in m["dof"] else 1.0))
    Oscillators(net)  # still a valid network


def test_hypervolume_matches_a_staircase_sum():
    """2-D hypervolume of random points against the area under their staircase."""
    rng = np.random.default_rng(0)
    f = rng.uniform(-1, 0.3, (40, 2))
    ref = np.array([0.0, 0.0])
    inside = f[(f < ref).all(1)]
    pts = inside[np.argsort(inside[:, 0])]
    area, best = 0.0, 0.0
    for k, (a, b) in enumerate(pts):
        best = min(best, b) if k else b
        nxt = pts[k + 1, 0] if k + 1 < len(pts) else ref[0]
        area += (nxt - a) * (ref[1] - best)
    assert hypervolume(f, ref) == pytest.approx(area, rel=1e-12)


@pytest.fixture(scope="module")
def uninterrupted(insect_xml, tmp_path_factory):
    out = tmp_path_factory.mktemp("opt") / "whole"
    assert main(["optimize", str(insect_xml), "--out", str(out), "--generations", "3", *TINY]) == 0
    return out


@pytest.mark.slow
def test_run_writes_its_tables_plots_and_replayable_solutions(uninterrupted, insect_xml, tmp_path):
    history = _table(uninterrupted / "history.csv")
    assert [int(h["generation"]) for h in history] == [0, 1, 2, 3]
    hv = [float(h["hypervolume"]) for h in history]
    assert all(b >= a for a, b in zip(hv, hv[1:]))  # the best-so-far front never loses volume
    rows = _table(uninterrupted / "evaluations.csv")
    assert len(rows) == 16 and {r["status"] for r in rows} <= {"finished", "diverged", "error"}
    assert rows[0]["tripod.frequency"] == "6.0"  # generation 0 starts from the fitted tripod
    pareto = _table(uninterrupted / "pareto.csv")
    assert pareto and set(pareto[0]) >= {"speed_m_s", "stability_m", "tripod.frequency", "solution"}
    for p in ("plots/pareto.png", "plots/convergence.png", "solutions/fastest.yaml", "checkpoints/gen_0003.pkl"):
        assert (uninterrupted / p).stat().st_size > 0, p
    assert not any((uninterrupted / "runs").iterdir())  # logs are removed unless --keep-logs
    replay = tmp_path / "replay.h5"
    assert main(["simulate", str(insect_xml), "--oscillators", str(uninterrupted / "solutions" / "fastest.yaml"),
                 "--duration", "0.04", "--out", str(replay), "--no-progress"]) == 0
    from scan2sim.exporters.runlog import read_log
    from scan2sim.headless.objectives import scores
    s = scores(read_log(replay), {})
    assert s.speed == float(pareto[0]["speed_m_s"])  # the replay is the evaluation, bit for bit


@pytest.mark.slow
def test_killed_in_generation_3_and_resumed_gives_the_same_front(uninterrupted, insect_xml, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "scan2sim.cli", "optimize", str(insect_xml), "--out", str(out), "--generations", "3",
           *TINY]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        # Killed once an evaluation of generation 3 has started (its run folder exists while it runs).
        deadline = time.time() + 300
        while not ((out / "runs").is_dir() and any((out / "runs").glob("gen0003_*"))):
            assert proc.poll() is None and time.time() < deadline, "the run ended before generation 3"
            time.sleep(0.002)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert not (out / "checkpoints" / "gen_0003.pkl").exists()
    assert main(["optimize", str(insect_xml), "--out", str(out), "--generations", "3", *TINY]) == 2  # needs --resume
    assert main(["optimize", str(insect_xml), "--out", str(out), "--generations", "3", *TINY, "--resume"]) == 0
    assert _table(out / "pareto.csv") == _table(uninterrupted / "pareto.csv")
    assert _table(out / "evaluations.csv") == _table(uninterrupted / "evaluations.csv")
    hv = lambda o: [h["hypervolume"] for h in _table(o / "history.csv")]  # noqa: E731
    assert hv(out) == hv(uninterrupted)


@pytest.mark.slow
def test_dask_cluster_gives_the_local_results(uninterrupted, insect_xml, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    out = tmp_path / "dask"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        address = c.scheduler_address.replace("tcp://", "dask://")
        assert main(["optimize", str(insect_xml), "--out", str(out), "--generations", "1", *TINY,
                     "--executor", address]) == 0
    # Generations 0 and 1 do not depend on how many follow.
    local = [r for r in _table(uninterrupted / "evaluations.csv") if int(r["generation"]) <= 1]
    assert _table(out / "evaluations.csv") == local


def test_a_failed_evaluation_is_a_penalised_row_not_an_exception(insect_xml, tmp_path, sample):
    from scan2sim.headless.optimize import FAILED, Body, _objectives, evaluate
    net = tripod_network_for(sample)
    net["muscles"][0]["dof"] = "no_such_dof"
    run = {"model": str(insect_xml), "out": str(tmp_path / "r" / "run.h5"), "duration": 0.01, "progress": False,
           "controller": {"kind": "oscillators", "network": net}}
    row = evaluate({"run": run, "limits": {}, "driven": None, "keep_log": False})
    assert row["status"] == "error" and "no_such_dof" in row["message"]
    assert not (tmp_path / "r").exists()
    f, g = _objectives(default_space(), row, Body(sample, sample.extent(), sample.total_mass(), {}))
    assert (g == FAILED).all() and np.isfinite(f).all()


def test_an_evaluation_redoes_what_a_killed_run_left_in_its_folder(insect_xml, tmp_path, sample):
    """A run killed after an evaluation's log was written but before it was scored (and
    removed) leaves the log; resuming evaluates the same point into the same folder."""
    from scan2sim.headless.optimize import evaluate
    net = tripod_network_for(sample)
    run = {"model": str(insect_xml), "out": str(tmp_path / "r" / "run.h5"), "duration": 0.04, "progress": False,
           "controller": {"kind": "oscillators", "network": net}}
    job = {"run": run, "limits": {}, "driven": [m["dof"] for m in net["muscles"]], "keep_log": True}
    first = evaluate(job)
    (tmp_path / "r" / "run.h5.partial-x.h5").write_bytes(b"")  # and a stage it left
    again = evaluate(job)
    assert first["status"] == again["status"] == "finished", again["message"]
    assert {k: v for k, v in first.items() if k != "wall_s"} == {k: v for k, v in again.items() if k != "wall_s"}
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["run.h5"]


def test_no_feasible_solution_still_writes_the_tables(insect_xml, tmp_path, capsys):
    """The sample insect's body touches the ground; allowing none of it makes every run infeasible."""
    space = tmp_path / "space.yaml"
    space.write_text(yaml.safe_dump({"parameters": {"tripod.frequency": [3, 12]},
                                     "constraints": {"body_contact": -1.0}}))
    out = tmp_path / "o"
    assert main(["optimize", str(insect_xml), "--out", str(out), "--generations", "0", "--space", str(space),
                 *TINY]) == 1
    assert "no feasible solution" in capsys.readouterr().err
    assert _table(out / "pareto.csv") == [] and len(_table(out / "evaluations.csv")) == 4
    assert float(_table(out / "history.csv")[0]["hypervolume"]) == 0.0


def test_energy_as_a_third_objective(insect_xml, tmp_path):
    space = tmp_path / "space.yaml"
    space.write_text(yaml.safe_dump({"parameters": {"tripod.frequency": [3, 12], "tripod.stride": [0.02, 0.1]},
                                     "objectives": ["speed", "stability", "energy"],
                                     "reference": {"speed": -10.0, "stability": -5.0}, "constraints": {"body_contact": 1.0}}))
    out = tmp_path / "o"
    assert main(["optimize", str(insect_xml), "--out", str(out), "--generations", "0", "--space", str(space),
                 *TINY]) == 0
    pareto = _table(out / "pareto.csv")
    assert pareto and all(float(r["energy_J"]) > 0 for r in pareto)
    assert float(_table(out / "history.csv")[0]["hypervolume"]) > 0
