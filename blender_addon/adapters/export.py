"""Rig -> files, without UI: refuse when the check list has errors, gather into a
temporary folder, write all or nothing (the exporters stage their output), and
optionally validate the result."""

from __future__ import annotations

import tempfile
from pathlib import Path

from scan2sim.exporters.formats import format_of, output_units, write_model
from scan2sim.exporters.model import ModelError

from .check import check_rig
from .gather import GatherSettings, gather_model


def refuse_on_errors(arm) -> list:
    issues = check_rig(arm)
    errors = [i for i in issues if i.severity == "ERROR"]
    if errors:
        shown = "; ".join(i.message for i in errors[:3])
        more = f" (and {len(errors) - 3} more, see the Check panel)" if len(errors) > 3 else ""
        raise ModelError(f"export refused: rig {arm.name!r} has {len(errors)} error(s): {shown}{more}")
    return issues


def export_rig(arm, path: str | Path, fmt: str | None = None, units: str = "auto", validate: bool = False):
    """Write the rig's Model to `path` in `units` (si, mm-g, or auto as `scan2sim convert`
    chooses); returns (written path, validation results)."""
    refuse_on_errors(arm)
    fmt = format_of(path, fmt)
    with tempfile.TemporaryDirectory(prefix="scan2sim_export_") as tmp:
        model = gather_model(arm, GatherSettings(Path(tmp)))
        chosen, _note = output_units(model, fmt, units)
        # The file browser asked before an existing file is named; only scan2sim's own files are replaced.
        out = write_model(model, path, fmt, chosen, force=True)
    results = []
    if validate:
        from ..bridge.validate import validate_file
        results = validate_file(out, fmt)
    return out, results
