"""F-curves written in bulk: one key per frame for a property of any ID (Blender 4.2's
action F-curves and 5.x's slotted channel bags alike)."""

from __future__ import annotations

import bpy
import numpy as np


INTERPOLATION = {"CONSTANT": 0, "LINEAR": 1}


def fcurves(idb):
    """The F-curve collection animating ID block `idb` (slotted actions in Blender 4.4+, legacy before)."""
    ad = idb.animation_data or idb.animation_data_create()
    if ad.action is None:
        ad.action = bpy.data.actions.new(f"{idb.name}Action")
    action = ad.action
    if not hasattr(action, "slots"):
        return action.fcurves
    from bpy_extras import anim_utils
    if ad.action_slot is None:
        ad.action_slot = action.slots.new(idb.id_type, idb.name)
    return anim_utils.action_ensure_channelbag_for_slot(action, ad.action_slot).fcurves


def set_keys(idb, data_path: str, frames, values, index: int = 0, interpolation: str = "LINEAR",
             group: str | None = None):
    """Replace the F-curve `data_path[index]` of `idb` with one key per frame (bulk, no per-key Python)."""
    curves = fcurves(idb)
    old = curves.find(data_path, index=index)
    if old is not None:
        curves.remove(old)
    try:
        fc = curves.new(data_path, index=index, group_name=group or "")
    except TypeError:
        fc = curves.new(data_path, index=index, action_group=group or "")
    n = len(frames)
    fc.keyframe_points.add(n)
    co = np.empty((n, 2), dtype=np.float32)
    co[:, 0] = frames
    co[:, 1] = values
    fc.keyframe_points.foreach_set("co", co.ravel())
    fc.keyframe_points.foreach_set("interpolation", np.full(n, INTERPOLATION[interpolation], dtype=np.int32))
    fc.update()
    return fc


def set_vector_keys(idb, data_path: str, frames, values: np.ndarray, interpolation: str = "LINEAR",
                    group: str | None = None):
    for i in range(values.shape[1]):
        set_keys(idb, data_path, frames, values[:, i], i, interpolation, group)
