"""bpy.ops.scan2sim.*: thin operators over the scene/gather/check/export
functions. Every one is undoable and reports bad input as one sentence."""

from __future__ import annotations

from pathlib import Path

import bpy
import mathutils
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty, StringProperty

from scan2sim.errors import UserError
from scan2sim.names import is_left, other_side

from ..properties import props
from ..adapters.check import check_scene, mirror_pairs
from ..adapters.frames import matrix_np, quat_matrix
from ..adapters.gather import bone_frames, rig_objects
from ..adapters.limits import sync_limits
from ..adapters.meshio import evaluated_arrays, load_mesh_file, new_mesh_data
from ..adapters.scene import bone_parent_matrix, build_scene

MESH_EXTENSIONS = (".stl", ".obj", ".ply")
UNITS = [("AUTO", "From file", "The unit system the file records (SI when it records none)"),
         ("si", "SI (m, kg)", ""), ("mm-g", "mm and g", "Foreign files written in millimetres and grams")]


def active_rig(context):
    ob = context.object
    if ob is not None and ob.type == "ARMATURE":
        return ob
    if ob is not None and ob.parent is not None and ob.parent.type == "ARMATURE":
        return ob.parent
    return None


def active_bone(context):
    arm = active_rig(context)
    if arm is None:
        return None, None
    return arm, arm.data.bones.active


def selected_bones(arm) -> list:
    out = []
    for b in arm.data.bones:
        pb = arm.pose.bones.get(b.name)
        sel = getattr(pb, "select", None) if pb is not None and hasattr(pb, "select") else getattr(b, "select", False)
        if sel:
            out.append(b)
    return out


def scoped_bones(arm, scope: str) -> list:
    if scope == "ALL":
        return list(arm.data.bones)
    bones = selected_bones(arm)
    if not bones and arm.data.bones.active is not None:
        bones = [arm.data.bones.active]
    return bones


class _Op:
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        try:
            return self.run(context) or {"FINISHED"}
        except UserError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}


class SCAN2SIM_OT_import_model(_Op, bpy.types.Operator):
    """Import a model directory, model.json, SDF, MJCF or URDF as an armature with meshes"""

    bl_idname = "scan2sim.import_model"
    bl_label = "Import model"
    filepath: StringProperty(subtype="FILE_PATH")
    filter_glob: StringProperty(default="*.json;*.sdf;*.xml;*.urdf", options={"HIDDEN"})
    units: EnumProperty(name="Units", items=UNITS, default="AUTO")
    model_dir: StringProperty(name="Model folder", subtype="DIR_PATH",
                              description="Folder mesh paths must stay inside (default: the file's folder)")
    allow_outside_paths: BoolProperty(name="Allow meshes outside", default=False)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def run(self, context):
        from scan2sim.exporters.formats import read_model
        from scan2sim.exporters.units import units_named
        if not self.filepath:
            raise UserError("import: give a file (model.json, .sdf, .xml or .urdf)")
        units = None if self.units == "AUTO" else units_named(self.units)
        model = read_model(self.filepath, units=units, allow_outside_paths=self.allow_outside_paths,
                           model_dir=self.model_dir or None)
        from scan2sim.exporters.checks import units_hint
        hint = units_hint(model, model.meta.get("source_units", "si"))
        if hint:  # the same doubt `scan2sim validate` states
            self.report({"WARNING"}, f"import: {hint} (here: the Units option)")
        from scan2sim.exporters import kept
        held = kept.summary(model.meta.get(kept.KEY))
        if held:  # as validate says it; the rig has no place for them
            self.report({"WARNING"}, f"import: {held}; the rig does not keep them, so an export from it will "
                                     "not hold them (convert the file instead)")
        arm = build_scene(model, context.collection)
        for ob in context.view_layer.objects:
            ob.select_set(False)
        arm.select_set(True)
        context.view_layer.objects.active = arm
        self.report({"INFO"}, f"imported {model.name}: {len(model.links)} links, {len(model.dofs)} DoFs")


class SCAN2SIM_OT_import_meshes(_Op, bpy.types.Operator):
    """Import a folder of segment meshes (STL, OBJ, PLY), one object per file; a parts folder written by
    `scan2sim mesh` also gives the part names and voxel size"""

    bl_idname = "scan2sim.import_meshes"
    bl_label = "Import segment meshes"
    directory: StringProperty(subtype="DIR_PATH")
    scale: FloatProperty(name="Scale", default=1.0, description="File units to metres")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def run(self, context):
        obs = import_mesh_folder(context, Path(self.directory), self.scale)
        self.report({"INFO"}, f"imported {len(obs)} meshes")


