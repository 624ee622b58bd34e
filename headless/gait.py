"""What a run log says about the gait: stance per leg (tarsal contact force > 0) and
duty factors, each leg's ground reaction force, the fictive path from the ball's
rotation, and static stability (signed distance from the centre of mass to the
support polygon of the stance legs)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scan2sim.errors import UserError

from .legs import tarsal_links
from scan2sim.exporters.runlog import RunLog


@dataclass
class Gait:
    times: np.ndarray
    legs: list[str]
    stance: np.ndarray
    """(n_steps, n_legs) bool."""

    @property
    def duty_factors(self) -> dict[str, float]:
        return {leg: float(self.stance[:, k].mean()) for k, leg in enumerate(self.legs)}


def gait(log: RunLog) -> Gait:
    tarsi = tarsal_links(log.link_names)
    if not tarsi:
        raise UserError(f"{log.path}: no tarsal links found by name (like LFTarsus1); cannot tell legs apart")
    fn = np.linalg.norm(log.data["contacts/normal_force"], axis=2)
    legs = list(tarsi)
    stance = np.column_stack([(fn[:, [log.link_index(n) for n in tarsi[leg]]] > 0).any(1) for leg in legs])
    return Gait(log.times, legs, stance)


def leg_forces(log: RunLog) -> dict[str, np.ndarray]:
    """Leg -> (n_steps, 3) ground reaction force (normal + friction) on its tarsal links."""
    total = log.data["contacts/normal_force"] + log.data["contacts/friction_force"]
    return {leg: total[:, [log.link_index(n) for n in names]].sum(1) for leg, names in tarsal_links(log.link_names).items()}


def fictive_path(log: RunLog) -> np.ndarray | None:
    """(n_steps, 3): x, y, heading of the animal on the plane, integrated from the ball's
    angular velocity (a ball turning about -y carries the animal forward along +x)."""
    if "ball/angular_velocity" not in log.data:
        return None
    w = log.data["ball/angular_velocity"]
    r = float(log.attrs["ball"]["radius"])
    dt = np.diff(log.times, prepend=log.times[:1])
    forward, lateral, yaw_rate = -w[:, 1] * r, w[:, 0] * r, -w[:, 2]
    heading = np.cumsum(yaw_rate * dt)
    vx = forward * np.cos(heading) - lateral * np.sin(heading)
    vy = forward * np.sin(heading) + lateral * np.cos(heading)
    return np.column_stack([np.cumsum(vx * dt), np.cumsum(vy * dt), heading])


def _cross(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull, counter-clockwise (monotone chain)."""
    pts = sorted(map(tuple, points))
    if len(pts) <= 2:
        return np.asarray(pts)

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and _cross(np.subtract(out[-1], out[-2]), np.subtract(p, out[-2])) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.asarray(lower[:-1] + upper[:-1])


def _segment_distance(p, a, b) -> float:
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-300), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def signed_distance(point: np.ndarray, polygon: np.ndarray) -> float:
    """Positive inside a convex polygon (distance to the nearest edge), negative outside."""
    if len(polygon) == 0:
        return float("nan")
    if len(polygon) == 1:
        return -float(np.linalg.norm(point - polygon[0]))
    edges = list(zip(polygon, np.roll(polygon, -1, axis=0)))
    d = min(_segment_distance(point, a, b) for a, b in edges)
    if len(polygon) < 3:
        return -d
    inside = all(_cross(b - a, point - a) >= 0 for a, b in edges)
    return d if inside else -d


def stability(log: RunLog, g: Gait) -> np.ndarray:
    """(n_steps,) signed distance (m) of the CoM's ground projection to the support polygon."""
    tarsi = tarsal_links(log.link_names)
    points = log.data["contacts/point"]
    com = log.data["com"][:, :2]
    out = np.full(len(log.times), np.nan)
    for i in range(len(log.times)):
        feet = []
        for k, leg in enumerate(g.legs):
            if g.stance[i, k]:
                p = points[i, [log.link_index(n) for n in tarsi[leg]], :2]
                p = p[np.isfinite(p).all(1)]
                if len(p):
                    feet.append(p.mean(0))
        if feet:
            out[i] = signed_distance(com[i], _hull(np.asarray(feet)))
    return out
