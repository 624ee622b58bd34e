"""Muscles and wrap surfaces drawn on a rig: each muscle a curve through its path points
(a bevelled poly spline, each point hooked to its bone, so the curve follows the rig
as it is posed or replayed), each wrap surface a mesh on its bone. What is drawn is
display only: it is marked, left out of the model, and drawn again from the rig's
muscle data after every edit."""

from __future__ import annotations

import bpy
import mathutils
import numpy as np
import trimesh

from scan2sim.errors import UserError
from scan2sim.exporters.model import WORLD

from ..properties import props
from .frames import matrix_np
from .gather import bone_frames
from .meshio import new_mesh_data
from .muscle_data import rig_muscles

DISPLAY = "scan2sim_display"
"""Custom property of a drawn object: 'muscle' or 'wrap'."""
NAME = "scan2sim_name"
"""Custom property: the muscle or wrap surface it draws."""
MUSCLE_RGBA = (0.75, 0.12, 0.12, 1.0)
WRAP_RGBA = (0.55, 0.6, 0.75, 0.35)
THICKNESS = 0.004
"""Drawn muscle radius, as a fraction of the rig's size."""


def bones_by_uid(arm) -> dict:
    return {b.scan2sim.uid: b for b in arm.data.bones if b.scan2sim.uid}


def rig_size(arm) -> float:
    heads = np.array([matrix_np(b.matrix_local)[:3, 3] for b in arm.data.bones] or [[0.0, 0.0, 0.0]])
    tails = np.array([tuple(b.tail_local) for b in arm.data.bones] or [[0.0, 0.0, 0.0]])
    pts = np.vstack([heads, tails])
    return float(np.ptp(pts, axis=0).max()) or 1.0


def drawn(arm, kind: str | None = None) -> list:
    return [ob for ob in arm.children if ob.get(DISPLAY) and (kind is None or ob.get(DISPLAY) == kind)]


def clear(arm) -> None:
    for ob in drawn(arm):
        data = ob.data
        bpy.data.objects.remove(ob, do_unlink=True)
        if data is not None and data.users == 0:
            (bpy.data.curves if isinstance(data, bpy.types.Curve) else bpy.data.meshes).remove(data)


def _material(name: str, rgba) -> bpy.types.Material:
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    mat.diffuse_color = rgba
    return mat


def link_rest_frame(bone) -> np.ndarray:
    """The link frame of a bone in the armature's space, at rest."""
    return bone_frames(np.eye(4), bone)[1]


def rest_from_posed(arm, bone, world_point) -> np.ndarray:
    """A world point on a posed bone, carried back to where it sits with the rig at rest
    (armature space)."""
    aw = matrix_np(arm.matrix_world)
    pose = matrix_np(arm.pose.bones[bone.name].matrix)
    rest = matrix_np(bone.matrix_local)
    p = np.append(np.asarray(world_point, dtype=float), 1.0)
    return (rest @ np.linalg.inv(pose) @ np.linalg.inv(aw) @ p)[:3]


def draw(arm) -> list:
    """Draw the rig's muscles and wrap surfaces anew; returns the drawn objects."""
    clear(arm)
    bones = bones_by_uid(arm)
    uid_to_link = {uid: props.link_name(b) for uid, b in bones.items()}
    link_to_bone = {props.link_name(b): b for b in bones.values()}
    muscles, wraps = rig_muscles(arm.scan2sim_rig, uid_to_link)
    radius = THICKNESS * rig_size(arm)
    out = []
    collection = arm.users_collection[0] if arm.users_collection else bpy.context.scene.collection
    for mu in muscles:
        cu = bpy.data.curves.new(f"{arm.name}.muscle.{mu.name}", "CURVE")
        cu.dimensions = "3D"
        cu.bevel_depth = radius
        cu.bevel_resolution = 2
        spline = cu.splines.new("POLY")
        spline.points.add(max(len(mu.points) - 1, 0))
        hooks = []
        for k, pt in enumerate(mu.points):
            bone = link_to_bone.get(pt.link)
            if pt.link != WORLD and bone is None:
                raise UserError(f"muscle {mu.name!r}: point {k + 1} is on a bone the rig no longer has; "
                                "move it to a bone with Move Point")
            frame = link_rest_frame(bone) if bone is not None else np.eye(4)
            p = frame @ np.append(np.asarray(pt.position, dtype=float), 1.0)
            spline.points[k].co = (*p[:3], 1.0)
            if bone is not None:
                hooks.append((k, bone))
        cu.materials.append(_material("scan2sim muscle", MUSCLE_RGBA))
        ob = bpy.data.objects.new(cu.name, cu)
        collection.objects.link(ob)
        ob.parent = arm
        ob.matrix_parent_inverse = mathutils.Matrix.Identity(4)
        ob[DISPLAY], ob[NAME] = "muscle", mu.name
        props.ensure_object(ob).role = "IGNORE"
        for k, bone in hooks:
            h = ob.modifiers.new(f"point {k + 1}", "HOOK")
            h.object, h.subtarget = arm, bone.name
            # Bound at rest: the point follows the bone's pose relative to its rest.
            h.matrix_inverse = bone.matrix_local.inverted()
            h.vertex_indices_set([k])
        out.append(ob)
    for w in wraps:
        bone = link_to_bone.get(w.link)
        if bone is None:
            continue
        mesh = _wrap_mesh(w)
        me = new_mesh_data(f"{arm.name}.wrap.{w.name}", mesh.vertices, mesh.faces)
        me.materials.append(_material("scan2sim wrap surface", WRAP_RGBA))
        ob = bpy.data.objects.new(me.name, me)
        collection.objects.link(ob)
        ob.parent, ob.parent_type, ob.parent_bone = arm, "BONE", bone.name
        # Bound at rest, whatever the current pose: a bone child hangs from the bone's tail.
        tail = matrix_np(bone.matrix_local) @ _translation(0.0, bone.length, 0.0)
        ob.matrix_parent_inverse = mathutils.Matrix.Identity(4)
        ob.matrix_basis = mathutils.Matrix((np.linalg.inv(tail) @ link_rest_frame(bone) @ w.pose.matrix).tolist())
        ob[DISPLAY], ob[NAME] = "wrap", w.name
        ob.display_type = "WIRE"
        props.ensure_object(ob).role = "IGNORE"
        out.append(ob)
    return out


def _translation(x: float, y: float, z: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def _wrap_mesh(w) -> trimesh.Trimesh:
    d = w.dimensions
    if w.shape == "sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=d[0])
    if w.shape == "cylinder":
        return trimesh.creation.cylinder(radius=d[0], height=d[1], sections=24)
    if w.shape == "ellipsoid":
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.apply_scale(d[:3])
        return m
    # torus about local z, as OpenSim's: the tube's radius (inner) round a circle of the outer radius
    return trimesh.creation.torus(major_radius=d[1], minor_radius=d[0])
