"""`scan2sim convert` and `scan2sim validate`."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from . import kept
from .chains import NOMINAL_KEY
from .checks import model_problems, principal_moments, units_hint
from .collector import collector_paused
from .formats import FORMATS, format_of, output_units, read_model, write_model
from .model import ModelError
from .units import UNITS, units_named


def _add_read_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--from", dest="src_format", choices=FORMATS, help="input format (default: from the extension)")
    p.add_argument("--input-units", choices=list(UNITS),
                   help="units the input is written in, for files that do not say (NeuroMechFly's SDF: mm-g); "
                        "default: what the file records, else si")
    p.add_argument("--model-dir", type=Path,
                   help="folder mesh paths must stay inside (default: the input file's folder)")
    p.add_argument("--allow-outside-paths", action="store_true",
                   help="accept mesh paths that leave the model folder (only for files you trust)")


def _read(args) -> object:
    units = units_named(args.input_units) if args.input_units else None
    model = read_model(args.input, args.src_format, units=units, allow_outside_paths=args.allow_outside_paths,
                       model_dir=args.model_dir)
    return model


@collector_paused()
def _checked(args, model) -> None:
    """Refuse a model with problems (every one listed); for a sound one, say what reading
    changed or doubts (merged frames, units that make no animal). A failing input gets its
    one sentence alone."""
    moments = principal_moments([lk.inertial for lk in model.links])  # for the checks and the units hint
    problems = model_problems(model, moments=moments)
    if problems:
        raise ModelError(problems, source=str(args.input))
    merged = model.meta.get("merged_massless_links")
    if merged:
        shown = ", ".join(f"{a} into {b}" for a, b in list(merged.items())[:5]) + (", ..." if len(merged) > 5 else "")
        print(f"scan2sim: note: {args.input}: {len(merged)} massless links held by fixed joints are frames, not "
              f"bodies, and were merged ({shown})", file=sys.stderr)
    nominal = model.meta.get(NOMINAL_KEY)
    if nominal:
        print(f"scan2sim: note: {args.input}: {len(nominal)} massless link{'s' if len(nominal) > 1 else ''} at the "
              f"base ({', '.join(nominal[:5])}{', ...' if len(nominal) > 5 else ''}) {'are' if len(nominal) > 1 else 'is'} "
              "fixed to the world, as PyBullet fixes a massless base, with a nominal mass", file=sys.stderr)
    hint = units_hint(model, model.meta.get("source_units", "si"), moments)
    if hint:
        print(f"scan2sim: warning: {args.input}: {hint}", file=sys.stderr)
    held = kept.summary(model.meta.get(kept.KEY))
    if held:
        print(f"scan2sim: warning: {args.input}: {held}", file=sys.stderr)


def add_convert_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", type=Path, help="model.json (or its folder), .sdf, .xml (MJCF) or .urdf")
    p.add_argument("output", type=Path, help="output file (.sdf, .xml, .urdf) or model folder / model.json")
    p.add_argument("--to", dest="dst_format", choices=FORMATS, help="output format (default: from the extension)")
    p.add_argument("--units", default="auto", choices=["auto", *UNITS],
                   help="units to write (mm-g: lengths in mm, masses in g, for PyBullet at insect scale); "
                        "auto (the default): si, except MJCF that MuJoCo would refuse in si (an insect), "
                        "which is written in mm-g with a note")
    p.add_argument("--sdf-flavor", default="standard", choices=["standard", "pybullet"],
                   help="pybullet: anchor a tethered model to a massless 'world' link, which PyBullet needs "
                        "and libsdformat refuses")
    p.add_argument("--force", action="store_true",
                   help="replace an output scan2sim wrote before (never another program's files)")
    _add_read_options(p)


def run_convert(args) -> int:
    model = _read(args)
    _checked(args, model)
    fmt = format_of(args.output, args.dst_format)
    if args.sdf_flavor != "standard" and fmt != "sdf":
        raise ModelError("--sdf-flavor applies to SDF output only")
    options = {"flavor": args.sdf_flavor} if fmt == "sdf" else {}
    units, note = output_units(model, fmt, args.units)
    if note:
        print(f"scan2sim convert: note: {note}", file=sys.stderr)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", kept.LeftOut)
        out = write_model(model, args.output, fmt, units=units, force=args.force, inputs=[args.input], **options)
    for w in caught:
        if issubclass(w.category, kept.LeftOut):
            print(f"scan2sim convert: warning: {args.output}: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    print(f"wrote {out} ({len(model.links)} links, {len(model.joints)} joints, {len(model.dofs)} DoFs, "
          f"{units.name})")
    return 0


def add_validate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", type=Path, help="model.json (or its folder), .sdf, .xml (MJCF) or .urdf")
    _add_read_options(p)


def run_validate(args) -> int:
    model = _read(args)
    _checked(args, model)  # exit 2 as for every bad input; each problem on its own line below the sentence
    print(f"{args.input}: ok — {len(model.links)} links, {len(model.joints)} joints, {len(model.dofs)} DoFs, "
          f"{model.base} base, total mass {model.total_mass():.6g} kg")
    return 0


COMMANDS = {
    "convert": (add_convert_arguments, run_convert),
    "validate": (add_validate_arguments, run_validate),
}
