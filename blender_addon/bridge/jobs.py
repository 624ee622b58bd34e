"""Mesh-pipeline work the add-on hands off: auto-rig part meshes (from a rig
spec, or a tree guessed from how the parts touch) and mesh a scan.

Plain Python, no bpy. Blender ships neither scipy nor scikit-image, which the
pipeline needs, so external.py runs this file's source as a script in the
configured scan2sim Python (`python -c SOURCE JOB.json`); where Blender's own
Python has the packages it is called in-process instead. A job is a JSON dict;
its result is written to job["result"] as JSON."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

COLLISION_KINDS = {"mesh": "MESH", "hull": "HULL", "capsule": "CAPSULE", "box": "BOX", "sphere": "SPHERE",
                   "vhacd": "DECOMPOSITION"}
"""The pipeline's collision kinds -> the add-on's link collision kinds."""

LAYOUT_DOFS = {"NONE": [], "PITCH": ["pitch"], "PITCH_YAW": ["pitch", "yaw"], "BALL": ["roll", "pitch", "yaw"]}


def _load_parts(paths: dict[str, str]):
    import trimesh

    from scan2sim.errors import UserError
    from scan2sim.mesh_pipeline.repair import is_closed
    out = {}
    for name, path in paths.items():
        # Loaded as `scan2sim build` loads a parts folder, so both give the same model.
        mesh = trimesh.load(path, force="mesh")
        if not is_closed(mesh):
            raise UserError(f"auto-rig: mesh {name!r} is not watertight; close it (or re-run the mesh pipeline) "
                            "so its mass and joint centres can be computed")
        out[name] = mesh
    return out


def contact_areas(parts: dict, tol: float):
    """(names, symmetric matrix of contact areas, matrix of gaps): the area of a part's
    surface within `tol` of another part's vertices, and the closest vertex distance."""
    import numpy as np
    from scipy.spatial import cKDTree
    names = list(parts)
    n = len(names)
    area = np.zeros((n, n))
    gap = np.full((n, n), np.inf)
    trees = {k: cKDTree(parts[k].vertices) for k in names}
    for i, a in enumerate(names):
        m = parts[a]
        # Vertex areas, so a finely meshed corner does not outweigh a broad contact.
        w = np.zeros(len(m.vertices))
        np.add.at(w, m.faces.ravel(), np.repeat(m.area_faces / 3, 3))
        for j, b in enumerate(names):
            if i != j:
                d, _ = trees[b].query(m.vertices)
                area[i, j] = w[d <= tol].sum()
                gap[i, j] = d.min()
    return names, np.maximum(area, area.T), np.minimum(gap, gap.T)


def guess_tree(parts: dict, tol: float, root: str | None = None) -> tuple[str, dict[str, str]]:
    """(root, {part: parent}): the spanning tree with the largest contact areas (ties and
    parts that touch nothing by the smallest gap), rooted at `root` or the largest part."""
    from scan2sim.errors import UserError
    names, area, gap = contact_areas(parts, tol)
    if root is None:
        root = max(names, key=lambda k: float(parts[k].volume))
    elif root not in parts:
        raise UserError(f"auto-rig: root {root!r} is not one of the selected meshes ({', '.join(names)})")
    edges = sorted((-area[i, j], gap[i, j], names[i], names[j], i, j)
                   for i in range(len(names)) for j in range(i + 1, len(names)))
    group = list(range(len(names)))

    def find(x):
        while group[x] != x:
            group[x] = group[group[x]]
            x = group[x]
        return x

    adjacent: dict[str, list[str]] = {k: [] for k in names}
    for *_, i, j in edges:
        ri, rj = find(i), find(j)
        if ri != rj:
            group[ri] = rj
            adjacent[names[i]].append(names[j])
            adjacent[names[j]].append(names[i])
    parents, stack = {}, [root]
    while stack:
        cur = stack.pop()
        for nxt in sorted(adjacent[cur]):
            if nxt != root and nxt not in parents:
                parents[nxt] = cur
                stack.append(nxt)
    return root, parents


def layout_spec(parts: dict, tol: float, name: str, root: str | None, dofs: str, density: float,
                collision: str) -> dict:
    """A rig spec (the YAML's dict form) guessed from the parts' layout."""
    root, parents = guess_tree(parts, tol, root)
    return {"name": name, "root": root, "density": density, "collision": collision,
            "parts": {child: {"parent": parent, "joint": f"{parent}_{child}", "dofs": list(LAYOUT_DOFS[dofs])}
                      for child, parent in parents.items()}}


def auto_rig(job: dict) -> dict:
    """Parts (STL paths, model frame) + a rig spec (a file, or guessed from the layout) ->
    a model directory at job["out"] (meshes stripped: the add-on binds the user's own)."""
    import dataclasses

    from scan2sim.exporters.model_json import write_model_json
    from scan2sim.mesh_pipeline.build import build_model
    from scan2sim.mesh_pipeline.inertials import part_densities
    from scan2sim.mesh_pipeline.rig import load_rig, parse_rig
    parts = _load_parts(job["parts"])
    if job.get("spec"):
        spec = load_rig(job["spec"])
    else:
        lay = job["layout"]
        spec = parse_rig(layout_spec(parts, job["voxel"], lay["name"], lay.get("root") or None, lay["dofs"],
                                     lay["density"], lay["collision"]), "layout of the selected meshes")
    kind = job.get("collision") or spec.collision
    with tempfile.TemporaryDirectory(prefix="scan2sim-autorig-") as tmp:
        # Collisions are the add-on's to make (from the bound meshes), so none are fitted here.
        model = build_model(parts, spec, Path(tmp), "mesh", job["voxel"])
        bare = dataclasses.replace(model, links=[dataclasses.replace(lk, visuals=[], collisions=[])
                                                 for lk in model.links])
        write_model_json(bare, job["out"])
    densities = part_densities({n: float(m.volume) for n, m in parts.items()}, spec.density, spec.masses,
                               spec.groups)
    return {"model": str(Path(job["out"]) / "model.json"), "densities": densities,
            "collision": COLLISION_KINDS.get(kind, "MESH"), "root": spec.root,
            "parents": {p.name: p.parent for p in spec.parts.values()}}


def mesh_scan(job: dict) -> dict:
    """`scan2sim mesh` with job["argv"] (its command line options); the parts folder it wrote."""
    import argparse

    from scan2sim.mesh_pipeline.cli import COMMANDS
    add_arguments, run = COMMANDS["mesh"]
    parser = argparse.ArgumentParser(prog="scan2sim mesh")
    add_arguments(parser)
    run(parser.parse_args(job["argv"]))
    return {"parts": parser.parse_args(job["argv"]).out}


JOBS = {"auto_rig": auto_rig, "mesh_scan": mesh_scan}


def run_job(name: str, job: dict) -> dict:
    result = JOBS[name](job)
    Path(job["result"]).write_text(json.dumps(result))
    return result


def main(argv: list[str]) -> int:
    from scan2sim.errors import UserError
    name, job_file = argv
    try:
        run_job(name, json.loads(Path(job_file).read_text()))
    except UserError as e:
        print(f"scan2sim: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
