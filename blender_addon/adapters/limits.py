"""Joint limits shown on the pose bones: a Limit Rotation (hinges) or Limit
Location (slides) constraint and locks on the other channels, so a user can
pose the rig and see what the model allows. Only joints whose DoF axes lie on
bone axes can be shown this way; others get no constraint (the model is still
exported exactly)."""

from __future__ import annotations

import numpy as np

from .frames import AXES, axis_letter, quat_matrix

ROT_NAME = "scan2sim limits"
LOC_NAME = "scan2sim slide limits"


def _channels(bone, kind: str):
    """[(letter, sign, dof)] for the bone's DoFs of `kind`, or None if not shown."""
    p = bone.scan2sim
    rot = quat_matrix(tuple(p.joint_rotation))
    out, used = [], set()
    for d in p.dofs:
        if d.type != kind:
            continue
        hit = axis_letter(rot @ np.asarray(d.axis))
        if hit is None or hit[0] in used:
            return None
        used.add(hit[0])
        out.append((hit[0], hit[1], d))
    return out


def euler_order(letters: list[str]) -> str:
    """Blender's Euler order 'ABC' rotates about A first, i.e. R = Rc Rb Ra; DoFs
    apply parent side first (R = R1 R2 R3), so the order is the DoFs reversed,
    after the unused axes."""
    free = [a for a in AXES if a not in letters]
    return "".join(free + list(reversed(letters)))


def _clear(pose_bone):
    for c in list(pose_bone.constraints):
        if c.name in (ROT_NAME, LOC_NAME):
            pose_bone.constraints.remove(c)


def sync_limits(arm, bone_name: str) -> bool:
    """Rebuild the bone's limit constraints from its DoFs; True when they could be shown."""
    bone = arm.data.bones[bone_name]
    pb = arm.pose.bones[bone_name]
    _clear(pb)
    hinges, slides = _channels(bone, "hinge"), _channels(bone, "slide")
    if hinges is None or slides is None:
        pb.lock_rotation = (False, False, False)
        pb.lock_location = (False, False, False)
        return False
    letters = [h[0] for h in hinges]
    if letters:
        pb.rotation_mode = euler_order(letters)
    pb.lock_rotation = tuple(a not in letters for a in AXES)
    pb.lock_location = tuple(a not in [s[0] for s in slides] for a in AXES)
    for items, ctype, name in ((hinges, "LIMIT_ROTATION", ROT_NAME), (slides, "LIMIT_LOCATION", LOC_NAME)):
        limited = [(a, s, d) for a, s, d in items if d.limited]
        if not limited:
            continue
        c = pb.constraints.new(ctype)
        c.name = name
        c.owner_space = "LOCAL"
        if ctype == "LIMIT_ROTATION":
            c.euler_order = pb.rotation_mode
        c.use_transform_limit = True
        for a, s, d in limited:
            lo, hi = (d.lower, d.upper) if s > 0 else (-d.upper, -d.lower)
            key = a.lower()
            if ctype == "LIMIT_ROTATION":
                setattr(c, f"use_limit_{key}", True)
            else:
                setattr(c, f"use_min_{key}", True)
                setattr(c, f"use_max_{key}", True)
            setattr(c, f"min_{key}", lo)
            setattr(c, f"max_{key}", hi)
    return True
