"""Rigid transforms: positions with unit quaternions (w, x, y, z), and the
roll-pitch-yaw convention shared by SDF and URDF (R = Rz(yaw) Ry(pitch) Rx(roll))."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def quat_to_matrix(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(m) -> tuple[float, float, float, float]:
    """Shepperd's method; the result has w >= 0 so equal rotations give equal quaternions."""
    m = np.asarray(m, dtype=float)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q) / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    return tuple(float(v) for v in q)


def rpy_to_matrix(rpy) -> np.ndarray:
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def matrix_to_rpy(m) -> tuple[float, float, float]:
    m = np.asarray(m, dtype=float)
    pitch = float(np.arctan2(-m[2, 0], np.hypot(m[0, 0], m[1, 0])))
    if np.hypot(m[0, 0], m[1, 0]) < 1e-12:
        # Gimbal lock: only roll - yaw (or roll + yaw) is defined; put it all in roll.
        return float(np.arctan2(-m[1, 2], m[1, 1])), pitch, 0.0
    return float(np.arctan2(m[2, 1], m[2, 2])), pitch, float(np.arctan2(m[1, 0], m[0, 0]))


def axis_angle_matrix(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def _quat_rotation(q) -> tuple[tuple[float, float, float], ...]:
    """The rotation matrix of a unit quaternion, as nested tuples (Pose's own arithmetic
    stays in Python floats: numpy's per-call cost dominates on 3-vectors)."""
    w, x, y, z = q
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
            (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
            (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))


def rotate(q, v) -> tuple[float, float, float]:
    """Vector `v` turned by the unit quaternion `q`."""
    if q == (1.0, 0.0, 0.0, 0.0):  # most frames in a file are not turned
        return (v[0] + 0.0, v[1] + 0.0, v[2] + 0.0)
    r = _quat_rotation(q)
    return (r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
            r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
            r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2])


def _rpy_quat(r: float, p: float, y: float) -> tuple[float, float, float, float]:
    """R = Rz(yaw) Ry(pitch) Rx(roll) as a quaternion (half-angle products)."""
    if r == 0.0 and p == 0.0 and y == 0.0:
        return (1.0, 0.0, 0.0, 0.0)
    cr, sr = math.cos(r / 2), math.sin(r / 2)
    cp, sp = math.cos(p / 2), math.sin(p / 2)
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def _matrix_rpy(m) -> tuple[float, float, float]:
    pitch = math.atan2(-m[2][0], math.hypot(m[0][0], m[1][0]))
    if math.hypot(m[0][0], m[1][0]) < 1e-12:
        # Gimbal lock: only roll - yaw (or roll + yaw) is defined; put it all in roll.
        return math.atan2(-m[1][2], m[1][1]), pitch, 0.0
    return math.atan2(m[2][1], m[2][2]), pitch, math.atan2(m[1][0], m[0][0])


_IDENTITY_QUAT = (1.0, 0.0, 0.0, 0.0)


