"""Millard et al. (2013) muscle curves as OpenSim's Millard2012EquilibriumMuscle builds
them: each curve is a chain of quintic Bezier 'corners', every corner the C-shaped
blend of two lines (a point and a slope at each end, curviness c in [0, 1] scaled to
0.1 + 0.8 c), with straight lines beyond its ends.

A Muscle's `parameters` name a curve's properties as "<OpenSim curve element>.<property>"
(e.g. "ActiveForceLengthCurve.minimum_value"); a property not given takes OpenSim's
default, and so do the properties OpenSim derives when a file leaves them out."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from scan2sim.errors import UserError
from scan2sim.exporters.model import MILLARD_CURVES, Muscle

DEFAULTS = {
    "ActiveForceLengthCurve": {"min_norm_active_fiber_length": 0.4441, "transition_norm_fiber_length": 0.73,
                               "max_norm_active_fiber_length": 1.8123, "shallow_ascending_slope": 0.8616,
                               "minimum_value": 0.1},
    "ForceVelocityCurve": {"concentric_slope_at_vmax": 0.0, "concentric_slope_near_vmax": 0.25,
                           "isometric_slope": 5.0, "eccentric_slope_at_vmax": 0.0, "eccentric_slope_near_vmax": 0.15,
                           "max_eccentric_velocity_force_multiplier": 1.4, "concentric_curviness": 0.6,
                           "eccentric_curviness": 0.9},
    "FiberForceLengthCurve": {"strain_at_zero_force": 0.0, "strain_at_one_norm_force": 0.7},
    "TendonForceLengthCurve": {"strain_at_one_norm_force": 0.049},
}
"""OpenSim 4.6's defaults of the curve properties a file may leave out."""
CURVE_NAMES = MILLARD_CURVES
UNDAMPED_MINIMUM = 0.1
"""The least active force-length value OpenSim keeps without fibre damping."""
ACTIVE_CURVINESS = 1.0
"""OpenSim builds the active force-length curve with full curviness."""


def _corner(x0, y0, dydx0, x1, y1, dydx1, curviness):
    """Control points (x, y; six each) of the quintic Bezier that leaves (x0, y0) along
    slope dydx0 and reaches (x1, y1) along slope dydx1, cutting the corner where the two
    lines meet by `curviness` (scaled)."""
    c = 0.1 + 0.8 * curviness
    if abs(dydx0 - dydx1) > math.sqrt(np.finfo(float).eps):
        xc = (y1 - y0 - x1 * dydx1 + x0 * dydx0) / (dydx0 - dydx1)
    else:
        xc = 0.5 * (x0 + x1)
    yc = (xc - x1) * dydx1 + y1
    xa, ya = x0 + c * (xc - x0), y0 + c * (yc - y0)
    xb, yb = x1 + c * (xc - x1), y1 + c * (yc - y1)
    return np.array([x0, xa, xa, xb, xb, x1]), np.array([y0, ya, ya, yb, yb, y1])


