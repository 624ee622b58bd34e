"""Mass properties of watertight parts: by density (default water) or a target
mass per part or group, expressed in a link frame."""

from __future__ import annotations

import numpy as np
import trimesh

from scan2sim.errors import UserError
from scan2sim.exporters.model import Inertial
from scan2sim.exporters.transforms import Pose

WATER = 1000.0


def body_inertial(mesh: trimesh.Trimesh, density: float = WATER) -> Inertial:
    """Mass, centre of mass and tensor about it, in the mesh's own (model) frame."""
    m = mesh.copy()
    m.density = density
    return Inertial.from_tensor(float(m.mass), m.center_mass, m.moment_inertia)


def in_link_frame(inertial: Inertial, link_pose: Pose) -> Inertial:
    """The same body seen from a link frame: the centre of mass moves into link
    coordinates and the tensor (still about the centre of mass) turns into link axes."""
    inv = link_pose.inverse()
    r = inv.rotation
    return Inertial.from_tensor(inertial.mass, inv.transform_point(inertial.com), r @ inertial.tensor @ r.T)


def about_point(inertial: Inertial, point) -> np.ndarray:
    """Parallel-axis shift: the tensor about `point` (same frame as com)."""
    d = np.asarray(inertial.com, float) - np.asarray(point, float)
    return inertial.tensor + inertial.mass * (np.dot(d, d) * np.eye(3) - np.outer(d, d))


def part_densities(volumes: dict[str, float], density: float = WATER, masses: dict[str, float] | None = None,
                   groups: dict[str, list[str]] | None = None) -> dict[str, float]:
    """Density per part: `masses` maps a part or a group name to a target mass (kg);
    a group's mass is shared by its parts in proportion to their volumes."""
    out = {name: float(density) for name in volumes}
    groups = groups or {}
    for key, mass in (masses or {}).items():
        members = groups.get(key, [key] if key in volumes else None)
        if members is None:
            raise UserError(f"rig spec: mass target {key!r} names no part or group; "
                            f"parts are {', '.join(sorted(volumes))}")
        missing = [m for m in members if m not in volumes]
        if missing:
            raise UserError(f"rig spec: group {key!r} names missing part(s) {', '.join(missing)}")
        if not float(mass) > 0:
            raise UserError(f"rig spec: mass of {key!r} must be > 0 kg (is {mass})")
        total = sum(volumes[m] for m in members)
        for m in members:
            out[m] = float(mass) / total
    return out
