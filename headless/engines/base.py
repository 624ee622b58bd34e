"""The interface every engine offers the runner, and what it observes. Engines
convert the file's units (e.g. mm-g) in and out: everything here is SI."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from scan2sim.errors import UserError


@dataclass
class Observation:
    time: float
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    link_pos: np.ndarray
    """(n_links, 3) link frame origins in the world."""
    link_quat: np.ndarray
    """(n_links, 4) w, x, y, z."""
    contact_normal: np.ndarray
    """(n_links, 3) sum of contact normal forces on each link."""
    contact_friction: np.ndarray
    contact_point: np.ndarray
    """(n_links, 3) normal-force-weighted mean contact point; NaN without contact."""
    com: np.ndarray
    ball_rotation: np.ndarray | None = None
    ball_angular_velocity: np.ndarray | None = None

    def finite(self) -> bool:
        return bool(np.isfinite(self.q).all() and np.isfinite(self.qd).all() and np.isfinite(self.com).all())


OBS_FIELDS = ("q", "qd", "tau", "link_pos", "link_quat", "contact_normal", "contact_friction", "contact_point", "com")


@dataclass
class Steps(Observation):
    """Observations of consecutive steps: every field of Observation with a leading step axis."""

    def __len__(self) -> int:
        return len(self.time)

    @classmethod
    def stack(cls, observations: list[Observation]) -> "Steps":
        o0 = observations[0]
        ball = {k: (np.array([getattr(o, k) for o in observations]) if getattr(o0, k) is not None else None)
                for k in ("ball_rotation", "ball_angular_velocity")}
        return cls(np.array([o.time for o in observations]),
                   *(np.array([getattr(o, k) for o in observations]) for k in OBS_FIELDS), **ball)

    def head(self, n: int) -> "Steps":
        return Steps(**{k: (None if v is None else v[:n]) for k, v in vars(self).items()})

    def row(self, i: int) -> Observation:
        return Observation(float(self.time[i]), **{k: (None if v is None else v[i]) for k, v in vars(self).items()
                                                   if k != "time"})


class DivergenceError(UserError):
    """The simulation blew up; the log up to here is kept."""


class Engine(ABC):
    """What the runner and the log process call. An engine module subclasses it; what
    only some engines can do is declared here (records_raw, the notes, the counters),
    so that callers never probe for attributes."""

    name: str
    dof_names: list[str]
    link_names: list[str]
    total_mass: float
    timestep: float
    ball: dict | None = None
    ground_height: float | None = None
    """World height of the ground plane the scene placed (None without a ground)."""
    interrupted: BaseException | None = None
    """Why the last run_plan stopped early (set by run_plan; raised by the runner once the steps before are logged)."""
    contact_overflow: int = 0
    """Steps that had more contacts than the engine records (their extra contacts are left out)."""
    records_raw: bool = False
    """Whether plan_raw, quick, decode and raw_layout exist: the steps' raw arrays go to the
    log process's shared memory and are decoded there."""

    @abstractmethod
    def reset(self, q: dict[str, float] | None = None) -> None: ...
    @abstractmethod
    def columns(self, names: list[str]) -> np.ndarray: ...
    @abstractmethod
    def set_position_targets(self, cols, q: np.ndarray, qd: np.ndarray, kp: np.ndarray, kd: np.ndarray,
                             max_force: np.ndarray) -> None: ...
    @abstractmethod
    def set_torques(self, cols, tau: np.ndarray) -> None: ...
    @abstractmethod
    def step(self) -> None: ...
    @abstractmethod
    def observe(self) -> Observation: ...
    @abstractmethod
    def run_plan(self, cols: np.ndarray, q: np.ndarray, qd: np.ndarray, kp: np.ndarray, kd: np.ndarray,
                 max_force: np.ndarray) -> Steps:
        """len(q) steps with PD targets q[i], qd[i] on `cols` at step i (everything else as
        set); the observation after each step (None if none ran; `interrupted` then holds why)."""
    @abstractmethod
    def link_points(self, names: list[str]) -> np.ndarray: ...
    @abstractmethod
    def close(self) -> None: ...

    def mute_model_muscles(self) -> None:
        """Give the model file's own muscle actuators no force from the next scene on: the
        controller computes the muscles' forces itself. Engines that do not simulate a
        file's muscles have nothing to mute."""

    def fork_advice(self, keep_out: bool) -> None:
        """Called before (keep_out) and after the log process is forked: the engine may keep
        state that the child never reads out of it, so that the run's next writes to it
        copy nothing (copy-on-write). Engines without such state do nothing."""

    def physics_notes(self) -> dict:
        """What the engine changed of the physics asked for, or how it ran, for the log's
        physics record (engine-specific keys)."""
        return {}

    # With records_raw:
    def raw_layout(self) -> dict[str, tuple[tuple, type]]:
        raise NotImplementedError(f"{self.name} does not record raw steps")

    def plan_raw(self, cols, q, qd, kp, kd, max_force, out: dict | None = None) -> dict:
        raise NotImplementedError(f"{self.name} does not record raw steps")

    def quick(self, raw) -> Steps:
        raise NotImplementedError(f"{self.name} does not record raw steps")

    def decode(self, raw) -> Steps:
        raise NotImplementedError(f"{self.name} does not record raw steps")