def _poly(coefficients: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Row i's polynomial (coefficients highest first) at u[i], by Horner's rule."""
    out = np.zeros_like(u)
    for column in coefficients.T:
        out = out * u + column
    return out


@dataclass(frozen=True)
class Curve:
    """y(x) through Bezier corners xs[i], ys[i] (6 control values each), linear outside."""

    xs: np.ndarray
    ys: np.ndarray
    slopes: tuple[float, float]

    def __post_init__(self):
        # Power-basis coefficients (highest first) per segment and of their derivatives:
        # arrays for many points at once, lists of floats for the scalar path the step
        # loop takes once per muscle and step.
        cx, cy = np.array([_power(p) for p in self.xs]), np.array([_power(p) for p in self.ys])
        slope = np.arange(5, 0, -1)
        for name, value in (("_cx", cx), ("_cy", cy), ("_dcx", cx[:, :-1] * slope), ("_dcy", cy[:, :-1] * slope)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_px", cx.tolist())
        object.__setattr__(self, "_dpx", (cx[:, :-1] * slope).tolist())
        object.__setattr__(self, "_py", cy.tolist())
        object.__setattr__(self, "_starts", [float(p[0]) for p in self.xs])

    def _scalar_u(self, x: float) -> tuple[int, float]:
        k = 0
        while k + 1 < len(self._starts) and x >= self._starts[k + 1]:
            k += 1
        px = self._px[k]
        x0, x1 = float(self.xs[k, 0]), float(self.xs[k, 5])
        lo, hi, u = 0.0, 1.0, (x - x0) / (x1 - x0)
        tol = 1e-14 * max(1.0, abs(x))
        for _ in range(100):
            f = _horner(px, u) - x
            if abs(f) <= tol:
                break
            if f < 0:
                lo = u
            else:
                hi = u
            d = _horner(self._dpx[k], u)
            new = u - f / d if d != 0 else lo - 1.0
            u = new if lo < new < hi else 0.5 * (lo + hi)
        return k, u

    def _u(self, x):
        """(segment, u) of each x inside the curve's domain: Newton on the monotone x(u)."""
        starts = self.xs[:, 0]
        seg = np.clip(np.searchsorted(starts, x, side="right") - 1, 0, len(starts) - 1)
        x0, x1 = self.xs[seg, 0], self.xs[seg, 5]
        cx, dcx = self._cx[seg], self._dcx[seg]
        lo, hi = np.zeros_like(x), np.ones_like(x)
        u = (x - x0) / (x1 - x0)
        tol = 1e-14 * max(1.0, float(np.abs(x).max(initial=0.0)))
        for _ in range(100):
            f = _poly(cx, u) - x
            if np.all(np.abs(f) <= tol):
                break
            lo, hi = np.where(f < 0, u, lo), np.where(f < 0, hi, u)
            d = _poly(dcx, u)
            new = u - f / np.where(np.abs(d) > 1e-300, d, 1e-300)
            bad = (new <= lo) | (new >= hi) | ~np.isfinite(new)
            u = np.where(bad, 0.5 * (lo + hi), new)
        return seg, u

    def __call__(self, x):
        if isinstance(x, float | int):
            x = float(x)
            if x < self._starts[0]:
                return float(self.ys[0, 0]) + self.slopes[0] * (x - self._starts[0])
            end = float(self.xs[-1, 5])
            if x > end:
                return float(self.ys[-1, 5]) + self.slopes[1] * (x - end)
            k, u = self._scalar_u(x)
            return _horner(self._py[k], u)
        return self._over(x, lambda flat, x0: self.ys[0, 0] + self.slopes[0] * (flat - x0),
                          lambda flat, x1: self.ys[-1, 5] + self.slopes[1] * (flat - x1),
                          lambda seg, u: _poly(self._cy[seg], u))

    def slope(self, x):
        """dy/dx at x (numbers or an array)."""
        return self._over(x, lambda flat, x0: np.full_like(flat, self.slopes[0]),
                          lambda flat, x1: np.full_like(flat, self.slopes[1]),
                          lambda seg, u: _poly(self._dcy[seg], u) / _poly(self._dcx[seg], u))

    def _over(self, x, left_of, right_of, inside_at):
        """An array function of x: the two lines beyond the ends, the corners between."""
        x = np.asarray(x, dtype=float)
        flat = np.atleast_1d(x).ravel()
        out = np.empty_like(flat)
        x0, x1 = self.xs[0, 0], self.xs[-1, 5]
        left, right = flat < x0, flat > x1
        inside = ~(left | right)
        out[left], out[right] = left_of(flat[left], x0), right_of(flat[right], x1)
        if inside.any():
            out[inside] = inside_at(*self._u(flat[inside]))
        return out.reshape(x.shape) if x.ndim else float(out[0])


def _power(p) -> list[float]:
    """A quintic Bezier's control values as polynomial coefficients in u, highest first."""
    basis = np.zeros(6)
    for k in range(6):
        # C(5,k) u^k (1-u)^(5-k), expanded
        term = np.polynomial.polynomial.polypow([1.0, -1.0], 5 - k) * math.comb(5, k)
        basis_k = np.zeros(6)
        basis_k[k:k + len(term)] = term
        basis += p[k] * basis_k
    return [float(c) for c in basis[::-1]]


def _horner(c: list[float], u: float) -> float:
    out = 0.0
    for a in c:
        out = out * u + a
    return out


def _chain(corners, slopes) -> Curve:
    xs = np.array([c[0] for c in corners])
    # x(u) must rise through every corner for y(x) to be a function (OpenSim checks the
    # same as "a C-shaped corner").
    if not (np.all(np.diff(xs, axis=1) >= 0) and np.all(xs[:, 5] > xs[:, 0]) and np.all(np.isfinite(xs))):
        raise ValueError("its corners do not follow one another along the curve")
    return Curve(xs, np.array([c[1] for c in corners]), slopes)


def active_force_length_curve(x0, x1, x2, x3, ylow, dydx) -> Curve:
    """Zero-slope shoulders at x0 and x3 (height ylow), a shallow plateau rising at
    `dydx` to the optimum 1 at x2, and a descending limb."""
    c = ACTIVE_CURVINESS
    delta = 0.05 * x2
    xs = x2 - delta
    y1 = 1 - dydx * (xs - x1)
    x01, y01, dydx01 = x0 + 0.5 * (x1 - x0), 0.5 * y1, 1.25 * y1 / (x1 - x0)
    x1s, y1s = x1 + 0.5 * (xs - x1), y1 + 0.5 * (1 - y1)
    x23, y23 = (x2 + delta) + 0.5 * (x3 - (x2 + delta)), 0.5
    dydx23 = -1.0 / ((x3 - delta) - (x2 + delta))
    return _chain([_corner(x0, ylow, 0, x01, y01, dydx01, c), _corner(x01, y01, dydx01, x1s, y1s, dydx, c),
                   _corner(x1s, y1s, dydx, x2, 1, 0, c), _corner(x2, 1, 0, x23, y23, dydx23, c),
                   _corner(x23, y23, dydx23, x3, ylow, 0, c)], (0.0, 0.0))


def force_velocity_curve(fmax_e, dydx_c, dydx_near_c, dydx_iso, dydx_e, dydx_near_e, curv_c, curv_e) -> Curve:
    """f_V over normalised fibre velocity −1 (shortening at vmax) to 1 (lengthening)."""
    y_near_c = 0.5 * (dydx_near_c + dydx_c) * 0.1
    y_near_e = fmax_e - 0.5 * (dydx_near_e + dydx_e) * 0.1
    return _chain([_corner(-1, 0, dydx_c, -0.9, y_near_c, dydx_near_c, curv_c),
                   _corner(-0.9, y_near_c, dydx_near_c, 0, 1, dydx_iso, curv_c),
                   _corner(0, 1, dydx_iso, 0.9, y_near_e, dydx_near_e, curv_e),
                   _corner(0.9, y_near_e, dydx_near_e, 1, fmax_e, dydx_e, curv_e)], (dydx_c, dydx_e))


def fiber_force_length_curve(e0, e1, k_low, k_iso, curviness) -> Curve:
    """Passive fibre force from 0 at strain e0 to 1 at strain e1 (slope k_iso there)."""
    x0, x1 = 1 + e0, 1 + e1
    dx = min(0.1 / k_iso, 0.1 * (x1 - x0))
    x_low = x0 + dx
    y_low = k_low * (x_low - (x0 + 0.5 * dx))
    return _chain([_corner(x0, 0, 0, x_low, y_low, k_low, curviness),
                   _corner(x_low, y_low, k_low, x1, 1, k_iso, curviness)], (0.0, k_iso))


def tendon_force_length_curve(e_iso, k_iso, f_toe, curviness) -> Curve:
    """Tendon force from 0 at slack length through the toe (force f_toe) to the linear
    region of slope k_iso that reaches 1 at strain e_iso."""
    x_iso = 1 + e_iso
    x_toe = (f_toe - 1) / k_iso + x_iso
    x_foot = 1 + (x_toe - 1) / 10
    y_mid = 0.5 * f_toe
    x_mid = (y_mid - 1) / k_iso + x_iso
    dydx_mid = y_mid / (x_mid - x_foot)
    x_ctrl = x_foot + 0.5 * (x_mid - x_foot)
    y_ctrl = dydx_mid * (x_ctrl - x_foot)
    return _chain([_corner(1, 0, 0, x_ctrl, y_ctrl, dydx_mid, curviness),
                   _corner(x_ctrl, y_ctrl, dydx_mid, x_toe, f_toe, k_iso, curviness)], (0.0, k_iso))


@dataclass(frozen=True)
class MillardCurves:
    active: Curve
    velocity: Curve
    passive: Curve
    tendon: Curve


def damping(m: Muscle) -> float:
    """The fibre's normalised damping beta (OpenSim's fiber_damping)."""
    return max(float(m.parameters.get("fiber_damping", 0.1)), 0.0)


def minimum_fiber_length(m: Muscle) -> float:
    """The shortest fibre OpenSim allows: the active curve's lower end, or where the
    fibre reaches its maximum pennation angle (default acos 0.1), whichever is longer."""
    active = float(m.parameters.get("ActiveForceLengthCurve.min_norm_active_fiber_length",
                                    DEFAULTS["ActiveForceLengthCurve"]["min_norm_active_fiber_length"]))
    height = m.optimal_fiber_length * math.sin(m.pennation_angle)
    widest = float(m.parameters.get("maximum_pennation_angle", math.acos(0.1)))
    return max(active * m.optimal_fiber_length, height / math.sin(widest))


def curves(m: Muscle) -> MillardCurves:
    """The muscle's four curves (cached per parameter set), changed as OpenSim changes
    them for its two formulations: with fibre damping (or a rigid tendon) the active
    force-length curve falls to 0 at its ends and the force-velocity curve is flat beyond
    ±vmax (the damping keeps the fibre velocity defined); without it both must stay
    invertible, so the active curve keeps at least UNDAMPED_MINIMUM and the
    force-velocity curve's slope at ±vmax at least half the slope near it."""
    key = tuple(sorted((k, float(v)) for k, v in m.parameters.items() if k.split(".", 1)[0] in CURVE_NAMES))
    try:
        # A rigid tendon never needs the force-velocity curve inverted: OpenSim keeps the
        # damped form's curves for it, damping or not.
        return _built(key, damping(m) > 0 or m.tendon == "rigid")
    except (ValueError, ZeroDivisionError, FloatingPointError) as e:
        raise UserError(f"muscle {m.name!r}: its Millard curve parameters make no curve ({e}); "
                        "check them against OpenSim's documentation") from None


@lru_cache(maxsize=256)
def _built(key, damped: bool) -> MillardCurves:
    p = {c: {**DEFAULTS[c], **{k.split(".", 1)[1]: v for k, v in key if k.startswith(c + ".")}} for c in CURVE_NAMES}
    a, v, f, t = (p[c] for c in CURVE_NAMES)
    ends = ("concentric_slope_at_vmax", "eccentric_slope_at_vmax")
    if damped:
        a["minimum_value"] = 0.0
        v.update(dict.fromkeys(ends, 0.0))
    else:
        a["minimum_value"] = max(a["minimum_value"], UNDAMPED_MINIMUM)
        for end in ends:
            v[end] = max(v[end], 0.5 * v[end.replace("_at_", "_near_")])
    e0, e1 = f["strain_at_zero_force"], f["strain_at_one_norm_force"]
    if e1 <= e0:
        raise ValueError("FiberForceLengthCurve strain_at_one_norm_force must exceed strain_at_zero_force")
    e_iso = t["strain_at_one_norm_force"]
    if e_iso <= 0:
        raise ValueError("TendonForceLengthCurve strain_at_one_norm_force must be above 0")
    return MillardCurves(
        active_force_length_curve(a["min_norm_active_fiber_length"], a["transition_norm_fiber_length"], 1.0,
                                  a["max_norm_active_fiber_length"], a["minimum_value"], a["shallow_ascending_slope"]),
        force_velocity_curve(v["max_eccentric_velocity_force_multiplier"], v["concentric_slope_at_vmax"],
                             v["concentric_slope_near_vmax"], v["isometric_slope"], v["eccentric_slope_at_vmax"],
                             v["eccentric_slope_near_vmax"], v["concentric_curviness"], v["eccentric_curviness"]),
        fiber_force_length_curve(e0, e1, f.get("stiffness_at_low_force", 0.2),
                                 f.get("stiffness_at_one_norm_force", 2.0 / (e1 - e0)), f.get("curviness", 0.75)),
        tendon_force_length_curve(e_iso, t.get("stiffness_at_one_norm_force", 1.375 / e_iso),
                                  t.get("norm_force_at_toe_end", 2.0 / 3.0), t.get("curviness", 0.5)))