def import_mesh_folder(context, folder: Path, scale: float = 1.0) -> list:
    """One object per mesh file (named by the parts summary when there is one), selected."""
    import json
    files = sorted(p for p in folder.glob("*") if p.suffix.lower() in MESH_EXTENSIONS) if folder.is_dir() else []
    if not files:
        raise UserError(f"import meshes: no STL, OBJ or PLY files in {folder}; pick the folder that holds them")
    names, voxel = {}, 0.0
    summary = folder / "summary.json"
    if summary.is_file():
        try:
            data = json.loads(summary.read_text())
            names = {p["file"]: p["name"] for p in data.get("parts", [])}
            voxel = min(float(v) for v in data["voxel_size_m"]) * scale
        except (ValueError, KeyError, TypeError) as e:
            raise UserError(f"import meshes: {summary} is not a scan2sim parts summary ({e}); "
                            "remove it or re-run scan2sim mesh") from None
    for ob in context.view_layer.objects:
        ob.select_set(False)
    obs = []
    for f in files:
        name = names.get(f.name, f.stem)
        verts, tris = load_mesh_file(f, (scale,) * 3)
        ob = bpy.data.objects.new(name, new_mesh_data(name, verts, tris))
        context.collection.objects.link(ob)
        props.ensure_object(ob).voxel_size = voxel
        ob.select_set(True)
        obs.append(ob)
    context.view_layer.objects.active = obs[0]
    return obs


class SCAN2SIM_OT_import_scan(_Op, bpy.types.Operator):
    """Run the mesh pipeline (`scan2sim mesh`) on a scan or label volume and import its part meshes"""

    bl_idname = "scan2sim.import_scan"
    bl_label = "Import scan"
    filepath: StringProperty(name="Scan", subtype="FILE_PATH",
                             description="TIFF slice folder or stack, .npy/.npz, .nrrd, .nii(.gz) or DICOM folder")
    directory_out: StringProperty(name="Parts folder", subtype="DIR_PATH",
                                  description="Where the part meshes go (default: SCAN_parts beside the scan)")
    overwrite: BoolProperty(name="Replace parts folder", default=False)
    threshold: StringProperty(name="Threshold", default="otsu", description="Grey value of the body, or 'otsu'")
    label_volume: BoolProperty(name="Label volume", default=False, description="The input holds segment ids")
    labels: StringProperty(name="Labels", subtype="FILE_PATH", description="Label volume splitting the body")
    names: StringProperty(name="Label names", subtype="FILE_PATH", description="JSON or CSV id -> name")
    second_threshold: FloatProperty(name="Second threshold", default=0.0)
    second_box: StringProperty(name="Second box", description="z0:z1,y0:y1,x0:x1 where the second threshold applies")
    voxel_size: StringProperty(name="Voxel size", description="e.g. 3.27683um (default: from the file)")
    decimate: FloatProperty(name="Keep faces", default=0.25, min=0.0, max=1.0)
    options: StringProperty(name="More options", description="Further `scan2sim mesh` options, as on its command line")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def run(self, context):
        import shlex
        from ..bridge.external import run_job
        if not self.filepath:
            raise UserError("import scan: give the scan (a TIFF folder or stack, .npy/.npz, .nrrd, .nii or DICOM)")
        scan = Path(bpy.path.abspath(self.filepath)).resolve()
        if not scan.exists():
            raise UserError(f"import scan: {scan} does not exist")
        out = Path(bpy.path.abspath(self.directory_out)) if self.directory_out else (
            scan.parent / f"{scan.name.split('.')[0]}_parts")
        argv = [str(scan), "--out", str(out), "--threshold", self.threshold, "--decimate", repr(self.decimate)]
        if self.overwrite:
            argv.append("--force")
        if self.label_volume:
            argv.append("--label-volume")
        for flag, value in (("--labels", self.labels), ("--names", self.names), ("--voxel-size", self.voxel_size)):
            if value:
                argv += [flag, bpy.path.abspath(value) if flag != "--voxel-size" else value]
        if self.second_box:
            argv += ["--second-threshold", repr(self.second_threshold), "--second-box", self.second_box]
        argv += shlex.split(self.options)
        run_job("mesh_scan", {"argv": argv}, "import scan")
        obs = import_mesh_folder(context, out)
        self.report({"INFO"}, f"meshed {scan.name} into {len(obs)} parts in {out}")


