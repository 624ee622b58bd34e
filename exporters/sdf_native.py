"""The SDF scanner (sdf_scan.c: one libxml2 SAX pass that hands the reader its
numbers and names), built on first use against the system libxml2 and cached. Where
it cannot be built, or it declines a file, the element reader in sdf.py reads the
file alone, with the same result.

    python -m scan2sim.exporters.sdf_native    # build now (again after a failure), print where
"""

from __future__ import annotations

from pathlib import Path

from scan2sim import native

from .meta import NAMESPACE
from .transforms import IDENTITY, Pose

SOURCE = Path(__file__).with_name("sdf_scan.c")


def scanner(force: bool = False):
    return native.extension(SOURCE, "_sdf_scan", "libxml-2.0", ["-I/usr/include/libxml2"], ["-lxml2"], force=force)


def scan(data: bytes):
    """What sdf_scan.c's `scan` gives for the document, or None: the element reader reads it."""
    module = scanner()
    return module.scan(data, Pose, IDENTITY, NAMESPACE) if module is not None else None


if __name__ == "__main__":
    import subprocess
    import sys

    try:
        print(scanner(force=True).__file__)
    except subprocess.CalledProcessError as e:
        sys.exit(f"cannot build the SDF scanner:\n{e.stderr}")
