"""Making a part watertight, consistently oriented and of positive volume
(pymeshfix), or failing with an error that names the part."""

from __future__ import annotations

import numpy as np
import trimesh

from scan2sim.errors import UserError


class PartError(UserError):
    """A part cannot be turned into a valid closed body."""


def is_closed(mesh: trimesh.Trimesh) -> bool:
    return bool(len(mesh.faces) >= 4 and mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0)


def repair(mesh: trimesh.Trimesh, name: str) -> trimesh.Trimesh:
    """A watertight copy with outward normals. Raises PartError naming the part."""
    import pymeshfix
    m = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    if not is_closed(m):
        v, f = pymeshfix.clean_from_arrays(np.asarray(m.vertices, float), np.asarray(m.faces, np.int32))
        m = trimesh.Trimesh(v, f, process=True)
    if len(m.faces) >= 4 and m.is_watertight and m.volume < 0:
        m.invert()
    if not is_closed(m):
        raise PartError(f"part {name!r} cannot be made watertight ({len(mesh.faces)} faces in, "
                        f"{len(m.faces)} after repair); it is too thin or too small at this voxel size: "
                        "merge it into its neighbour, lower the threshold, or drop it from the names table")
    return m
