"""Staging outputs all or nothing, copying meshes next to a model, and resolving
mesh URIs (relative, model://, package://, file://) inside a model directory."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

from scan2sim.outputs import output_with_files

from .model import Mesh, Model, ModelError, resolve_inside


def staged_output(out_file: Path, kind: str = "model-file", force: bool = False, inputs=()):
    """A staging folder for `out_file` and the files beside it (meshes/, side files),
    under the output policy of scan2sim.outputs: all or nothing, nothing replaced
    that scan2sim did not write, existing outputs only with `force`."""
    return output_with_files(out_file, kind, inputs=inputs, force=force, option="output")


FOREIGN_MESHES = (".vtp",)
"""Mesh formats engines cannot read (OpenSim's VTK PolyData): written as STL."""


def vtp_to_stl(src: Path, dest: Path) -> None:
    """A VTK PolyData file as a binary STL of its triangles (VTK, the mesh extra)."""
    try:
        from vtkmodules.vtkFiltersCore import vtkTriangleFilter
        from vtkmodules.vtkIOGeometry import vtkSTLWriter
        from vtkmodules.vtkIOXML import vtkXMLPolyDataReader
    except ImportError:
        raise ModelError(f"mesh {src} is a VTK file; reading it needs VTK: pip install vtk") from None
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(src))
    reader.Update()
    poly = reader.GetOutput()
    if poly is None or poly.GetNumberOfPoints() == 0:
        raise ModelError(f"mesh {src} is not a readable VTK PolyData file (or holds no points); fix or remove it")
    triangles = vtkTriangleFilter()
    triangles.SetInputData(poly)
    triangles.Update()
    writer = vtkSTLWriter()
    writer.SetFileName(str(dest))
    writer.SetFileTypeToBinary()
    writer.SetInputData(triangles.GetOutput())
    if writer.Write() != 1:
        raise ModelError(f"could not write {dest} from the VTK mesh {src}")


def copy_meshes(model: Model, stage: Path, subdir: str = "meshes") -> dict[str, str]:
    """Copy every mesh file into `stage/subdir`; return absolute source -> relative URI.
    Files of the same name but different content get distinct names."""
    mapping: dict[str, str] = {}
    used: dict[str, str] = {}
    for src in model.mesh_paths():
        p = Path(src)
        if not p.is_file():
            raise ModelError(f"mesh file {src} does not exist; fix the path or regenerate the mesh")
        name = p.name if p.suffix.lower() not in FOREIGN_MESHES else p.stem + ".stl"
        if name in used and used[name] != src:
            digest = hashlib.sha1(src.encode()).hexdigest()[:8]
            name = f"{p.stem}_{digest}{p.suffix}"
        used[name] = src
        rel = f"{subdir}/{name}"
        dest = stage / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        if p.suffix.lower() in FOREIGN_MESHES:
            vtp_to_stl(p, dest)
        else:
            shutil.copyfile(p, dest)
        mapping[src] = rel
    return mapping


def resolve_mesh_uri(uri: str, model_dir: Path, allow_outside: bool, where: str, root: Path | None = None) -> str:
    """Absolute path for a mesh URI in a file that lies in `model_dir`; the result must
    stay inside `root` (default `model_dir`) unless `allow_outside`.

    model://NAME/rest and package://NAME/rest are looked up as `rest` under the
    model directory and as NAME/rest under it and its parents, the usual layouts of
    a Gazebo model folder or a ROS package."""
    uri = uri.strip()
    if uri.startswith("file://"):
        return str(resolve_inside(model_dir, uri[len("file://"):], allow_outside, where, root))
    for scheme in ("model://", "package://"):
        if uri.startswith(scheme):
            rest = uri[len(scheme):]
            pkg, _, sub = rest.partition("/")
            candidates = [Path(model_dir) / sub]
            for anc in [model_dir, *Path(model_dir).resolve().parents]:
                candidates.append(anc / pkg / sub)
                if anc.name == pkg:
                    candidates.append(anc / sub)
            for c in candidates:
                if c.is_file():
                    return str(resolve_inside(model_dir, str(c), allow_outside, where, root))
            raise ModelError([(where, f"mesh {uri!r} not found under {model_dir} or a folder named {pkg!r} above it")])
    if "://" in uri:
        raise ModelError([(where, f"mesh URI {uri!r} uses an unsupported scheme; use a relative path")])
    return str(resolve_inside(model_dir, uri, allow_outside, where, root))


def relative_meshes(model: Model, mapping: dict[str, str]) -> None:
    """Point every mesh of `model` (a copy) at its relative URI."""
    for lk in model.links:
        for g in (*lk.visuals, *lk.collisions):
            if isinstance(g.geometry, Mesh):
                g.geometry = Mesh(mapping[g.geometry.path], g.geometry.scale)
