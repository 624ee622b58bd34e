"""A tripod gait network for any insect-like Model, from its leg DoFs.

Legs are found by name as in headless/legs.py (a tarsal link per leg LF .. RH); a leg's
DoFs are those of the joints between the body and its tarsus. What each DoF does to
the foot at the built posture (the leg's Jacobian J, not the DoF names, which each rig
spells its own way) turns a foot path into joint motions: the foot is to move on an
ellipse, `stride` forward and back and `height` up while it moves forward,

    Δq(θ) = J⁺ (s cos θ · forward − h sin θ · up)  =  R cos(θ + ψ) per DoF

(J⁺ damped least squares),

so each DoF gets one Ekeberg muscle with amplitude R and phase ψ on its leg's
oscillator. A lift by one hinge of a sprawled leg also swings the foot sideways, and
a tripod of such pushes sent the synthetic insect skidding; J⁺ cancels that with the
other DoFs. The strokes are centred on the centre of mass (rest = J⁺ shift), so that
each tripod's triangle holds it. The six oscillators are coupled in the tripod
pattern (LF RM LH against RF LM RH). The result is the dict `Oscillators` reads
(`yaml.safe_dump` writes it as NETWORK.yaml); `--oscillators tripod` builds it.
`tripod_from_replay` builds one from a recorded walk instead."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scan2sim.errors import UserError
from scan2sim.exporters.model import WORLD, Model

from ..legs import LEGS, leg_tips

TRIPOD = {"LF": 0.0, "RM": 0.0, "LH": 0.0, "RF": np.pi, "LM": np.pi, "RH": np.pi}
"""Each leg's oscillator phase in the tripod pattern (LF RM LH against RF LM RH)."""
DAMPING = 0.3
"""Damped least squares for the leg's inverse kinematics (fraction of its largest gain)."""


def _leg_chain(model: Model, tip: str) -> list:
    """Joints with DoFs from the body out to `tip` (body side first)."""
    chain, link = [], tip
    root = model.root.name
    while link != root:
        joint = model.parent_joint(link)
        if joint is None or joint.parent == WORLD:
            break
        chain.append(joint)
        link = joint.parent
    return [j for j in reversed(chain) if j.dofs]


def tripod_network_for(model: Model, frequency: float = 6.0, stride: float = 0.06, height: float = 0.04,
                       stiffness: float = 0.4, damping: float = -0.9, coupling: float = 20.0,
                       forward=(1.0, 0.0, 0.0), up=(0.0, 0.0, 1.0)) -> dict:
    """A tripod network for `model` (an SI Model). `stride`, `height`: half the foot's
    stroke and its lift, as fractions of the body's extent; `stiffness`, `damping`:
    inertia-scaled Ekeberg gains (like the replay's Kp, Kd); `coupling`: oscillator
    coupling weight; `forward`, `up`: directions in the model frame."""
    tips = leg_tips([lk.name for lk in model.links])
    if len(tips) < 6:
        found = ", ".join(tips) or "none"
        raise UserError(f"model {model.name}: a tripod needs six legs LF LM LH RF RM RH with tarsal links named "
                        f"like LFTarsus (found {found}); write the network YAML by hand (docs/simulation.md)")
    forward = np.asarray(forward, float) / np.linalg.norm(forward)
    up = np.asarray(up, float) / np.linalg.norm(up)
    size = model.extent()
    legs = {leg: _Leg.of(model, leg, tip) for leg, tip in tips.items()}
    ahead = float(np.mean([leg.foot0 @ forward for leg in legs.values()]) - model.center_of_mass() @ forward)
    oscillators, muscles = {}, []
    for name, leg in legs.items():
        rest = leg.reach(leg.foot0 - forward * ahead)
        pinv = _damped_pinv(leg.jacobian(rest))
        a = pinv @ (forward * stride * size)
        b = pinv @ (up * height * size)
        oscillators[name] = {"frequency": frequency, "amplitude": 1.0, "initial_amplitude": 0.0,
                             "phase": float(TRIPOD[name])}
        for dof, ak, bk, rk in zip(leg.dofs, a, b, rest):
            amp = float(np.hypot(ak, bk))
            muscles.append({"dof": dof.name, "oscillator": name, "alpha": stiffness * amp, "beta": stiffness / 2.0,
                            "gamma": 1.0, "delta": damping, "rest": _inside(float(rk), dof, amp),
                            "phase": float(np.arctan2(bk, ak)), "scale": "inertia"})
    couplings = [{"from": a, "to": b, "weight": coupling, "bias": float(TRIPOD[a] - TRIPOD[b])}
                 for a in oscillators for b in oscillators if a != b]
    return {"frequency": frequency, "convergence": 20.0, "oscillators": oscillators, "couplings": couplings,
            "muscles": muscles}


def _inside(rest: float, dof, amplitude: float) -> float:
    """Keep the stroke inside the DoF's limits."""
    if dof.lower is None or dof.upper is None:
        return rest
    lo, hi = dof.lower + amplitude, dof.upper - amplitude
    return float(np.clip(rest, lo, hi)) if lo <= hi else 0.5 * (dof.lower + dof.upper)


