"""`scan2sim simulate`, `scan2sim analyze`, `scan2sim sweep`, `scan2sim optimize`."""

from __future__ import annotations

import argparse
import json
import sys

from scan2sim.errors import UserError
from scan2sim.numbers import check_number, non_negative, number, positive


def _simulate_args(p: argparse.ArgumentParser):
    p.add_argument("model", help="SDF, MJCF (.xml), URDF or model directory")
    p.add_argument("--out", required=True, help="the log to write (run.h5)")
    p.add_argument("--engine", choices=("pybullet", "mujoco"), help="default: PyBullet for SDF/URDF, MuJoCo for MJCF")
    p.add_argument("--units", choices=("si", "mm-g"),
                   help="unit system of a foreign file without a scan2sim block (NeuroMechFly's SDF: mm-g)")
    p.add_argument("--allow-outside-paths", action="store_true", help="allow mesh paths outside the model folder")
    c = p.add_mutually_exclusive_group()
    c.add_argument("--replay", metavar="TABLE", help="joint-angle table (CSV or HDF5, columns named by DoF)")
    c.add_argument("--oscillators", metavar="NETWORK.yaml|tripod",
                   help="coupled phase oscillators driving Ekeberg muscles: a network YAML, or 'tripod' (a tripod "
                        "gait built from the model's legs)")
    c.add_argument("--controller", metavar="FILE.py[:NAME]|MODULE:NAME", help="a step(time, observation) callable")
    c.add_argument("--muscles", metavar="EXCITATIONS.csv|NETWORK.yaml|MUSCLE=U,...",
                   help="the model's Hill muscles (Millard 2012 or Thelen 2003) driven by excitations: a table (time "
                        "column, one column per muscle), an oscillator network whose 'excitations' give muscles "
                        "flexor or extensor drives (docs/muscles.md), or constants like muscle1=0.5,muscle2=0.2")
    p.add_argument("--kp", type=non_negative, default=0.4,
                   help="replay position gain Kp: stiffness Kp I/dt² per DoF of effective inertia I (default 0.4)")
    p.add_argument("--kd", type=non_negative, default=0.9,
                   help="replay velocity gain Kd: damping Kd I/dt (default 0.9)")
    p.add_argument("--max-torque", type=positive,
                   help="PD motor torque cap, N m or N (default per DoF: its effort, at most body weight x extent)")
    p.add_argument("--duration", type=number(lo=0, hi=1e6, lo_open=True),
                   help="simulated seconds (default: the replay's length)")
    p.add_argument("--timestep", type=number(lo=0, hi=0.1, lo_open=True), default=5e-4, help="s (default 5e-4)")
    p.add_argument("--solver-iterations", type=number(lo=1, hi=100000, integer=True), default=100)
    p.add_argument("--erp", type=number(lo=0, hi=1), help="PyBullet error reduction parameter")
    p.add_argument("--cfm", type=non_negative, help="PyBullet global constraint force mixing")
    p.add_argument("--contact-erp", type=number(lo=0, hi=1), help="PyBullet contact ERP")
    p.add_argument("--contact-softness", type=positive, help="MuJoCo contact time constant (s; default 2 timesteps)")
    p.add_argument("--armature", type=non_negative,
                   help="MuJoCo hinge armature, kg m² (default 5e-2 x mass x extent²; 0 for none)")
    p.add_argument("--scene", choices=("flat", "tethered", "treadmill"), default="flat")
    p.add_argument("--friction", type=number(lo=0, hi=100), default=1.0, help="ground sliding friction")
    p.add_argument("--ball-radius", type=positive, help="m (default 4.98e-3, NeuroMechFly's)")
    p.add_argument("--ball-mass", type=positive, help="kg (default 54.6e-6)")
    p.add_argument("--ball-friction", type=number(lo=0, hi=100), help="(default 1.3)")
    p.add_argument("--ball-position", type=number(), nargs=3, metavar=("X", "Y", "Z"),
                   help="ball centre in m, model frame (default: fitted to the legs' tarsal tips)")
    p.add_argument("--tether-pitch", type=number(lo=-1.6, hi=1.6), metavar="RAD",
                   help="body pitch on the ball, rad about +y, head down > 0 (default: fitted with the ball)")
    p.add_argument("--projectile", action="append", default=[], metavar="TIME[,MASS,RADIUS,SPEED]",
                   help="throw a sphere at the centre of mass at TIME s (repeatable)")
    p.add_argument("--self-collision", action="append", default=[], metavar="LINK_A,LINK_B",
                   help="let two links collide (repeatable)")
    p.add_argument("--contact-links", help="comma-separated links that may touch ground or ball (default: all)")
    p.add_argument("--untether", action="store_true", help="drop the model's joint to the world (free base)")
    p.add_argument("--free-tether", action="store_true", help="leave the support DoFs free in tethered scenes")
    p.add_argument("--flush-interval", type=positive, default=0.25, help="sim seconds between log flushes")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--force", action="store_true", help="replace --out if it is a log scan2sim wrote")


