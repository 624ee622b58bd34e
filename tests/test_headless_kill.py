"""A run killed with SIGKILL leaves its log, under its staging name OUT.partial-*.h5
(never a half-written OUT), and 'scan2sim analyze' reads it."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import NMF
from scan2sim.errors import UserError
from scan2sim.exporters.runlog import read_log

DATA = NMF
SDF = DATA / "sdf" / "neuromechfly_noLimits.sdf"
pytestmark = pytest.mark.skipif(not SDF.exists(), reason="NeuroMechFly data not present")


def _steps(log: Path) -> int:
    """Complete steps so far; 0 while the writer is mid-flush (HDF5 has no concurrent reads)."""
    try:
        return read_log(log).n_steps
    except UserError:
        return 0


def test_sigkill_leaves_readable_log(tmp_path):
    out = tmp_path / "run.h5"
    cmd = [sys.executable, "-m", "scan2sim.cli", "simulate", str(SDF), "--units", "mm-g", "--allow-outside-paths",
           "--replay", str(DATA / "walking_fly1_joint_angles.csv"), "--scene", "treadmill", "--out", str(out),
           "--duration", "1.0", "--flush-interval", "0.005", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def partial():
        return next(tmp_path.glob("run.h5.partial-*.h5"), None)
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            if partial() and _steps(partial()) > 30:
                break
            assert proc.poll() is None, "the run ended before it could be killed"
            time.sleep(0.2)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not out.exists()
    out = partial()
    log = read_log(out)
    assert log.attrs["status"] == "running" and 30 < log.n_steps < 2001
    r = subprocess.run([sys.executable, "-m", "scan2sim.cli", "analyze", str(out), "--out", str(tmp_path / "an"),
                        "--no-plots"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rows = (tmp_path / "an" / "gait.csv").read_text().splitlines()
    assert len(rows) == log.n_steps + 1
