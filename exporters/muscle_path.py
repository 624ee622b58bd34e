"""The path of a muscle for given DoF values: its active points in the model frame, the
wraps over surfaces, and the muscle-tendon length.

Points: fixed ones sit on their link; a conditional point is in the path only while its
DoF is inside its range (ends included); a moving point's coordinates follow their DoFs.

Wraps follow OpenSim's rules, so lengths agree with it: each wrap of a muscle looks at
the segments between its range of points; a segment that crosses the surface must wrap
(the first such one); otherwise, with a quadrant, a segment passing on the wrong side
wraps round the allowed side, and the one that lengthens the path least is taken. The
two tangent points join the path, so later wraps see them; with two or more wraps the
whole pass repeats (at most 8 times) until the length changes by less than 0.5 mm.

Over a cylinder (or a sphere) the wrapped part is the shortest path, a helix (a great
circle) tangent to the straight parts. Over an ellipsoid it is OpenSim's: the curve
where the ellipsoid meets the plane through both path points and the surface point
nearest the middle of the crossing chord, tangent to the straight parts in that plane."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .curves import coupled_value
from .kinematics import Kinematics
from .model import WORLD, Model, ModelError, Muscle, WrapSurface

MAX_PASSES = 8
SETTLED = 0.0005
"""m: OpenSim stops repeating the wrap passes when the length changes by less."""
_GAUSS = np.polynomial.legendre.leggauss(48)


@dataclass
class _Wrapped:
    """A wrap found on one segment: tangent points (model frame) and the length on the surface."""

    r1: np.ndarray
    r2: np.ndarray
    surface_length: float
    mandatory: bool


def _axis_sign(quadrant: str) -> tuple[int, int]:
    """(axis index, sign) of a quadrant; sign 0 for "all"."""
    if quadrant == "all":
        return 0, 0
    return "xyz".index(quadrant[1]), (1 if quadrant[0] == "+" else -1)


def _circle_wrap(p1: np.ndarray, p2: np.ndarray, radius: float, side: np.ndarray | None):
    """Shortest way round a circle (centre 0) from 2-D p1 to 2-D p2: (straight length 1,
    straight 2, arc angle, tangent angle 1, tangent angle 2, direction +1 ccw / -1 cw).
    `side`: a 2-D direction the arc's middle must lie towards (None: the shorter way)."""
    d1, d2 = float(np.hypot(*p1)), float(np.hypot(*p2))
    f1, f2 = math.atan2(p1[1], p1[0]), math.atan2(p2[1], p2[0])
    a1, a2 = math.acos(min(1.0, radius / d1)), math.acos(min(1.0, radius / d2))
    t1, t2 = math.sqrt(max(d1 * d1 - radius * radius, 0.0)), math.sqrt(max(d2 * d2 - radius * radius, 0.0))
    best = None
    for direction in (1, -1):
        start = f1 + direction * a1
        end = f2 - direction * a2
        arc = ((end - start) * direction) % (2 * math.pi)
        if side is not None:
            mid = start + direction * arc / 2
            if math.cos(mid) * side[0] + math.sin(mid) * side[1] < 0:
                continue
        length = t1 + t2 + radius * arc
        if best is None or length < best[0]:
            best = (length, t1, t2, arc, start, end, direction)
    if best is None:
        return None
    return best[1:]


