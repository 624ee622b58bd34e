"""Run jobs.py work where its packages are: in the configured scan2sim Python
(the add-on preference, or $SCAN2SIM_SIM_PYTHON: a Python with
`pip install 'scan2sim[mesh,sim]'`), else in Blender's own Python when it happens
to have them (scipy, scikit-image, ...), else say how to set one up."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from scan2sim.errors import UserError

from . import jobs
from .validate import sim_python

NEEDS = {"auto_rig": ("scipy", "rtree", "trimesh", "yaml"),
         "mesh_scan": ("scipy", "skimage", "tifffile", "trimesh", "fast_simplification", "pymeshfix")}


def setup_hint(what: str) -> str:
    return (f"{what} runs the mesh pipeline, which needs packages Blender's Python does not ship; install "
            "scan2sim in a Python of your own (pip install 'scan2sim[mesh,sim]') and set it as 'scan2sim Python' "
            "in the add-on's preferences (or $SCAN2SIM_SIM_PYTHON)")


def _in_process_ok(name: str) -> bool:
    return all(importlib.util.find_spec(m) is not None for m in NEEDS[name])


def python_command(py: str) -> list[str]:
    """The configured Python in isolated mode: Blender's PYTHONPATH and the user site stay out."""
    return [py, "-I"]


def run_job(name: str, job: dict, what: str) -> dict:
    """Run jobs.JOBS[name] on `job`; returns its result. Errors become one UserError sentence."""
    py = sim_python()
    with tempfile.TemporaryDirectory(prefix="scan2sim-job-") as tmp:
        job = {**job, "result": str(Path(tmp) / "result.json")}
        if py is None:
            if not _in_process_ok(name):
                raise UserError(setup_hint(what))
            return jobs.run_job(name, job)
        job_file = Path(tmp) / "job.json"
        job_file.write_text(json.dumps(job))
        source = Path(jobs.__file__).read_text()
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
        r = subprocess.run(python_command(py) + ["-c", source, name, str(job_file)], cwd=tmp, env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if r.stderr:
            sys.stderr.write(r.stderr)
        if r.returncode != 0:
            lines = [ln for ln in r.stderr.replace("\r", "\n").splitlines() if ln.strip()]
            last = lines[-1] if lines else f"exit status {r.returncode}"
            raise UserError(f"{what} failed in {py}: {last.removeprefix('scan2sim: error: ')}")
        return json.loads(Path(job["result"]).read_text())
