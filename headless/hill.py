"""Hill-type muscle curves: normalised active and passive fibre force against
normalised fibre length, and the fibre length a muscle-tendon length gives.

Millard (2012), as OpenSim's Millard2012EquilibriumMuscle computes it: quintic Bezier
curves (headless/millard.py), the fibre's damping beta (`fiber_damping`, default 0.1)
beside its force-velocity curve, and a rigid tendon when the muscle's `tendon` says so.

Thelen (2003), as OpenSim's Thelen2003Muscle computes them:
  active  f_L(l) = exp(-(l - 1)^2 / gamma)                      gamma = KshapeActive (0.45)
  passive f_PE(l) = (exp(k (l - 1) / e0) - 1) / (exp(k) - 1)     k = KshapePassive (5), e0 = FmaxMuscleStrain (0.6)
with f_PE = 0 below l = 1. Pennation follows the constant-thickness model,
l_f sin(alpha) = l_opt sin(alpha_opt)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scan2sim.errors import UserError
from scan2sim.exporters.model import Muscle

from . import millard

THELEN_DEFAULTS = {"KshapeActive": 0.45, "KshapePassive": 5.0, "FmaxMuscleStrain": 0.6, "FmaxTendonStrain": 0.04,
                   "Af": 0.25, "Flen": 1.4}
"""OpenSim's defaults for Thelen2003Muscle."""


def _param(m: Muscle, name: str) -> float:
    return float(m.parameters.get(name, THELEN_DEFAULTS[name]))


def _law(m: Muscle) -> str:
    if m.kind not in ("thelen2003", "millard2012"):
        raise UserError(f"muscle {m.name!r}: force-length curves of the {m.kind} model are not computed; "
                        "set its kind to millard2012 or thelen2003")
    return m.kind


def check_simulated(m: Muscle) -> None:
    """One sentence for a muscle the step loop cannot run as its law says."""
    _law(m)
    if m.kind == "thelen2003" and m.tendon == "rigid":
        raise UserError(f"muscle {m.name!r}: a Thelen 2003 muscle runs with an elastic tendon only; set its tendon "
                        "to elastic (OpenSim's ignore_tendon_compliance false) or its kind to millard2012")


def active_force_length(m: Muscle, l_norm):
    if _law(m) == "millard2012":
        return millard.curves(m).active(l_norm)
    gamma = _param(m, "KshapeActive")
    return np.exp(-((np.asarray(l_norm, dtype=float) - 1.0) ** 2) / gamma)


def passive_force_length(m: Muscle, l_norm):
    if _law(m) == "millard2012":
        return millard.curves(m).passive(l_norm)
    k, e0 = _param(m, "KshapePassive"), _param(m, "FmaxMuscleStrain")
    x = np.asarray(l_norm, dtype=float)
    return np.where(x > 1.0, (np.exp(k * (x - 1.0) / e0) - 1.0) / (math.exp(k) - 1.0), 0.0)


def rigid_tendon_fiber(m: Muscle, mtu_length):
    """(fibre length, pennation angle) for a rigid tendon at the given MTU length(s)."""
    along = np.maximum(np.asarray(mtu_length, dtype=float) - m.tendon_slack_length, 1e-9 * m.optimal_fiber_length)
    height = m.optimal_fiber_length * math.sin(m.pennation_angle)
    fiber = np.sqrt(along ** 2 + height ** 2)
    return fiber, np.arctan2(height, along)


def max_isometric_force_along_tendon(m: Muscle, mtu_length):
    """Force along the tendon at full activation with a rigid tendon, N: F0 (f_L + f_PE) cos(alpha)."""
    fiber, alpha = rigid_tendon_fiber(m, mtu_length)
    l_norm = fiber / m.optimal_fiber_length
    return m.max_isometric_force * (active_force_length(m, l_norm) + passive_force_length(m, l_norm)) * np.cos(alpha)


# --- Thelen 2003 dynamics, as OpenSim's Thelen2003Muscle -------------------------------
# State: activation a and fibre length l_M. The tendon force f_T(l_T / l_TS) equals the
# fibre force along the tendon, F0 (a f_L f_V + f_PE) cos(alpha), which gives f_V and,
# through the inverted force-velocity curve (Thelen's eqs 6-7, extended linearly beyond
# its asymptotes as OpenSim does), the fibre velocity.

K_TOE, F_TOE = 3.0, 0.33