class SCAN2SIM_OT_add_link(_Op, bpy.types.Operator):
    """Add a bone (a link) for a mesh: head at the joint centre, mesh parented to it, world placement kept"""

    bl_idname = "scan2sim.add_link"
    bl_label = "Add link"
    mesh: StringProperty(name="Mesh", description="Object to make a link of (default: the active object)")
    rig: StringProperty(name="Rig", description="Armature to add to (default: the active rig, else a new one)")
    parent: StringProperty(name="Parent bone", description="Blank: a root link")
    head: FloatVectorProperty(name="Joint centre", size=3, subtype="TRANSLATION")
    use_head: BoolProperty(name="Use joint centre", default=False,
                           description="Off: the joint sits at the mesh's bounding-box centre")
    tail: FloatVectorProperty(name="Bone tip", size=3, subtype="TRANSLATION")
    use_tail: BoolProperty(default=False)
    link_name: StringProperty(name="Link name", description="Default: the mesh's name")

    def run(self, context):
        ob = bpy.data.objects.get(self.mesh) if self.mesh else context.object
        if ob is None or ob.type not in {"MESH"}:
            raise UserError("add link: choose a mesh object (select it or pass mesh=NAME)")
        arm = bpy.data.objects.get(self.rig) if self.rig else active_rig(context)
        if arm is None or arm.type != "ARMATURE":
            data = bpy.data.armatures.new(self.rig or "rig")
            arm = bpy.data.objects.new(self.rig or "rig", data)
            context.collection.objects.link(arm)
            arm.scan2sim_rig.uid = props.new_uid()
            arm.scan2sim_rig.model_name = arm.name
            arm.show_in_front = True
        if self.parent and self.parent not in arm.data.bones:
            raise UserError(f"add link: rig {arm.name!r} has no bone {self.parent!r}; add the parent first")
        corners = np.array([ob.matrix_world @ mathutils.Vector(c) for c in ob.bound_box])
        head = np.array(self.head) if self.use_head else 0.5 * (corners.max(0) + corners.min(0))
        size = float(np.linalg.norm(corners.max(0) - corners.min(0))) or 1e-3
        tail = np.array(self.tail) if self.use_tail else head + np.array([0.0, 0.5 * size, 0.0])
        inv_arm = np.linalg.inv(matrix_np(arm.matrix_world))
        name = self.link_name or ob.name
        prev_active = context.view_layer.objects.active
        context.view_layer.objects.active = arm
        mode = arm.mode
        bpy.ops.object.mode_set(mode="EDIT")
        try:
            eb = arm.data.edit_bones.new(name[:63])
            eb.head = (inv_arm @ np.append(head, 1.0))[:3]
            eb.tail = (inv_arm @ np.append(tail, 1.0))[:3]
            if self.parent:
                eb.parent = arm.data.edit_bones[self.parent]
            bone_name = eb.name
        finally:
            bpy.ops.object.mode_set(mode="OBJECT" if mode == "EDIT" else mode)
        bone = arm.data.bones[bone_name]
        p = props.ensure_link(bone)
        p.link_name = name
        world = matrix_np(ob.matrix_world)
        ob.parent = arm
        ob.parent_type = "BONE"
        ob.parent_bone = bone_name
        ob.matrix_parent_inverse = mathutils.Matrix.Identity(4)
        ob.matrix_basis = mathutils.Matrix((np.linalg.inv(bone_parent_matrix(arm, bone)) @ world).tolist())
        props.ensure_object(ob)
        arm.data.bones.active = bone
        context.view_layer.objects.active = prev_active if prev_active is not None else arm


class SCAN2SIM_OT_add_dof(_Op, bpy.types.Operator):
    """Add a degree of freedom to the active bone's joint"""

    bl_idname = "scan2sim.add_dof"
    bl_label = "Add DoF"
    axis: EnumProperty(name="Axis", items=[(a, a, "") for a in "XYZ"], default="X",
                       description="Bone axis the DoF turns about")
    type: EnumProperty(name="Type", items=props.DOF_TYPES, default="hinge")
    name: StringProperty(name="Name")
    lower: FloatProperty(name="Lower", default=0.0)
    upper: FloatProperty(name="Upper", default=0.0)
    limited: BoolProperty(name="Limited", default=False)

    def run(self, context):
        arm, bone = active_bone(context)
        if bone is None:
            raise UserError("add DoF: make a bone of the rig active first")
        p = props.ensure_link(bone)
        # Axes in the joint frame; the button picks a bone axis.
        axis = quat_matrix(tuple(p.joint_rotation)).T @ np.eye(3)["XYZ".index(self.axis)]
        d = p.dofs.add()
        d.name = self.name or f"joint_{p.link_name}_{self.axis.lower()}{len(p.dofs)}"
        d.type = self.type
        d.axis = axis
        d.limited = self.limited
        d.lower, d.upper = self.lower, self.upper
        p.active_dof = len(p.dofs) - 1
        sync_limits(arm, bone.name)