TORQUE_CAP = 1.0
"""Default per-DoF torque cap, in units of the body's weight times its extent (M g L):
about what one joint needs to lift the whole body on a lever as long as the body."""


def torque_caps(model, dof_names: list[str], total_mass: float, extent: float, gravity: float = 9.81) -> np.ndarray:
    """Per DoF, the PD motors' torque (or force) cap, SI: the DoF's `effort` where the model
    gives one below the body default TORQUE_CAP x M g L, else that default (a file's
    efforts far above what the body can exert, such as NeuroMechFly's 10 N m, are
    placeholders for 'unlimited'). Slide DoFs get M g x TORQUE_CAP."""
    default = TORQUE_CAP * total_mass * gravity * extent
    dofs = {d.name: d for d in model.dofs} if model is not None else {}
    out = np.full(len(dof_names), default)
    for k, name in enumerate(dof_names):
        d = dofs.get(name)
        cap = default if d is None or d.type != "slide" else default / max(extent, 1e-300)
        if d is not None and d.effort and 0 < d.effort < cap:
            cap = d.effort
        out[k] = cap
    return out


def resolve_caps(max_force, caps: np.ndarray, cols) -> np.ndarray:
    """The motors' caps for `cols`: `max_force` where given, the DoF's default where NaN/None."""
    cols = np.atleast_1d(np.asarray(cols, dtype=int))
    given = np.broadcast_to(np.asarray(max_force if max_force is not None else np.nan, dtype=float),
                            (len(cols),))
    return np.where(np.isfinite(given), given, caps[cols])


def place_ball(engine, ball, postures: list[dict[str, float]]) -> tuple[np.ndarray, float, dict | None]:
    """Where the treadmill ball goes (model frame, SI), the body's pitch on it and the fit
    (headless/treadmill.py) as a dict, or None where the scene gives the position."""
    if ball.position is not None:
        return np.asarray(ball.position, dtype=float), float(ball.pitch or 0.0), None
    from ..treadmill import TOLERANCE, fit_ball, tip_paths
    model = engine.source.model
    paths = tip_paths(engine, postures, model)
    engine.reset(postures[0])
    extent = model.extent() if model is not None else float(np.ptp(np.concatenate(list(paths.values())), axis=0).max())
    fit = fit_ball(paths, ball.radius, engine.centre_of_mass(), TOLERANCE * extent, ball.pitch)
    return np.asarray(fit.centre), fit.pitch, fit.to_dict()
