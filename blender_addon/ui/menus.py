"""File > Import and File > Export entries, one per model format, for the
operators the Import and Export panels use."""

from __future__ import annotations

import bpy

# (format as export_model names it, menu text, file filter)
FORMATS = (("sdf", "SDF (.sdf)", "*.sdf"), ("mjcf", "MuJoCo MJCF (.xml)", "*.xml"),
           ("urdf", "URDF (.urdf)", "*.urdf"), ("json", "scan2sim model (model.json)", "*.json"))


def draw_import(self, context) -> None:
    for _fmt, text, glob in FORMATS:
        op = self.layout.operator("scan2sim.import_model", text=f"{text} [scan2sim]")
        op.filter_glob = glob


def draw_export(self, context) -> None:
    for fmt, text, glob in FORMATS:
        op = self.layout.operator("scan2sim.export_model", text=f"{text} [scan2sim]")
        op.format = fmt


def register() -> None:
    bpy.types.TOPBAR_MT_file_import.append(draw_import)
    bpy.types.TOPBAR_MT_file_export.append(draw_export)


def unregister() -> None:
    bpy.types.TOPBAR_MT_file_import.remove(draw_import)
    bpy.types.TOPBAR_MT_file_export.remove(draw_export)