class SCAN2SIM_OT_remove_dof(_Op, bpy.types.Operator):
    """Remove the active DoF of the active bone"""

    bl_idname = "scan2sim.remove_dof"
    bl_label = "Remove DoF"
    index: IntProperty(default=-1, description="-1: the active DoF")

    def run(self, context):
        arm, bone = active_bone(context)
        if bone is None or not bone.scan2sim.dofs:
            raise UserError("remove DoF: the active bone has no DoFs")
        p = bone.scan2sim
        i = self.index if self.index >= 0 else p.active_dof
        if not 0 <= i < len(p.dofs):
            raise UserError(f"remove DoF: index {i} is out of range (0..{len(p.dofs) - 1})")
        p.dofs.remove(i)
        p.active_dof = max(0, min(i, len(p.dofs) - 1))
        sync_limits(arm, bone.name)


class SCAN2SIM_OT_move_dof(_Op, bpy.types.Operator):
    """Move the active DoF up or down: DoFs apply in order, parent side first"""

    bl_idname = "scan2sim.move_dof"
    bl_label = "Move DoF"
    direction: EnumProperty(items=[("UP", "Up", ""), ("DOWN", "Down", "")], default="UP")

    def run(self, context):
        arm, bone = active_bone(context)
        if bone is None or not bone.scan2sim.dofs:
            raise UserError("move DoF: the active bone has no DoFs")
        p = bone.scan2sim
        i = p.active_dof
        j = i - 1 if self.direction == "UP" else i + 1
        if not 0 <= j < len(p.dofs):
            return {"CANCELLED"}
        p.dofs.move(i, j)
        p.active_dof = j
        sync_limits(arm, bone.name)


class SCAN2SIM_OT_sync_limits(_Op, bpy.types.Operator):
    """Rebuild the limit constraints of the rig's pose bones from their DoFs"""

    bl_idname = "scan2sim.sync_limits"
    bl_label = "Show limits"

    def run(self, context):
        arm = active_rig(context)
        if arm is None:
            raise UserError("show limits: select a rig")
        shown = sum(sync_limits(arm, b.name) for b in arm.data.bones)
        self.report({"INFO"}, f"limits shown on {shown} of {len(arm.data.bones)} bones")


class SCAN2SIM_OT_set_masses(_Op, bpy.types.Operator):
    """Masses by density, or a target mass shared over the chosen links by volume"""

    bl_idname = "scan2sim.set_masses"
    bl_label = "Set masses"
    mode: EnumProperty(items=[("DENSITY", "Density", ""), ("MASS", "Target mass", "")], default="DENSITY")
    density: FloatProperty(name="Density", min=0.0, default=1000.0)
    mass: FloatProperty(name="Target mass", min=0.0, default=1e-6, precision=9)
    scope: EnumProperty(items=[("SELECTED", "Selected bones", ""), ("ALL", "All bones", "")], default="SELECTED")

    def run(self, context):
        arm = active_rig(context)
        if arm is None:
            raise UserError("set masses: select a rig")
        bones = scoped_bones(arm, self.scope)
        if not bones:
            raise UserError("set masses: no bones selected")
        if self.mode == "DENSITY":
            if not self.density > 0:
                raise UserError("set masses: density must be > 0")
            for b in bones:
                props.ensure_link(b).mass_mode = "DENSITY"
                b.scan2sim.density = self.density
            return None
        volumes = _bone_volumes(context, arm, bones)
        total = sum(volumes.values())
        if not total > 0:
            raise UserError("set masses: the chosen bones' meshes enclose no volume; repair them first")
        for b in bones:
            p = props.ensure_link(b)
            p.mass_mode = "MASS"
            p.mass = self.mass * volumes[b.name] / total
        return None


def _bone_volumes(context, arm, bones) -> dict[str, float]:
    import trimesh
    dg = context.evaluated_depsgraph_get()
    objs = rig_objects(arm)
    out = {}
    for b in bones:
        vol = 0.0
        for ob in objs.get(b.name, []):
            if ob.scan2sim.role == "COLLISION":
                continue
            ob_eval = ob.evaluated_get(dg)
            v, t = evaluated_arrays(ob_eval)
            m = matrix_np(ob_eval.matrix_world)
            vol += abs(trimesh.Trimesh(v, t, process=False).volume * np.linalg.det(m[:3, :3]))
        out[b.name] = vol
    return out


class SCAN2SIM_OT_set_collision(_Op, bpy.types.Operator):
    """Collision shape of the chosen links"""

    bl_idname = "scan2sim.set_collision"
    bl_label = "Set collision shape"
    kind: EnumProperty(items=props.COLLISION_KINDS, default="MESH")
    scope: EnumProperty(items=[("SELECTED", "Selected bones", ""), ("ALL", "All bones", "")], default="SELECTED")

    def run(self, context):
        arm = active_rig(context)
        if arm is None:
            raise UserError("set collision: select a rig")
        for b in scoped_bones(arm, self.scope):
            props.ensure_link(b).collision = self.kind


