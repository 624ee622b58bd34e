"""Coupled phase oscillators (Ijspeert's CPG model), the rhythm both oscillator
controllers share:

    dθ_i/dt = 2π f_i + Σ_j w_ij r_j sin(θ_j − θ_i − φ_ij)      dr_i/dt = a (R_i − r_i)

advanced by explicit Euler steps. Each oscillator drives a flexor and an extensor in
antiphase: M_F = r (1 + cos(θ + ψ)) / 2, M_E = r (1 − cos(θ + ψ)) / 2."""

from __future__ import annotations

import numpy as np

from scan2sim.errors import UserError
from scan2sim.exporters.muscle_pairs import pair_names
from scan2sim.numbers import check_number


def need(d: dict, key: str, where: str):
    if key not in d:
        raise UserError(f"{where}: missing {key!r}")
    return d[key]


class PhaseNetwork:
    """The `frequency`, `convergence`, `oscillators` and `couplings` of a network spec."""

    def __init__(self, spec, where: str):
        if not isinstance(spec, dict) or not spec.get("oscillators") or not isinstance(spec["oscillators"], dict):
            raise UserError(f"{where}: needs an 'oscillators' mapping (name -> frequency, amplitude, phase)")
        self.where = where
        f0 = self._number(spec, "frequency", 10.0, "the network's frequency", lo=0, unit="Hz")
        self.names = [str(n) for n in spec["oscillators"]]
        osc = []
        for name, o in spec["oscillators"].items():
            o = o or {}
            if not isinstance(o, dict):
                raise UserError(f"{where}: oscillator {name!r} is {o!r}; give a mapping like "
                                "{frequency: 7, amplitude: 1, phase: 0}")
            osc.append(o)
        self.freq = np.array([self._number(o, "frequency", f0, f"the frequency of oscillator {n!r}", lo=0, unit="Hz")
                              for n, o in zip(self.names, osc)])
        self.amp = np.array([self._number(o, "amplitude", 1.0, f"the amplitude of oscillator {n!r}", lo=0)
                             for n, o in zip(self.names, osc)])
        self.theta = np.array([self._number(o, "phase", 0.0, f"the phase of oscillator {n!r}", unit="rad")
                               for n, o in zip(self.names, osc)])
        self.r = np.array([self._number(o, "initial_amplitude", a, f"the initial amplitude of oscillator {n!r}", lo=0)
                           for n, o, a in zip(self.names, osc, self.amp)])
        self.rate = self._number(spec, "convergence", 20.0, "the network's convergence", lo=0, unit="1/s")
        n = len(self.names)
        self.w, self.bias = np.zeros((n, n)), np.zeros((n, n))
        self.index = {name: k for k, name in enumerate(self.names)}
        couplings = spec.get("couplings", []) or []
        if not isinstance(couplings, list):
            raise UserError(f"{where}: 'couplings' is a list of {{from, to, weight, bias}} mappings")
        for c in couplings:
            if not isinstance(c, dict):
                raise UserError(f"{where}: coupling {c!r} is not a mapping like {{from: LF, to: RF, weight: 1}}")
            src, dst = need(c, "from", f"{where}: coupling"), need(c, "to", f"{where}: coupling")
            for name in (src, dst):
                self.oscillator(name, "coupling")
            at = self.index[dst], self.index[src]
            self.w[at] = self._number(c, "weight", 1.0, f"the weight of coupling {src}->{dst}")
            self.bias[at] = self._number(c, "bias", 0.0, f"the bias of coupling {src}->{dst}", unit="rad")

    def _number(self, d: dict, key: str, default: float, what: str, **limits) -> float:
        return float(check_number(d.get(key, default), f"{self.where}: {what}", **limits))

    def oscillator(self, name: str, user: str) -> int:
        if name not in self.index:
            raise UserError(f"{self.where}: {user} names oscillator {name!r}, which is not defined "
                            f"({', '.join(self.names)})")
        return self.index[name]

    def advance(self, dt: float) -> None:
        diff = self.theta[None, :] - self.theta[:, None] - self.bias
        dtheta = 2 * np.pi * self.freq + (self.w * self.r[None, :] * np.sin(diff)).sum(1)
        self.theta = self.theta + dt * dtheta
        self.r = self.r + dt * self.rate * (self.amp - self.r)

    def drive(self, which: np.ndarray, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M_F, M_E) of oscillators `which` at phase offsets `psi`, now."""
        c = np.cos(self.theta[which] + psi)
        r = self.r[which]
        return r * (1 + c) / 2, r * (1 - c) / 2


def excitation_network(network: dict, gain: float = 0.8, offset: float = 0.05) -> dict:
    """An Ekeberg network's rhythm (e.g. controllers.tripod.tripod_network_for) for Hill
    muscle pairs (exporters.muscle_pairs): each Ekeberg muscle on DoF d gives d's flexor
    its oscillator's flexor drive at the muscle's phase and d's extensor the antiphase,
    u = offset + gain M (the pair's net pull follows the Ekeberg torque's sign)."""
    out = {k: v for k, v in network.items() if k != "muscles"}
    out["excitations"] = []
    for m in network.get("muscles", []):
        for role, name in zip(("flexor", "extensor"), pair_names(m["dof"])):
            out["excitations"].append({"muscle": name, "oscillator": m["oscillator"], "role": role,
                                       "phase": float(m.get("phase", 0.0)), "gain": gain, "offset": offset})
    return out
