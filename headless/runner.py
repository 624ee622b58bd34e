"""The simulation loop: controller in the loop, every step logged, divergence caught."""

from __future__ import annotations

import sys
import time as wallclock
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scan2sim.progress import tqdm

from scan2sim.errors import UserError
from scan2sim.outputs import check_output, output_file

from .controllers.base import PYBULLET_KD, PYBULLET_KP, DEFAULT_MAX_TORQUE, Action, Controller
from .engines import make_engine
from .engines.base import DivergenceError, Steps
from .log import Header
from .log_process import open_log
from .scene import Physics, Scene
from .source import open_source

BLOW_UP = 1e3
"""Positions beyond this many body lengths from the start, or speeds above it in rad/s, mean divergence."""


@dataclass
class RunConfig:
    model: str
    out: str
    controller: Controller
    engine: str | None = None
    units: str | None = None
    scene: Scene = field(default_factory=Scene)
    physics: Physics = field(default_factory=Physics)
    duration: float | None = None
    flush_interval: float = 0.25
    """Sim seconds between flushes to disk (done in the log process)."""
    untether: bool = False
    allow_outside_paths: bool = False
    progress: bool = True
    log: bool = True
    log_beside: bool = True
    """Write the log in a child process beside the run (HDF5 writing overlaps the steps);
    False writes it in the run's own process, for runs that already fill every core."""
    force: bool = False
    """Replace an existing log at `out` (only one scan2sim wrote)."""
    inputs: tuple[str, ...] = ()
    """Files the run reads besides the model (replay table, network): `out` may not replace them."""


@dataclass
class RunResult:
    out: Path
    status: str
    steps: int
    sim_time: float
    wall_time: float
    message: str = ""


class _Apply:
    """Maps DoF names to engine columns once per distinct name list."""

    def __init__(self, engine):
        self.engine, self._cache = engine, {}

    def cols(self, names):
        key = tuple(names)
        if key not in self._cache:
            self._cache[key] = self.engine.columns(list(names))
        return self._cache[key]

    def __call__(self, a: Action):
        e = self.engine
        if a.position_names:
            cols = self.cols(a.position_names)
            n = len(cols)
            e.set_position_targets(cols, np.asarray(a.q, float), np.zeros(n) if a.qd is None else np.asarray(a.qd, float),
                                   np.broadcast_to(np.asarray(a.kp, float), (n,)),
                                   np.broadcast_to(np.asarray(a.kd, float), (n,)),
                                   np.broadcast_to(np.asarray(a.max_force, float), (n,)))
        if a.torque_names:
            e.set_torques(self.cols(a.torque_names), np.asarray(a.tau, float))


def _controller_step(controller, t, obs) -> Action:
    try:
        a = controller.step(t, obs)
    except UserError:
        raise
    except Exception as e:
        raise UserError(f"the {controller.kind} controller raised {type(e).__name__}: {e} (at t = {t:.4f} s); "
                        "fix the controller; the log up to here is kept") from None
    return Action.from_dict(a, f"the {controller.kind} controller") if not isinstance(a, Action) else a