class SCAN2SIM_OT_mirror(_Op, bpy.types.Operator):
    """Copy link and joint settings from one side to the other (LFCoxa -> RFCoxa, arm.L -> arm.R)"""

    bl_idname = "scan2sim.mirror"
    bl_label = "Mirror sides"
    direction: EnumProperty(items=[("L_TO_R", "Left to right", ""), ("R_TO_L", "Right to left", "")],
                            default="L_TO_R")

    def run(self, context):
        arm = active_rig(context)
        if arm is None:
            raise UserError("mirror: select a rig")
        pairs = mirror_pairs(arm)
        if not pairs:
            raise UserError("mirror: no left/right bone pairs found (names like LFCoxa/RFCoxa or arm.L/arm.R)")
        aw = matrix_np(arm.matrix_world)
        heads = np.array([bone_frames(aw, b)[0][:3, 3] for b in arm.data.bones])
        centre = 0.5 * (heads.max(0) + heads.min(0))
        flips = []
        for axis in range(3):
            f = np.ones(3)
            f[axis] = -1
            flips.append(sum(np.linalg.norm((bone_frames(aw, a)[0][:3, 3] - centre) * f -
                                            (bone_frames(aw, b)[0][:3, 3] - centre)) for a, b in pairs))
        reflect = np.diag(np.where(np.arange(3) == int(np.argmin(flips)), -1.0, 1.0))
        for a, b in pairs:
            a_left = is_left(props.link_name(a))
            src, dst = (a, b) if a_left == (self.direction == "L_TO_R") else (b, a)
            _mirror_bone(arm, aw, src, dst, reflect)
            sync_limits(arm, dst.name)
        self.report({"INFO"}, f"mirrored {len(pairs)} bone pairs")


def _mirror_bone(arm, aw, src, dst, reflect) -> None:
    ps, pd = src.scan2sim, props.ensure_link(dst)
    for attr in ("mass_mode", "density", "mass", "collision", "use_friction", "friction"):
        setattr(pd, attr, getattr(ps, attr))
    js, _ = bone_frames(aw, src)
    jd, _ = bone_frames(aw, dst)
    old = [(d.type, np.array(d.axis)) for d in pd.dofs]
    pd.dofs.clear()
    for i, d in enumerate(ps.dofs):
        world = js[:3, :3] @ np.asarray(d.axis)
        # A rotation axis is a pseudo-vector: a mirror flips it; a slide direction mirrors plainly.
        mirrored = (-reflect @ world) if d.type == "hinge" else reflect @ world
        axis = jd[:3, :3].T @ mirrored
        lo, hi = d.lower, d.upper
        if i < len(old) and old[i][0] == d.type and float(np.dot(old[i][1], axis)) < 0:
            axis, lo, hi = -axis, -d.upper, -d.lower
        n = pd.dofs.add()
        for attr in ("type", "limited", "use_effort", "effort", "use_velocity", "velocity", "damping", "stiffness",
                     "spring_reference", "armature", "friction"):
            setattr(n, attr, getattr(d, attr))
        n.name = other_side(d.name) or d.name + "_mirror"
        n.axis = _without_noise(axis, float(np.linalg.norm(d.axis)))
        n.lower, n.upper = lo, hi


def _without_noise(axis: np.ndarray, length: float) -> np.ndarray:
    """`axis` with the rounding of the bone matrices taken out: a component far below
    the others is zero (an axis along a bone axis stays exactly on it), at `length`."""
    a = np.where(np.abs(axis) < 1e-6 * np.abs(axis).max(), 0.0, axis)
    return a * (length / np.linalg.norm(a))


class SCAN2SIM_OT_zero_pose(_Op, bpy.types.Operator):
    """Go to the zero pose (clear the pose), or make the current pose the zero pose"""

    bl_idname = "scan2sim.zero_pose"
    bl_label = "Zero pose"
    mode: EnumProperty(items=[("RESET", "Go to zero pose", "Clear every bone's pose"),
                              ("APPLY", "Set current as zero", "The current pose becomes the rest (zero) pose; "
                                                                "meshes stay where they are")], default="RESET")

    def run(self, context):
        arm = active_rig(context)
        if arm is None:
            raise UserError("zero pose: select a rig")
        if self.mode == "RESET":
            for pb in arm.pose.bones:
                pb.location = (0.0, 0.0, 0.0)
                pb.rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
                pb.rotation_euler = (0.0, 0.0, 0.0)
                pb.rotation_axis_angle = (0.0, 0.0, 1.0, 0.0)
                pb.scale = (1.0, 1.0, 1.0)
            return None
        context.view_layer.update()
        worlds = {ob.name: ob.matrix_world.copy() for ob in arm.children_recursive}
        prev = context.view_layer.objects.active
        context.view_layer.objects.active = arm
        mode = arm.mode
        bpy.ops.object.mode_set(mode="POSE")
        bpy.ops.pose.armature_apply(selected=False)
        bpy.ops.object.mode_set(mode=mode)
        context.view_layer.update()
        for ob in arm.children_recursive:
            if ob.parent == arm and ob.parent_type == "BONE":
                bone = arm.data.bones[ob.parent_bone]
                ob.matrix_parent_inverse = mathutils.Matrix(
                    (np.linalg.inv(bone_parent_matrix(arm, bone)) @ matrix_np(worlds[ob.name])
                     @ np.linalg.inv(matrix_np(ob.matrix_basis))).tolist())
        context.view_layer.objects.active = prev


