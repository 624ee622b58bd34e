"""`scan2sim optimize` throughput, side by side in one process.

1. One generation (the initial population) of the default space on the demo's
   synthetic insect (built here by `scan2sim sample`, `mesh`, `build` as `scan2sim demo`
   does; MuJoCo, flat ground) with 2 local workers, 1, then 2 again: the
   evaluations per second of the generation loop, their ratio (2 workers: the mean of
   both runs), and whether the three gave identical evaluations.
   With --baseline COMMIT, the same generations at that commit (its tree imported in a
   child process of this interpreter), 1 worker and 2, between this commit's runs.
2. NeuroMechFly on the treadmill in MuJoCo with the tripod network fitted to its legs:
   one generation of 16 one-second evaluations on 2 workers, its wall time.

    .venv/bin/python bench/bench_optimize.py [--population 8] [--duration 0.5] [--nmf-population 16]
                                             [--nmf-duration 1.0] [--no-nmf] [--baseline COMMIT]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

from scan2sim.headless.optimize import Settings, optimize
from scan2sim.headless.optimize_space import default_space

from commit_tree import commit_env

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "neuromechfly"
SDF = DATA / "sdf" / "neuromechfly_noLimits.sdf"


def _evaluations(out: Path) -> list[dict]:
    with open(out / "evaluations.csv") as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def one_generation(s: Settings) -> tuple[float, float, list[dict]]:
    """(evaluations per second of the generation, seconds of the whole call, evaluations)."""
    t0 = time.perf_counter()
    optimize(s, default_space(), force=True)
    total = time.perf_counter() - t0
    with open(Path(s.out) / "history.csv") as f:
        rate = float(next(csv.DictReader(f))["evaluations_per_s"])
    return rate, total, _evaluations(Path(s.out))


BASELINE_SCRIPT = """
import csv, sys
from pathlib import Path
from scan2sim.headless.optimize import Settings, optimize
from scan2sim.headless.optimize_space import default_space
xml, out, population, duration = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
for workers in (1, 2):
    optimize(Settings(xml, str(out), generations=0, population=population, duration=duration, workers=workers,
                      progress=False), default_space(), force=True)
    with open(out / "history.csv") as f:
        print(workers, float(next(csv.DictReader(f))["evaluations_per_s"]))
"""


def baseline_rates(commit: str, xml: Path, population: int, duration: float, tmp: Path) -> dict[int, float]:
    """Evaluations per second of one generation at `commit`, by number of workers."""
    import subprocess
    out = subprocess.run([sys.executable, "-c", BASELINE_SCRIPT, str(xml), str(tmp / "base-opt"), str(population),
                          str(duration)], check=True, capture_output=True, text=True, env=commit_env(commit, tmp),
                         cwd=tmp)
    return {int(w): float(r) for w, r in (line.split() for line in out.stdout.strip().splitlines()[-2:])}


def demo_insect(root: Path) -> Path:
    """The demo's synthetic insect (scan -> parts -> model), its MJCF."""
    from scan2sim.cli import main as cli
    s, parts, model = root / "sample", root / "parts", root / "model"
    assert cli(["sample", "--out", str(s)]) == 0
    truth = json.loads((s / "truth.json").read_text())
    box = ",".join(f"{a}:{b}" for a, b in truth["wing_box_zyx"])
    assert cli(["mesh", str(s / "scan"), "--threshold", str(truth["threshold"]), "--second-threshold",
                str(truth["wing_threshold"]), "--second-box", box, "--labels", str(s / "labels.npz"),
                "--out", str(parts)]) == 0
    assert cli(["build", str(parts), "--rig", str(s / "rig.yaml"), "--out", str(model)]) == 0
    return model / "model.xml"


def _peak_mib() -> str:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return f"peak memory: this process {own:.0f} MiB, largest worker {kids:.0f} MiB"


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--population", type=int, default=8)
    p.add_argument("--duration", type=float, default=0.5)
    p.add_argument("--nmf-population", type=int, default=16)
    p.add_argument("--nmf-duration", type=float, default=1.0)
    p.add_argument("--no-nmf", action="store_true")
    p.add_argument("--baseline", metavar="COMMIT", help="also time one generation at this commit")
    a = p.parse_args()
    print(f"cores: {os.cpu_count()}, load before: {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        xml = demo_insect(Path(tmp))
        results = {}
        for label, workers in (("2 workers (first)", 2), ("1 worker", 1), ("2 workers (last)", 2)):
            s = Settings(str(xml), str(Path(tmp) / "opt"), generations=0, population=a.population,
                         duration=a.duration, workers=workers, progress=False)
            results[label] = one_generation(s)
            rate, total, _ = results[label]
            print(f"synthetic insect, {a.population} evaluations of {a.duration} s, {label}: {rate:.3f} eval/s "
                  f"(whole call {total:.1f} s)", flush=True)
            if a.baseline and label == "1 worker":
                base = baseline_rates(a.baseline, xml, a.population, a.duration, Path(tmp))
                print(f"  {a.baseline}: 1 worker {base[1]:.3f} eval/s, 2 workers {base[2]:.3f} eval/s "
                      f"(speed-up of 2 workers there {base[2] / base[1]:.2f}x)", flush=True)
        two = (results["2 workers (first)"][0] + results["2 workers (last)"][0]) / 2
        one = results["1 worker"][0]
        same = all(r[2] == results["1 worker"][2] for r in results.values())
        print(f"speed-up of 2 workers: {two / one:.2f}x; identical evaluations: {same}")
        if a.baseline:
            print(f"this commit against {a.baseline}: 1 worker {one / base[1]:.2f}x, 2 workers {two / base[2]:.2f}x")
        if not a.no_nmf and SDF.exists():
            s = Settings(str(SDF), str(Path(tmp) / "nmf"), generations=0, population=a.nmf_population,
                         duration=a.nmf_duration, scene="treadmill", engine="mujoco", units="mm-g",
                         allow_outside_paths=True, workers=2, progress=False)
            rate, total, rows = one_generation(s)
            done = sum(r["status"] == "finished" for r in rows)
            print(f"NeuroMechFly, treadmill, MuJoCo: one generation of {a.nmf_population} x {a.nmf_duration} s "
                  f"on 2 workers: {total:.1f} s (generation loop {a.nmf_population / rate:.1f} s, {rate:.3f} eval/s, "
                  f"{done} finished); 20 h at this rate: {rate * 72000:.0f} evaluations")
    print(_peak_mib())
    return 0


if __name__ == "__main__":
    sys.exit(main())
