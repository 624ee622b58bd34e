"""Hill-type muscles driven by excitations, in either engine.

Each step: the path's length and moment arms at the body's pose (exporters.muscle_path),
the MTU velocity from the joint velocities (dl/dt = -sum r q'), the muscle's forces from
its state (headless.hill), and the generalised forces sum r F applied to the DoFs the
muscles cross; then activation and fibre length advance by one timestep (explicit
midpoint). Excitations come from a table (CSV or HDF5: a time column and one column
per muscle, resampled linearly, clamped at its ends), constants, an oscillator network
(YAML: its `excitations` give each muscle an oscillator's flexor or extensor drive), or
a callable u(time) -> {muscle: excitation}. States go to the log's muscles/ group."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scan2sim.errors import UserError
from scan2sim.exporters.muscle_path import MusclePaths
from scan2sim.inputs import read_yaml
from scan2sim.numbers import check_number

from .. import hill
from ..cpg import PhaseNetwork, need
from .base import Action, Controller
from .replay import read_table

STEP = 1e-7
"""Relative step (rad or m) for the moment arms' central differences."""
STATE_FIELDS = ("activation", "fiber_length", "fiber_velocity", "mtu_length", "mtu_velocity", "tendon_force",
                "active_fiber_force", "passive_fiber_force", "excitation")


class NetworkExcitations:
    """Excitations from coupled phase oscillators (headless/cpg.py): each entry of the
    spec's `excitations` gives a muscle u = clip(offset + gain M, 0, 1), M its
    oscillator's flexor drive r (1 + cos(θ + ψ))/2 or, for `role: extensor`, the
    antiphase r (1 − cos(θ + ψ))/2. The network advances one timestep at a time as
    the run's time passes."""

    ROLES = ("flexor", "extensor")

    def __init__(self, spec: dict, where: str, muscles: list[str], timestep: float):
        self.network = PhaseNetwork(spec, where)
        entries = spec.get("excitations")
        if not isinstance(entries, list) or not entries:
            raise UserError(f"{where}: needs an 'excitations' list (muscle, oscillator, role, phase, gain, offset) "
                            "to drive Hill muscles")
        self.muscles, which, psi, gain, offset, flexor = [], [], [], [], [], []
        for e in entries:
            if not isinstance(e, dict):
                raise UserError(f"{where}: each excitation is a mapping like {{muscle: m1, oscillator: LF}}")
            name = str(need(e, "muscle", f"{where}: excitation"))
            if name not in muscles:
                raise UserError(f"{where}: excitation names muscle {name!r}, which is not a muscle of the model "
                                f"({', '.join(muscles)})")
            if name in self.muscles:
                raise UserError(f"{where}: muscle {name!r} has two excitations; give it one")
            role = str(e.get("role", "flexor"))
            if role not in self.ROLES:
                raise UserError(f"{where}: excitation of {name!r} has role {role!r}; use flexor or extensor")
            self.muscles.append(name)
            which.append(self.network.oscillator(str(need(e, "oscillator", f"{where}: excitation of {name!r}")),
                                                 f"the excitation of {name!r}"))
            psi.append(check_number(e.get("phase", 0.0), f"{where}: phase of {name!r}", unit="rad"))
            gain.append(check_number(e.get("gain", 1.0), f"{where}: gain of {name!r}", lo=0))
            offset.append(check_number(e.get("offset", 0.0), f"{where}: offset of {name!r}", lo=-1, hi=1))
            flexor.append(role == "flexor")
        self.which, self.psi = np.array(which, dtype=int), np.array(psi)
        self.gain, self.offset, self.flexor = np.array(gain), np.array(offset), np.array(flexor)
        self.timestep, self.time = timestep, 0.0

    def __call__(self, t: float) -> dict[str, float]:
        while self.time + 0.5 * self.timestep <= t:
            self.network.advance(self.timestep)
            self.time += self.timestep
        mf, me = self.network.drive(self.which, self.psi)
        u = np.clip(self.offset + self.gain * np.where(self.flexor, mf, me), 0.0, 1.0)
        return dict(zip(self.muscles, u.tolist()))


class Excitations:
    """u(t) per muscle."""

    def __init__(self, source, muscles: list[str], timestep: float | None = None):
        """`timestep`: the run's, which an oscillator network advances by."""
        self.muscles = muscles
        self.fn = None
        spec, where = None, "oscillator network"
        if isinstance(source, (str, Path)) and Path(source).suffix.lower() in (".yaml", ".yml"):
            spec, where = read_yaml(Path(source), "oscillator network"), str(source)
        elif isinstance(source, dict) and "oscillators" in source:
            spec = source
        if spec is not None:
            if timestep is None:
                raise TypeError("excitations from an oscillator network need the run's timestep")
            self.fn = NetworkExcitations(spec, where, muscles, timestep)
        elif callable(source):
            self.fn = source
        elif isinstance(source, dict):
            unknown = set(source) - set(muscles)
            if unknown:
                raise UserError(f"excitations name {sorted(unknown)[0]!r}, which is not a muscle of the model "
                                f"({', '.join(muscles)})")
            self.fn = lambda t, c=dict(source): c
        else:
            times, cols = read_table(Path(source))
            if times is None:
                raise UserError(f"excitation table {source}: needs a time column (time_s, time or t)")
            unknown = set(cols) - set(muscles)
            if unknown:
                raise UserError(f"excitation table {source}: column {sorted(unknown)[0]!r} is not a muscle "
                                f"of the model ({', '.join(muscles)})")
            self.fn = lambda t: {k: float(np.interp(t, times, v)) for k, v in cols.items()}

    def __call__(self, t: float) -> dict[str, float]:
        u = self.fn(t) or {}
        return {m: float(u.get(m, 0.0)) for m in self.muscles}