def _toe(e0: float) -> tuple[float, float]:
    """(toe strain, linear stiffness) of Thelen's tendon, the exact values OpenSim uses."""
    t = math.exp(3.0)
    e_toe = 99.0 * e0 * t / (166.0 * t - 67.0)
    return e_toe, 0.67 / (e0 - e_toe)


def tendon_force_length(m: Muscle, strain):
    """Normalised tendon force at tendon strain (l_T / l_TS - 1)."""
    if _law(m) == "millard2012":
        return millard.curves(m).tendon(1.0 + np.asarray(strain, dtype=float))
    e_toe, k_lin = _toe(_param(m, "FmaxTendonStrain"))
    x = np.asarray(strain, dtype=float)
    toe = F_TOE / (math.exp(K_TOE) - 1.0) * (np.exp(K_TOE * np.clip(x, 0.0, e_toe) / e_toe) - 1.0)
    return np.where(x > e_toe, k_lin * (x - e_toe) + F_TOE, np.where(x > 0.0, toe, 0.0))


def normalized_fiber_velocity(m: Muscle, a: float, fal: float, force: float) -> float:
    """Thelen's fibre velocity (optimal lengths / s / vmax) for normalised active force
    `force` = a f_L f_V."""
    af, flen = _param(m, "Af"), _param(m, "Flen")
    threshold = float(m.parameters.get("fv_linear_extrap_threshold", 0.95))
    afl = a * fal
    k = 0.25 + 0.75 * a

    def b_db(f):
        if f <= afl:
            return afl + f / af, 1.0 / af
        return (2 + 2 / af) * (afl * flen - f) / (flen - 1), -(2 + 2 / af) / (flen - 1)

    top = afl * flen * threshold
    if 0.0 < force < top:
        b, _ = b_db(force)
        return k * (force - afl) / b
    f0 = 0.0 if force <= 0.0 else top
    b, db = b_db(f0)
    v0 = k * (f0 - afl) / b
    slope = k / b - k * (f0 - afl) / (b * b) * db
    return v0 + slope * (force - f0)


def clamped_activation(m: Muscle, a: float) -> float:
    """`a` within [the muscle's minimum activation (default 0.01), 1]."""
    return min(max(a, float(m.parameters.get("minimum_activation", 0.01))), 1.0)


def activation_rate(m: Muscle, a: float, u: float) -> float:
    """Thelen 2003 eq 1: da/dt = (u - a) / tau, tau = t_act (0.5 + 1.5 a) rising and
    t_deact / (0.5 + 1.5 a) falling, both clamped to [minimum activation, 1]."""
    a, u = clamped_activation(m, a), clamped_activation(m, u)
    tau = (m.activation_time_constant * (0.5 + 1.5 * a) if u > a
           else m.deactivation_time_constant / (0.5 + 1.5 * a))
    return (u - a) / tau


@dataclass
class MuscleState:
    """One muscle's state and what follows from it at one instant (SI)."""

    activation: float
    fiber_length: float
    fiber_velocity: float = 0.0
    mtu_length: float = 0.0
    mtu_velocity: float = 0.0
    tendon_force: float = 0.0
    active_fiber_force: float = 0.0
    passive_fiber_force: float = 0.0


def _pennation(m: Muscle, fiber: float) -> float:
    h = m.optimal_fiber_length * math.sin(m.pennation_angle)
    return math.asin(min(h / fiber, 1.0 - 1e-12)) if h > 0 else 0.0


def evaluate(m: Muscle, s: MuscleState) -> MuscleState:
    """Fill in the forces and the fibre velocity of `s` from its activation, fibre length,
    MTU length and MTU velocity (a rigid-tendon Millard muscle: its fibre length too)."""
    if _law(m) == "millard2012":
        return _evaluate_millard(m, s)
    a = clamped_activation(m, s.activation)
    phi = _pennation(m, s.fiber_length)
    cos_phi = math.cos(phi)
    tendon = s.mtu_length - s.fiber_length * cos_phi
    ln = s.fiber_length / m.optimal_fiber_length
    fse = float(tendon_force_length(m, tendon / m.tendon_slack_length - 1.0))
    fal = float(active_force_length(m, ln))
    fpe = float(passive_force_length(m, ln))
    active = fse / cos_phi - fpe
    v = normalized_fiber_velocity(m, a, max(fal, 1e-12), active)
    s.fiber_velocity = v * m.max_contraction_velocity * m.optimal_fiber_length
    s.tendon_force = fse * m.max_isometric_force
    s.active_fiber_force = active * m.max_isometric_force
    s.passive_fiber_force = fpe * m.max_isometric_force
    return s


