"""Blender rig -> Model, read-only. Reads the rest pose of the armature and the
evaluated (modifier-applied, depsgraph) copy of every mesh, writes those meshes
in their link's frame to `mesh_dir`, and never changes the user's data: no
transform_apply, no re-parenting, no rotation-mode or selection changes."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np
import trimesh

from scan2sim.exporters.model import (WORLD, Box, Capsule, Collision, Cylinder, Dof, Inertial, Joint, Link, Material,
                                      Mesh, Model, ModelError, Sphere, Visual)
from scan2sim.exporters.transforms import Pose

from . import hulls
from .frames import matrix_np, orthonormal, quat_matrix
from .meshio import evaluated_arrays, transform, write_stl
from .muscle_data import rig_muscles
from ..properties.props import link_name

MESH_TYPES = {"MESH", "CURVE", "SURFACE", "META", "FONT"}


@dataclass
class GatherSettings:
    mesh_dir: Path
    """Folder the evaluated meshes are written to (STL, link frame)."""
    bones: list[str] | None = None
    """Restrict to these bones (None: all)."""


@dataclass
class Part:
    """One object of a link, evaluated, in the link frame."""

    ob_name: str
    role: str
    collision: str
    shape: str
    verts: np.ndarray
    tris: np.ndarray
    pose: Pose = field(default_factory=Pose)
    """Primitive shapes only: the shape's frame in the link frame."""
    size: tuple = (0.0, 0.0, 0.0)
    material: Material | None = None


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "mesh"


def bones_in_order(arm) -> list:
    """Bones parents first, siblings in name order (stable output)."""
    out = []
    stack = sorted((b for b in arm.data.bones if b.parent is None), key=lambda b: b.name, reverse=True)
    while stack:
        b = stack.pop()
        out.append(b)
        stack.extend(sorted(b.children, key=lambda c: c.name, reverse=True))
    return out


def bone_frames(arm_world: np.ndarray, bone) -> tuple[np.ndarray, np.ndarray]:
    """(joint frame, link frame) of a bone in the model (world) frame, rigid 4x4."""
    bm = arm_world @ matrix_np(bone.matrix_local)
    rot = orthonormal(bm[:3, :3])
    p = bone.scan2sim
    joint = np.eye(4)
    joint[:3, :3] = rot @ quat_matrix(tuple(p.joint_rotation))
    joint[:3, 3] = bm[:3, 3]
    link = np.eye(4)
    link[:3, :3] = rot @ quat_matrix(tuple(p.link_rotation))
    # Offsets scale with the armature; a rig's float32 bone matrix is orthonormal only to
    # ~1e-7, which must not leak into the offset (the exporters' chain folding is exact).
    stretch = rot.T @ bm[:3, :3]
    if np.allclose(stretch, np.eye(3), atol=1e-5, rtol=0):
        stretch = np.eye(3)
    link[:3, 3] = rot @ stretch @ np.asarray(p.link_offset, dtype=float) + bm[:3, 3]
    return joint, link


def owning_bone(arm, ob) -> str | None:
    """The bone an object hangs from (directly or through other objects), or None."""
    cur = ob
    while cur.parent is not None and cur.parent != arm:
        cur = cur.parent
    if cur.parent == arm and cur.parent_type == "BONE" and cur.parent_bone in arm.data.bones:
        return cur.parent_bone
    return None


def rig_objects(arm) -> dict[str, list]:
    """Geometry objects of the rig by bone name (objects marked Ignore left out)."""
    out: dict[str, list] = {}
    for ob in arm.children_recursive:
        if ob.type not in MESH_TYPES or ob.scan2sim.role == "IGNORE":
            continue
        bone = owning_bone(arm, ob)
        if bone is not None:
            out.setdefault(bone, []).append(ob)
    for obs in out.values():
        obs.sort(key=lambda o: o.name)
    return out


def rest_world(arm, arm_eval, bone, ob_eval) -> np.ndarray:
    """The object's world matrix with the rig at its rest pose (the zero pose),
    whatever the current pose: undo the bone's pose matrix, keep everything else."""
    aw = matrix_np(arm_eval.matrix_world)
    pose = matrix_np(arm_eval.pose.bones[bone.name].matrix)
    rest = matrix_np(bone.matrix_local)
    return aw @ rest @ np.linalg.inv(pose) @ np.linalg.inv(aw) @ matrix_np(ob_eval.matrix_world)