def _cylinder(p1: np.ndarray, p2: np.ndarray, w: WrapSurface) -> _Wrapped | None:
    radius, length = w.dimensions
    axis, sign = _axis_sign(w.quadrant)
    q1, q2 = p1[:2], p2[:2]
    seg = q2 - q1
    t = float(np.clip(-(q1 @ seg) / (seg @ seg), 0.0, 1.0)) if seg @ seg > 0 else 0.0
    near = q1 + t * seg
    crosses = float(near @ near) < radius * radius and 0.0 < t < 1.0
    if min(np.hypot(*q1), np.hypot(*q2)) <= radius:
        return None
    if sign == 0:
        if not crosses:
            return None
        side = None
    else:
        if axis == 2:
            side = None
        else:
            side = np.zeros(2)
            side[axis] = sign
        on_side = [np.sign(p[axis]) == sign for p in (p1, p2)]
        if any(on_side) and not crosses:
            # On the allowed side, or passing the wrong side between points on both sides.
            if not (np.sign(p1[axis]) != np.sign(p2[axis]) and np.sign(near[axis] if axis < 2 else 0) != sign):
                return None
    found = _circle_wrap(q1, q2, radius, side)
    if found is None:
        return None
    t1, t2, arc, start, end, _ = found
    flat = t1 + t2 + radius * arc
    dz = p2[2] - p1[2]
    z1 = p1[2] + dz * t1 / flat
    z2 = p1[2] + dz * (t1 + radius * arc) / flat
    if _beyond_ends(p1, p2, radius, length, start, end, arc):
        return None
    r1 = np.array([radius * math.cos(start), radius * math.sin(start), z1])
    r2 = np.array([radius * math.cos(end), radius * math.sin(end), z2])
    return _Wrapped(r1, r2, math.hypot(radius * arc, z2 - z1), crosses)


def _beyond_ends(p1, p2, radius: float, length: float, start: float, end: float, arc: float) -> bool:
    """Whether the wrap misses a cylinder of finite `length`, decided as OpenSim decides
    it: the tangent lines' axial positions taken where they meet the plane through both
    path points and the cylinder's edge nearest (or, going the long way, farthest from)
    the straight line, and both beyond an end."""
    d1, d2 = float(np.hypot(*p1[:2])), float(np.hypot(*p2[:2]))
    mpt = p1 + d1 / (d1 + d2) * (p2 - p1)
    centre = np.array([0.0, 0.0, mpt[2]])
    normal = np.cross(p1 - centre, p2 - centre)
    side = np.cross([0.0, 0.0, 1.0], normal)
    side[2] = 0.0
    if np.linalg.norm(side) == 0:
        return False
    side /= np.linalg.norm(side)
    mid = 0.5 * (start + end) if arc <= math.pi else 0.5 * (start + end) + math.pi
    apexes = [centre + radius * side, centre - radius * side]
    near_first = sorted(apexes, key=lambda x: float(np.sum((x - mpt) ** 2)))
    mid_dir = np.array([math.cos(mid), math.sin(mid)])
    mpt_dir = mpt[:2] / (np.linalg.norm(mpt[:2]) or 1.0)
    apex = near_first[0] if float(mid_dir @ mpt_dir) >= 0 else near_first[1]
    n = np.cross(p1 - apex, p2 - apex)
    if abs(n[2]) < 1e-15:
        return False
    half = length / 2
    for angle in (start, end):
        x, y = radius * math.cos(angle), radius * math.sin(angle)
        z = (float(n @ p1) - n[0] * x - n[1] * y) / n[2]
        if -half <= z <= half:
            return False
    return True


TORUS_CYLINDER = 10000.0
"""m: the length of the cylinder a torus wrap is computed on (OpenSim's, effectively endless)."""


def _stationary_on_line(p1: np.ndarray, p2: np.ndarray, radius: float) -> np.ndarray:
    """The point of the line from p1 towards p2 whose distance to the circle of `radius`
    about z in the plane z = 0 is stationary, found from p1 (u = 0) as OpenSim's
    least-squares search finds it: the root of d(distance²)/du nearest its start."""
    n = (p2 - p1) / np.linalg.norm(p2 - p1)
    c2, c3, c4, c5 = 2.0 * float(p1 @ n), float(p1[:2] @ n[:2]), float(n[:2] @ n[:2]), float(p1[:2] @ p1[:2])

    def slope(u: float) -> float:
        rho = math.sqrt(max(u * u * c4 + 2.0 * c3 * u + c5, 1e-300))
        return c2 + 2.0 * u - 2.0 * radius * (2.0 * c4 * u + 2.0 * c3) / rho

    u, scale = 0.0, max(float(np.linalg.norm(p2 - p1)), radius, 1e-12)
    for _ in range(200):
        f = slope(u)
        h = 1e-7 * scale
        d = (slope(u + h) - slope(u - h)) / (2 * h)
        step = -f / d if d != 0 else -f
        # Halve a step that does not bring the slope closer to zero (as a least-squares search would).
        for _ in range(40):
            if abs(slope(u + step)) < abs(f):
                break
            step *= 0.5
        u += step
        if abs(step) <= 1e-13 * scale:
            break
    return p1 + u * n