class SCAN2SIM_OT_auto_rig(_Op, bpy.types.Operator):
    """Auto-rig the selected meshes with the mesh pipeline: from a rig spec (YAML), or, without one, from their
    layout (a tree of the parts that touch). The meshes are bound to the new bones where they are"""

    bl_idname = "scan2sim.auto_rig"
    bl_label = "Auto-rig"
    spec: StringProperty(name="Rig spec", subtype="FILE_PATH",
                         description="YAML rig spec (blank: guess the tree from how the meshes touch)")
    root: StringProperty(name="Root", description="Without a spec: the root part (blank: the largest)")
    dofs: EnumProperty(name="DoFs", description="Without a spec: the DoFs of every joint", default="PITCH",
                       items=[("PITCH", "Hinge (pitch)", ""), ("PITCH_YAW", "Pitch and yaw", ""),
                              ("BALL", "Roll, pitch, yaw", ""), ("NONE", "Fixed", "")])
    density: FloatProperty(name="Density", default=1000.0, min=0.0, description="Without a spec: kg/m^3")
    collision: EnumProperty(name="Collision", default="AUTO", items=[
        ("AUTO", "From the spec", "The spec's collision kind (mesh without a spec)"), ("mesh", "Mesh", ""),
        ("hull", "Convex hull", ""), ("capsule", "Capsule", ""), ("box", "Box", ""), ("sphere", "Sphere", ""),
        ("vhacd", "Decomposition", "")])
    voxel_size: FloatProperty(name="Voxel size", default=0.0, min=0.0, precision=9,
                              description="Contact tolerance scale (m); 0: the imported parts' voxel size, else "
                                          "0.4% of the selection's size")
    model_name: StringProperty(name="Model name", default="model", description="Without a spec")

    def run(self, context):
        from ..bridge.autorig import auto_rig
        obs = sorted((o for o in context.selected_objects if o.type == "MESH"), key=lambda o: o.name)
        layout = None
        if not self.spec:
            layout = {"name": self.model_name, "root": self.root, "dofs": self.dofs, "density": self.density,
                      "collision": "mesh" if self.collision == "AUTO" else self.collision}
        spec = bpy.path.abspath(self.spec) if self.spec else None
        arm = auto_rig(context, obs, spec, layout, self.voxel_size,
                       None if self.collision == "AUTO" else self.collision)
        for ob in context.view_layer.objects:
            ob.select_set(False)
        arm.select_set(True)
        context.view_layer.objects.active = arm
        self.report({"INFO"}, f"rigged {len(obs)} meshes: {len(arm.data.bones)} bones")


class SCAN2SIM_OT_show_inertia(_Op, bpy.types.Operator):
    """Show (or hide) each link's centre of mass and inertia ellipsoid, and the whole body's centre of mass"""

    bl_idname = "scan2sim.show_inertia"
    bl_label = "Show centre of mass and inertia"
    COLLECTION = "scan2sim overlays"

    def run(self, context):
        import tempfile
        from scan2sim.exporters.model import ModelError
        from ..adapters.gather import GatherSettings, gather_model
        arm = active_rig(context)
        if arm is None:
            raise UserError("show inertia: select a rig")
        name = f"{self.COLLECTION} ({arm.name})"
        old = bpy.data.collections.get(name)
        if old is not None:
            meshes = {ob.data.name for ob in old.objects if isinstance(ob.data, bpy.types.Mesh)}
            for ob in list(old.objects):
                bpy.data.objects.remove(ob)
            for name in meshes:  # the ellipsoids' sphere, now used by nothing
                if name in bpy.data.meshes and bpy.data.meshes[name].users == 0:
                    bpy.data.meshes.remove(bpy.data.meshes[name])
            bpy.data.collections.remove(old)
            return None
        with tempfile.TemporaryDirectory() as tmp:
            try:
                model = gather_model(arm, GatherSettings(Path(tmp)))
            except ModelError as e:
                raise UserError(f"show inertia: {e}") from None
        coll = bpy.data.collections.new(name)
        context.scene.collection.children.link(coll)
        import trimesh
        s = trimesh.creation.icosphere(subdivisions=2)
        sphere = new_mesh_data("scan2sim_unit_sphere", s.vertices, s.faces)
        for lk in model.links:
            i = lk.inertial
            if i is None or not i.mass > 0:
                continue
            vals, vecs = np.linalg.eigh(i.tensor)
            # Ellipsoid of uniform density with the same principal moments.
            a2 = np.maximum(5.0 / (2 * i.mass) * (vals.sum() - 2 * vals), 1e-30)
            m = lk.pose.matrix @ np.block([[vecs * np.sqrt(a2), np.asarray(i.com)[:, None]], [np.zeros((1, 3)), 1]])
            ob = bpy.data.objects.new(f"inertia {lk.name}", sphere)
            ob.matrix_world = mathutils.Matrix(m.tolist())
            ob.display_type = "WIRE"
            ob.scan2sim.role = "IGNORE"
            coll.objects.link(ob)
        com = bpy.data.objects.new("centre of mass", None)
        com.empty_display_type = "SPHERE"
        com.empty_display_size = 0.02 * model.extent()
        com.location = model.center_of_mass()
        com.scan2sim.role = "IGNORE"
        coll.objects.link(com)


