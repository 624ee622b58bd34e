"""`scan2sim sample`, `scan2sim mesh`, `scan2sim build`."""

from __future__ import annotations

import argparse

from scan2sim.errors import UserError
from scan2sim.numbers import check_number, number


def _sample_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="folder to write (scan/, labels.npz, names.json, rig.yaml, truth.json)")
    p.add_argument("--seed", type=number(lo=0, integer=True), default=0)
    p.add_argument("--stack", choices=("slices", "tiff"), default="slices",
                   help="a folder of TIFF slices (default) or one multi-page scan.tif")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")


def _sample_run(args) -> int:
    from pathlib import Path

    from .synthetic import THRESHOLD, WING_THRESHOLD, write_sample
    out = Path(args.out)
    write_sample(out, args.seed, args.stack, force=args.force)
    import json
    truth = json.loads((out / "truth.json").read_text())
    box = ",".join(f"{a}:{b}" for a, b in truth["wing_box_zyx"])
    scan = out / ("scan" if args.stack == "slices" else "scan.tif")
    print(f"wrote {out}: {len(truth['parts'])} parts, {truth['total_mass_kg'] * 1e6:.4f} mg at "
          f"{truth['density']:g} kg/m^3\nnext:\n  scan2sim mesh {scan} --threshold {THRESHOLD} "
          f"--second-threshold {WING_THRESHOLD} --second-box {box} --labels {out / 'labels.npz'} --out parts/\n"
          f"  scan2sim build parts/ --rig {out / 'rig.yaml'} --out model/")
    return 0


def _mesh_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", help="TIFF slice folder, .tif stack, .npy/.npz, .nrrd, .nii(.gz) or DICOM folder")
    p.add_argument("--out", required=True, help="parts folder to write (one STL per part + summary.json)")
    p.add_argument("--voxel-size", help="e.g. 3.27683um, or z,y,x: 1.5mm,0.957mm,0.957mm (default: from the file)")
    p.add_argument("--threshold", default="otsu", help="grey value of the body surface, or 'otsu' (default)")
    p.add_argument("--second-threshold", type=number(), help="threshold for a thin structure inside --second-box")
    p.add_argument("--second-box", help="z0:z1,y0:y1,x0:x1 (voxels) where --second-threshold applies")
    p.add_argument("--closing", type=number(lo=0, hi=64, integer=True), default=0, help="closing radius in voxels (default 0)")
    p.add_argument("--fill-holes", choices=("3d", "slices", "none"), default="3d",
                   help="3d (default): fill only cavities enclosed in 3-D, so shells (bone, cuticle, a chest "
                        "around its lungs) stay hollow; slices: also fill each 2-D slice first - RISK: every "
                        "slice through a hollow bone or organ is a ring, so its cavity is filled and its volume "
                        "and mass come out too large; none: no filling")
    p.add_argument("--no-fill-holes", action="store_true", help="same as --fill-holes none")
    p.add_argument("--fill-holes-max", type=number(lo=0, unit="mm^3"), metavar="MM3",
                   help="fill only cavities up to this volume in mm^3 (small pores), leave larger ones hollow")
    p.add_argument("--min-component", type=number(lo=0, integer=True), default=64, help="drop components below this many voxels")
    p.add_argument("--keep-largest", type=number(lo=0, integer=True), default=0, help="keep only the k largest components of the mask")
    p.add_argument("--classes", metavar="NAME:VALUE,...",
                   help="tissue classes by threshold, e.g. bone:226,soft:-100: a body voxel belongs to the class of "
                        "the highest threshold it reaches, and each class is its own part (the lowest threshold "
                        "is the body's; replaces --threshold)")
    p.add_argument("--label-volume", action="store_true", help="INPUT is a label volume (segment ids), not a scan")
    p.add_argument("--labels", help="a label volume matching the scan that splits the body into parts")
    p.add_argument("--names", help="names table for the labels (JSON {\"1\": \"Thorax\"} or CSV id,name)")
    p.add_argument("--rig", help="rig spec whose 'cuts' split parts by planes")
    p.add_argument("--symmetrize", choices=("R", "L"), help="mirror this side onto the other (RF... -> LF...)")
    p.add_argument("--sagittal-centre", type=number(), help="midline y index for --symmetrize (default: the body's)")
    p.add_argument("--slices", help="slice range START:STOP")
    p.add_argument("--crop", help="crop box y0:y1,x0:x1 (voxels)")
    p.add_argument("--smooth", type=number(lo=0, hi=1000, integer=True), default=0, help="Taubin smoothing iterations (volume kept)")
    p.add_argument("--decimate", type=number(lo=0, hi=1, lo_open=True), default=0.25, help="keep this fraction of faces (default 0.25; 1 = none)")
    p.add_argument("--faces", type=number(lo=4, integer=True), help="decimate each part to about this many faces instead")
    p.add_argument("--max-error", type=number(lo=0, lo_open=True), metavar="VOXELS",
                   help="keep the faces needed for each part's Hausdorff distance to its undecimated surface to "
                        "stay within this many voxels (of the smallest voxel edge), beyond --decimate or --faces")
    p.add_argument("--keep-components", type=number(lo=0, integer=True), default=1, help="components kept per part (0 = all)")
    p.add_argument("--density", type=number(lo=0, hi=1e5, lo_open=True, unit="kg/m^3"),
                   help="kg/m^3 of every part (default 1000, water)")
    p.add_argument("--density-calibration", metavar="FILE.csv",
                   help="grey value -> density: a CSV with columns value,density_kg_m3 (e.g. HU of a phantom's "
                        "inserts and their densities), linear between points and clamped at the ends; each part's "
                        "mass, centre of mass and inertia tensor then come from its voxels")
    p.add_argument("--bin", type=number(lo=1, hi=6, integer=True), default=1,
                   help="mesh N x N x N blocks of the thresholded scan, streamed slab by slab (2 to 6; default 1: "
                        "full resolution); one body part, no --labels, cuts or --symmetrize")
    p.add_argument("--surface", choices=("grey", "mask"), default="grey",
                   help="grey (default): the surface placed between voxels by their grey values; mask: the "
                        "thresholded mask's own surface, on voxel-edge midpoints (no sub-voxel placement, "
                        "several times faster at full resolution)")
    p.add_argument("--workers", type=number(lo=1, hi=256, integer=True), default=2, help="processes (default 2)")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")


