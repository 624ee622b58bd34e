"""Moving triangle meshes between files, numpy arrays and Blender mesh data.
Files are read with trimesh; Blender meshes are read through foreach_get so
nothing is converted vertex by vertex in Python."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
import trimesh

from scan2sim.exporters.meshfile import load_mesh


def load_mesh_file(path: str | Path, scale=(1.0, 1.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) float64 and triangles (m, 3) int of a mesh file, scaled per axis;
    a ModelError sentence for a file that is not a readable mesh."""
    loaded = load_mesh(path, "mesh", process=False)
    # STL repeats each vertex per triangle; weld only bit-identical ones (no tolerance,
    # which would merge distinct vertices of sub-millimetre parts).
    verts, inverse = np.unique(np.asarray(loaded.vertices, dtype=float), axis=0, return_inverse=True)
    tris = inverse.reshape(-1)[np.asarray(loaded.faces, dtype=np.int64)]
    return verts * np.asarray(scale, dtype=float), tris


def new_mesh_data(name: str, verts: np.ndarray, tris: np.ndarray) -> bpy.types.Mesh:
    """Mesh data holding exactly these triangles. Not Mesh.validate(): it also drops a face
    that repeats another's vertices, which a closed pipeline mesh can hold (a two-sided fin)
    and which the mesh then needs to stay watertight."""
    tris = np.asarray(tris, dtype=np.int64).reshape(-1, 3)
    if len(tris) and (tris.min() < 0 or tris.max() >= len(verts)):
        raise ValueError(f"mesh {name!r}: a triangle refers to a vertex that does not exist")
    tris = tris[(tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])]
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(verts))
    me.vertices.foreach_set("co", np.asarray(verts, dtype=np.float32).ravel())
    n = len(tris)
    me.loops.add(3 * n)
    me.loops.foreach_set("vertex_index", np.asarray(tris, dtype=np.int32).ravel())
    me.polygons.add(n)
    me.polygons.foreach_set("loop_start", np.arange(0, 3 * n, 3, dtype=np.int32))
    me.update(calc_edges=True)
    return me


def mesh_arrays(me: bpy.types.Mesh) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (object space) and triangles of a mesh datablock (triangulated on the fly)."""
    verts = np.empty(3 * len(me.vertices), dtype=np.float32)
    me.vertices.foreach_get("co", verts)
    me.calc_loop_triangles()
    tris = np.empty(3 * len(me.loop_triangles), dtype=np.int32)
    me.loop_triangles.foreach_get("vertices", tris)
    return verts.reshape(-1, 3).astype(float), tris.reshape(-1, 3).astype(np.int64)


def evaluated_arrays(ob_eval) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (object space) and triangles of an evaluated object, via a temporary
    mesh that is freed again (the user's data is never touched)."""
    me = ob_eval.to_mesh()
    try:
        return mesh_arrays(me)
    finally:
        ob_eval.to_mesh_clear()


def transform(verts: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    m = np.asarray(matrix, dtype=float)
    return verts @ m[:3, :3].T + m[:3, 3]


def write_stl(path: Path, verts: np.ndarray, tris: np.ndarray) -> Path:
    trimesh.Trimesh(verts, tris, process=False).export(str(path), file_type="stl")
    return path


def is_watertight(tris: np.ndarray) -> bool:
    """Every edge shared by exactly two triangles, consistently oriented."""
    if len(tris) == 0:
        return False
    edges = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    directed, counts = np.unique(edges, axis=0, return_counts=True)
    if (counts != 1).any():
        return False
    undirected = np.sort(directed, axis=1)
    _, ucounts = np.unique(undirected, axis=0, return_counts=True)
    return bool((ucounts == 2).all())