class SCAN2SIM_OT_check(_Op, bpy.types.Operator):
    """Check the rig: missing masses, open meshes, zero-length bones, limits, parenting, symmetry, names"""

    bl_idname = "scan2sim.check"
    bl_label = "Check"

    def run(self, context):
        issues = check_scene(context.scene, active_rig(context))
        lint = context.scene.scan2sim.lint
        lint.clear()
        for i in issues:
            item = lint.add()
            item.severity, item.message, item.object_name, item.bone_name = (
                i.severity, i.message, i.object_name, i.bone_name)
        errors = sum(i.severity == "ERROR" for i in issues)
        self.report({"WARNING"} if errors else {"INFO"},
                    f"check: {errors} error(s), {len(issues) - errors} warning(s)")


class SCAN2SIM_OT_lint_jump(_Op, bpy.types.Operator):
    """Select the object or bone a check-list line is about"""

    bl_idname = "scan2sim.lint_jump"
    bl_label = "Jump to"
    index: IntProperty(default=-1, description="-1: the active line")

    def run(self, context):
        s = context.scene.scan2sim
        i = self.index if self.index >= 0 else s.lint_index
        if not 0 <= i < len(s.lint):
            raise UserError("jump: no such line in the check list; run Check first")
        item = s.lint[i]
        s.lint_index = i
        if item.object_name:
            ob = context.scene.objects.get(item.object_name)
            if ob is None:
                raise UserError(f"jump: object {item.object_name!r} is gone; run Check again")
            for o in context.view_layer.objects:
                o.select_set(False)
            ob.select_set(True)
            context.view_layer.objects.active = ob
        elif item.bone_name:
            arm = next((o for o in context.scene.objects if o.type == "ARMATURE" and item.bone_name in o.data.bones),
                       None)
            if arm is None:
                raise UserError(f"jump: bone {item.bone_name!r} is gone; run Check again")
            for o in context.view_layer.objects:
                o.select_set(False)
            arm.select_set(True)
            context.view_layer.objects.active = arm
            arm.data.bones.active = arm.data.bones[item.bone_name]


class SCAN2SIM_OT_export_model(_Op, bpy.types.Operator):
    """Export the rig to SDF, MJCF, URDF or a model directory (refused while the check list has errors)"""

    bl_idname = "scan2sim.export_model"
    bl_label = "Export model"
    filepath: StringProperty(subtype="FILE_PATH")
    format: EnumProperty(name="Format", items=[("AUTO", "From extension", ""), ("sdf", "SDF", ""),
                                               ("mjcf", "MJCF", ""), ("urdf", "URDF", ""),
                                               ("json", "Model directory", "")], default="AUTO")
    units: EnumProperty(name="Units", items=[("auto", "Auto", "SI; mm-g for an MJCF file MuJoCo would refuse in SI "
                                                              "(an insect)"), *UNITS[1:]], default="auto")
    validate: BoolProperty(name="Validate", default=False,
                           description="Check the result with the reference parsers")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def run(self, context):
        from ..adapters.export import export_rig
        arm = active_rig(context)
        if arm is None:
            raise UserError("export: select the rig (an armature) to export")
        if not self.filepath:
            raise UserError("export: give an output path (.sdf, .xml, .urdf or a folder for a model directory)")
        fmt = None if self.format == "AUTO" else self.format
        out, results = export_rig(arm, bpy.path.abspath(self.filepath), fmt, self.units, self.validate)
        failed = [r for r in results if r.ok is False]
        for r in results:
            print(f"scan2sim validate: {r.tool}: {'ok' if r.ok else 'skipped' if r.ok is None else 'FAILED'}: "
                  f"{r.message}")
        if failed:
            self.report({"ERROR"}, f"wrote {out}, but validation failed: " +
                        "; ".join(f"{r.tool}: {r.message}" for r in failed))
            return {"CANCELLED"}
        self.report({"INFO"}, f"wrote {out}")