def _fill_max(mm3: float | None) -> float | None:
    """mm^3 -> m^3."""
    return None if mm3 is None else mm3 * 1e-9


def _mesh_run(args) -> int:
    from .binarize import BinarizeOptions, parse_box
    from .pipeline import MeshOptions, mesh_volume, summary_table
    from .rig import load_rig
    from .segment import Cut
    from .units import parse_voxel_size
    from .volume import ROI
    t = args.threshold
    if t != "otsu":
        try:
            t = float(t)
        except ValueError:
            raise UserError(f"--threshold: {t!r} is neither a number nor 'otsu'") from None
        check_number(t, "--threshold")
    if (args.second_threshold is None) != (args.second_box is None):
        raise UserError("--second-threshold and --second-box go together")
    calibration = None
    if args.density_calibration:
        if args.density is not None:
            raise UserError("--density and --density-calibration exclude each other: give one density for every "
                            "part, or a calibration for every voxel")
        from .density import read_calibration
        calibration = read_calibration(args.density_calibration)
    classes = ()
    if args.classes:
        from .classes import parse_classes
        if args.threshold != "otsu":
            raise UserError("--classes sets the thresholds (the lowest is the body's); drop --threshold")
        classes = parse_classes(args.classes)
    cuts = ()
    if args.rig:
        cuts = tuple(Cut.from_spec(c, i) for i, c in enumerate(load_rig(args.rig).cuts))
    opts = MeshOptions(
        binarize=BinarizeOptions(t, args.second_threshold, parse_box(args.second_box) if args.second_box else None,
                                 args.closing, "none" if args.no_fill_holes else args.fill_holes,
                                 _fill_max(args.fill_holes_max), args.min_component, args.keep_largest),
        labels=args.labels, names=args.names, classes=classes, symmetrize=args.symmetrize,
        sagittal_centre=args.sagittal_centre,
        cuts=cuts, keep_components=args.keep_components, smooth=args.smooth,
        decimate_ratio=None if args.faces else args.decimate, decimate_faces=args.faces, max_error=args.max_error,
        density=1000.0 if args.density is None else args.density, calibration=calibration,
        workers=max(1, args.workers), bin=args.bin, surface=args.surface)
    summary = mesh_volume(args.input, args.out, opts, ROI.parse(args.slices, args.crop),
                          parse_voxel_size(args.voxel_size) if args.voxel_size else None,
                          "labels" if args.label_volume else None, force=args.force)
    print(summary_table(summary))
    print(f"wrote {len(summary.parts)} parts to {args.out}")
    return 0


def _build_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("parts", help="parts folder written by scan2sim mesh")
    p.add_argument("--rig", required=True, help="rig spec (YAML)")
    p.add_argument("--out", required=True, help="model directory to write (model.json, meshes/, model.sdf, model.xml)")
    p.add_argument("--collision", choices=("mesh", "hull", "capsule", "box", "sphere", "decomposition", "vhacd"),
                   help="collision shape per part (default: the rig spec's, else mesh); decomposition: "
                        "convex hulls from CoACD, written per part")
    p.add_argument("--coacd-threshold", type=number(lo=0, hi=1, lo_open=True), default=0.05,
                   help="decomposition: largest concavity left per hull, relative to the part (default 0.05)")
    p.add_argument("--coacd-max-hulls", type=number(lo=-1, integer=True), default=-1, help="decomposition: hulls per part at most (-1: any)")
    p.add_argument("--coacd-resolution", type=number(lo=10, integer=True), default=2000, help="decomposition: samples per piece (default 2000)")
    p.add_argument("--coacd-preprocess-resolution", type=number(lo=10, integer=True), default=50,
                   help="decomposition: voxel resolution of CoACD's manifold pre-pass (default 50)")
    p.add_argument("--coacd-mcts-iterations", type=number(lo=1, integer=True), default=150, help="decomposition: tree search iterations")
    p.add_argument("--coacd-seed", type=number(lo=0, integer=True), default=0, help="decomposition: random seed (default 0)")
    p.add_argument("--units", choices=("mm-g", "si"), default="mm-g",
                   help="units of model.sdf and model.xml (default mm-g; model.json is always SI)")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")


def _build_run(args) -> int:
    from .build import build_model_dir
    from .collision import Decomposition
    decomposition = Decomposition(args.coacd_threshold, args.coacd_max_hulls, args.coacd_preprocess_resolution,
                                  args.coacd_resolution, args.coacd_mcts_iterations, seed=args.coacd_seed)
    model = build_model_dir(args.parts, args.rig, args.out, args.collision, args.force, units=args.units,
                            decomposition=decomposition)
    print(f"wrote {args.out}: {len(model.links)} links, {len(model.joints)} joints, {len(model.dofs)} DoFs, "
          f"{model.total_mass() * 1e6:.4f} mg")
    return 0


COMMANDS = {"sample": (_sample_args, _sample_run), "mesh": (_mesh_args, _mesh_run), "build": (_build_args, _build_run)}
