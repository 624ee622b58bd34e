"""Runner overhead and sweep throughput, side by side in one process.

1. Per engine, the raw engine step loop (PyBullet stepSimulation / MuJoCo mj_step on
   NeuroMechFly on the treadmill, the replay's PD targets written into the engine each
   step from a precomputed table, nothing else) against the full runner (replay
   controller + observation + HDF5 logging every step) on the same model, scene and
   step count: the same physics, so the difference is what the runner adds. MuJoCo also
   prints the bare loop (the model without the contact sensor the engine adds for the
   log) and the runner's own step loop without the log process (plan_raw: C when built). Repetitions are interleaved (raw, full, raw, full, ...) and the median
   of each is compared, so that load from other jobs hits both alike.
2. A local sweep of N replay runs on 1 process and on 2 processes (the 2-process run
   first and last, the 1-process run between, the mean of the two 2-process runs).

3. (--replays) MuJoCo steps/s of the NeuroMechFly replay tethered above the ball and on
   flat ground (untethered): the runner against a bare mj_step loop of the same compiled
   model, and the tethered runner against another commit's (--baseline, in a child
   process on the same machine).

    python bench/bench_sim.py [--engines pybullet mujoco] [--steps 400] [--reps 5]
                              [--runs 4] [--run-duration 0.5] [--sweep-engine pybullet]
                              [--no-sweep] [--replays [--replay-steps 2000] [--baseline COMMIT]]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from scan2sim.headless.controllers.base import Action
from scan2sim.headless.controllers.replay import Replay
from scan2sim.headless.engines import make_engine
from scan2sim.headless.engines.base import resolve_caps
from scan2sim.headless.runner import RunConfig, set_up, simulate
from scan2sim.headless.scene import Physics, Scene
from scan2sim.headless.source import open_source
from scan2sim.headless.sweep import sweep

from commit_tree import commit_env

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "neuromechfly"
SDF = DATA / "sdf" / "neuromechfly_noLimits.sdf"
ANGLES = DATA / "walking_fly1_joint_angles.csv"


def recording_loop(steps: int) -> float:
    """MuJoCo's planned loop as the runner runs it (engine.plan_raw: the C loop when built,
    recording state, contacts and constraint forces into preallocated arrays), without the
    controller's blocks, the log process or HDF5."""
    src = open_source(SDF, "mujoco", "mm-g", allow_outside_paths=True)
    engine = make_engine(src, Scene("treadmill"), Physics())
    try:
        ctrl = Replay(ANGLES)
        set_up(engine, ctrl, holds_tether=True)
        plan = ctrl.plan(np.arange(steps) * engine.timestep)
        k = len(plan.position_names)
        out = engine._raw(steps)
        for a in out.values():
            a.fill(0)  # touch the pages, as the log process's shared slots are
        t0 = time.perf_counter()
        engine.plan_raw(engine.columns(plan.position_names), plan.q, plan.qd, np.full(k, plan.kp), np.full(k, plan.kd),
                        np.full(k, plan.max_force), out=out)
        return time.perf_counter() - t0
    finally:
        engine.close()
        src.close()


def raw_loop(engine_name: str, steps: int) -> float:
    """Seconds for `steps` bare engine steps after the same scene set-up as the runner, with
    the replay's PD targets written straight into the engine each step (precomputed, as a
    hand-written loop would): the same physics as the runner, no observation, no log."""
    src = open_source(SDF, engine_name, "mm-g", allow_outside_paths=True)
    engine = make_engine(src, Scene("treadmill"), Physics())
    try:
        ctrl = Replay(ANGLES)
        _, held = set_up(engine, ctrl, holds_tether=True)
        held = [n for n in held if n not in ctrl.driven()]
        plan = ctrl.plan(np.arange(steps) * engine.timestep)
        hold = Action(held, np.array([engine.start_q.get(n, 0.0) for n in held]), np.zeros(len(held)))
        cols = engine.columns(plan.position_names)
        n = len(cols)
        # The caps the runner gives (the plan's, or each DoF's default where it gives none).
        gains = (np.full(n, plan.kp), np.full(n, plan.kd), resolve_caps(plan.max_force, engine.max_torque, cols))
        hcols = engine.columns(hold.position_names)
        engine.set_position_targets(hcols, hold.q, hold.qd, np.full(len(hcols), hold.kp), np.full(len(hcols), hold.kd),
                                    np.full(len(hcols), hold.max_force))
        engine.set_position_targets(cols, plan.q[0], plan.qd[0], *gains)
        if engine_name == "pybullet":
            import pybullet as pb
            idx = engine._dof_idx[cols].tolist()
            s = engine._dof_pos_scale[cols]
            rows = [((plan.q[i] * s).tolist(), (plan.qd[i] * s).tolist()) for i in range(steps)]
            kp, kd = gains[0].tolist(), gains[1].tolist()
            forces = (gains[2] * engine._dof_force_scale[cols]).tolist()
            body, c = engine.body, engine.c
            t0 = time.perf_counter()
            for q, qd in rows:
                pb.setJointMotorControlArray(body, idx, pb.POSITION_CONTROL, targetPositions=q, targetVelocities=qd,
                                             positionGains=kp, velocityGains=kd, forces=forces, physicsClientId=c)
                pb.stepSimulation(physicsClientId=c)
        else:
            import mujoco
            engine.step()  # writes gains and activations into the model once
            m, d = engine.m, engine.d
            lead = plan.kd * engine.timestep / plan.kp
            targets = (plan.q + lead * plan.qd) * engine._pos_scale[cols]
            act = engine._act[cols]
            t0 = time.perf_counter()
            for i in range(steps):
                d.ctrl[act] = targets[i]
                mujoco.mj_step(m, d)
        return time.perf_counter() - t0
    finally:
        engine.close()
        src.close()


