"""Reading one mesh file under the input policy: a regular file within the size
limit, its format from its extension, and a sentence (not a parser's exception)
when it is truncated or not a mesh."""

from __future__ import annotations

import struct
from pathlib import Path

from scan2sim.inputs import check_input

from .model import ModelError

FORMATS = {".stl": "stl", ".obj": "obj", ".ply": "ply", ".off": "off", ".glb": "glb", ".gltf": "gltf",
           ".dae": "dae"}


def _check_stl(path: Path, data: bytes) -> None:
    if data[:5].lower() == b"solid" and b"facet" in data[:1024]:
        return  # ASCII STL: trimesh parses it
    if len(data) < 84:
        raise ModelError(f"mesh {path} is {len(data)} bytes, too short for an STL file; re-export it")
    (n,) = struct.unpack_from("<I", data, 80)
    if len(data) < 84 + 50 * n:
        raise ModelError(f"mesh {path} is truncated: its header promises {n} triangles "
                         f"({84 + 50 * n} bytes) but it has {len(data)} bytes; re-export it")


def load_mesh(path: str | Path, what: str = "mesh", process: bool = True):
    """A trimesh.Trimesh from `path`, processed as trimesh does by default (`process`
    False: the file's vertices as they are, none merged)."""
    import io

    import trimesh

    from scan2sim.inputs import read_input_bytes
    p = check_input(path, what, "mesh", error=ModelError)
    kind = FORMATS.get(p.suffix.lower())
    if kind is None:
        raise ModelError(f"{what} {p}: unknown mesh format {p.suffix!r}; use one of {', '.join(sorted(FORMATS))}")
    data = read_input_bytes(p, what, "mesh", error=ModelError)
    if kind == "stl":
        _check_stl(p, data)
    try:
        mesh = trimesh.load(io.BytesIO(data), file_type=kind, force="mesh", process=process)
    except Exception as e:  # noqa: BLE001 - a parser's failure on a bad file, told as a sentence
        raise ModelError(f"{what} {p} cannot be read as {kind.upper()} ({type(e).__name__}); re-export it") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ModelError(f"{what} {p} holds no triangles; re-export it")
    return mesh
