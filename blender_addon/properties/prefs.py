"""The add-on's preferences (the Python that runs the simulators), readable from any
module without importing the registration module, which imports every operator."""

from __future__ import annotations

import bpy
from bpy.props import StringProperty

registered = {"package": None, "prefs": None}


def preferences_class(package: str):
    class Scan2SimPreferences(bpy.types.AddonPreferences):
        bl_idname = package
        sim_python: StringProperty(
            name="scan2sim Python", subtype="FILE_PATH",
            description="A Python with scan2sim and its simulators and mesh pipeline "
                        "(pip install 'scan2sim[mesh,sim]'): validation, simulation, auto-rig and scan import run "
                        "in it, since Blender's Python has neither mujoco, pybullet, scipy nor scikit-image")

        def draw(self, context):
            self.layout.prop(self, "sim_python")

    return Scan2SimPreferences


def preference(name: str):
    package = registered["package"]
    if not package:
        return None
    addon = bpy.context.preferences.addons.get(package)
    prefs = getattr(addon, "preferences", None)
    return getattr(prefs, name, None) or None
