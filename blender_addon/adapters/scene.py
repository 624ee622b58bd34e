"""Model -> Blender objects: an armature with one bone per link (bone head at the
link's joint frame), the link's meshes parented to its bone, scan2sim properties
filled in, limits shown as constraints. No UI needed: works from the `bpy`
module and `blender --background` (the render job reuses it)."""

from __future__ import annotations

import json

import bpy
import mathutils
import numpy as np
import trimesh

from scan2sim.exporters.model import WORLD, Box, Capsule, Cylinder, Mesh, Model, Sphere

from ..properties import props
from .frames import best_bone_rotation, matrix_np
from .limits import sync_limits
from .muscle_data import fill_rig_muscles
from .meshio import load_mesh_file, new_mesh_data

MIN_BONE_FRACTION = 0.02
"""Shortest bone as a fraction of the model's extent (Blender drops bones under 1e-6)."""


def _joint_frames(model: Model) -> dict[str, np.ndarray]:
    out = {}
    for lk in model.links:
        j = model.parent_joint(lk.name)
        out[lk.name] = (lk.pose @ j.pose).matrix if j is not None else lk.pose.matrix
    return out


def _bone_layout(model: Model, frames: dict[str, np.ndarray]):
    """For each link: (bone rest matrix in the model frame, bone length)."""
    extent = model.extent()
    min_len = max(extent * MIN_BONE_FRACTION, 1e-5)
    layout = {}
    for lk in model.topological_links():
        origin = frames[lk.name][:3, 3]
        offsets = [frames[j.child][:3, 3] - origin for j in model.child_joints(lk.name) if j.child in frames]
        offsets = [o for o in offsets if np.linalg.norm(o) > 1e-12]
        pj = model.parent_joint(lk.name)
        if offsets:
            direction = np.mean(offsets, axis=0)
            length = float(np.linalg.norm(direction)) or max(float(np.linalg.norm(o)) for o in offsets)
        elif pj is not None and pj.parent in layout:
            direction = origin - frames[pj.parent][:3, 3]
            length = 0.6 * layout[pj.parent][1]
        else:
            direction, length = None, min_len * 5
        rot = frames[lk.name][:3, :3]
        perm = best_bone_rotation(rot, direction)
        m = np.eye(4)
        m[:3, :3] = rot @ perm
        m[:3, 3] = origin
        layout[lk.name] = (m, max(length, min_len))
    return layout


def _primitive_mesh(g) -> tuple[np.ndarray, np.ndarray, str, tuple]:
    """Display mesh for a primitive, the shape name and size stored on the object."""
    if isinstance(g, Box):
        tm = trimesh.creation.box(extents=g.size)
        return tm.vertices, tm.faces, "BOX", tuple(g.size)
    # Built at unit size and scaled: trimesh welds vertices closer than 1e-8.
    if isinstance(g, Sphere):
        tm = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        return tm.vertices * g.radius, tm.faces, "SPHERE", (g.radius, 0.0, 0.0)
    if isinstance(g, Cylinder):
        tm = trimesh.creation.cylinder(radius=1.0, height=g.length / g.radius, sections=24)
        return tm.vertices * g.radius, tm.faces, "CYLINDER", (g.radius, g.length, 0.0)
    if isinstance(g, Capsule):
        tm = trimesh.creation.capsule(height=g.length / g.radius, radius=1.0, count=[16, 16])
        return tm.vertices * g.radius, tm.faces, "CAPSULE", (g.radius, g.length, 0.0)
    raise TypeError(f"unknown geometry {g!r}")


def _same_geometry(a, b) -> bool:
    if type(a.geometry) is not type(b.geometry):
        return False
    return a.geometry == b.geometry and np.allclose(a.pose.matrix, b.pose.matrix, atol=1e-12, rtol=0)


class _Builder:
    def __init__(self, model: Model, collection, name: str | None):
        self.model = model
        self.collection = collection
        self.name = name or model.name
        self.mesh_cache: dict = {}
        self.materials: dict = {}

    def mesh_data(self, g, label: str):
        if isinstance(g, Mesh):
            key = ("mesh", g.path, tuple(g.scale))
            if key not in self.mesh_cache:
                verts, tris = load_mesh_file(g.path, g.scale)
                self.mesh_cache[key] = (new_mesh_data(label, verts, tris), "MESH", (0.0, 0.0, 0.0))
            return self.mesh_cache[key]
        verts, tris, shape, size = _primitive_mesh(g)
        return new_mesh_data(label, verts, tris), shape, size

    def material(self, mat):
        key = (mat.name, tuple(mat.rgba))
        if key not in self.materials:
            m = bpy.data.materials.new(mat.name)
            m.diffuse_color = tuple(mat.rgba)
            m["scan2sim_name"] = mat.name
            self.materials[key] = m
        return self.materials[key]

    def add_object(self, arm, bone, label, item, world: np.ndarray, role: str):
        data, shape, size = self.mesh_data(item.geometry, label)
        ob = bpy.data.objects.new(label, data)
        self.collection.objects.link(ob)
        p = props.ensure_object(ob)
        p.role = role
        p.shape = shape
        p.size = size
        if role == "COLLISION":
            ob.display_type = "WIRE"
        material = getattr(item, "material", None)
        if material is not None:
            # Object-linked slot: mesh data shared by several objects keeps one material each.
            if not ob.data.materials:
                ob.data.materials.append(None)
            ob.material_slots[0].link = "OBJECT"
            ob.material_slots[0].material = self.material(material)
        ob.parent = arm
        ob.parent_type = "BONE"
        ob.parent_bone = bone.name
        ob.matrix_parent_inverse = mathutils.Matrix.Identity(4)
        ob.matrix_basis = mathutils.Matrix((np.linalg.inv(bone_parent_matrix(arm, bone)) @ world).tolist())
        return ob


