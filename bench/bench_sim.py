"""Runner overhead and sweep throughput, side by side in one process.

1. The raw engine step loop (PyBullet stepSimulation on NeuroMechFly on the treadmill,
   PD targets set once) against the full runner (replay controller + observation +
   HDF5 logging every step) on the same model, scene and step count.
2. A local sweep of N runs on 1 process and on 2 processes.

    /work/venv/bin/python bench/bench_sim.py [--steps 400] [--runs 4]
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pybullet as pb

from scan2sim.headless.controllers.replay import Replay
from scan2sim.headless.engines import make_engine
from scan2sim.headless.runner import RunConfig, simulate
from scan2sim.headless.scene import Physics, Scene
from scan2sim.headless.source import open_source
from scan2sim.headless.sweep import sweep

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "neuromechfly"
SDF = DATA / "sdf" / "neuromechfly_noLimits.sdf"
ANGLES = DATA / "walking_fly1_joint_angles.csv"


def raw_loop(steps: int) -> float:
    src = open_source(SDF, "pybullet", "mm-g", allow_outside_paths=True)
    engine = make_engine(src, Scene("treadmill"), Physics())
    ctrl = Replay(ANGLES)
    ctrl.setup(engine.dof_names, engine.timestep, engine)
    engine.start_q = {**engine.start_q, **ctrl.start()}
    engine.build_scene(engine.start_q, ctrl.postures())
    a = ctrl.step(0.0, None)
    cols = engine.columns(a.position_names)
    n = len(cols)
    engine.set_position_targets(cols, a.q, a.qd, np.full(n, a.kp), np.full(n, a.kd), np.full(n, a.max_force))
    t0 = time.perf_counter()
    for _ in range(steps):
        pb.stepSimulation(physicsClientId=engine.c)
    dt = time.perf_counter() - t0
    engine.close()
    src.close()
    return dt


def full_runner(steps: int, out: Path) -> float:
    r = simulate(RunConfig(str(SDF), str(out), Replay(ANGLES), units="mm-g", allow_outside_paths=True,
                           scene=Scene("treadmill"), duration=steps * 5e-4, progress=False))
    return r.wall_time


def sweep_time(runs: int, workers: int, out: Path) -> float:
    spec = {"base": {"model": str(SDF), "units": "mm-g", "allow_outside_paths": True, "duration": 0.1,
                     "scene": {"kind": "treadmill"}, "controller": {"kind": "replay", "table": str(ANGLES)}},
            "grid": {"controller.kp": [0.3 + 0.01 * k for k in range(runs)]}}
    t0 = time.perf_counter()
    sweep(spec, out, workers=workers, progress=False)
    return time.perf_counter() - t0


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--runs", type=int, default=4)
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        raw, full = [], []
        for k in range(3):  # interleaved, best of three, to be fair to both under machine noise
            raw.append(raw_loop(a.steps))
            full.append(full_runner(a.steps, tmp / f"run{k}.h5"))
        r, f = min(raw), min(full)
        print(f"raw step loop : {r:.3f} s for {a.steps} steps ({r / a.steps * 1e3:.3f} ms/step)")
        print(f"full runner   : {f:.3f} s for {a.steps} steps ({f / a.steps * 1e3:.3f} ms/step)")
        print(f"runner overhead: {(f / r - 1) * 100:+.1f} % (target <= 10 %)")
        one = sweep_time(a.runs, 1, tmp / "s1")
        two = sweep_time(a.runs, 2, tmp / "s2")
        print(f"sweep of {a.runs} runs: 1 process {one:.2f} s, 2 processes {two:.2f} s, "
              f"speed-up {one / two:.2f}x (target >= 1.8x)")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory (this process): {peak:.0f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
