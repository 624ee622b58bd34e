"""Coupled phase oscillators (headless/cpg.py) driving Ekeberg muscles. Each muscle
acts on one DoF from one oscillator's flexor and extensor drive M_F, M_E:

    T = α (M_F − M_E) + β (M_F + M_E + γ) Δφ + δ φ̇,   Δφ = φ_rest − φ

(δ < 0 damps). With `scale: inertia` α and β are in units of I/dt² and δ of I/dt,
I the DoF's effective inertia in the engine (dimensionless, like PyBullet's gains),
so one network suits bodies of any size. The network is a YAML file; see
docs/simulation.md."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scan2sim.errors import UserError
from scan2sim.inputs import read_yaml

from ..cpg import PhaseNetwork, need
from .base import DEFAULT_MAX_TORQUE, Action, Controller

BUILTIN = ("tripod",)
"""Networks built from the model's legs when the run starts (tripod.tripod_network_for)."""


@dataclass
class MuscleSpec:
    dof: str
    oscillator: str
    alpha: float
    beta: float
    gamma: float = 1.0
    delta: float = 0.0
    rest: float = 0.0
    phase: float = 0.0
    scale: str = "absolute"


class Oscillators(Controller):
    kind = "oscillators"

    def __init__(self, network: str | Path | dict, duration: float | None = None):
        """`network`: a YAML file, a dict of the same, or a built-in name (BUILTIN), built
        from the model's legs when the run starts."""
        self.path, self.builtin, self._duration = None, None, duration
        if isinstance(network, str) and network in BUILTIN and not Path(network).exists():
            self.builtin = network
            self.duration = duration
            return
        if isinstance(network, (str, Path)):
            self.path = Path(network)
            if not self.path.exists():
                raise UserError(f"oscillator network {self.path} does not exist; give a YAML file or one of "
                                f"the built-in networks: {', '.join(BUILTIN)}")
            spec = read_yaml(self.path, "oscillator network")
        else:
            spec = network
        self._parse(spec)

    def _parse(self, spec):
        where = str(self.path or self.builtin or "oscillator network")
        self.network = PhaseNetwork(spec, where)
        self.spec = spec
        self.names = self.network.names
        self.muscles = []
        for m in spec.get("muscles", []):
            for key in ("dof", "oscillator", "alpha", "beta"):
                need(m, key, f"{where}: muscle")
            ms = MuscleSpec(**{k: (v if k in ("dof", "oscillator", "scale") else float(v)) for k, v in m.items()})
            self.network.oscillator(ms.oscillator, f"the muscle on {ms.dof!r}")
            self.muscles.append(ms)
        if not self.muscles:
            hint = (" (its 'excitations' drive a model's Hill muscles: run it with --muscles)"
                    if spec.get("excitations") else "")
            raise UserError(f"{where}: needs a 'muscles' list (dof, oscillator, alpha, beta, gamma, delta, rest)"
                            + hint)
        self._osc_of = np.array([self.network.index[m.oscillator] for m in self.muscles])
        self.duration = self._duration if self._duration is not None else spec.get("duration")
        self._tau = np.zeros(len(self.muscles))
        self.max_torque = float(spec["max_torque"]) if spec.get("max_torque") is not None else DEFAULT_MAX_TORQUE

    def setup(self, dof_names, timestep, engine):
        super().setup(dof_names, timestep, engine)
        if self.builtin is not None:
            model = engine.source.model
            if model is None:
                raise UserError(f"the built-in network {self.builtin!r} is made from the model's legs, but "
                                f"{engine.source.given} could not be read as a Model; give a network YAML")
            from .tripod import tripod_network_for
            self._parse(tripod_network_for(model))
        missing = [m.dof for m in self.muscles if m.dof not in dof_names]
        if missing:
            raise UserError(f"{self.path or 'oscillator network'}: muscle on {missing[0]!r}, which names no DoF "
                            "of the model")
        self.dofs = [m.dof for m in self.muscles]
        self._cols = np.array([dof_names.index(d) for d in self.dofs])
        inertia = engine.effective_inertia(engine.columns(self.dofs))
        dt = timestep
        scale_k = np.array([i / dt ** 2 if m.scale == "inertia" else 1.0 for m, i in zip(self.muscles, inertia)])
        scale_d = np.array([i / dt if m.scale == "inertia" else 1.0 for m, i in zip(self.muscles, inertia)])
        self.alpha = np.array([m.alpha for m in self.muscles]) * scale_k
        self.beta = np.array([m.beta for m in self.muscles]) * scale_k
        self.delta = np.array([m.delta for m in self.muscles]) * scale_d
        self.gamma = np.array([m.gamma for m in self.muscles])
        self.rest = np.array([m.rest for m in self.muscles])
        self.psi = np.array([m.phase for m in self.muscles])
        self._inertia = np.asarray(inertia, dtype=float)

    def start(self):
        start = dict(self.spec.get("start", {}))
        for m in self.muscles:
            start.setdefault(m.dof, m.rest)
        return start

    def postures(self):
        """The muscles' equilibrium postures over one cycle of the initial phases."""
        out, base = [], self.start()
        for u in np.linspace(0, 2 * np.pi, 48, endpoint=False):
            p = dict(base)
            for m, k in zip(self.muscles, self._osc_of):
                r = self.network.amp[k]
                offset = (m.alpha * r * np.cos(self.network.theta[k] + u + m.phase) / (m.beta * (r + m.gamma))
                          if m.beta else 0.0)
                p[m.dof] = m.rest + offset
            out.append(p)
        return out

    def step(self, time, obs):
        """The Ekeberg torque is a spring-damper about a moving equilibrium,
        T = K (φ_eq − φ) + δ φ̇ with K = β(M_F + M_E + γ), φ_eq = φ_rest + α(M_F − M_E)/K;
        it is handed to the engine's implicit PD motor (gains K dt²/I and −δ dt/I), which
        stays stable against loads far heavier than a leg, like a treadmill ball."""
        mf, me = self.network.drive(self._osc_of, self.psi)
        k = self.beta * (mf + me + self.gamma)
        eq = self.rest + np.divide(self.alpha * (mf - me), k, out=np.zeros_like(k), where=k != 0)
        phi, dphi = obs.q[self._cols], obs.qd[self._cols]
        self._tau = k * (eq - phi) + self.delta * dphi
        self._eq = eq
        dt = self.timestep
        self.network.advance(dt)
        return Action(self.dofs, eq, np.zeros_like(eq), k * dt ** 2 / self._inertia, -self.delta * dt / self._inertia,
                      self.max_torque)

    def driven(self):
        return set(self.dofs)

    def state_widths(self):
        return {"phase": len(self.names), "amplitude": len(self.names), "muscle_torque": len(self.muscles),
                "equilibrium": len(self.muscles)}

    def state(self):
        return {"phase": self.network.theta, "amplitude": self.network.r, "muscle_torque": self._tau,
                "equilibrium": getattr(self, "_eq", self.rest)}

    def describe(self):
        return {"kind": self.kind, "network": str(self.path) if self.path else self.builtin, "oscillators": self.names,
                "muscle_dofs": [m.dof for m in self.muscles], "spec": self.spec}