def bone_parent_matrix(arm, bone) -> np.ndarray:
    """World matrix a bone-parented child hangs from at the rest pose: the bone's tail."""
    tail = np.eye(4)
    tail[1, 3] = bone.length
    return matrix_np(arm.matrix_world) @ matrix_np(bone.matrix_local) @ tail


def _enter_edit_mode(arm):
    view_layer = bpy.context.view_layer
    if bpy.context.object is not None and bpy.context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")


_BUILT = ("objects", "meshes", "materials", "armatures")
"""What building a rig adds to bpy.data, and what a failed build takes away again."""


def build_scene(model: Model, collection=None, name: str | None = None) -> bpy.types.Object:
    """Create the rig of `model` in `collection` (default: the scene's) and return the
    armature object. All or nothing: when building fails part way (a mesh file that cannot
    be read), everything it added is removed and the error raised, the scene as it was."""
    before = {kind: {id_.as_pointer() for id_ in getattr(bpy.data, kind)} for kind in _BUILT}
    active_before = bpy.context.view_layer.objects.active
    try:
        return _build_scene(model, collection, name)
    except BaseException:
        _remove_added(before)
        if active_before is not None and active_before.name in bpy.context.view_layer.objects:
            bpy.context.view_layer.objects.active = active_before
        raise


def _remove_added(before: dict[str, set[int]]) -> None:
    if bpy.context.object is not None and bpy.context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    for kind in _BUILT:  # objects first: their data is then free to go
        data = getattr(bpy.data, kind)
        for id_ in [i for i in data if i.as_pointer() not in before[kind]]:
            data.remove(id_)


def _build_scene(model: Model, collection, name: str | None) -> bpy.types.Object:
    collection = collection or bpy.context.scene.collection
    b = _Builder(model, collection, name)
    frames = _joint_frames(model)
    layout = _bone_layout(model, frames)
    arm_data = bpy.data.armatures.new(b.name)
    arm = bpy.data.objects.new(b.name, arm_data)
    collection.objects.link(arm)
    arm.show_in_front = True
    bone_names: dict[str, str] = {}
    active_before = bpy.context.view_layer.objects.active
    _enter_edit_mode(arm)
    try:
        for lk in model.topological_links():
            m, length = layout[lk.name]
            eb = arm_data.edit_bones.new(lk.name[:63])
            eb.head = (0.0, 0.0, 0.0)
            eb.tail = (0.0, length, 0.0)
            eb.matrix = mathutils.Matrix(m.tolist())
            j = model.parent_joint(lk.name)
            if j is not None and j.parent != WORLD:
                eb.parent = arm_data.edit_bones[bone_names[j.parent]]
                eb.use_connect = False
            bone_names[lk.name] = eb.name
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    rig = arm.scan2sim_rig
    rig.uid = props.new_uid()
    rig.model_name = model.name
    rig.meta_json = json.dumps(model.meta, default=str)
    wj = model.world_joint
    rig.base = "FIXED" if wj is not None and wj.is_fixed else "FREE"
    uids = {}
    for lk in model.links:
        bone = arm_data.bones[bone_names[lk.name]]
        p = props.ensure_link(bone)
        p.link_name = lk.name
        uids[lk.name] = p.uid
        bone_m = matrix_np(bone.matrix_local)
        joint_m = frames[lk.name]
        joint_in_bone = np.linalg.inv(bone_m) @ joint_m
        link_in_bone = np.linalg.inv(bone_m) @ lk.pose.matrix
        p.joint_rotation = mathutils.Matrix(joint_in_bone[:3, :3].tolist()).to_quaternion()
        p.link_offset = link_in_bone[:3, 3]
        p.link_rotation = mathutils.Matrix(link_in_bone[:3, :3].tolist()).to_quaternion()
        if lk.inertial is not None:
            p.mass_mode = "EXPLICIT"
            p.mass = lk.inertial.mass
            p.com = lk.inertial.com
            p.inertia = lk.inertial.inertia
        frictions = [c.friction for c in lk.collisions if c.friction is not None]
        if frictions:
            p.use_friction = True
            p.friction = frictions[0]
        p.collision = "MESH" if lk.collisions else "NONE"
        j = model.parent_joint(lk.name)
        if j is not None:
            p.joint_name = j.name
            for d in j.dofs:
                _fill_dof(p.dofs.add(), d)
        _add_geometry(b, arm, bone, lk)
    fill_rig_muscles(rig, model, uids)
    for name in bone_names.values():
        sync_limits(arm, name)
    if active_before is not None and active_before.name in bpy.context.view_layer.objects:
        bpy.context.view_layer.objects.active = active_before
    return arm


def _fill_dof(p, d) -> None:
    p.name = d.name
    p.type = d.type
    p.axis = d.axis
    p.limited = d.limited
    if d.limited:
        p.lower, p.upper = d.lower, d.upper
    p.use_effort = d.effort is not None
    p.effort = d.effort or 0.0
    p.use_velocity = d.velocity is not None
    p.velocity = d.velocity or 0.0
    for attr in ("damping", "stiffness", "spring_reference", "armature", "friction"):
        setattr(p, attr, getattr(d, attr))


def _add_geometry(b: _Builder, arm, bone, lk) -> None:
    pose = lk.pose.matrix
    unmatched = list(lk.collisions)
    for v in lk.visuals:
        twin = next((c for c in unmatched if _same_geometry(v, c)), None)
        if twin is not None:
            unmatched.remove(twin)
        b.add_object(arm, bone, v.name, v, pose @ v.pose.matrix, "BOTH" if twin is not None else "VISUAL")
    for c in unmatched:
        b.add_object(arm, bone, c.name, c, pose @ c.pose.matrix, "COLLISION")
