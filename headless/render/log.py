"""The run log as the render job needs it: read with the headless reader, cut to
its last complete step, with a warning for every sign of an unfinished run (a
status other than 'finished', rows past `n_complete`, unwritten rows, or a file
cut short on disk, which HDF5 refuses to open until it is padded back to the
length its superblock records)."""

from __future__ import annotations

import re
import shutil
import tempfile
import warnings
from pathlib import Path

import h5py

from scan2sim.blender_addon.replay.animation import LogData
from scan2sim.errors import UserError

from scan2sim.exporters.runlog import read_log

class RenderWarning(UserWarning):
    """Something in the log was left out of the render (it still renders)."""


def warn(message: str) -> None:
    warnings.warn(message, RenderWarning, stacklevel=3)


_TRUNCATED = re.compile(r"eof = (\d+).*stored_eof = (\d+)")


def _padded_copy(path: Path, message: str, tmp: Path) -> Path | None:
    m = _TRUNCATED.search(message)
    if not m or int(m.group(2)) <= int(m.group(1)):
        return None
    copy = tmp / path.name
    shutil.copyfile(path, copy)
    with open(copy, "r+b") as f:
        f.truncate(int(m.group(2)))
    return copy


def load_for_render(path: str | Path) -> LogData:
    """The log's complete steps as LogData; `warnings` say what was left out."""
    path = Path(path)
    warnings: list[str] = []
    with tempfile.TemporaryDirectory(prefix="scan2sim-log-") as tmp:
        source = path
        try:
            with h5py.File(path, "r"):  # HDF5 refuses a file cut short: pad a copy below
                pass
        except OSError as e:
            padded = _padded_copy(path, str(e), Path(tmp)) if path.is_file() else None
            if padded is None:
                read_log(path)  # raises the reader's own message
                raise
            warnings.append(f"{path} is cut short on disk ({e.__class__.__name__}); reading what is left")
            source = padded
            try:
                with h5py.File(source, "r") as f:
                    f["times"]
            except (OSError, KeyError, RuntimeError) as e2:
                raise UserError(f"{path} is cut short and its remaining part cannot be read ({e2}); "
                                "rerun the simulation") from None
        try:
            log = read_log(source)
        except (OSError, KeyError, ValueError, RuntimeError) as e:
            raise UserError(f"{path} is damaged beyond its last complete step ({e}); rerun the simulation") from None
    log.path = path  # not the padded copy
    note = log.unfinished()
    if note:
        warnings.append(note)
    return LogData.from_run_log(log, warnings)