def _damped_pinv(jac: np.ndarray, damping: float = DAMPING) -> np.ndarray:
    """Jᵀ (J Jᵀ + λ² I)⁻¹ with λ = `damping` x the largest singular value: near a
    stretched-leg singularity the plain J⁺ asked a hind leg for 1.5 rad strokes."""
    lam = damping * np.linalg.norm(jac, 2)
    return jac.T @ np.linalg.inv(jac @ jac.T + lam ** 2 * np.eye(jac.shape[0]))


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: the rotation by `angle` about the unit `axis`."""
    x, y, z = axis
    c, s = np.cos(angle), np.sin(angle)
    t = 1.0 - c
    return np.array([[c + x * x * t, x * y * t - z * s, x * z * t + y * s],
                     [y * x * t + z * s, c + y * y * t, y * z * t - x * s],
                     [z * x * t - y * s, z * y * t + x * s, c + z * z * t]])


@dataclass
class _Leg:
    """A leg's hinges with their axes and centres at the built posture (world frame,
    body side first) and its foot; kinematics by the product of exponentials."""

    dofs: list
    axes: np.ndarray
    centres: np.ndarray
    foot0: np.ndarray

    @classmethod
    def of(cls, model: Model, leg: str, tip: str) -> "_Leg":
        dofs, axes, centres = [], [], []
        for j in _leg_chain(model, tip):
            if j.child == tip:
                continue  # the tarsus's own joint turns the foot, not where it is
            frame = model.link(j.child).pose @ j.pose
            for d in j.dofs:
                if d.type == "hinge":
                    dofs.append(d)
                    axes.append(frame.rotation @ np.asarray(d.axis, dtype=float))
                    centres.append(np.asarray(frame.xyz, dtype=float))
        if len(dofs) < 2:
            raise UserError(f"model {model.name}: leg {leg} has {len(dofs)} hinge between the body and {tip}; a "
                            "tripod needs at least two to swing and lift the foot")
        link = model.link(tip)
        foot = np.asarray(link.pose.transform_point(link.inertial.com), dtype=float)
        axes = np.array(axes)
        return cls(dofs, axes / np.linalg.norm(axes, axis=1, keepdims=True), np.array(centres), foot)

    def pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The foot at posture `q` and its Jacobian ∂foot/∂q: every hinge turns about its
        built axis and centre as moved by the hinges nearer the body (product of
        exponentials in the world frame), so column k is a_k × (foot − c_k)."""
        rot, shift = np.eye(3), np.zeros(3)
        axes, centres = np.empty_like(self.axes), np.empty_like(self.centres)
        for k in range(len(self.dofs)):
            axes[k] = rot @ self.axes[k]
            centres[k] = rot @ self.centres[k] + shift
            turn = _rotation(axes[k], q[k])
            rot, shift = turn @ rot, turn @ (shift - centres[k]) + centres[k]
        foot = rot @ self.foot0 + shift
        return foot, np.cross(axes, foot - centres).T

    def foot(self, q: np.ndarray) -> np.ndarray:
        return self.pose(q)[0]

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        return self.pose(q)[1]

    def reach(self, target: np.ndarray, iterations: int = 20) -> np.ndarray:
        """The smallest posture change (Gauss-Newton on J⁺) that puts the foot at `target`."""
        q = np.zeros(len(self.dofs))
        for _ in range(iterations):
            foot, jac = self.pose(q)
            q = q + _damped_pinv(jac) @ (target - foot)
        return q


def _leg_of(dof: str) -> str | None:
    return next((leg for leg in LEGS if leg in dof), None)


def tripod_from_replay(table: str | Path, frequency: float | None = None, stiffness: float = 0.4,
                       damping: float = -0.9, coupling: float = 20.0, dofs: list[str] | None = None) -> dict:
    """A tripod network whose muscles reproduce, joint by joint, the mean posture and the
    first harmonic of a recorded walk (amplitude and phase relative to the leg's own
    oscillator); the legs are coupled in the tripod pattern. `stiffness`, `damping` are
    the inertia-scaled Ekeberg gains (β(M_F+M_E+γ) and δ)."""
    from .replay import read_table
    times, cols = read_table(table)
    dt = float(np.median(np.diff(times))) if times is not None else 5e-4
    names = [n for n in (dofs or cols) if _leg_of(n)]
    q = np.column_stack([cols[n] for n in names])
    mean = q.mean(0)
    x = q - mean
    if frequency is None:
        spectrum = (np.abs(np.fft.rfft(x, axis=0)) ** 2).sum(1)
        freqs = np.fft.rfftfreq(len(x), dt)
        band = (freqs > 3) & (freqs < 30)
        frequency = float(freqs[band][np.argmax(spectrum[band])])
    t = np.arange(len(x)) * dt
    phasor = (x * np.exp(-2j * np.pi * frequency * t)[:, None]).mean(0) * 2
    amp, phase = np.abs(phasor), np.angle(phasor)
    gamma = 1.0
    beta = stiffness / (1.0 + gamma)
    oscillators, muscles = {}, []
    for leg in LEGS:
        members = [k for k, n in enumerate(names) if _leg_of(n) == leg]
        if not members:
            continue
        ref = max(members, key=lambda k: amp[k])
        oscillators[leg] = {"frequency": frequency, "amplitude": 1.0, "phase": float(TRIPOD[leg])}
        for k in members:
            muscles.append({"dof": names[k], "oscillator": leg, "alpha": float(stiffness * amp[k]),
                            "beta": float(beta), "gamma": gamma, "delta": float(damping), "rest": float(mean[k]),
                            "phase": float(phase[k] - phase[ref]), "scale": "inertia"})
    couplings = [{"from": a, "to": b, "weight": coupling, "bias": float(TRIPOD[a] - TRIPOD[b])}
                 for a in oscillators for b in oscillators if a != b]
    return {"frequency": frequency, "convergence": 20.0, "oscillators": oscillators, "couplings": couplings,
            "muscles": muscles}