def evaluated_part(ob, ob_eval, to_link: np.ndarray) -> Part:
    p = ob.scan2sim
    verts, tris = evaluated_arrays(ob_eval)
    mat = ob.active_material
    material = (Material(mat.get("scan2sim_name", mat.name), tuple(float(c) for c in mat.diffuse_color))
                if mat is not None else None)
    part = Part(ob.name, p.role, p.collision, p.shape, transform(verts, to_link), tris, material=material)
    if p.shape != "MESH":
        scale = np.linalg.norm(to_link[:3, :3], axis=0)
        part.pose = Pose.from_matrix(np.block([[orthonormal(to_link[:3, :3]), to_link[:3, 3:4]],
                                               [np.zeros((1, 3)), np.ones((1, 1))]]))
        s = np.asarray(p.size, dtype=float)
        part.size = {"BOX": tuple(s * scale), "SPHERE": (s[0] * scale.max(), 0.0, 0.0),
                     "CYLINDER": (s[0] * max(scale[0], scale[1]), s[1] * scale[2], 0.0),
                     "CAPSULE": (s[0] * max(scale[0], scale[1]), s[1] * scale[2], 0.0)}[p.shape]
    return part


def _primitive(part: Part):
    s = part.size
    return {"BOX": lambda: Box(tuple(s)), "SPHERE": lambda: Sphere(s[0]),
            "CYLINDER": lambda: Cylinder(s[0], s[1]), "CAPSULE": lambda: Capsule(s[0], s[1])}[part.shape]()


def _fitted(kind: str, verts: np.ndarray):
    """A primitive fitted to points: (geometry, pose in the link frame)."""
    centre = 0.5 * (verts.max(0) + verts.min(0))
    cov = np.cov((verts - verts.mean(0)).T) if len(verts) > 3 else np.eye(3)
    _, vecs = np.linalg.eigh(cov)
    rot = vecs[:, ::-1].copy()
    if np.linalg.det(rot) < 0:
        rot[:, 2] *= -1
    local = (verts - centre) @ rot
    lo, hi = local.min(0), local.max(0)
    centre = centre + rot @ (0.5 * (lo + hi))
    size = hi - lo
    if kind == "SPHERE":
        return Sphere(float(np.linalg.norm(verts - centre, axis=1).max())), Pose(tuple(centre))
    if kind == "BOX":
        return Box(tuple(float(v) for v in np.maximum(size, 1e-12))), Pose.from_matrix(_frame(rot, centre))
    # Capsule along the longest principal axis (first column): local z must be that axis.
    zrot = np.column_stack([rot[:, 1], rot[:, 2], rot[:, 0]])
    radius = float(max(size[1], size[2]) / 2)
    return Capsule(radius, float(max(size[0] - 2 * radius, 0.0))), Pose.from_matrix(_frame(zrot, centre))


def _frame(rot, centre) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rot
    m[:3, 3] = centre
    return m


def _inertial(bone, parts: list[Part], name: str) -> Inertial | None:
    p = bone.scan2sim
    if p.mass_mode == "EXPLICIT":
        return Inertial(float(p.mass), tuple(float(v) for v in p.com), tuple(float(v) for v in p.inertia))
    body = [q for q in parts if q.role in ("BOTH", "VISUAL")] or [q for q in parts if q.role == "COLLISION"]
    if not body:
        return None
    verts, tris, base = [], [], 0
    for q in body:
        verts.append(q.verts)
        tris.append(q.tris + base)
        base += len(q.verts)
    tm = trimesh.Trimesh(np.concatenate(verts), np.concatenate(tris), process=False)
    tm.density = p.density if p.mass_mode == "DENSITY" else 1.0
    mass = float(tm.mass)
    if not (np.isfinite(mass) and mass > 0):
        raise ModelError([(f"bone {bone.name!r}", f"the meshes of link {name!r} enclose no volume "
                                                  "(not closed, or inside out); repair them, or give an explicit inertial")])
    inertial = Inertial.from_tensor(mass, tm.center_mass, tm.moment_inertia)
    if p.mass_mode == "MASS":
        k = p.mass / mass
        inertial = Inertial(p.mass, inertial.com, tuple(v * k for v in inertial.inertia))
    return inertial


def _collision_name(ob_name: str) -> str:
    return ob_name[:-len("_visual")] + "_collision" if ob_name.endswith("_visual") else ob_name + "_collision"