def equilibrium_fiber_length(m: Muscle, mtu_length: float, activation: float) -> float:
    """The fibre length at which a muscle at rest (f_V = 1) balances its tendon."""
    from scipy.optimize import brentq

    if m.kind == "millard2012" and m.tendon == "rigid":
        return float(rigid_tendon_fiber(m, mtu_length)[0])

    a = clamped_activation(m, activation)

    def error(fiber):
        phi = _pennation(m, fiber)
        tendon = mtu_length - fiber * math.cos(phi)
        ln = fiber / m.optimal_fiber_length
        fibre = (a * float(active_force_length(m, ln)) + float(passive_force_length(m, ln))) * math.cos(phi)
        return fibre - float(tendon_force_length(m, tendon / m.tendon_slack_length - 1.0))

    low = max(m.optimal_fiber_length * math.sin(m.pennation_angle) * (1 + 1e-9), 0.01 * m.optimal_fiber_length)
    high = mtu_length
    if error(low) * error(high) > 0:
        raise UserError(f"muscle {m.name!r}: no fibre length balances its tendon at MTU length {mtu_length:.4g} m "
                        "(the tendon is slack or longer than the muscle); check its slack and optimal lengths")
    return float(brentq(error, low, high, xtol=1e-14, rtol=1e-12))


# --- Millard 2012 dynamics, as OpenSim's Millard2012EquilibriumMuscle ------------------
# Elastic tendon: the tendon force f_T / cos(alpha) balanced by a f_L f_V(v) + f_PE +
# beta v along the fibre, solved for the fibre velocity v (normalised by vmax l_opt; the
# damping makes the left side strictly increasing in v). Rigid tendon: the fibre length
# and velocity follow from the MTU's, and the tendon carries the fibre's force.

def _millard_velocity(m: Muscle, curve, a_fal: float, target: float) -> float:
    """The normalised fibre velocity v with a_fal f_V(v) + beta v = target: strictly
    increasing in v with damping, and without it through a force-velocity curve whose
    end slopes are positive (millard.curves), so one root, bracketed by doubling."""
    from scipy.optimize import brentq

    beta = millard.damping(m)
    if beta <= 0 and a_fal <= 0:
        return 0.0

    def g(v):
        return a_fal * float(curve(v)) + beta * v - target

    low, high = -1.0, 1.0
    while g(low) > 0:
        low *= 2.0
    while g(high) < 0:
        high *= 2.0
    return float(brentq(g, low, high, xtol=1e-14, rtol=1e-13))


def _evaluate_millard(m: Muscle, s: MuscleState) -> MuscleState:
    c = millard.curves(m)
    a = clamped_activation(m, s.activation)
    beta = millard.damping(m)
    l_opt, f0 = m.optimal_fiber_length, m.max_isometric_force
    v_max = m.max_contraction_velocity * m.optimal_fiber_length
    shortest = millard.minimum_fiber_length(m)
    if m.tendon == "rigid":
        fiber, alpha = rigid_tendon_fiber(m, s.mtu_length)
        fiber, alpha = float(fiber), float(alpha)
        along = fiber * math.cos(alpha)
        s.fiber_velocity = along / fiber * s.mtu_velocity
        if fiber <= shortest:  # the fibre stops at its shortest, as OpenSim clamps it
            fiber, alpha, s.fiber_velocity = shortest, _pennation(m, shortest), 0.0
        s.fiber_length = fiber
        v = s.fiber_velocity / v_max
        ln = fiber / l_opt
        fal, fpe = float(c.active(ln)), float(c.passive(ln))
        active = a * fal * float(c.velocity(v))
        s.tendon_force = max(f0 * (active + fpe + beta * v) * math.cos(alpha), 0.0)  # a tendon only pulls
    else:
        phi = _pennation(m, s.fiber_length)
        cos_phi = math.cos(phi)
        ln = s.fiber_length / l_opt
        strain = (s.mtu_length - s.fiber_length * cos_phi) / m.tendon_slack_length - 1.0
        fse = float(c.tendon(1.0 + strain))
        fal, fpe = float(c.active(ln)), float(c.passive(ln))
        v = _millard_velocity(m, c.velocity, a * fal, fse / cos_phi - fpe)
        if s.fiber_length <= shortest and v < 0:
            v = 0.0
        active = a * fal * float(c.velocity(v))
        s.fiber_velocity = v * v_max
        s.tendon_force = fse * f0
    s.active_fiber_force = active * f0
    s.passive_fiber_force = fpe * f0
    return s