def bare_loop(steps: int) -> float:
    """MuJoCo's raw loop on the model without the sensors the engine adds for the log
    (their cost inside mj_step is logging cost, which raw_loop counts as engine time)."""
    from scan2sim.headless.engines.mujoco_engine import MuJoCoEngine
    add = MuJoCoEngine._add_sensors
    MuJoCoEngine._add_sensors = lambda self: None
    try:
        return raw_loop("mujoco", steps)
    finally:
        MuJoCoEngine._add_sensors = add


def full_runner(engine_name: str, steps: int, out: Path) -> float:
    """Seconds of the runner's loop (controller, observation, log) for `steps` steps."""
    r = simulate(RunConfig(str(SDF), str(out), Replay(ANGLES), engine=engine_name, units="mm-g",
                           allow_outside_paths=True, scene=Scene("treadmill"), duration=steps * 5e-4,
                           progress=False))
    return r.wall_time


def sweep_time(engine_name: str, runs: int, duration: float, workers: int, out: Path) -> float:
    spec = {"base": {"model": str(SDF), "engine": engine_name, "units": "mm-g", "allow_outside_paths": True,
                     "duration": duration, "scene": {"kind": "treadmill"},
                     "controller": {"kind": "replay", "table": str(ANGLES)}},
            "grid": {"controller.kp": [0.3 + 0.01 * k for k in range(runs)]}}
    t0 = time.perf_counter()
    sweep(spec, out, workers=workers, progress=False)
    return time.perf_counter() - t0


def overhead(engine_name: str, steps: int, reps: int, tmp: Path) -> None:
    raw, full, bare, rec = [], [], [], []
    for k in range(reps):
        raw.append(raw_loop(engine_name, steps))
        full.append(full_runner(engine_name, steps, tmp / f"{engine_name}{k}.h5"))
        if engine_name == "mujoco":
            bare.append(bare_loop(steps))
            rec.append(recording_loop(steps))
    r, f = statistics.median(raw), statistics.median(full)
    if bare:
        from scan2sim.headless.engines.mujoco_native import step_loop
        b = statistics.median(bare)
        print(f"{engine_name:8s} bare step loop: median {b / steps * 1e3:.3f} ms/step (no logging sensor; "
              f"the full runner is {(f / b - 1) * 100:+.1f} % over it)")
        print(f"{engine_name:8s} runner's loop : median {statistics.median(rec) / steps * 1e3:.3f} ms/step "
              f"(plan_raw in {'C' if step_loop() else 'Python'}, recording; no log process)")
    print(f"{engine_name:8s} raw step loop : median {r / steps * 1e3:.3f} ms/step "
          f"(runs {', '.join(f'{x / steps * 1e3:.2f}' for x in raw)})")
    print(f"{engine_name:8s} full runner   : median {f / steps * 1e3:.3f} ms/step "
          f"(runs {', '.join(f'{x / steps * 1e3:.2f}' for x in full)})")
    print(f"{engine_name:8s} runner overhead: {(f / r - 1) * 100:+.1f} % (target <= 10 %)")


REPLAY_SCENES = {"tethered": ("treadmill", False), "flat": ("flat", True)}
"""The replays of part 3: name -> (scene, untether). 'tethered': the body held above the ball."""


def runner_steps_per_s(scene: str, untether: bool, steps: int, out: Path) -> float:
    r = simulate(RunConfig(str(SDF), str(out), Replay(ANGLES), engine="mujoco", units="mm-g",
                           allow_outside_paths=True, scene=Scene(scene), duration=steps * 5e-4, untether=untether,
                           progress=False))
    return steps / r.wall_time