def _geometry_items(bone, name: str, parts: list[Part], mesh_dir: Path):
    link_p = bone.scan2sim
    visuals, collisions = [], []
    friction = float(link_p.friction) if link_p.use_friction else None
    for q in parts:
        if q.shape != "MESH":
            geom, pose = _primitive(q), q.pose
        else:
            path = mesh_dir / f"{_safe(name)}__{_safe(q.ob_name)}.stl"
            write_stl(path, q.verts, q.tris)
            geom, pose = Mesh(str(path.resolve())), Pose()
        if q.role in ("BOTH", "VISUAL"):
            visuals.append(Visual(q.ob_name, geom, pose, q.material))
        if q.role not in ("BOTH", "COLLISION"):
            continue
        kind = q.collision if q.collision != "INHERIT" else ("MESH" if q.role == "COLLISION" else link_p.collision)
        cname = _collision_name(q.ob_name) if q.role == "BOTH" else q.ob_name
        if kind == "NONE":
            continue
        if kind == "MESH":
            collisions.append(Collision(cname, geom, pose, friction))
        elif kind in ("HULL", "DECOMPOSITION"):
            pieces = hulls.convex_hull_parts(q.verts, q.tris, split=kind == "DECOMPOSITION")
            for k, (hv, ht) in enumerate(pieces):
                suffix = f"_hull{k}" if len(pieces) > 1 else "_hull"
                path = mesh_dir / f"{_safe(name)}__{_safe(q.ob_name)}{suffix}.stl"
                write_stl(path, hv, ht)
                collisions.append(Collision(cname + (f"_{k}" if len(pieces) > 1 else ""), Mesh(str(path.resolve())),
                                            Pose(), friction))
        else:
            geom_f, pose_f = _fitted(kind, q.verts)
            collisions.append(Collision(cname, geom_f, pose_f, friction))
    return visuals, collisions


def _dofs(bone, joint_name: str) -> list[Dof]:
    out = []
    for i, d in enumerate(bone.scan2sim.dofs):
        out.append(Dof(d.name or f"{joint_name}_{i}", d.type, tuple(float(a) for a in d.axis),
                       float(d.lower) if d.limited else None, float(d.upper) if d.limited else None,
                       float(d.effort) if d.use_effort else None, float(d.velocity) if d.use_velocity else None,
                       float(d.damping), float(d.stiffness), float(d.spring_reference), float(d.armature),
                       float(d.friction)))
    return out


def gather_model(arm, settings: GatherSettings, depsgraph=None) -> Model:
    """The Model an armature describes, at its rest pose; meshes written to settings.mesh_dir."""
    if arm is None or arm.type != "ARMATURE":
        raise ModelError("select the rig (an armature object) to export")
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    mesh_dir = Path(settings.mesh_dir)
    mesh_dir.mkdir(parents=True, exist_ok=True)
    arm_eval = arm.evaluated_get(depsgraph)
    aw = matrix_np(arm_eval.matrix_world)
    objects = rig_objects(arm)
    rig = arm.scan2sim_rig
    bones = bones_in_order(arm)
    if settings.bones is not None:
        bones = [b for b in bones if b.name in settings.bones]
    links, joints = [], []
    for bone in bones:
        name = link_name(bone)
        joint_m, link_m = bone_frames(aw, bone)
        to_link = np.linalg.inv(link_m)
        parts = [evaluated_part(ob, ob.evaluated_get(depsgraph),
                                to_link @ rest_world(arm, arm_eval, bone, ob.evaluated_get(depsgraph)))
                 for ob in objects.get(bone.name, [])]
        visuals, collisions = _geometry_items(bone, name, parts, mesh_dir)
        links.append(Link(name, Pose.from_matrix(link_m), _inertial(bone, parts, name), visuals, collisions))
        p = bone.scan2sim
        parent = p.parent_link or (link_name(bone.parent) if bone.parent is not None else None)
        if parent is None and not p.dofs and rig.base == "FREE":
            continue
        jname = p.joint_name or (p.dofs[0].name if len(p.dofs) == 1 and p.dofs[0].name else f"joint_{name}")
        joints.append(Joint(jname, parent or WORLD, name, _dofs(bone, jname), Pose.from_matrix(to_link @ joint_m)))
    uid_to_link = {b.scan2sim.uid: link_name(b) for b in arm.data.bones if b.scan2sim.uid}
    muscles, wraps = rig_muscles(rig, uid_to_link)
    meta = {"generator": "scan2sim.blender_addon", "blender": bpy.app.version_string,
            "source": bpy.data.filepath or "<unsaved>", "rig": arm.name}
    return Model(rig.model_name or arm.name, links, joints, muscles, meta, wraps)