def _torus(p1: np.ndarray, p2: np.ndarray, w: WrapSurface) -> _Wrapped | None:
    """OpenSim's torus wrap: the circle through the middle of the tube (radius the outer
    radius) point nearest the line p1-p2, and there a cylinder of the inner radius along
    the circle, the path wrapping on its side facing the torus's axis (through the hole)."""
    inner, outer = w.dimensions
    axis, sign = _axis_sign(w.quadrant)
    a1, a2 = _stationary_on_line(p1, p2, outer), _stationary_on_line(p2, p1, outer)

    def distance(a):
        return math.sqrt(max(float(a @ a) + outer * outer - 2.0 * outer * math.hypot(a[0], a[1]), 0.0))

    if sign:
        ok = [np.sign(a[axis]) == sign for a in (a1, a2)]
        if not any(ok):
            return None
        a = (a1 if distance(a1) < distance(a2) else a2) if all(ok) else (a1 if ok[0] else a2)
    else:
        a = a1 if distance(a1) < distance(a2) else a2
    rho = math.hypot(a[0], a[1])
    if rho == 0:
        return None
    c = np.array([a[0] * outer / rho, a[1] * outer / rho, 0.0])
    x = -c / np.linalg.norm(c)
    y = np.array([0.0, 0.0, -1.0])
    rows = np.array([x, y, np.cross(x, y)])  # torus -> cylinder frame
    shift = rows @ -c
    cyl = WrapSurface(w.name, w.link, "cylinder", (inner, TORUS_CYLINDER), quadrant="+x")
    found = _cylinder(rows @ p1 + shift, rows @ p2 + shift, cyl)
    if found is None:
        return None
    found.r1, found.r2 = rows.T @ (found.r1 - shift), rows.T @ (found.r2 - shift)
    return found


