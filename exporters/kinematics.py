"""Forward kinematics of a Model: where each link is for given DoF values.

Only the free DoFs (`Model.coordinates`) are given; coupled DoFs follow them through
their curves. A joint moves its child by its DoFs applied in order, each along or
about its axis in the frame the previous ones moved (as MuJoCo applies several joints
of one body, and as OpenSim's CustomJoint applies translations then rotations)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .curves import coupled_value
from .model import WORLD, Dof, Model
from .transforms import axis_angle_matrix


def dof_motion(kind: str, axis, q: float) -> np.ndarray:
    """A DoF's rigid motion by `q` in its joint frame: a rotation about `axis` through the
    origin (hinge) or a translation along it (slide), 4x4."""
    m = np.eye(4)
    if kind == "hinge":
        m[:3, :3] = axis_angle_matrix(axis, q)
    else:
        m[:3, 3] = np.asarray(axis, dtype=float) * q
    return m


@dataclass
class _Step:
    link: str
    parent: str
    offset: np.ndarray
    """parent frame -> joint frame at the zero pose (4x4)."""
    joint_to_child: np.ndarray
    dofs: list[Dof]


class Kinematics:
    """Link transforms (4x4, model frame) of `model` for given DoF values; built once per model."""

    def __init__(self, model: Model):
        self.model = model
        self.coordinates = model.coordinates
        self.defaults = {d.name: d.default for d in self.coordinates}
        self.steps: list[_Step] = []
        for lk in model.topological_links():
            j = model.parent_joint(lk.name)
            child0 = lk.pose.matrix
            if j is None:
                self.steps.append(_Step(lk.name, WORLD, child0, np.eye(4), []))
                continue
            parent0 = np.eye(4) if j.parent == WORLD else model.link(j.parent).pose.matrix
            jm = j.pose.matrix
            self.steps.append(_Step(lk.name, j.parent, np.linalg.inv(parent0) @ child0 @ jm, np.linalg.inv(jm),
                                    list(j.dofs)))

    def values(self, coordinates: dict[str, float] | None = None) -> dict[str, float]:
        """Every DoF's value: the given free ones (others at their defaults), coupled ones derived."""
        v = dict(self.defaults)
        if coordinates:
            unknown = set(coordinates) - set(v)
            if unknown:
                raise KeyError(f"no free DoF named {sorted(unknown)[0]!r} in model {self.model.name!r}")
            v.update(coordinates)
        for d in self.model.dofs:
            if d.coupling is not None:
                v[d.name] = coupled_value(d.coupling, v)
        return v

    def transforms(self, coordinates: dict[str, float] | None = None) -> dict[str, np.ndarray]:
        """Link name -> 4x4 pose in the model frame (WORLD -> identity)."""
        v = self.values(coordinates)
        out = {WORLD: np.eye(4)}
        for s in self.steps:
            m = out[s.parent] @ s.offset
            for d in s.dofs:
                q = v[d.name]
                if q != 0.0:
                    m = m @ dof_motion(d.type, d.axis, q)
            out[s.link] = m @ s.joint_to_child
        return out
