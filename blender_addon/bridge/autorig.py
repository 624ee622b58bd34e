"""Auto-rig the user's part meshes: their evaluated world-space copies go to the
mesh pipeline (jobs.auto_rig, through external.py), which returns the rigged
Model; build_scene makes its armature, and the user's own objects are bound to
their bones with keep-transform parenting (matrix_parent_inverse), so neither
their mesh data nor their world placement changes."""

from __future__ import annotations

import tempfile
from pathlib import Path

import mathutils
import numpy as np

from scan2sim.errors import UserError
from scan2sim.exporters.model_json import read_model_json

from ..properties import props
from .external import run_job
from ..adapters.frames import matrix_np
from ..adapters.meshio import evaluated_arrays, transform, write_stl
from ..adapters.scene import bone_parent_matrix, build_scene

AUTO_VOXEL_FRACTION = 0.004
"""Contact tolerance for meshes of unknown voxel size, as a fraction of the selection's extent."""


def world_parts(obs, folder: Path, depsgraph) -> tuple[dict[str, str], float]:
    """Write each object's evaluated mesh in world coordinates; ({name: STL path}, extent)."""
    paths, lo, hi = {}, np.full(3, np.inf), np.full(3, -np.inf)
    for k, ob in enumerate(obs):
        ob_eval = ob.evaluated_get(depsgraph)
        verts, tris = evaluated_arrays(ob_eval)
        world = transform(verts, matrix_np(ob_eval.matrix_world))
        if len(world):
            lo, hi = np.minimum(lo, world.min(0)), np.maximum(hi, world.max(0))
        paths[ob.name] = str(write_stl(folder / f"part{k}.stl", world, tris))
    return paths, float(np.linalg.norm(hi - lo)) if np.isfinite(lo).all() else 1.0


def bind_keep_transform(ob, arm, bone_name: str) -> None:
    """Parent `ob` to a bone without moving it: the parent inverse absorbs the bone's
    rest matrix (the rig is at rest), matrix_basis and the mesh stay as they are."""
    world = matrix_np(ob.matrix_world)
    basis = matrix_np(ob.matrix_basis)
    bone = arm.data.bones[bone_name]
    ob.parent = arm
    ob.parent_type = "BONE"
    ob.parent_bone = bone_name
    ob.matrix_parent_inverse = mathutils.Matrix(
        (np.linalg.inv(bone_parent_matrix(arm, bone)) @ world @ np.linalg.inv(basis)).tolist())


def auto_rig(context, obs, spec: str | None, layout: dict | None = None, voxel: float = 0.0,
             collision: str | None = None):
    """Rig mesh objects `obs` (by a rig spec file, or by `layout` settings) and return the armature."""
    if not obs:
        raise UserError("auto-rig: select the part meshes first")
    names = [ob.name for ob in obs]
    if spec and not Path(spec).is_file():
        raise UserError(f"auto-rig: rig spec {spec} does not exist; pick the YAML file (or leave it blank to rig "
                        "the meshes from their layout)")
    context.view_layer.update()
    depsgraph = context.evaluated_depsgraph_get()
    with tempfile.TemporaryDirectory(prefix="scan2sim-autorig-") as tmp:
        parts, extent = world_parts(obs, Path(tmp), depsgraph)
        known = [ob.scan2sim.voxel_size for ob in obs if ob.scan2sim.voxel_size > 0]
        voxel = voxel or (min(known) if known else AUTO_VOXEL_FRACTION * extent)
        job = {"parts": parts, "spec": str(spec) if spec else None, "layout": layout, "voxel": voxel,
               "collision": collision, "out": str(Path(tmp) / "model")}
        result = run_job("auto_rig", job, "auto-rig")
        model = read_model_json(result["model"])
    missing = sorted(set(lk.name for lk in model.links) - set(names))
    if missing:
        raise UserError(f"auto-rig: the rig names part(s) {', '.join(missing)} that are not selected")
    arm = build_scene(model, context.collection)
    by_link = {props.link_name(b): b for b in arm.data.bones}
    for ob in obs:
        bone = by_link[ob.name]
        bind_keep_transform(ob, arm, bone.name)
        props.ensure_object(ob)
        p = bone.scan2sim
        p.mass_mode = "DENSITY"
        p.density = result["densities"][ob.name]
        p.collision = result["collision"]
    context.view_layer.update()
    return arm