def nearest_on_ellipsoid(a: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points of the ellipsoid x^2/a^2 + y^2/b^2 + z^2/c^2 = 1 nearest to each of `points`
    (n, 3): x_i = a_i^2 s_i / (a_i^2 + t), with t found by bisection (vectorised)."""
    s = np.atleast_2d(np.asarray(points, dtype=float))
    a2 = a * a
    present = np.abs(s) > 1e-15 * a
    lo = -np.min(np.where(present, a2, np.inf), axis=1)
    lo = np.where(np.isfinite(lo), lo, -np.min(a2))
    hi = np.max(a) * np.linalg.norm(s, axis=1) + np.max(a2)
    for _ in range(120):
        mid = 0.5 * (lo + hi)
        g = np.sum((a * s / (a2 + mid[:, None])) ** 2, axis=1) - 1.0
        lo, hi = np.where(g > 0, mid, lo), np.where(g > 0, hi, mid)
    x = a2 * s / (a2 + 0.5 * (lo + hi)[:, None])
    return x / np.sqrt(np.sum((x / a) ** 2, axis=1))[:, None]


MU_BLEND_MIN, MU_BLEND_MAX = 0.7073, 0.9
"""OpenSim's hybrid method: the chord this parallel (cosine) to an axis or less uses the
fan of nearest points only; this parallel or more, the axis plane only; blended between."""
FAN_SAMPLES = 300
SV_BOUNDARY_BLEND = 0.3


def _wrap_plane_point(a: np.ndarray, p1: np.ndarray, p2: np.ndarray, r1: np.ndarray, r2: np.ndarray,
                      axis: int, sign: int) -> np.ndarray:
    """The surface point c1 that, with p1 and p2, fixes the plane of an ellipsoid wrap
    (OpenSim's hybrid method): where the chord r1-r2 crosses the plane of the axis it is
    most parallel to, or the mean direction of the fan of nearest points along it, blended
    by how parallel the chord is; then moved to the quadrant's side."""
    chord = r2 - r1
    mu = np.abs(p1 - p2) / np.linalg.norm(p1 - p2)
    best = int(np.argmax(mu))
    weight_axis = mu[best]
    c1 = None
    with np.errstate(divide="ignore", invalid="ignore"):
        t_best = -r1[best] / chord[best]
    if weight_axis > MU_BLEND_MIN:
        fade = 1.0
        if not 0.0 <= t_best <= 1.0:
            fade = 0.0
        elif t_best < SV_BOUNDARY_BLEND:
            fade = t_best / SV_BOUNDARY_BLEND
        elif t_best > 1.0 - SV_BOUNDARY_BLEND:
            fade = (1.0 - t_best) / SV_BOUNDARY_BLEND
        weight_axis = MU_BLEND_MIN + fade * (weight_axis - MU_BLEND_MIN)
        if weight_axis > MU_BLEND_MIN:
            c1 = nearest_on_ellipsoid(a, r1 + t_best * chord)[0]
    fan_weight = None
    if weight_axis < MU_BLEND_MAX:
        ts = np.arange(1, FAN_SAMPLES - 1) / FAN_SAMPLES
        samples = r1 + ts[:, None] * chord
        blades = nearest_on_ellipsoid(a, samples) - samples
        norms = np.linalg.norm(blades, axis=1, keepdims=True)
        total = np.sum(np.divide(blades, norms, out=np.zeros_like(blades), where=norms > 0), axis=0)
        fan_point = r1 + 0.5 * chord + total / np.linalg.norm(total)
        fan_c1 = nearest_on_ellipsoid(a, fan_point)[0]
        if weight_axis <= MU_BLEND_MIN or c1 is None:
            c1, fan_weight = fan_c1, 1.0
        else:
            tt = (weight_axis - MU_BLEND_MIN) / (MU_BLEND_MAX - MU_BLEND_MIN)
            c1 = nearest_on_ellipsoid(a, tt * c1 + (1.0 - tt) * fan_c1)[0]
            fan_weight = 1.0 - tt
    if sign != 0 and np.sign(c1[axis]) != sign:
        c1 = c1.copy()
        c1[axis] = -c1[axis]
        if fan_weight is None:
            fan_weight = 1.0 - (weight_axis - MU_BLEND_MIN) / (MU_BLEND_MAX - MU_BLEND_MIN)
        fan_weight = min(fan_weight, 1.0)
        if fan_weight > 0.0:
            c1[axis] -= fan_weight * c1[axis]
            c1 = nearest_on_ellipsoid(a, c1)[0]
    return c1


def _ellipsoid(p1: np.ndarray, p2: np.ndarray, w: WrapSurface) -> _Wrapped | None:
    a = np.asarray(w.dimensions if w.shape == "ellipsoid" else (w.dimensions[0],) * 3, dtype=float)
    axis, sign = _axis_sign(w.quadrant)
    if np.sum((p1 / a) ** 2) < 1.0 or np.sum((p2 / a) ** 2) < 1.0:
        return None
    d = p2 - p1
    f1, f2 = d / a, p1 / a
    qa, qb, qc = f1 @ f1, 2 * f1 @ f2, f2 @ f2 - 1.0
    disc = qb * qb - 4 * qa * qc
    if disc <= 0:
        return None
    l1, l2 = (-qb - math.sqrt(disc)) / (2 * qa), (-qb + math.sqrt(disc)) / (2 * qa)
    if not (0.0 < l1 < 1.0 and 0.0 < l2 < 1.0):
        return None
    c1 = _wrap_plane_point(a, p1, p2, p1 + l1 * d, p1 + l2 * d, axis, sign)
    n = np.cross(d, c1 - p1)
    if np.linalg.norm(n) == 0:
        return None
    n /= np.linalg.norm(n)
    h = float(n @ c1)
    e1 = d / np.linalg.norm(d)
    e2 = np.cross(n, e1)
    x0 = h * n
    m = np.diag(1.0 / (a * a))
    basis = np.stack([e1, e2], axis=1)
    A = basis.T @ m @ basis
    b = basis.T @ m @ x0
    c = float(x0 @ m @ x0)
    u0 = -np.linalg.solve(A, b)
    k = float(b @ np.linalg.solve(A, b) - c + 1.0)
    lam, vecs = np.linalg.eigh(A)
    semi = np.sqrt(k / lam)

    def to_w(p3):
        u = basis.T @ (p3 - x0) - u0
        return (vecs.T @ u) / semi

    def from_angle(theta):
        u = u0 + vecs @ (semi * np.array([math.cos(theta), math.sin(theta)]))
        return x0 + basis @ u

    wc = to_w(c1)
    found = _circle_wrap(to_w(p1), to_w(p2), 1.0, wc / np.linalg.norm(wc))
    if found is None:
        return None
    _, _, arc, start, _, direction = found
    # Arc length on the ellipse (semi axes `semi`) from `start` through `arc` radians.
    x, wts = _GAUSS
    th = start + direction * arc * (x + 1) / 2
    speed = np.sqrt((semi[0] * np.sin(th)) ** 2 + (semi[1] * np.cos(th)) ** 2)
    length = float(np.sum(wts * speed) * arc / 2)
    return _Wrapped(from_angle(start), from_angle(start + direction * arc), length, True)


def wrap_segment(p1: np.ndarray, p2: np.ndarray, w: WrapSurface, frame: np.ndarray) -> _Wrapped | None:
    """The wrap of segment p1-p2 (model frame) over `w` whose frame is `frame` (4x4), or None."""
    inv = np.linalg.inv(frame)
    q1, q2 = inv[:3, :3] @ p1 + inv[:3, 3], inv[:3, :3] @ p2 + inv[:3, 3]
    if w.shape == "cylinder":
        found = _cylinder(q1, q2, w)
    elif w.shape in ("ellipsoid", "sphere"):
        found = _ellipsoid(q1, q2, w)
    elif w.shape == "torus":
        found = _torus(q1, q2, w)
    else:
        raise ModelError(f"wrap surface {w.name!r} is a {w.shape}, which muscle paths do not wrap over; "
                         "use a sphere, cylinder, ellipsoid or torus")
    if found is None:
        return None
    found.r1 = frame[:3, :3] @ found.r1 + frame[:3, 3]
    found.r2 = frame[:3, :3] @ found.r2 + frame[:3, 3]
    return found


@dataclass
class PathState:
    """A muscle's path at one pose: its points in the model frame (wrap tangent points
    included) and its length."""

    points: np.ndarray
    length: float
    wrap_lengths: dict[str, float]
    active: tuple[int, ...] = ()
    """Indices (into the muscle's points) of the points in the path: conditional ones come and go."""
    wrap_after: dict[str, int] = field(default_factory=dict)
    """Wrap surface -> index of the muscle point its wrap follows in the path."""


class MusclePaths:
    """Paths and lengths of every muscle of a model; built once per model."""

    def __init__(self, model: Model, kinematics: Kinematics | None = None):
        self.model = model
        self.kinematics = kinematics or Kinematics(model)
        self.surfaces = {w.name: w for w in model.wrap_surfaces}

    def points(self, muscle: Muscle, transforms: dict, values: dict) -> tuple[list[np.ndarray], list[int]]:
        """Active points in the model frame and their indices in `muscle.points`."""
        out, index = [], []
        for i, p in enumerate(muscle.points):
            if p.active_range is not None:
                q = values[p.coordinate]
                if not p.active_range[0] <= q <= p.active_range[1]:
                    continue
            local = np.array(p.position, dtype=float)
            if p.motion is not None:
                for k, c in enumerate(p.motion):
                    if c is not None:
                        local[k] = coupled_value(c, values)
            t = transforms[p.link if p.link != WORLD else WORLD]
            out.append(t[:3, :3] @ local + t[:3, 3])
            index.append(i)
        return out, index

    def pose(self, coordinates: dict[str, float] | None = None) -> tuple[dict, dict]:
        """(every DoF's value, link transforms) for the free DoF values, to share among muscles."""
        return self.kinematics.values(coordinates), self.kinematics.transforms(coordinates)

    def state(self, muscle: Muscle, coordinates: dict[str, float] | None = None,
              transforms: dict | None = None, pose: tuple[dict, dict] | None = None) -> PathState:
        if pose is not None:
            values, transforms = pose
        else:
            values = self.kinematics.values(coordinates)
            transforms = transforms if transforms is not None else self.kinematics.transforms(coordinates)
        pts, index = self.points(muscle, transforms, values)
        # Path entries: (point, original index or None, wrap name or None).
        path = [(p, i, None) for p, i in zip(pts, index)]
        wrap_len: dict[str, float] = {}
        if not muscle.wraps:
            return PathState(np.array(pts), _polyline(pts), wrap_len, tuple(index))
        last = math.inf
        for _ in range(MAX_PASSES if len(muscle.wraps) > 1 else 1):
            for pw in muscle.wraps:
                w = self.surfaces[pw.surface]
                path = [e for e in path if e[2] != w.name]
                wrap_len.pop(w.name, None)
                lo, hi = pw.points if pw.points is not None else (0, len(muscle.points) - 1)
                ends = [k for k, e in enumerate(path) if e[1] is not None and lo <= e[1] <= hi]
                if not ends:
                    continue
                frame = transforms[w.link] @ w.pose.matrix
                best, best_k, best_change = None, None, math.inf
                for k in range(ends[0], ends[-1]):
                    a, b = path[k], path[k + 1]
                    if a[2] is not None and a[2] == b[2]:
                        continue
                    found = wrap_segment(a[0], b[0], w, frame)
                    if found is None:
                        continue
                    if found.mandatory:
                        best, best_k = found, k
                        break
                    change = (np.linalg.norm(found.r1 - a[0]) + found.surface_length
                              + np.linalg.norm(b[0] - found.r2) - np.linalg.norm(b[0] - a[0]))
                    if change < best_change:
                        best, best_k, best_change = found, k, change
                if best is not None:
                    path[best_k + 1:best_k + 1] = [(best.r1, None, w.name), (best.r2, None, w.name)]
                    wrap_len[w.name] = best.surface_length
            length = _path_length(path, wrap_len)
            if abs(length - last) < SETTLED:
                break
            last = length
        after, last = {}, None
        for e in path:
            if e[1] is not None:
                last = e[1]
            elif e[2] not in after:
                after[e[2]] = last
        return PathState(np.array([e[0] for e in path]), _path_length(path, wrap_len), wrap_len, tuple(index), after)

    def length(self, muscle: Muscle, coordinates: dict[str, float] | None = None) -> float:
        return self.state(muscle, coordinates).length


def _polyline(pts) -> float:
    return float(sum(np.linalg.norm(b - a) for a, b in zip(pts[:-1], pts[1:])))


def _path_length(path, wrap_len) -> float:
    total = 0.0
    for a, b in zip(path[:-1], path[1:]):
        if a[2] is not None and a[2] == b[2]:
            total += wrap_len[a[2]]
        else:
            total += float(np.linalg.norm(b[0] - a[0]))
    return total
