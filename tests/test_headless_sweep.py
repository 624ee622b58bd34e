"""Sweeps: local processes and a Dask cluster give the same logs; finished runs are skipped."""

import csv

import numpy as np
import pytest

from conftest import NMF
from scan2sim.exporters.runlog import read_log
from scan2sim.headless.sweep import sweep

DATA = NMF
SDF = DATA / "sdf" / "neuromechfly_noLimits.sdf"
pytestmark = pytest.mark.skipif(not SDF.exists(), reason="NeuroMechFly data not present")

SPEC = {
    "base": {"model": str(SDF), "units": "mm-g", "allow_outside_paths": True, "duration": 0.02,
             "scene": {"kind": "tethered"},
             "controller": {"kind": "replay", "table": str(DATA / "walking_fly1_joint_angles.csv")}},
    "grid": {"controller.kp": [0.2, 0.4], "controller.kd": [0.9]},
}


def _summary(out):
    with open(out / "summary.csv") as f:
        return list(csv.DictReader(f))


def test_local_and_dask_give_same_logs(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    local = sweep(SPEC, tmp_path / "local", workers=2, progress=False)
    assert [r["status"] for r in local] == ["finished", "finished"]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        address = cluster.scheduler_address.replace("tcp://", "dask://")
        remote = sweep(SPEC, tmp_path / "dask", executor=address, progress=False)
    assert [r["id"] for r in remote] == [r["id"] for r in local]
    for row in local:
        a = read_log(tmp_path / "local" / "runs" / row["id"] / "run.h5")
        b = read_log(tmp_path / "dask" / "runs" / row["id"] / "run.h5")
        assert a.attrs["controller"] == b.attrs["controller"]
        assert set(a.data) == set(b.data)
        for k in a.data:
            np.testing.assert_array_equal(a.data[k], b.data[k], err_msg=k)
    kps = {float(r["controller.kp"]) for r in _summary(tmp_path / "local")}
    assert kps == {0.2, 0.4}
    q = [read_log(tmp_path / "local" / "runs" / r["id"] / "run.h5").data["joints/position"] for r in local]
    assert not np.array_equal(q[0], q[1])  # the parameter reached the runs


def test_resume_skips_finished_runs(tmp_path):
    spec = {**SPEC, "grid": {"controller.kp": [0.4]}}
    sweep(spec, tmp_path, workers=1, progress=False)
    log = next((tmp_path / "runs").glob("*/run.h5"))
    before = log.stat().st_mtime_ns
    rows = sweep(spec, tmp_path, workers=1, progress=False)
    assert rows[0]["message"].startswith("skipped") and log.stat().st_mtime_ns == before