def bare_steps_per_s(scene: str, untether: bool, steps: int) -> float:
    """A hand-written mj_step loop on the model the runner compiles (same scene, actuators,
    welds and log sensor), the replay's ctrl written each step: nothing else."""
    import mujoco
    src = open_source(SDF, "mujoco", "mm-g", allow_outside_paths=True, strip_tether=untether)
    engine = make_engine(src, Scene(scene), Physics())
    try:
        ctrl = Replay(ANGLES)
        set_up(engine, ctrl, holds_tether=scene != "flat")
        plan = ctrl.plan(np.arange(steps) * engine.timestep)
        cols = engine.columns(plan.position_names)
        n = len(cols)
        engine.set_position_targets(cols, plan.q[0], plan.qd[0], np.full(n, plan.kp), np.full(n, plan.kd),
                                    np.full(n, np.nan))
        engine.step()  # writes gains and caps into the model once
        m, d = engine.m, engine.d
        targets = (plan.q + plan.kd * engine.timestep / plan.kp * plan.qd) * engine._pos_scale[cols]
        act = engine._act[cols]
        t0 = time.perf_counter()
        for i in range(steps):
            d.ctrl[act] = targets[i]
            mujoco.mj_step(m, d)
        return steps / (time.perf_counter() - t0)
    finally:
        engine.close()
        src.close()


BASELINE_SCRIPT = """
import sys
from scan2sim.headless.controllers.replay import Replay
from scan2sim.headless.runner import RunConfig, simulate
from scan2sim.headless.scene import Scene
steps = int(sys.argv[1])
r = simulate(RunConfig(sys.argv[2], sys.argv[3], Replay(sys.argv[4]), engine="mujoco", units="mm-g",
                       allow_outside_paths=True, scene=Scene("treadmill"), duration=steps * 5e-4, progress=False))
print(steps / r.wall_time)
"""


def baseline_steps_per_s(commit: str, steps: int, tmp: Path) -> float:
    """The tethered replay's runner steps/s at another commit of this repository (imported
    as scan2sim in a child process of this interpreter)."""
    import subprocess
    log = tmp / f"base-{commit}.h5"
    log.unlink(missing_ok=True)  # later commits refuse to replace a log without --force
    out = subprocess.run([sys.executable, "-c", BASELINE_SCRIPT, str(steps), str(SDF), str(log), str(ANGLES)],
                         check=True, capture_output=True, text=True, env=commit_env(commit, tmp), cwd=tmp)
    return float(out.stdout.strip().splitlines()[-1])


def replays(steps: int, reps: int, baseline: str | None, tmp: Path) -> None:
    """MuJoCo steps/s of the tethered and flat replays, runner against the bare loop of the
    same compiled model; the tethered one also against `baseline`'s runner."""
    for name, (scene, untether) in REPLAY_SCENES.items():
        runner, bare, base = [], [], []
        for k in range(reps):  # interleaved, medians
            bare.append(bare_steps_per_s(scene, untether, steps))
            runner.append(runner_steps_per_s(scene, untether, steps, tmp / f"{name}{k}.h5"))
            if baseline and name == "tethered":
                base.append(baseline_steps_per_s(baseline, steps, tmp))
        r, b = statistics.median(runner), statistics.median(bare)
        line = (f"mujoco {name:8s} replay: runner {r:.0f} steps/s, bare mj_step loop {b:.0f} steps/s, "
                f"runner/bare {r / b:.2f} (target >= 0.9)")
        if base:
            line += f"; {baseline} runner {statistics.median(base):.0f} steps/s, speed-up {r / statistics.median(base):.2f}x"
        print(line, flush=True)


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--engines", nargs="*", default=["pybullet", "mujoco"], choices=("pybullet", "mujoco"),
                   help="engines for the overhead part (none: sweep only)")
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--reps", type=int, default=5)
    p.add_argument("--runs", type=int, default=4)
    p.add_argument("--run-duration", type=float, default=0.5, help="simulated s per sweep run")
    p.add_argument("--sweep-engine", default="pybullet", choices=("pybullet", "mujoco"))
    p.add_argument("--no-sweep", action="store_true")
    p.add_argument("--replays", action="store_true",
                   help="part 3: MuJoCo tethered and flat replays, runner against bare mj_step (and --baseline)")
    p.add_argument("--replay-steps", type=int, default=2000)
    p.add_argument("--baseline", metavar="COMMIT", help="a commit whose tethered replay runner to time beside")
    a = p.parse_args(argv)
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if a.replays:
            replays(a.replay_steps, a.reps, a.baseline, tmp)
        for name in a.engines:
            overhead(name, a.steps, a.reps, tmp)
        if not a.no_sweep:
            two = [sweep_time(a.sweep_engine, a.runs, a.run_duration, 2, tmp / "s2a")]
            one = sweep_time(a.sweep_engine, a.runs, a.run_duration, 1, tmp / "s1")
            two.append(sweep_time(a.sweep_engine, a.runs, a.run_duration, 2, tmp / "s2b"))
            t2 = statistics.mean(two)
            print(f"sweep ({a.sweep_engine}) of {a.runs} runs x {a.run_duration} s: 1 process {one:.2f} s, "
                  f"2 processes {t2:.2f} s ({two[0]:.2f}, {two[1]:.2f}), speed-up {one / t2:.2f}x (target >= 1.8x)")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory (this process): {peak:.0f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