def simulate_spec(a) -> dict:
    if a.replay:
        controller = {"kind": "replay", "table": a.replay, "kp": a.kp, "kd": a.kd, "max_torque": a.max_torque}
    elif a.oscillators:
        controller = {"kind": "oscillators", "network": a.oscillators}
    elif a.controller:
        controller = {"kind": "user", "ref": a.controller}
    elif a.muscles:
        controller = {"kind": "muscles", "excitations": _excitations(a.muscles)}
    else:
        controller = {"kind": "passive"}
    ball = {k: v for k, v in (("radius", a.ball_radius), ("mass", a.ball_mass), ("friction", a.ball_friction),
                              ("position", a.ball_position), ("pitch", a.tether_pitch)) if v is not None}
    projectiles = []
    for text in a.projectile:
        fields = text.split(",")
        if not 1 <= len(fields) <= 4:
            raise UserError(f"--projectile {text!r}: give TIME[,MASS,RADIUS,SPEED]")
        values = [check_number(v, f"--projectile {text!r}", lo=0, lo_open=k > 0) for k, v in enumerate(fields)]
        projectiles.append(dict(zip(("time", "mass", "radius", "speed"), values)))
    pairs = []
    for text in a.self_collision:
        parts = text.split(",")
        if len(parts) != 2:
            raise UserError(f"--self-collision {text!r}: give two link names separated by a comma")
        pairs.append(parts)
    scene = {"kind": a.scene, "friction": a.friction, "projectiles": projectiles, "self_collisions": pairs}
    if ball or a.scene == "treadmill":
        scene["ball"] = ball
    if a.contact_links:
        scene["contact_links"] = a.contact_links.split(",")
    if a.free_tether:
        scene["hold_tether"] = False
    physics = {"timestep": a.timestep, "solver_iterations": a.solver_iterations, "erp": a.erp, "cfm": a.cfm,
               "contact_erp": a.contact_erp, "contact_softness": a.contact_softness,
               "armature": a.armature}
    return {"model": a.model, "out": a.out, "engine": a.engine, "units": a.units,
            "allow_outside_paths": a.allow_outside_paths, "duration": a.duration, "untether": a.untether,
            "flush_interval": a.flush_interval, "scene": scene, "physics": physics, "controller": controller,
            "progress": not a.no_progress, "force": a.force}


def _excitations(text: str):
    """A table path, or MUSCLE=U pairs separated by commas."""
    if "=" not in text:
        return text
    out = {}
    for part in text.split(","):
        name, _, value = part.partition("=")
        out[name.strip()] = check_number(value, f"--muscles {name.strip() or text!r}", lo=0, hi=1)
    return out


def simulate_run(a) -> int:
    from .config import run_config
    from .runner import simulate
    result = simulate(run_config(simulate_spec(a)))
    print(f"{result.out}: {result.steps} steps, {result.sim_time:.4f} s simulated in {result.wall_time:.1f} s "
          f"({result.sim_time / max(result.wall_time, 1e-9):.2f}x real time)")
    return 0


def _analyze_args(p):
    p.add_argument("log", help="run.h5 from 'scan2sim simulate'")
    p.add_argument("--out", required=True, help="folder for the tables and plots")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--force", action="store_true", help="replace --out if scan2sim wrote it")
    p.add_argument("--labels", metavar="STANCE.csv",
                   help="hand-labelled stance, time_s,LF,LM,LH,RF,RM,RH (0/1): writes labels_comparison.json")
    p.add_argument("--fictrac", metavar="FILE.dat", help="FicTrac output of the same recording (needs --labels)")
    p.add_argument("--compare", metavar="OTHER.h5",
                   help="a second log of the same replay (e.g. the other engine): writes compare.json")


def analyze_run(a) -> int:
    from .analyze import analyze
    s = analyze(a.log, a.out, plots=not a.no_plots, labels=a.labels, fictrac=a.fictrac, compare=a.compare,
                force=a.force)
    print(json.dumps({k: v for k, v in s.items() if k != "joint_torque_rms_Nm"}, indent=2))
    if s["status"] != "finished":
        print(f"note: the run's status is {s['status']!r}; analysed its {s['steps']} complete steps", file=sys.stderr)
    return 0


