"""`scan2sim addon build --out DIR`: the Blender extension zip (no bpy needed)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from .package import PLATFORMS


def default_cache() -> Path:
    return Path(os.environ.get("SCAN2SIM_WHEEL_CACHE", Path.home() / ".cache" / "scan2sim" / "wheels"))


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    b = sub.add_parser("build", help="write scan2sim-VERSION.zip (a Blender 4.2+ extension and legacy add-on)")
    b.add_argument("--out", type=Path, required=True, help="folder for the zip")
    b.add_argument("--wheels", type=Path, default=None,
                   help="wheel cache (default $SCAN2SIM_WHEEL_CACHE or ~/.cache/scan2sim/wheels)")
    b.add_argument("--platform", action="append", choices=sorted(PLATFORMS), default=None,
                   help="Blender platform to bundle wheels for (repeatable; default all)")
    b.add_argument("--offline", action="store_true", help="use only the wheel cache, never pip download")
    b.add_argument("--force", action="store_true", help="replace a zip scan2sim built before")


def run(args) -> int:
    from .package import build_extension
    out = build_extension(args.out, args.wheels or default_cache(), args.platform, args.offline, args.force)
    print(out)
    return 0


COMMANDS = {"addon": (add_arguments, run)}
