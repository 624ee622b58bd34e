"""What a controller gives the runner each step, and what every controller offers."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scan2sim.errors import UserError

PYBULLET_KP, PYBULLET_KD = 0.4, 0.9
"""NeuroMechFly's published replay gains, PyBullet positionGain / velocityGain."""
DEFAULT_MAX_TORQUE = None
"""N m cap of the PD motors: None gives each DoF its default (engines.base.torque_caps: the
DoF's effort or a cap scaled to the body's weight and size)."""


@dataclass
class Action:
    """PD position targets (PyBullet-style gains, see docs/simulation.md) and/or torques (SI)."""

    position_names: list[str] = field(default_factory=list)
    q: np.ndarray | None = None
    qd: np.ndarray | None = None
    kp: np.ndarray | float = PYBULLET_KP
    kd: np.ndarray | float = PYBULLET_KD
    max_force: np.ndarray | float | None = DEFAULT_MAX_TORQUE
    torque_names: list[str] = field(default_factory=list)
    tau: np.ndarray | None = None

    @classmethod
    def from_dict(cls, d: dict, where: str) -> "Action":
        """A user controller may return {'position': {dof: q}, 'velocity': {dof: qd}, 'torque': {dof: tau},
        'kp':, 'kd':, 'max_force':}."""
        if isinstance(d, Action):
            return d
        if not isinstance(d, dict):
            raise UserError(f"{where} returned {type(d).__name__}; it must return a dict with 'position' "
                            "and/or 'torque' (DoF name -> value) or an Action")
        unknown = set(d) - {"position", "velocity", "torque", "kp", "kd", "max_force"}
        if unknown:
            raise UserError(f"{where} returned unknown keys {sorted(unknown)}; use position, velocity, torque, kp, "
                            "kd, max_force")
        pos, tor = dict(d.get("position", {})), dict(d.get("torque", {}))
        vel = d.get("velocity", {})
        names = list(pos)
        a = cls(names, np.array([pos[n] for n in names], dtype=float),
                np.array([vel.get(n, 0.0) for n in names], dtype=float),
                torque_names=list(tor), tau=np.array(list(tor.values()), dtype=float))
        for k in ("kp", "kd", "max_force"):
            if k in d:
                setattr(a, k, d[k])
        return a


@dataclass
class Plan:
    """PD targets decided before the run (open-loop), one row per step: the runner hands
    them to the engine a block at a time instead of calling `step` every step."""

    position_names: list[str]
    q: np.ndarray
    qd: np.ndarray
    kp: float = PYBULLET_KP
    kd: float = PYBULLET_KD
    max_force: float | None = DEFAULT_MAX_TORQUE
    state: dict[str, np.ndarray] = field(default_factory=dict)
    """Controller state per row, as `Controller.state` would give after each step."""


class Controller:
    """Subclasses set `kind` and implement `step`; `start` gives the first posture."""

    kind = "none"
    duration: float | None = None
    """The run's natural length in s (a replay's table), if the controller has one."""

    def setup(self, dof_names: list[str], timestep: float, engine) -> None:
        self.dof_names, self.timestep = dof_names, timestep

    def start(self) -> dict[str, float]:
        return {}

    def postures(self) -> list[dict[str, float]]:
        """Postures the body takes (for placing the ball under the legs)."""
        return [self.start()]

    def step(self, time: float, obs) -> Action:
        return Action()

    def plan(self, times: np.ndarray) -> Plan | None:
        """The actions for steps starting at `times`, if they do not depend on what the body
        does (None: call `step` every step)."""
        return None

    def driven(self) -> set[str] | None:
        """The DoFs this controller drives, when known before it runs (the rest are held)."""
        return None

    def state_widths(self) -> dict[str, int]:
        return {}

    def state(self) -> dict[str, np.ndarray]:
        return {}

    def describe(self) -> dict:
        return {"kind": self.kind}


class Passive(Controller):
    kind = "passive"

    def driven(self):
        return set()