def _unit(w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """The unit quaternion with w >= 0 that Pose keeps for (w, x, y, z)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (0.0 < n < math.inf):
        s = max(abs(w), abs(x), abs(y), abs(z))  # huge or tiny: scaled first, its squares overflow or vanish
        if not (0.0 < s < math.inf):
            raise ValueError(f"quaternion {(w, x, y, z)} has no direction")
        w, x, y, z = w / s, x / s, y / s, z / s
        n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0:
        n = -n
    return (w / n, x / n, y / n, z / n)


def compose(a: "Pose", b: "Pose") -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """The position and quaternion of a @ b, without making the Pose (for loops that
    only look at a frame)."""
    aq, bq = a.quat, b.quat
    t = rotate(aq, b.xyz)
    xyz = (a.xyz[0] + t[0], a.xyz[1] + t[1], a.xyz[2] + t[2])
    if bq == _IDENTITY_QUAT:
        return xyz, aq
    if aq == _IDENTITY_QUAT:
        return xyz, bq
    return xyz, _unit(aq[0] * bq[0] - aq[1] * bq[1] - aq[2] * bq[2] - aq[3] * bq[3],
                      aq[0] * bq[1] + aq[1] * bq[0] + aq[2] * bq[3] - aq[3] * bq[2],
                      aq[0] * bq[2] - aq[1] * bq[3] + aq[2] * bq[0] + aq[3] * bq[1],
                      aq[0] * bq[3] + aq[1] * bq[2] - aq[2] * bq[1] + aq[3] * bq[0])


def _made(xyz: tuple[float, float, float], quat: tuple[float, float, float, float]) -> "Pose":
    """A Pose from floats already checked and a quaternion already unit with w >= 0
    (another pose's, or its conjugate), without normalising again."""
    pose = object.__new__(Pose)
    object.__setattr__(pose, "xyz", xyz)
    object.__setattr__(pose, "quat", quat)
    return pose


@dataclass(frozen=True)
class Pose:
    """A frame: position (m) and orientation as a unit quaternion (w, x, y, z)."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def __post_init__(self):
        object.__setattr__(self, "xyz", tuple(float(v) for v in self.xyz))
        w, x, y, z = (float(v) for v in self.quat)
        object.__setattr__(self, "quat", _unit(w, x, y, z))

    # Immutable: copies may share it (deep-copying a big model copies no poses).
    def __copy__(self) -> "Pose":
        return self

    def __deepcopy__(self, memo) -> "Pose":
        return self

    @classmethod
    def from_rpy(cls, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> "Pose":
        r, p, y = rpy
        if r == 0.0 and p == 0.0 and y == 0.0 and cls is Pose:  # most poses in a file: no need to normalise
            a, b, c = xyz
            return _made((float(a), float(b), float(c)), _IDENTITY_QUAT)
        return cls(tuple(xyz), _rpy_quat(float(r), float(p), float(y)))

    @classmethod
    def from_matrix(cls, m) -> "Pose":
        m = np.asarray(m, dtype=float)
        return cls(tuple(m[:3, 3]), matrix_to_quat(m[:3, :3]))

    @property
    def rotation(self) -> np.ndarray:
        return np.array(_quat_rotation(self.quat))

    @property
    def rpy(self) -> tuple[float, float, float]:
        if self.quat == _IDENTITY_QUAT:
            return (0.0, 0.0, 0.0)
        return _matrix_rpy(_quat_rotation(self.quat))

    @property
    def matrix(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = _quat_rotation(self.quat)
        m[:3, 3] = self.xyz
        return m

    def __matmul__(self, other: "Pose") -> "Pose":
        return _made(*compose(self, other))

    def inverse(self) -> "Pose":
        w, x, y, z = self.quat
        conj = (w, -x, -y, -z)
        t = rotate(conj, self.xyz)
        return _made((-t[0], -t[1], -t[2]), conj)

    def transform_point(self, p) -> np.ndarray:
        v = rotate(self.quat, tuple(float(c) for c in p))
        return np.array((v[0] + self.xyz[0], v[1] + self.xyz[1], v[2] + self.xyz[2]))

    def is_identity(self, tol: float = 1e-12) -> bool:
        if self.quat == _IDENTITY_QUAT and self.xyz == (0.0, 0.0, 0.0):
            return True
        return bool(np.allclose(self.matrix, np.eye(4), atol=tol, rtol=0))

    def scaled(self, length: float) -> "Pose":
        return Pose(tuple(v * length for v in self.xyz), self.quat)


IDENTITY = Pose()


def inertia_matrix(ixx, iyy, izz, ixy, ixz, iyz) -> np.ndarray:
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=float)


__all__ = [
    "Pose", "IDENTITY", "quat_to_matrix", "matrix_to_quat", "rpy_to_matrix", "matrix_to_rpy",
    "axis_angle_matrix", "inertia_matrix", "rotate",
]
