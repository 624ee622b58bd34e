"""Frames of a rig, in plain numpy (float64): a bone's rest frame is its
joint's frame up to a signed axis permutation (so the bone can point along the
limb while DoF axes stay on bone axes), and the link frame is an offset from it."""

from __future__ import annotations

import itertools

import numpy as np

from scan2sim.exporters.transforms import quat_to_matrix

AXES = "XYZ"


def signed_permutations() -> list[np.ndarray]:
    """The 24 rotations that map coordinate axes onto coordinate axes."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            for col, (row, s) in enumerate(zip(perm, signs)):
                m[row, col] = s
            if np.linalg.det(m) > 0:
                out.append(m)
    return out


_PERMS = signed_permutations()


def best_bone_rotation(joint_rotation: np.ndarray, direction: np.ndarray | None) -> np.ndarray:
    """P among the axis permutations so that the bone's y axis (R_joint P e_y) is
    closest to `direction` (towards the child); identity without a direction."""
    if direction is None or np.linalg.norm(direction) == 0:
        return np.eye(3)
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    scores = [float((joint_rotation @ p[:, 1]) @ d) for p in _PERMS]
    return _PERMS[int(np.argmax(scores))]


def orthonormal(m3: np.ndarray) -> np.ndarray:
    """Nearest rotation (polar decomposition): drops scale and shear of an object matrix."""
    u, _, vt = np.linalg.svd(np.asarray(m3, dtype=float))
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r


def matrix_np(m) -> np.ndarray:
    """A mathutils.Matrix (or nested sequence) as a float64 array."""
    return np.array([list(row) for row in m], dtype=float)


def quat_matrix(q) -> np.ndarray:
    """Rotation of a stored (float32) quaternion; snapped when it is an axis
    permutation, which build_scene stores and float32 cannot hold exactly."""
    m = quat_to_matrix(q)
    snapped = np.round(m)
    if np.allclose(m, snapped, atol=1e-6, rtol=0) and abs(np.linalg.det(snapped) - 1.0) < 1e-9:
        return snapped
    return m


def axis_letter(axis) -> tuple[str, float] | None:
    """('X'|'Y'|'Z', sign) when `axis` lies on a coordinate axis, else None."""
    a = np.asarray(axis, dtype=float)
    n = np.linalg.norm(a)
    if n == 0:
        return None
    a = a / n
    i = int(np.argmax(np.abs(a)))
    if abs(abs(a[i]) - 1.0) > 1e-6:
        return None
    return AXES[i], float(np.sign(a[i]))