def _sweep_args(p):
    p.add_argument("sweep", help="YAML: base (one run's settings) and grid (name -> values) or runs (list)")
    p.add_argument("--out", required=True, help="folder for runs/ID/run.h5 and summary.csv")
    p.add_argument("--executor", default="local", help="'local' (default) or dask://HOST:PORT")
    p.add_argument("--workers", type=number(lo=1, hi=1024, integer=True), help="local processes (default: CPU count)")
    p.add_argument("--allow-outside-paths", action="store_true",
                   help="let the files the sweep names (model, tables) lie outside its folder")
    p.add_argument("--no-progress", action="store_true")


def sweep_run(a) -> int:
    from .sweep import load_sweep, sweep
    rows = sweep(load_sweep(a.sweep, a.allow_outside_paths), a.out, a.executor, a.workers,
                 progress=not a.no_progress)
    bad = [r for r in rows if r["status"] != "finished"]
    print(f"{len(rows)} runs, {len(bad)} not finished; summary in {a.out}/summary.csv")
    if bad:
        first = bad[0]
        print(f"scan2sim sweep: {len(bad)} of {len(rows)} runs did not finish; the first, {first['id']}, "
              f"ended {first['status']}: {first.get('message') or 'no message'} (all in {a.out}/summary.csv)",
              file=sys.stderr)
    return 1 if bad else 0


def _optimize_args(p):
    p.add_argument("model", help="SDF, MJCF (.xml), URDF or model directory, with six legs named like LFTarsus")
    p.add_argument("--out", required=True, help="folder for checkpoints, CSV tables, plots and solutions/")
    p.add_argument("--space", help="YAML: network and parameters (name -> [lo, hi]); default: the tripod fitting")
    p.add_argument("--generations", type=int, default=10, help="generations after the initial one (default 10)")
    p.add_argument("--population", type=int, default=16, help="solutions per generation (default 16, at least 4)")
    p.add_argument("--duration", type=float, default=0.5, help="simulated seconds per evaluation (default 0.5)")
    p.add_argument("--scene", choices=("flat", "treadmill"), default="flat",
                   help="flat: speed of the centre of mass; treadmill: the ball's fictive speed")
    p.add_argument("--engine", choices=("pybullet", "mujoco"), help="default: from the model's format")
    p.add_argument("--units", choices=("si", "mm-g"), help="unit system of a foreign file (NeuroMechFly's SDF: mm-g)")
    p.add_argument("--allow-outside-paths", action="store_true", help="allow mesh paths outside the model folder")
    p.add_argument("--timestep", type=float, default=5e-4, help="s (default 5e-4)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the search (default 0)")
    p.add_argument("--executor", default="local", help="'local' (default) or dask://HOST:PORT")
    p.add_argument("--workers", type=int, help="local processes (default: CPU count)")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint in --out")
    p.add_argument("--force", action="store_true", help="replace an optimisation already in --out")
    p.add_argument("--keep-logs", action="store_true", help="keep every evaluation's run.h5 under --out/runs")
    p.add_argument("--no-progress", action="store_true")


def optimize_run(a) -> int:
    from .optimize import Settings, optimize
    from .optimize_space import load_space
    space = load_space(a.space)
    s = Settings(a.model, a.out, a.generations, a.population, a.duration, a.scene, a.engine, a.units,
                 a.allow_outside_paths, a.timestep, a.seed, a.executor, a.workers, a.keep_logs, not a.no_progress)
    summary = optimize(s, space, resume=a.resume, force=a.force)
    hv = summary["hypervolume"]
    print(f"{summary['evaluations']} evaluations, {summary['pareto_solutions']} Pareto-optimal solutions, "
          f"hypervolume {hv[0]:.4g} -> {hv[-1]:.4g}; tables and plots in {a.out}/")
    fastest = summary["chosen"].get("fastest")
    if fastest:
        print(f"fastest: {fastest['speed_m_s']:.4g} m/s, stability {fastest['stability_m']:.4g} m; replay with\n"
              f"  scan2sim simulate {a.model} --oscillators {a.out}/{fastest['solution']} --scene {a.scene} "
              f"--duration {a.duration} --out run.h5")
        better, base = summary["chosen"].get("fastest_as_stable"), summary["baseline"]
        if better and base and base["speed_m_s"] > 0:
            print(f"fastest at least as stable as the starting network: {better['speed_m_s']:.4g} m/s "
                  f"({better['speed_m_s'] / base['speed_m_s']:.2f}x its {base['speed_m_s']:.4g} m/s), stability "
                  f"{better['stability_m']:.4g} m: {a.out}/{better['solution']}")
    else:
        print("no feasible solution was found; see evaluations.csv for why each run failed", file=sys.stderr)
    return 0 if fastest else 1


COMMANDS = {
    "simulate": (_simulate_args, simulate_run),
    "analyze": (_analyze_args, analyze_run),
    "sweep": (_sweep_args, sweep_run),
    "optimize": (_optimize_args, optimize_run),
}
