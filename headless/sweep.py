"""Parameter sweeps: a base run and a grid (every combination) or a list of parameter
sets, each run logged to OUT/runs/ID/run.h5, a summary table OUT/summary.csv.
Finished runs (a log with status 'finished') are not repeated."""

from __future__ import annotations

import copy
import csv
import hashlib
import itertools
import json
from pathlib import Path

import h5py
from scan2sim.progress import tqdm

from scan2sim.errors import UserError
from scan2sim.inputs import confine, read_yaml
from scan2sim.outputs import MARKER, check_output, writer_lock, written_by_scan2sim

from .config import run_config, set_dotted
from .executors import make_executor


PRELOAD = ("scan2sim.headless.runner", "scan2sim.headless.engines.mujoco_engine",
           "scan2sim.headless.engines.pybullet_engine")
"""What forked local workers inherit instead of importing each."""


MAX_RUNS = 100_000


def load_sweep(path: str | Path, allow_outside_paths: bool = False) -> dict:
    """The sweep spec; the files it names (model, replay table, network) resolve
    against its folder and stay inside it unless `allow_outside_paths`."""
    path = Path(path)
    spec = read_yaml(path, "sweep file")
    if not isinstance(spec, dict) or not isinstance(spec.get("base"), dict) or not ("grid" in spec or "runs" in spec):
        raise UserError(f"{path}: a sweep needs 'base' (one run's settings) and 'grid' (name -> values) or 'runs' "
                        "(a list of parameter sets)")
    unknown = set(spec) - {"base", "grid", "runs"}
    if unknown:
        raise UserError(f"{path}: unknown sweep keys {sorted(unknown)}; use base, grid or runs")
    if "grid" in spec and (not isinstance(spec["grid"], dict) or not spec["grid"]
                           or not all(isinstance(v, list) and v for v in spec["grid"].values())):
        raise UserError(f"{path}: 'grid' maps each setting to a non-empty list of values")
    if "runs" in spec and (not isinstance(spec["runs"], list) or not spec["runs"]
                           or not all(isinstance(r, dict) for r in spec["runs"])):
        raise UserError(f"{path}: 'runs' is a non-empty list of settings (name: value)")
    count = len(spec["runs"]) if "runs" in spec else 1
    for values in (spec.get("grid") or {}).values():
        count *= len(values)
    if count > MAX_RUNS:
        raise UserError(f"{path}: the sweep has {count} runs, over the limit of {MAX_RUNS}; split it")
    base = spec["base"]
    if isinstance(base.get("model"), str):
        base["model"] = str(confine(path.parent, base["model"], allow_outside_paths, "sweep model"))
    ctrl = base.get("controller")
    if isinstance(ctrl, dict):
        for key in ("table", "network"):
            if isinstance(ctrl.get(key), str) and ctrl[key] != "tripod":
                ctrl[key] = str(confine(path.parent, ctrl[key], allow_outside_paths, f"sweep controller {key}"))
    if allow_outside_paths:
        base["allow_outside_paths"] = True
    return spec


def parameter_sets(spec: dict) -> list[dict]:
    if "runs" in spec:
        return [dict(r) for r in spec["runs"]]
    grid = spec["grid"]
    keys = list(grid)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]


def run_id(k: int, params: dict) -> str:
    digest = hashlib.sha1(json.dumps(params, sort_keys=True, default=str).encode()).hexdigest()[:8]
    return f"run{k:04d}_{digest}"


def _finished(log: Path) -> bool:
    try:
        with h5py.File(log, "r") as f:
            return f.attrs.get("status") == "finished"
    except OSError:
        return False


def run_one(job: dict) -> dict:
    """Run one simulation in a worker; never raises for bad settings (the summary says)."""
    from .runner import simulate
    out = Path(job["spec"]["out"])
    out.parent.mkdir(parents=True, exist_ok=True)
    job["spec"]["force"] = True  # a failed earlier try of this run, in this sweep's own folder
    row = {"id": job["id"], **{k: v for k, v in job["params"].items()}}
    try:
        result = simulate(run_config(job["spec"]))
        row.update(status=result.status, steps=result.steps, sim_time_s=round(result.sim_time, 9),
                   wall_time_s=round(result.wall_time, 3), message="")
    except UserError as e:
        row.update(status="error", steps=0, sim_time_s=0.0, wall_time_s=0.0, message=str(e))
    return row


def sweep(spec: dict, out_dir: str | Path, executor: str | None = None, workers: int | None = None,
          progress: bool = True) -> list[dict]:
    out = Path(out_dir)
    _check_sweep_folder(out)
    jobs, rows = [], {}
    sets = parameter_sets(spec)
    for k, params in enumerate(sets):
        rid = run_id(k, params)
        s = copy.deepcopy(spec["base"])
        for key, value in params.items():
            set_dotted(s, key, value)
        s["out"] = str(out / "runs" / rid / "run.h5")
        s["progress"] = False
        run_config(s)  # bad settings fail here, before anything runs
        job = {"id": rid, "params": params, "spec": s}
        if _finished(Path(s["out"])):
            rows[k] = {"id": rid, **params, "status": "finished", "steps": None, "sim_time_s": None,
                       "wall_time_s": None, "message": "skipped: already finished"}
        else:
            jobs.append((k, job))
    with writer_lock(out):
        out.mkdir(parents=True, exist_ok=True)
        (out / MARKER).write_text(json.dumps({"kind": "sweep", "written_by": "scan2sim"}) + "\n")
        ex = make_executor(executor, workers, preload=PRELOAD)
        try:
            with tqdm(total=len(sets), initial=len(rows), unit="run", disable=not progress) as bar:
                for i, row in ex.run_all(run_one, [j for _, j in jobs]):
                    rows[jobs[i][0]] = row
                    bar.update(1)
        finally:
            ex.close()
        ordered = [rows[k] for k in range(len(sets))]
        write_csv(out / "summary.csv", ordered)
    return ordered


def _check_sweep_folder(out: Path) -> None:
    """A sweep resumes in its own folder (finished runs are kept), so an existing
    folder is taken only when scan2sim made it for a sweep."""
    if out.is_dir() and any(out.iterdir()) and not written_by_scan2sim(out, "sweep"):
        raise UserError(f"{out} exists and is not a scan2sim sweep folder; choose a new --out "
                        "(a sweep folder of scan2sim's resumes where it stopped)")
    check_output(out, "sweep", force=True)


def write_csv(path: Path, rows: list[dict], keys: list[str] | None = None):
    """A table of dicts as CSV, written to a temporary name and renamed (never half-written);
    `keys`: the columns when `rows` may be empty."""
    keys = keys or list(dict.fromkeys(k for r in rows for k in r))
    tmp = path.with_suffix(".csv.partial")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)
