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


def _fix_pieces(m: trimesh.Trimesh) -> trimesh.Trimesh:
    """pymeshfix on each piece that is not closed, the closed ones kept as they are:
    pymeshfix keeps only the largest piece of what it is given, which would drop a
    part's islands (a one-voxel wing tip, a loose bristle) that are already closed.
    Where the pieces do not come out closed together, pymeshfix on the whole."""
    pieces = m.split(only_watertight=False)
    out = []
    for p in pieces:
        if not (p.is_watertight and p.is_winding_consistent) and len(p.faces) >= 4:
            fixed = _pymeshfix(p)
            # Keep the piece's sense: a cavity's shell stays inward.
            if fixed.is_watertight and np.sign(fixed.volume) != np.sign(p.volume):
                fixed.invert()
            p = fixed
        if len(p.faces) >= 4:
            out.append(p)
    joined = trimesh.Trimesh(*trimesh.util.append_faces([p.vertices for p in out], [p.faces for p in out]),
                             process=True) if out else m
    return joined if is_closed(joined) else _pymeshfix(m)


def _pymeshfix(m: trimesh.Trimesh) -> trimesh.Trimesh:
    import pymeshfix
    v, f = pymeshfix.clean_from_arrays(np.asarray(m.vertices, float), np.asarray(m.faces, np.int32))
    return trimesh.Trimesh(v, f, process=True)


def repair(mesh: trimesh.Trimesh, name: str) -> trimesh.Trimesh:
    """A watertight copy with outward normals. Raises PartError naming the part."""
    m = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    if not is_closed(m):
        m = _fix_pieces(m)
    if len(m.faces) >= 4 and m.is_watertight and m.volume < 0:
        m.invert()
    if not is_closed(m):
        raise PartError(f"part {name!r} cannot be made watertight ({len(mesh.faces)} faces in, "
                        f"{len(m.faces)} after repair); it is too thin or too small at this voxel size: "
                        "merge it into its neighbour, lower the threshold, or drop it from the names table")
    return m
