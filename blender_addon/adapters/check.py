"""The lint list: what stops a rig from exporting (errors) and what looks wrong
(warnings), each tied to the object or bone to jump to. Read-only."""

from __future__ import annotations

import re
import tempfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from scan2sim.exporters.checks import model_problems
from scan2sim.exporters.model import ModelError
from scan2sim.names import other_side

from .frames import matrix_np
from .gather import MESH_TYPES, GatherSettings, bone_frames, bones_in_order, gather_model, owning_bone, rig_objects
from .meshio import evaluated_arrays, is_watertight
from ..properties.props import link_name

SYMMETRY_TOLERANCE = 0.02
"""Mirror mismatch allowed, as a fraction of the rig's size."""


@dataclass
class Issue:
    severity: str  # "ERROR" | "WARNING"
    message: str
    object_name: str = ""
    bone_name: str = ""


def mirror_pairs(arm) -> list[tuple]:
    by_link = {link_name(b): b for b in arm.data.bones}
    pairs, seen = [], set()
    for name, b in by_link.items():
        other = other_side(name)
        if other and other in by_link and other not in seen and name != other:
            pairs.append((b, by_link[other]))
            seen.update((name, other))
    return pairs


def _symmetry(arm, aw) -> list[Issue]:
    pairs = mirror_pairs(arm)
    if not pairs:
        return []
    heads = np.array([bone_frames(aw, b)[0][:3, 3] for b in arm.data.bones])
    size = float(np.linalg.norm(heads.max(0) - heads.min(0))) or 1.0
    centre = 0.5 * (heads.max(0) + heads.min(0))
    pos = [(bone_frames(aw, a)[0][:3, 3] - centre, bone_frames(aw, b)[0][:3, 3] - centre) for a, b in pairs]
    # The mirror plane is the one through the rig's centre that explains the pairs best.
    errs = []
    for axis in range(3):
        flip = np.ones(3)
        flip[axis] = -1
        errs.append([float(np.linalg.norm(pa * flip - pb)) for pa, pb in pos])
    axis = int(np.argmin([sum(e) for e in errs]))
    out = []
    for (a, b), err in zip(pairs, errs[axis]):
        pa, pb = a.scan2sim, b.scan2sim
        where = f"{link_name(a)} / {link_name(b)}"
        if err > SYMMETRY_TOLERANCE * size:
            out.append(Issue("WARNING", f"symmetry: {where} joints are {err:.3g} apart from mirror images "
                                        f"(across the {'XYZ'[axis]} plane)", bone_name=a.name))
        if len(pa.dofs) != len(pb.dofs):
            out.append(Issue("WARNING", f"symmetry: {where} have {len(pa.dofs)} and {len(pb.dofs)} DoFs; "
                                        "use Mirror to copy one side", bone_name=a.name))
        if pa.mass_mode != pb.mass_mode or (pa.mass_mode != "DENSITY" and
                                            not np.isclose(pa.mass, pb.mass, rtol=0.05, atol=0)):
            out.append(Issue("WARNING", f"symmetry: {where} masses differ ({pa.mass_mode} {pa.mass:.4g} vs "
                                        f"{pb.mass_mode} {pb.mass:.4g})", bone_name=a.name))
    return out


def _cycles(arm) -> list[Issue]:
    """Parent overrides can point back down the tree; Blender's own parenting cannot loop."""
    names = Counter(link_name(b) for b in arm.data.bones)
    parent = {}
    out = []
    for b in arm.data.bones:
        p = b.scan2sim.parent_link or (link_name(b.parent) if b.parent else None)
        if b.scan2sim.parent_link and b.scan2sim.parent_link not in names:
            out.append(Issue("ERROR", f"bone {b.name!r}: parent link {b.scan2sim.parent_link!r} does not exist; "
                                      "clear the parent override or name an existing link", bone_name=b.name))
        if p is not None:
            parent[link_name(b)] = p
    by_link = {link_name(b): b for b in arm.data.bones}
    reported = set()
    for start in parent:
        path, cur = [start], start
        while cur in parent:
            cur = parent[cur]
            if cur in path:
                cycle = path[path.index(cur):]
                key = frozenset(cycle)
                if key not in reported:
                    reported.add(key)
                    out.append(Issue("ERROR", "cyclic parenting: " + " -> ".join(cycle + [cur]) +
                                     "; clear a parent override to break the loop", bone_name=by_link[cur].name))
                break
            path.append(cur)
    return out


