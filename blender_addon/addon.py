"""Registration. The add-on's top-level module (an extension's
`bl_ext.<repo>.scan2sim`, or a legacy install's folder) calls register(__name__)
so the preferences attach to the right add-on; tests call it with any name."""

from __future__ import annotations

import bpy

from .ui import menus, muscle_ops, operators, panels

from .properties import prefs as preferences, props


def register(package: str = "scan2sim") -> None:
    props.register()
    for cls in operators.CLASSES + muscle_ops.CLASSES + panels.CLASSES:
        bpy.utils.register_class(cls)
    prefs = preferences.preferences_class(package)
    bpy.utils.register_class(prefs)
    menus.register()
    preferences.registered.update(package=package, prefs=prefs)


def unregister() -> None:
    menus.unregister()
    if preferences.registered["prefs"] is not None:
        bpy.utils.unregister_class(preferences.registered["prefs"])
    for cls in reversed(operators.CLASSES + muscle_ops.CLASSES + panels.CLASSES):
        bpy.utils.unregister_class(cls)
    props.unregister()
    preferences.registered.update(package=None, prefs=None)
