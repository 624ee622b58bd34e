"""bpy.ops.scan2sim.*muscle*: author the rig's muscles. Points are added and moved on
the active bone at the 3D cursor (or a given location), in the bone's link frame at
rest, so a point placed on a posed rig stays where it was put on that bone. Every edit
draws the muscles again (adapters/muscles.py)."""

from __future__ import annotations

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatVectorProperty, IntProperty, StringProperty

from scan2sim.errors import UserError

from ..adapters import muscles as drawing
from ..properties import props
from .operators import _Op, active_bone, active_rig


def _rig(context, what: str):
    arm = active_rig(context)
    if arm is None:
        raise UserError(f"{what}: select the rig (an armature object) first")
    return arm


def _muscle(context, what: str, index: int = -1):
    arm = _rig(context, what)
    rig = arm.scan2sim_rig
    i = rig.active_muscle if index < 0 else index
    if not 0 <= i < len(rig.muscles):
        raise UserError(f"{what}: the rig has no muscle {i + 1}; add one with Add Muscle")
    return arm, rig.muscles[i]


def _link_point(context, arm, bone, location, use_cursor: bool) -> np.ndarray:
    """The point at the cursor (or `location`, world) in the bone's link frame at rest."""
    world = np.array(context.scene.cursor.location if use_cursor else location, dtype=float)
    rest = drawing.rest_from_posed(arm, bone, world)
    frame = drawing.link_rest_frame(bone)
    return (np.linalg.inv(frame) @ np.append(rest, 1.0))[:3]


class SCAN2SIM_OT_add_muscle(_Op, bpy.types.Operator):
    """Add a muscle to the rig; give it points with Add Point"""

    bl_idname = "scan2sim.add_muscle"
    bl_label = "Add Muscle"
    name: StringProperty(name="Name")
    kind: EnumProperty(name="Model", items=props.MUSCLE_KINDS, default="millard2012")

    def run(self, context):
        arm = _rig(context, "add muscle")
        rig = arm.scan2sim_rig
        names = {m.name for m in rig.muscles}
        name = self.name or next(f"muscle{k}" for k in range(1, len(names) + 2) if f"muscle{k}" not in names)
        if name in names:
            raise UserError(f"add muscle: the rig already has a muscle named {name!r}; choose another name")
        m = rig.muscles.add()
        m.name, m.kind = name, self.kind
        rig.active_muscle = len(rig.muscles) - 1
        drawing.draw(arm)


class SCAN2SIM_OT_remove_muscle(_Op, bpy.types.Operator):
    """Remove the active muscle"""

    bl_idname = "scan2sim.remove_muscle"
    bl_label = "Remove Muscle"
    index: IntProperty(default=-1, description="-1: the active muscle")

    def run(self, context):
        arm, _ = _muscle(context, "remove muscle", self.index)
        rig = arm.scan2sim_rig
        i = rig.active_muscle if self.index < 0 else self.index
        rig.muscles.remove(i)
        rig.active_muscle = max(0, min(i, len(rig.muscles) - 1))
        drawing.draw(arm)


class SCAN2SIM_OT_add_muscle_point(_Op, bpy.types.Operator):
    """Add a point to the active muscle's path on the active bone, at the 3D cursor,
    after the active point"""

    bl_idname = "scan2sim.add_muscle_point"
    bl_label = "Add Point"
    use_cursor: BoolProperty(name="At the 3D cursor", default=True)
    location: FloatVectorProperty(name="Location", size=3, subtype="TRANSLATION",
                                  description="World location, where not at the cursor")

    def run(self, context):
        arm, m = _muscle(context, "add point")
        _, bone = active_bone(context)
        if bone is None:
            raise UserError("add point: make the bone the point sits on the active bone")
        p = props.ensure_link(bone)
        at = min(m.active_point + 1, len(m.points)) if len(m.points) else 0
        pt = m.points.add()
        pt.link_uid = p.uid
        pt.position = _link_point(context, arm, bone, self.location, self.use_cursor)
        m.points.move(len(m.points) - 1, at)
        m.active_point = at
        drawing.draw(arm)


class SCAN2SIM_OT_move_muscle_point(_Op, bpy.types.Operator):
    """Move the active point of the active muscle to the 3D cursor, on the active bone"""

    bl_idname = "scan2sim.move_muscle_point"
    bl_label = "Move Point"
    use_cursor: BoolProperty(name="To the 3D cursor", default=True)
    location: FloatVectorProperty(name="Location", size=3, subtype="TRANSLATION")

    def run(self, context):
        arm, m = _muscle(context, "move point")
        if not m.points:
            raise UserError(f"move point: muscle {m.name!r} has no points; add one with Add Point")
        _, bone = active_bone(context)
        if bone is None:
            raise UserError("move point: make the bone the point sits on the active bone")
        pt = m.points[min(m.active_point, len(m.points) - 1)]
        pt.link_uid = props.ensure_link(bone).uid
        pt.position = _link_point(context, arm, bone, self.location, self.use_cursor)
        drawing.draw(arm)


class SCAN2SIM_OT_remove_muscle_point(_Op, bpy.types.Operator):
    """Remove the active point of the active muscle"""

    bl_idname = "scan2sim.remove_muscle_point"
    bl_label = "Remove Point"

    def run(self, context):
        arm, m = _muscle(context, "remove point")
        if not m.points:
            raise UserError(f"remove point: muscle {m.name!r} has no points")
        i = min(m.active_point, len(m.points) - 1)
        m.points.remove(i)
        m.active_point = max(0, min(i, len(m.points) - 1))
        drawing.draw(arm)


class SCAN2SIM_OT_draw_muscles(_Op, bpy.types.Operator):
    """Draw the rig's muscles as curves through their points and its wrap surfaces"""

    bl_idname = "scan2sim.draw_muscles"
    bl_label = "Draw Muscles"

    def run(self, context):
        drawing.draw(_rig(context, "draw muscles"))


CLASSES = (SCAN2SIM_OT_add_muscle, SCAN2SIM_OT_remove_muscle, SCAN2SIM_OT_add_muscle_point,
           SCAN2SIM_OT_move_muscle_point, SCAN2SIM_OT_remove_muscle_point, SCAN2SIM_OT_draw_muscles)