class HillMuscles(Controller):
    """`excitations`: a table path, {muscle: u} constants, an oscillator network (a YAML
    path or its dict, with `excitations`), or a callable u(time) -> {muscle: u};
    `initial_activation`: one value or {muscle: a} (default: each muscle's
    default_activation, else 0.05)."""

    kind = "muscles"

    def __init__(self, excitations=None, initial_activation: dict | float | None = None):
        self.source = excitations if excitations is not None else {}
        self.initial = initial_activation

    def setup(self, dof_names, timestep, engine) -> None:
        super().setup(dof_names, timestep, engine)
        model = getattr(engine.source, "model", None)
        if model is None or not model.muscles:
            raise UserError("the muscles controller needs a model with muscles (model.json, MJCF or SDF written by "
                            "scan2sim, or an .osim converted with scan2sim convert)")
        for m in model.muscles:
            hill.check_simulated(m)
        engine.mute_model_muscles()
        self.model, self.paths = model, MusclePaths(model)
        self.muscles = model.muscles
        self.excitation = Excitations(self.source, [m.name for m in self.muscles], timestep)
        self.coordinates = [d for d in model.coordinates if d.name in dof_names]
        self.index = [dof_names.index(d.name) for d in self.coordinates]
        defaults = {d.name: d.default for d in self.coordinates}
        self.start_q = defaults
        lengths = [self.paths.length(m, defaults) for m in self.muscles]
        self.states = []
        for m, length in zip(self.muscles, lengths):
            a0 = self._initial(m)
            fiber = hill.equilibrium_fiber_length(m, length, a0)
            self.states.append(hill.evaluate(m, hill.MuscleState(a0, fiber, mtu_length=length)))
        u = self.excitation(0.0)
        self._u = np.array([u[m.name] for m in self.muscles])

    def _initial(self, m) -> float:
        if isinstance(self.initial, dict):
            return float(self.initial.get(m.name, m.parameters.get("default_activation", 0.05)))
        if self.initial is not None:
            return float(self.initial)
        return float(m.parameters.get("default_activation", 0.05))

    def start(self) -> dict[str, float]:
        return dict(self.start_q)

    def driven(self):
        return {d.name for d in self.coordinates}

    def _geometry(self, q: dict[str, float]):
        """Lengths (n_muscles) and moment arms (n_muscles, n_coordinates) at q."""
        base = self.paths.pose(q)
        lengths = np.array([self.paths.state(m, pose=base).length for m in self.muscles])
        arms = np.zeros((len(self.muscles), len(self.coordinates)))
        for k, d in enumerate(self.coordinates):
            h = STEP * max(1.0, abs(q[d.name]))
            up, down = self.paths.pose({**q, d.name: q[d.name] + h}), self.paths.pose({**q, d.name: q[d.name] - h})
            for i, m in enumerate(self.muscles):
                arms[i, k] = -(self.paths.state(m, pose=up).length - self.paths.state(m, pose=down).length) / (2 * h)
        return lengths, arms

    def step(self, time: float, obs) -> Action:
        q = {d.name: float(obs.q[i]) for d, i in zip(self.coordinates, self.index)}
        qd = np.array([obs.qd[i] for i in self.index])
        lengths, arms = self._geometry(q)
        velocities = -arms @ qd
        u = self.excitation(time)
        self._u = np.array([u[m.name] for m in self.muscles])
        dt = self.timestep
        forces = np.zeros(len(self.muscles))
        for i, (m, s) in enumerate(zip(self.muscles, self.states)):
            s.mtu_length, s.mtu_velocity = lengths[i], velocities[i]
            hill.evaluate(m, s)
            forces[i] = s.tendon_force
            # Explicit midpoint over one step, the MTU moving at its current speed.
            half = hill.MuscleState(s.activation + 0.5 * dt * hill.activation_rate(m, s.activation, self._u[i]),
                                    s.fiber_length + 0.5 * dt * s.fiber_velocity,
                                    mtu_length=s.mtu_length + 0.5 * dt * s.mtu_velocity)
            hill.evaluate(m, half)
            s.activation += dt * hill.activation_rate(m, half.activation, self._u[i])
            s.fiber_length += dt * half.fiber_velocity
            if not (np.isfinite(s.fiber_length) and s.fiber_length > 0 and np.isfinite(s.tendon_force)):
                raise UserError(f"muscle {m.name!r} diverged at t = {time:.4f} s (fibre length {s.fiber_length:.3g} m, "
                                f"tendon force {s.tendon_force:.3g} N); lower --timestep or check its joint limits")
        tau = arms.T @ forces
        return Action(torque_names=[d.name for d in self.coordinates], tau=tau)

    def state_widths(self) -> dict[str, int]:
        return {f"muscles/{f}": len(self.muscles) for f in STATE_FIELDS}

    def state(self) -> dict[str, np.ndarray]:
        out = {f"muscles/{f}": np.array([getattr(s, f) for s in self.states]) for f in STATE_FIELDS
               if f != "excitation"}
        out["muscles/excitation"] = self._u.copy()
        return out

    def describe(self) -> dict:
        src = self.source if isinstance(self.source, dict) else str(self.source)
        return {"kind": self.kind, "excitations": src,
                "muscles": [m.name for m in self.muscles], "muscle_kinds": [m.kind for m in self.muscles],
                "max_isometric_force": [m.max_isometric_force for m in self.muscles]}

