"""The common path of every XML model writer (SDF, MJCF, URDF): checks, units, meshes
beside the file, the document moved into place all or nothing, the muscles side file."""

from __future__ import annotations

from pathlib import Path

from scan2sim.outputs import check_output, file_mark

from .files import copy_meshes, staged_output
from .model import Model


def write_xml_model(model: Model, path: str | Path, units, to_xml, muscles_side_file: bool = False,
                    checks=(), force: bool = False, inputs=()) -> Path:
    """The common path of every XML writer: check the model, convert it to `units`,
    copy its meshes, build the document with `to_xml(model_in_units, mesh_uris)` and
    move it into place, all or nothing. SDF and URDF keep muscles in a side file."""
    from lxml import etree

    from .checks import check_model
    from .sidecar import sidecar_path, write_muscles_sidecar
    from .units import copy_model, to_units

    path = Path(path)
    check_output(path, "model-file", inputs, force, "output")
    check_model(model)
    m = copy_model(to_units(model, units))
    for check in checks:
        check(m)
    with staged_output(path, "model-file", force, [*inputs, *m.mesh_paths()]) as stage:
        doc = to_xml(m, copy_meshes(m, stage))
        if not isinstance(doc, etree._ElementTree):
            doc = etree.ElementTree(doc)
        # What lets --force replace this file later (scan2sim.outputs).
        doc.getroot().addprevious(etree.Comment(f" {file_mark('model-file')} "))
        doc.write(str(stage / path.name), xml_declaration=True, encoding="utf-8", pretty_print=True)
        if muscles_side_file:
            write_muscles_sidecar(m, stage, path.name)
    if muscles_side_file and not m.muscles:
        # A side file from an earlier export would give the reader muscles this model lacks.
        sidecar_path(path).unlink(missing_ok=True)
    return path
