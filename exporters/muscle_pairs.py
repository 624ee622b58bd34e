"""Antagonist muscle pairs across hinges: for a body without measured muscles, a flexor
and an extensor per hinge DoF, each a straight two-point muscle from the parent link to
the child link that runs past the joint at a fixed distance on either side of the
hinge axis, so its moment arm about the DoF is that distance (positive for the flexor,
negative for the extensor) at the zero pose. Hill parameters are scaled to the body."""

from __future__ import annotations

import copy

import numpy as np

from .kinematics import Kinematics
from .model import WORLD, Model, ModelError, Muscle, MusclePoint

ARM = 0.01
"""Moment arm, as a fraction of the body's extent."""
REACH = 4.0
"""Each point sits this many moment arms from the joint, along the muscle."""
STRENGTH = 0.25
"""Maximum isometric moment F0 x arm, in units of the body's weight x extent."""


def pair_names(dof: str) -> tuple[str, str]:
    return f"{dof}_flexor", f"{dof}_extensor"


def antagonist_pairs(model: Model, dofs: list[str] | None = None, arm: float | None = None,
                     strength: float = STRENGTH, kind: str = "millard2012", gravity: float = 9.81) -> Model:
    """A copy of `model` with a flexor and an extensor (pair_names) on each hinge DoF of
    `dofs` (default: every hinge of a joint between two links). `arm`: the moment arm
    in m (default ARM x extent)."""
    size = model.extent()
    r = ARM * size if arm is None else float(arm)
    if not r > 0:
        raise ModelError(f"antagonist pairs: the moment arm must be above 0 m (got {r})")
    frames = Kinematics(model).transforms({d.name: 0.0 for d in model.coordinates})
    joints = {d.name: (j, d) for j in model.joints for d in j.dofs}
    chosen = dofs if dofs is not None else [n for n, (j, d) in joints.items()
                                              if d.type == "hinge" and d.coupling is None and j.parent != WORLD]
    out = copy.deepcopy(model)
    existing = {m.name for m in out.muscles}
    f0 = strength * model.total_mass() * gravity * size / r
    for name in chosen:
        if name not in joints:
            raise ModelError(f"antagonist pairs: the model has no DoF named {name!r}")
        j, d = joints[name]
        if d.type != "hinge" or j.parent == WORLD or d.coupling is not None:
            raise ModelError(f"antagonist pairs: DoF {name!r} is not a free hinge between two links")
        parent, child = frames[j.parent], frames[j.child]
        joint = child @ j.pose.matrix  # the joint frame at the zero pose (SDF's convention)
        axis = joint[:3, :3] @ np.asarray(d.axis, dtype=float)
        axis /= np.linalg.norm(axis)
        along = child[:3, 3] - joint[:3, 3]
        side = np.cross(axis, along)
        if np.linalg.norm(side) < 1e-9 * size:
            side = np.cross(axis, [1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.cross(axis, [0.0, 1.0, 0.0])
        side /= np.linalg.norm(side)
        run = np.cross(side, axis)  # parent -> child along `run` at +side: r = -dl/dq = +arm
        for sign, muscle in zip((1.0, -1.0), pair_names(name)):
            if muscle in existing:
                raise ModelError(f"antagonist pairs: the model already has a muscle named {muscle!r}")
            offset = joint[:3, 3] + sign * r * side
            origin, insertion = offset - REACH * r * run, offset + REACH * r * run
            length = 2 * REACH * r
            points = [MusclePoint(j.parent, _local(parent, origin)), MusclePoint(j.child, _local(child, insertion))]
            out.muscles.append(Muscle(muscle, points, f0, 0.6 * length, 0.4 * length, kind=kind, tendon="rigid"))
    return out


def _local(frame: np.ndarray, point: np.ndarray) -> tuple[float, float, float]:
    inv = np.linalg.inv(frame)
    return tuple(float(v) for v in inv[:3, :3] @ point + inv[:3, 3])
