"""All-or-nothing output folders: build in a hidden sibling, rename on success."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

from scan2sim.errors import UserError


@contextlib.contextmanager
def staged_dir(out: str | Path, force: bool = False):
    out = Path(out)
    if out.exists() and not force:
        raise UserError(f"{out} already exists; remove it or pass --force to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        yield stage
        if out.exists():
            shutil.rmtree(out)
        os.replace(stage, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
