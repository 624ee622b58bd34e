"""Hill muscle cost per evaluation: `hill.evaluate` (forces and fibre velocity of one
muscle at one state, what the muscles controller calls twice per muscle per step) for
Thelen 2003, Millard 2012 with an elastic tendon and with a rigid one, on the shared
TugOfWar muscle, in one process, the three interleaved and the best of --repeats rounds
kept; the Thelen figure is the baseline of the ratios. Peak resident memory of the process at the end.

    .venv/bin/python bench/bench_muscles.py [--calls 2000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import copy
import resource
import time
from pathlib import Path

import numpy as np

from scan2sim.exporters.osim_read import read_osim
from scan2sim.headless import hill

TUG = Path(__file__).resolve().parents[2] / "shared" / "data" / "opensim" / "TugOfWar" / "tugofwar.osim"


def per_call(muscle, states) -> float:
    t = time.perf_counter()
    for s in states:
        hill.evaluate(muscle, hill.MuscleState(*s))
    return (time.perf_counter() - t) / len(states)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--calls", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    thelen = read_osim(TUG).muscles[0]
    elastic = copy.deepcopy(thelen)
    elastic.kind, elastic.parameters = "millard2012", {}
    rigid = copy.deepcopy(elastic)
    rigid.tendon = "rigid"
    rng = np.random.default_rng(1)
    length = thelen.optimal_fiber_length + thelen.tendon_slack_length
    states = [(float(rng.uniform(0.05, 1.0)), float(thelen.optimal_fiber_length * rng.uniform(0.7, 1.3)), 0.0,
               float(length * rng.uniform(0.95, 1.05)), float(rng.uniform(-0.2, 0.2))) for _ in range(a.calls)]
    rows = [("thelen2003 (baseline)", thelen), ("millard2012, elastic tendon", elastic),
            ("millard2012, rigid tendon", rigid)]
    best = [np.inf] * len(rows)
    for _ in range(a.repeats):
        for k, (_, muscle) in enumerate(rows):
            best[k] = min(best[k], per_call(muscle, states))
    print("| muscle | per evaluation | ratio to Thelen |")
    print("|---|---|---|")
    for (label, _), t in zip(rows, best):
        print(f"| {label} | {t * 1e6:.1f} µs | x{t / best[0]:.2f} |")
    print(f"\npeak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