def _first_problem(steps: Steps, scale: float, origin: np.ndarray) -> tuple[int, str | None]:
    """The first step that diverged and why, or (len(steps), None)."""
    n = len(steps)
    q, qd = steps.q.reshape(n, -1), steps.qd.reshape(n, -1)
    pos = steps.link_pos.reshape(n, -1, 3)
    # The whole block at once first (NaN makes a comparison False, so they fail this too).
    if (np.abs(qd).max(initial=0.0) <= BLOW_UP * 100 and np.isfinite(q).all() and np.isfinite(steps.com).all()
            and (pos.max(initial=0.0) - origin.min()) <= BLOW_UP * scale
            and (origin.max() - pos.min(initial=0.0)) <= BLOW_UP * scale):
        return n, None
    bad_value = ~(np.isfinite(q).all(1) & np.isfinite(qd).all(1) & np.isfinite(steps.com).all(1))
    with np.errstate(invalid="ignore"):
        speed = np.maximum(qd.max(1, initial=0.0), -qd.min(1, initial=0.0))
        d = steps.link_pos.reshape(n, -1) - np.tile(origin, steps.link_pos[0].size // 3)
        far = np.maximum(d.max(1, initial=0.0), -d.min(1, initial=0.0))
    far = np.where(np.isfinite(far), far, np.inf)
    bad = bad_value | (speed > BLOW_UP * 100) | (far > BLOW_UP * scale)
    if not bad.any():
        return n, None
    i = int(np.argmax(bad))
    if bad_value[i]:
        return i, "a joint position, velocity or the centre of mass became NaN or infinite"
    if speed[i] > BLOW_UP * 100:
        return i, f"a joint speed reached {speed[i]:.3g} (rad or m)/s"
    return i, f"a link flew {far[i]:.3g} m away (body size {scale:.3g} m)"


def _block_length(block: int, left: int) -> int:
    """Steps in the next block: `block`, except near the end, where blocks halve down to
    TAIL steps, so that the log process writes each block while the next, half as long,
    runs, and the run waits only for the last, short one (docs/performance.md has the costs)."""
    return min(block, left if left <= TAIL else -(-left // 2))


TAIL = 16


def _diverged(t: float, problem: str) -> str:
    return (f"the simulation diverged at t = {t:.4f} s: {problem}; try a smaller --timestep, "
            "more --solver-iterations or softer gains (log kept up to the previous step)")


def _physics_record(physics: Physics, engine) -> dict:
    """The physics settings as run, with what the engine had to change (PyBullet's damping
    caps) and which MuJoCo step loop ran."""
    return {**physics.to_dict(), **engine.physics_notes()}


def set_up(engine, ctrl, holds_tether: bool) -> tuple[dict[str, float], list[str]]:
    """Set the controller up on the engine and build the scene: the start posture, and the
    DoFs held at their start when the controller does not drive them (locked for good
    when the controller says which it drives)."""
    ctrl.setup(engine.dof_names, engine.timestep, engine)
    start = {**engine.start_q, **ctrl.start()}
    engine.start_q = start
    tether = set(engine.tether_dofs)
    held = [n for n in engine.dof_names if n not in tether or holds_tether]
    driven = ctrl.driven()
    if driven is not None:
        engine.lock([n for n in held if n not in driven], start)
    engine.build_scene(start, ctrl.postures())
    return start, held


def simulate(cfg: RunConfig) -> RunResult:
    """Run `cfg`; its log is written under a staging name and moved to `cfg.out` once
    closed (scan2sim.outputs), so `out` is never a half-written file."""
    if not cfg.log:
        return _simulate(cfg)
    inputs = [cfg.model, *cfg.inputs]
    check_output(cfg.out, "run-log", inputs, cfg.force)
    with output_file(cfg.out, "run-log", inputs, cfg.force, suffix=".h5", keep_on=(Exception, KeyboardInterrupt)) \
            as stage:
        result = _simulate(replace(cfg, out=str(stage)))
    return replace(result, out=Path(cfg.out))


def _simulate(cfg: RunConfig) -> RunResult:
    source = open_source(cfg.model, cfg.engine, cfg.units, allow_outside_paths=cfg.allow_outside_paths,
                         strip_tether=cfg.untether)
    try:
        engine = make_engine(source, cfg.scene, cfg.physics)
    except Exception:
        source.close()
        raise
    try:
        cfg.scene.check_links(engine.link_names)
    except UserError:
        engine.close()
        source.close()
        raise
    try:
        return _run(cfg, source, engine)
    finally:
        engine.close()
        source.close()


def _run(cfg, source, engine) -> RunResult:
    dt = cfg.physics.timestep
    ctrl = cfg.controller
    start, held = set_up(engine, ctrl, cfg.scene.holds_tether)
    fit = (engine.ball or {}).get("fit")
    if fit and cfg.progress:
        c = np.asarray(fit["centre"]) * 1e3
        print(f"treadmill ball fitted to the legs: centre ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) mm, pitch "
              f"{np.degrees(fit['pitch']):.1f} deg, residual {fit['residual'] * 1e6:.0f} um", file=sys.stderr)
    duration = cfg.duration if cfg.duration is not None else ctrl.duration
    if duration is None or duration <= 0:
        raise UserError("give a positive --duration (the controller has no natural length)")
    n_steps = int(round(duration / dt))
    apply = _Apply(engine)
    obs = engine.observe()
    scale = source.model.extent() if source.model is not None else float(np.ptp(obs.link_pos, axis=0).max() or 1.0)
    origin = obs.com.copy()
    scene = cfg.scene.to_dict()
    if fit:  # the scene as run (the fit itself is in the ball group): Ball(**scene["ball"]) reproduces it
        scene["ball"].update(position=list(fit["centre"]), pitch=fit["pitch"])
    header = Header(engine.name, dt, source.name, engine.dof_names, engine.link_names, ctrl.describe(),
                    scene, _physics_record(cfg.physics, engine), str(source.given), engine.total_mass, engine.ball,
                    ctrl.state_widths())
    block = max(1, int(round(cfg.flush_interval / dt)))
    writer = open_log(cfg.out, header, block, engine=engine, block=block, beside=cfg.log_beside) if cfg.log else None
    if writer and engine.ground_height is not None:
        writer.note("ground_height", float(engine.ground_height))
    loop = _StepLoop(engine, ctrl, apply, start, held, writer)
    bar = tqdm(total=round(duration, 6), unit="sim s", disable=not cfg.progress, leave=False,
               bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} sim s [{elapsed}<{remaining}{postfix}]")
    t0 = wallclock.perf_counter()
    status, message, k = "finished", "", 0
    try:
        if writer:
            writer.append(obs, ctrl.state())
        while k < n_steps:
            m = _block_length(block, n_steps - k)
            steps, states, error, shared = loop.run(obs, m)
            i, problem = _first_problem(steps, scale, origin) if steps is not None else (0, None)
            if writer and shared is not None:
                slot, raw = shared
                writer.submit_raw(slot, i, {key: raw[key][:i] if key == "time" else raw[key]
                                            for key in ("time", "applied")},
                                  {key: v[:i] for key, v in states.items()})
            elif writer and i:
                writer.append_steps(steps.head(i), {key: v[:i] for key, v in states.items()})
            k += i
            if problem:
                status, message = "diverged", _diverged(float(steps.time[i]), problem)
                raise DivergenceError(message)
            if steps is not None:
                obs = steps.row(len(steps) - 1)
            if error is not None:
                raise error
            bar.n = round(obs.time, 6)
            elapsed = wallclock.perf_counter() - t0
            bar.set_postfix_str(f"{obs.time / max(elapsed, 1e-9):.2f}x real time", refresh=False)
            bar.refresh()
    except UserError as e:
        if status == "finished":
            status, message = "error", str(e)
        raise
    except BaseException as e:
        status, message = "interrupted", f"the run stopped at t = {obs.time:.4f} s ({type(e).__name__})"
        raise
    finally:
        bar.close()
        if writer:
            writer.close(status, message)
    wall = wallclock.perf_counter() - t0
    return RunResult(Path(cfg.out), status, k, obs.time, wall, message)


class _StepLoop:
    """Runs blocks of steps: open-loop plans go to the engine whole (engine.run_plan), other
    controllers are called every step with the observation."""

    def __init__(self, engine, ctrl, apply, start, holdable, writer=None):
        self.engine, self.ctrl, self.apply, self.start, self.holdable = engine, ctrl, apply, start, holdable
        self.writer = writer
        self.hold: Action | None = None
        self.last_names = None

    def _command(self, position_names, torque_names):
        """Hold every DoF the controller does not drive at its start (re-sent only when the
        driven set changes: motor targets persist in both engines)."""
        e = self.engine
        if self.hold is None:
            driven = set(position_names) | set(torque_names)
            held = [n for n in self.holdable if n not in driven]
            free = [n for n in e.dof_names if n not in driven and n not in held]
            self.hold = Action(held, np.array([self.start.get(n, 0.0) for n in held]), np.zeros(len(held)),
                               PYBULLET_KP, PYBULLET_KD, DEFAULT_MAX_TORQUE)
            if free:
                e.set_torques(e.columns(free), np.zeros(len(free)))
        names = (tuple(position_names), tuple(torque_names))
        if names != self.last_names:
            self.apply(self.hold)
            self.last_names = names

    def run(self, obs, n: int):
        """(steps, controller states, error to raise once these steps are logged, and the
        (slot, raw arrays) when the steps went into the log process's shared memory undecoded)."""
        ctrl, e = self.ctrl, self.engine
        times = obs.time + e.timestep * np.arange(n)
        plan = ctrl.plan(times)
        if plan is not None:
            self._command(plan.position_names, [])
            cols = self.apply.cols(plan.position_names)
            k = len(cols)
            args = (cols, plan.q, plan.qd, np.full(k, plan.kp, float), np.full(k, plan.kd, float),
                    np.full(k, plan.max_force, float))
            shared = self.writer.slot() if self.writer is not None and e.records_raw else None
            if shared is not None:
                raw = e.plan_raw(*args, out=shared[1])
                return e.quick(raw), plan.state, None, (shared[0], raw)
            steps = e.run_plan(*args)
            return steps, plan.state, e.interrupted, None
        observations, states, error = [], [], None
        for t in times:
            try:
                action = _controller_step(ctrl, t, obs)
                self._command(action.position_names, action.torque_names)
                self.apply(action)
                e.step()
                obs = e.observe()
            except (UserError, KeyboardInterrupt) as err:  # log the steps so far, then stop
                error = err
                break
            observations.append(obs)
            states.append(ctrl.state())
            if not _all_finite(obs):
                break
        if not observations:
            return None, {}, error, None
        return Steps.stack(observations), {k: np.array([s[k] for s in states]) for k in states[0]}, error, None


def _all_finite(obs) -> bool:
    return obs.finite() and bool(np.isfinite(obs.link_pos).all())
