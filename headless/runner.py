"""The simulation loop: controller in the loop, every step logged, divergence caught."""

from __future__ import annotations

import time as wallclock
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from scan2sim.errors import UserError

from .controllers.base import PYBULLET_KD, PYBULLET_KP, DEFAULT_MAX_TORQUE, Action, Controller
from .engines import make_engine
from .engines.base import DivergenceError
from .log import Header, LogWriter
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
    flush_interval: float = 0.05
    """Sim seconds between flushes to disk."""
    untether: bool = False
    allow_outside_paths: bool = False
    progress: bool = True
    log: bool = True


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


def _check(obs, scale: float, origin: np.ndarray):
    if not obs.finite():
        return "a joint position, velocity or the centre of mass became NaN or infinite"
    if np.abs(obs.qd).max(initial=0) > BLOW_UP * 100:
        return f"a joint speed reached {np.abs(obs.qd).max():.3g} (rad or m)/s"
    far = np.abs(obs.link_pos - origin).max(initial=0)
    if not np.isfinite(far) or far > BLOW_UP * scale:
        return f"a link flew {far:.3g} m away (body size {scale:.3g} m)"
    return None


def simulate(cfg: RunConfig) -> RunResult:
    source = open_source(cfg.model, cfg.engine, cfg.units, allow_outside_paths=cfg.allow_outside_paths,
                         strip_tether=cfg.untether)
    try:
        engine = make_engine(source, cfg.scene, cfg.physics)
    except Exception:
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
    ctrl.setup(engine.dof_names, dt, engine)
    start = {**engine.start_q, **ctrl.start()}
    engine.start_q = start
    tether = set(engine.tether_dofs)
    driven = ctrl.driven()
    locked: list[str] = []
    if driven is not None:
        locked = [n for n in engine.dof_names if n not in driven and (n not in tether or cfg.scene.holds_tether)]
        engine.lock(locked, start)
    engine.build_scene(start, ctrl.postures())
    duration = cfg.duration if cfg.duration is not None else getattr(ctrl, "duration", None)
    if duration is None or duration <= 0:
        raise UserError("give a positive --duration (the controller has no natural length)")
    n_steps = int(round(duration / dt))
    apply = _Apply(engine)
    obs = engine.observe()
    scale = source.model.extent() if source.model is not None else float(np.ptp(obs.link_pos, axis=0).max() or 1.0)
    origin = obs.com.copy()
    header = Header(engine.name, dt, source.name, engine.dof_names, engine.link_names, ctrl.describe(),
                    cfg.scene.to_dict(), cfg.physics.to_dict(), str(source.given), engine.total_mass, engine.ball,
                    ctrl.state_widths())
    writer = LogWriter(cfg.out, header, flush_every=max(1, int(round(cfg.flush_interval / dt)))) if cfg.log else None
    hold: Action | None = None
    last_names = None
    bar = tqdm(total=round(duration, 6), unit="sim s", disable=not cfg.progress, leave=False,
               bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} sim s [{elapsed}<{remaining}{postfix}]")
    t0 = wallclock.perf_counter()
    status, message, k = "finished", "", 0
    try:
        if writer:
            writer.append(obs, ctrl.state())
        for k in range(1, n_steps + 1):
            action = _controller_step(ctrl, obs.time, obs)
            if hold is None:
                driven = set(action.position_names) | set(action.torque_names)
                held = [n for n in engine.dof_names if n not in driven and (n not in tether or cfg.scene.holds_tether)]
                free = [n for n in engine.dof_names if n not in driven and n not in held]
                hold = Action(held, np.array([start.get(n, 0.0) for n in held]), np.zeros(len(held)),
                              PYBULLET_KP, PYBULLET_KD, DEFAULT_MAX_TORQUE)
                if free:
                    engine.set_torques(engine.columns(free), np.zeros(len(free)))
            names = (tuple(action.position_names), tuple(action.torque_names))
            if names != last_names:  # motor targets persist in both engines: re-send the hold only when needed
                apply(hold)
                last_names = names
            apply(action)
            engine.step()
            obs = engine.observe()
            problem = _check(obs, scale, origin)
            if problem:
                status = "diverged"
                message = (f"the simulation diverged at t = {obs.time:.4f} s: {problem}; try a smaller --timestep, "
                           "more --solver-iterations or softer gains (log kept up to the previous step)")
                raise DivergenceError(message)
            if writer:
                writer.append(obs, ctrl.state())
            if k % 200 == 0 or k == n_steps:
                bar.n = round(obs.time, 6)
                elapsed = wallclock.perf_counter() - t0
                bar.set_postfix_str(f"{obs.time / max(elapsed, 1e-9):.2f}x real time", refresh=False)
                bar.refresh()
    except UserError as e:
        if status == "finished":
            status, message = "error", str(e)
        raise
    finally:
        bar.close()
        if writer:
            writer.close(status, message)
    wall = wallclock.perf_counter() - t0
    return RunResult(Path(cfg.out), status, k, obs.time, wall, message)