def check_rig(arm, depsgraph=None) -> list[Issue]:
    """Every issue of one rig, errors first."""
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    aw = matrix_np(arm.evaluated_get(depsgraph).matrix_world)
    out: list[Issue] = []
    names = Counter(link_name(b) for b in arm.data.bones)
    for name, n in names.items():
        if n > 1:
            bones = [b.name for b in arm.data.bones if link_name(b) == name]
            out.append(Issue("ERROR", f"two links with one name: {name!r} is the link name of bones "
                                      f"{', '.join(bones)}; give each a unique link name", bone_name=bones[1]))
    out += _cycles(arm)
    objects = rig_objects(arm)
    heads = np.array([(aw @ matrix_np(b.matrix_local))[:3, 3] for b in arm.data.bones]) if arm.data.bones else np.zeros((1, 3))
    size = float(np.linalg.norm(heads.max(0) - heads.min(0))) or 1.0
    for b in bones_in_order(arm):
        p = b.scan2sim
        world_len = float(np.linalg.norm((aw[:3, :3] @ matrix_np(b.matrix_local)[:3, :3])[:, 1])) * b.length
        if world_len <= 1e-6 * size:
            out.append(Issue("ERROR", f"zero-length bone {b.name!r}: its frame is undefined; lengthen it "
                                      "or fix the armature's scale", bone_name=b.name))
        for d in p.dofs:
            if d.limited and d.lower > d.upper:
                out.append(Issue("ERROR", f"limits out of order: DoF {d.name!r} of {b.name!r} has lower "
                                          f"{d.lower:.4g} > upper {d.upper:.4g}; swap them", bone_name=b.name))
            if np.linalg.norm(d.axis) == 0:
                out.append(Issue("ERROR", f"DoF {d.name!r} of {b.name!r} has a zero axis", bone_name=b.name))
        obs = objects.get(b.name, [])
        if p.mass_mode in ("MASS", "EXPLICIT") and not p.mass > 0:
            out.append(Issue("ERROR", f"missing mass: link {link_name(b)!r} ({p.mass_mode.lower()}) has mass "
                                      f"{p.mass:.4g}; set a mass > 0", bone_name=b.name))
        if p.mass_mode == "DENSITY" and not p.density > 0:
            out.append(Issue("ERROR", f"missing mass: link {link_name(b)!r} has density {p.density:.4g}; "
                                      "set a density > 0", bone_name=b.name))
        if not obs:
            if p.mass_mode == "EXPLICIT":
                out.append(Issue("WARNING", f"bone {b.name!r} has no mesh: link {link_name(b)!r} is invisible and "
                                            "does not collide", bone_name=b.name))
            else:
                out.append(Issue("ERROR", f"bone {b.name!r} has no mesh, so link {link_name(b)!r} has no mass; "
                                          "parent a mesh to the bone or give an explicit inertial", bone_name=b.name))
        for ob in obs:
            if ob.scan2sim.shape != "MESH":
                continue
            ob_eval = ob.evaluated_get(depsgraph)
            _, tris = evaluated_arrays(ob_eval)
            if not is_watertight(tris):
                used_for_mass = p.mass_mode != "EXPLICIT" and ob.scan2sim.role != "COLLISION"
                out.append(Issue("ERROR" if used_for_mass else "WARNING",
                                 f"non-watertight mesh {ob.name!r} (link {link_name(b)!r})" +
                                 ("; its volume and inertia are wrong: repair it, or give an explicit inertial"
                                  if used_for_mass else "; collisions with it may be unreliable"),
                                 object_name=ob.name, bone_name=b.name))
    for ob in arm.children:
        if ob.type in MESH_TYPES and ob.scan2sim.role != "IGNORE" and owning_bone(arm, ob) is None:
            out.append(Issue("WARNING", f"unparented mesh {ob.name!r}: it hangs from the armature, not a bone; "
                                        "parent it to a bone (Ctrl+P > Bone)", object_name=ob.name))
    out += _symmetry(arm, aw)
    if not any(i.severity == "ERROR" for i in out):
        out += _model_issues(arm, depsgraph)
    return sorted(out, key=lambda i: i.severity != "ERROR")


def _model_issues(arm, depsgraph) -> list[Issue]:
    """What the exporters' checks say about the gathered Model, mapped back to bones."""
    bones = bones_in_order(arm)
    with tempfile.TemporaryDirectory(prefix="scan2sim_check_") as tmp:
        try:
            model = gather_model(arm, GatherSettings(Path(tmp)), depsgraph)
        except ModelError as e:
            return [Issue("ERROR", m if not w else f"{w}: {m}") for w, m in e.problems]
        out = []
        for where, message in model_problems(model, check_files=False):
            m = re.match(r"links\[(\d+)\]", where)
            bone = bones[int(m.group(1))].name if m and int(m.group(1)) < len(bones) else ""
            out.append(Issue("ERROR", f"{where}: {message}", bone_name=bone))
        return out


def scene_issues(scene, rigs) -> list[Issue]:
    """Meshes in the scene that belong to no rig."""
    owned = set()
    for arm in rigs:
        for obs in rig_objects(arm).values():
            owned.update(o.name for o in obs)
        owned.update(o.name for o in arm.children_recursive)
    return [Issue("WARNING", f"unparented mesh {ob.name!r}: not part of any rig; parent it to a bone or set its "
                             "role to Ignore", object_name=ob.name)
            for ob in scene.objects
            if ob.type in MESH_TYPES and ob.name not in owned and ob.scan2sim.role != "IGNORE"]


def check_scene(scene, arm=None, depsgraph=None) -> list[Issue]:
    rigs = [arm] if arm is not None else [o for o in scene.objects if o.type == "ARMATURE"]
    out = []
    for a in rigs:
        out += check_rig(a, depsgraph)
    out += scene_issues(scene, rigs)
    if not rigs:
        out.append(Issue("ERROR", "no rig: import a model or build an armature first"))
    return sorted(out, key=lambda i: i.severity != "ERROR")