class SCAN2SIM_OT_load_log(_Op, bpy.types.Operator):
    """Replay a run log (run.h5) on the active rig: keyframes and overlays (contact forces, centre of mass,
    support polygon); scrub the timeline to move through the run"""

    bl_idname = "scan2sim.load_log"
    bl_label = "Load log"
    filepath: StringProperty(subtype="FILE_PATH")
    filter_glob: StringProperty(default="*.h5;*.hdf5", options={"HIDDEN"})
    fps: FloatProperty(name="Frame rate", default=30.0, min=0.01)
    speed: FloatProperty(name="Speed", default=1.0, min=1e-6, description="0.1: ten times slower than real time")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def run(self, context):
        from ..bridge.simulate import replay_on
        path = self.filepath or context.scene.scan2sim.log_path
        if not path:
            raise UserError("load log: give the run.h5 that 'scan2sim simulate' wrote")
        rp = replay_on(context, active_rig(context), path, self.fps, self.speed)
        context.scene.scan2sim.log_path = path
        for w in rp.warnings:
            self.report({"WARNING"}, w)
        self.report({"INFO"}, f"loaded {rp.log.n_steps} steps onto frames {rp.timeline.frame_start}.."
                              f"{rp.timeline.frame_end}")


class SCAN2SIM_OT_simulate(_Op, bpy.types.Operator):
    """Simulate the active rig with `scan2sim simulate` in the configured scan2sim Python, then load the log"""

    bl_idname = "scan2sim.simulate"
    bl_label = "Simulate"
    _run = None
    _timer = None
    _arm = None

    def settings(self, context):
        from ..bridge.simulate import SimSettings
        s = context.scene.scan2sim
        arm = active_rig(context)
        out = s.sim_out or str(Path(bpy.app.tempdir or "/tmp") / "scan2sim" / f"{arm.name}.h5")
        return SimSettings(Path(out), s.sim_engine, s.sim_duration, s.sim_timestep, s.sim_scene, s.export_units,
                           s.sim_replay)

    def _start(self, context):
        from ..bridge.simulate import start
        arm = active_rig(context)
        if arm is None:
            raise UserError("simulate: select the rig (an armature) to simulate")
        self._arm = arm.name
        self._run = start(arm, self.settings(context))
        context.scene.scan2sim.sim_progress = 0.0
        context.scene.scan2sim.sim_status = "running"

    def _finish(self, context) -> None:
        s = context.scene.scan2sim
        try:
            path = self._run.check()
        except UserError:
            s.sim_status = "failed"
            raise
        s.sim_progress = 1.0
        s.sim_status = "done"
        s.log_path = str(path)
        from ..bridge.simulate import replay_on
        rp = replay_on(context, bpy.data.objects[self._arm], path)
        self.report({"INFO"}, f"simulated {self._run.duration:g} s; replaying {rp.log.n_steps} steps on frames "
                              f"{rp.timeline.frame_start}..{rp.timeline.frame_end}")

    def run(self, context):
        """Blocking (scripts, background mode): start, wait, load."""
        self._start(context)
        self._finish(context)

    def invoke(self, context, event):
        try:
            self._start(context)
        except UserError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.25, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._run.cancel()
            self._stop(context)
            context.scene.scan2sim.sim_status = "cancelled"
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        context.scene.scan2sim.sim_progress = self._run.progress
        for area in context.screen.areas if context.screen else ():
            area.tag_redraw()
        if self._run.poll() is None:
            return {"PASS_THROUGH"}
        self._stop(context)
        try:
            self._finish(context)
        except UserError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}

    def _stop(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None


CLASSES = (SCAN2SIM_OT_import_model, SCAN2SIM_OT_import_meshes, SCAN2SIM_OT_import_scan, SCAN2SIM_OT_add_link,
           SCAN2SIM_OT_add_dof, SCAN2SIM_OT_remove_dof, SCAN2SIM_OT_move_dof, SCAN2SIM_OT_sync_limits,
           SCAN2SIM_OT_set_masses, SCAN2SIM_OT_set_collision, SCAN2SIM_OT_mirror, SCAN2SIM_OT_zero_pose,
           SCAN2SIM_OT_auto_rig, SCAN2SIM_OT_show_inertia, SCAN2SIM_OT_check, SCAN2SIM_OT_lint_jump,
           SCAN2SIM_OT_export_model, SCAN2SIM_OT_load_log, SCAN2SIM_OT_simulate)
