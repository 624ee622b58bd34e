"""The sidebar tab "scan2sim" in the 3D view: Import, Rig, Physics, Muscles, Check,
Export, Simulate.
Panels only draw properties and operator buttons; all work is in operators."""

from __future__ import annotations

import bpy

from .operators import active_bone, active_rig


class SCAN2SIM_UL_dofs(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.prop(item, "name", text="", emboss=False)
        row.label(text=item.type)
        if item.limited:
            row.label(text=f"[{item.lower:.3g}, {item.upper:.3g}]")


class SCAN2SIM_UL_lint(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.label(text=item.message, icon="ERROR" if item.severity == "ERROR" else "INFO")
        op = row.operator("scan2sim.lint_jump", text="", icon="RESTRICT_SELECT_OFF")
        op.index = index


class _Panel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "scan2sim"


class SCAN2SIM_PT_import(_Panel, bpy.types.Panel):
    bl_label = "Import"
    bl_idname = "SCAN2SIM_PT_import"

    def draw(self, context):
        col = self.layout.column(align=True)
        col.operator("scan2sim.import_model", text="Model (SDF, MJCF, URDF, model.json)", icon="IMPORT")
        col.operator("scan2sim.import_meshes", text="Segment meshes (folder)", icon="MESH_DATA")
        col.operator("scan2sim.import_scan", text="Scan (mesh pipeline)", icon="TEXTURE")


class SCAN2SIM_PT_rig(_Panel, bpy.types.Panel):
    bl_label = "Rig"
    bl_idname = "SCAN2SIM_PT_rig"

    def draw(self, context):
        layout = self.layout
        arm, bone = active_bone(context)
        row = layout.row(align=True)
        row.operator("scan2sim.add_link", icon="BONE_DATA")
        row.operator("scan2sim.auto_rig", icon="ARMATURE_DATA")
        if arm is None:
            layout.label(text="Select a rig (armature) or a mesh to rig")
            return
        rig = arm.scan2sim_rig
        layout.prop(rig, "model_name")
        layout.prop(rig, "base")
        row = layout.row(align=True)
        row.operator("scan2sim.zero_pose", text="Zero pose").mode = "RESET"
        row.operator("scan2sim.zero_pose", text="Set as zero").mode = "APPLY"
        row = layout.row(align=True)
        row.operator("scan2sim.mirror", text="Mirror L→R").direction = "L_TO_R"
        row.operator("scan2sim.mirror", text="Mirror R→L").direction = "R_TO_L"
        layout.operator("scan2sim.sync_limits", icon="CON_ROTLIMIT")
        if bone is None:
            layout.label(text="Make a bone active to edit its joint")
            return
        p = bone.scan2sim
        box = layout.box()
        box.label(text=f"Bone {bone.name}", icon="BONE_DATA")
        box.prop(p, "link_name")
        box.prop(p, "joint_name")
        box.prop(p, "parent_link")
        row = box.row()
        row.template_list("SCAN2SIM_UL_dofs", "", p, "dofs", p, "active_dof", rows=3)
        col = row.column(align=True)
        col.operator_menu_enum("scan2sim.add_dof", "axis", text="", icon="ADD")
        col.operator("scan2sim.remove_dof", text="", icon="REMOVE")
        col.operator("scan2sim.move_dof", text="", icon="TRIA_UP").direction = "UP"
        col.operator("scan2sim.move_dof", text="", icon="TRIA_DOWN").direction = "DOWN"
        if 0 <= p.active_dof < len(p.dofs):
            d = p.dofs[p.active_dof]
            col = box.column()
            col.prop(d, "type")
            col.prop(d, "axis")
            col.prop(d, "limited")
            sub = col.row(align=True)
            sub.enabled = d.limited
            sub.prop(d, "lower")
            sub.prop(d, "upper")
            for flag, value in (("use_effort", "effort"), ("use_velocity", "velocity")):
                sub = col.row(align=True)
                sub.prop(d, flag, text="")
                sub2 = sub.row()
                sub2.enabled = getattr(d, flag)
                sub2.prop(d, value)
            for attr in ("damping", "stiffness", "spring_reference", "armature", "friction"):
                col.prop(d, attr)


class SCAN2SIM_PT_physics(_Panel, bpy.types.Panel):
    bl_label = "Physics"
    bl_idname = "SCAN2SIM_PT_physics"

    def draw(self, context):
        layout = self.layout
        s = context.scene.scan2sim
        arm, bone = active_bone(context)
        row = layout.row(align=True)
        row.prop(s, "default_density")
        row.operator("scan2sim.set_masses", text="By density").density = s.default_density
        row = layout.row(align=True)
        row.prop(s, "target_mass")
        op = row.operator("scan2sim.set_masses", text="To target")
        op.mode, op.mass = "MASS", s.target_mass
        layout.operator_menu_enum("scan2sim.set_collision", "kind", text="Collision shape")
        layout.operator("scan2sim.show_inertia", icon="SPHERE")
        if bone is not None:
            p = bone.scan2sim
            box = layout.box()
            box.label(text=f"Link {p.link_name or bone.name}")
            box.prop(p, "mass_mode")
            if p.mass_mode == "DENSITY":
                box.prop(p, "density")
            else:
                box.prop(p, "mass")
            if p.mass_mode == "EXPLICIT":
                box.prop(p, "com")
                box.prop(p, "inertia")
            box.prop(p, "collision")
            row = box.row(align=True)
            row.prop(p, "use_friction", text="")
            sub = row.row()
            sub.enabled = p.use_friction
            sub.prop(p, "friction")
        ob = context.object
        if ob is not None and ob.type == "MESH":
            box = layout.box()
            box.label(text=f"Object {ob.name}", icon="MESH_DATA")
            box.prop(ob.scan2sim, "role")
            box.prop(ob.scan2sim, "collision")
            box.prop(ob.scan2sim, "shape")
        elif arm is None:
            layout.label(text="Select a rig to set masses and collisions")


class SCAN2SIM_UL_muscles(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.prop(item, "name", text="", emboss=False)
        row.label(text=f"{item.kind}, {len(item.points)} points")


class SCAN2SIM_UL_muscle_points(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        arm = item.id_data  # the rig object the muscle belongs to
        bones = {b.scan2sim.uid: b.name for b in arm.data.bones} if arm.type == "ARMATURE" else {}
        row = layout.row(align=True)
        row.label(text=f"{index + 1}: {bones.get(item.link_uid, item.link_uid or '?')}")
        row.label(text=" ".join(f"{v:.3g}" for v in item.position))
        if item.motion_json:
            row.label(text="", icon="DRIVER")


class SCAN2SIM_PT_muscles(_Panel, bpy.types.Panel):
    bl_label = "Muscles"
    bl_idname = "SCAN2SIM_PT_muscles"

    def draw(self, context):
        layout = self.layout
        arm = active_rig(context)
        if arm is None:
            layout.label(text="Select a rig to author its muscles")
            return
        rig = arm.scan2sim_rig
        row = layout.row()
        row.template_list("SCAN2SIM_UL_muscles", "", rig, "muscles", rig, "active_muscle", rows=3)
        col = row.column(align=True)
        col.operator("scan2sim.add_muscle", text="", icon="ADD")
        col.operator("scan2sim.remove_muscle", text="", icon="REMOVE")
        layout.operator("scan2sim.draw_muscles", icon="CURVE_DATA")
        if not 0 <= rig.active_muscle < len(rig.muscles):
            return
        m = rig.muscles[rig.active_muscle]
        box = layout.box()
        for attr in ("kind", "tendon", "max_isometric_force", "optimal_fiber_length", "tendon_slack_length",
                     "pennation_angle", "max_contraction_velocity", "activation_time_constant",
                     "deactivation_time_constant", "parameters_json"):
            box.prop(m, attr)
        box.label(text="Path (points on the active bone, at the 3D cursor)")
        row = box.row()
        row.template_list("SCAN2SIM_UL_muscle_points", "", m, "points", m, "active_point", rows=4)
        col = row.column(align=True)
        col.operator("scan2sim.add_muscle_point", text="", icon="ADD")
        col.operator("scan2sim.move_muscle_point", text="", icon="PIVOT_CURSOR")
        col.operator("scan2sim.remove_muscle_point", text="", icon="REMOVE")


class SCAN2SIM_PT_check(_Panel, bpy.types.Panel):
    bl_label = "Check"
    bl_idname = "SCAN2SIM_PT_check"

    def draw(self, context):
        layout = self.layout
        s = context.scene.scan2sim
        layout.operator("scan2sim.check", icon="CHECKMARK")
        if len(s.lint):
            layout.template_list("SCAN2SIM_UL_lint", "", s, "lint", s, "lint_index", rows=5)
            layout.operator("scan2sim.lint_jump", text="Jump to selected line")
        else:
            layout.label(text="No check results yet" if active_rig(context) is None else "Run Check to list problems")


class SCAN2SIM_PT_export(_Panel, bpy.types.Panel):
    bl_label = "Export"
    bl_idname = "SCAN2SIM_PT_export"

    def draw(self, context):
        layout = self.layout
        s = context.scene.scan2sim
        layout.prop(s, "export_format")
        layout.prop(s, "export_units")
        layout.prop(s, "export_validate")
        layout.prop(s, "export_path")
        col = layout.column()
        col.enabled = active_rig(context) is not None
        op = col.operator("scan2sim.export_model", icon="EXPORT")
        op.format, op.units, op.validate, op.filepath = s.export_format, s.export_units, s.export_validate, s.export_path
        if active_rig(context) is None:
            layout.label(text="Select a rig to export")


class SCAN2SIM_PT_simulate(_Panel, bpy.types.Panel):
    bl_label = "Simulate"
    bl_idname = "SCAN2SIM_PT_simulate"

    def draw(self, context):
        layout = self.layout
        s = context.scene.scan2sim
        arm = active_rig(context)
        col = layout.column()
        for name in ("sim_engine", "sim_scene", "sim_duration", "sim_timestep", "sim_replay", "sim_out"):
            col.prop(s, name)
        row = layout.row()
        row.enabled = arm is not None and s.sim_status != "running"
        row.operator("scan2sim.simulate", icon="PLAY")
        if s.sim_status:
            row = layout.row()
            row.prop(s, "sim_progress", text=s.sim_status.capitalize(), slider=True)
        row = layout.row(align=True)
        row.enabled = arm is not None
        row.operator("scan2sim.load_log", icon="FILE_CACHE")
        if s.log_path:
            layout.label(text=f"Log: {bpy.path.basename(s.log_path)}")
        if arm is None:
            layout.label(text="Select a rig to simulate it or load a log onto it")


CLASSES = (SCAN2SIM_UL_dofs, SCAN2SIM_UL_lint, SCAN2SIM_UL_muscles, SCAN2SIM_UL_muscle_points, SCAN2SIM_PT_import,
           SCAN2SIM_PT_rig, SCAN2SIM_PT_physics, SCAN2SIM_PT_muscles, SCAN2SIM_PT_check, SCAN2SIM_PT_export,
           SCAN2SIM_PT_simulate)
