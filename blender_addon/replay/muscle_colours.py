"""The rig's muscles in a replay: drawn as curves that follow the animated rig
(adapters/muscles.py), each with its own material keyed from the rest colour to the
active one by the logged activation of the muscle of the same name."""

from __future__ import annotations

import numpy as np

from ..adapters import muscles as drawing
from .overlays import key_color, new_material


def muscle_colours(arm, log, tl, style) -> list:
    """The drawn muscle curves (none when the rig has no muscles)."""
    if not len(arm.scan2sim_rig.muscles):
        return []
    shown = drawing.draw(arm)
    column = {name: k for k, name in enumerate(log.muscle_names)}
    curves = [ob for ob in shown if ob.get(drawing.DISPLAY) == "muscle"]
    for ob in curves:
        name = ob.get(drawing.NAME)
        mat = new_material(f"muscle {name}", style.rest)
        ob.data.materials.clear()
        ob.data.materials.append(mat)
        if log.activation is not None and name in column:
            level = np.clip(np.nan_to_num(tl.at(log.activation[:, column[name]])), 0.0, 1.0)[:, None]
            key_color(mat, tl.frames, (1 - level) * np.asarray(style.rest) + level * np.asarray(style.active))
    return curves
