"""`scan2sim mesh`: volume -> binarize -> (symmetrize, cut) -> surfaces -> clean ->
smooth -> decimate -> repair -> mass, one watertight STL per part in metres plus
summary.json, written all or nothing."""

from __future__ import annotations

import contextlib
import json
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import trimesh
from scan2sim.progress import tqdm

from scan2sim.errors import UserError
from scan2sim.inputs import read_input_text
from scan2sim.names import unique_stems
from scan2sim.outputs import check_output, output_dir
from scan2sim.processes import worker_pool

from . import binned, surface
from .binarize import BinarizeOptions, binarize, check_fill_mode, threshold_map, threshold_value
from .clean import keep_components, taubin_smooth
from .decimate import decimate, decimate_within
from .density import Calibration, part_inertials
from .distance import sampled_distance
from .inertials import WATER
from .repair import repair
from .segment import Cut, apply_cuts, symmetrize
from .volume import ROI, Volume, read_names, read_volume

SUMMARY = "summary.json"


@dataclass(frozen=True)
class MeshOptions:
    binarize: BinarizeOptions = BinarizeOptions()
    labels: str | None = None
    """A label volume matching the scan (same shape before the ROI), splitting the body into parts."""
    classes: tuple = ()
    """Tissue classes (classes.TissueClass, highest threshold first): each its own part."""
    names: str | None = None
    symmetrize: str | None = None
    """'R' or 'L': the side to keep and mirror; None = no mirroring."""
    sagittal_centre: float | None = None
    cuts: tuple[Cut, ...] = ()
    keep_components: int = 1
    smooth: int = 0
    decimate_ratio: float | None = 0.25
    decimate_faces: int | None = None
    max_error: float | None = None
    """Largest Hausdorff distance (voxels) decimation may move a part from its undecimated
    surface: the part keeps the faces that takes, beyond the ratio or face count."""
    density: float = WATER
    calibration: Calibration | None = None
    """Grey value -> kg/m^3: masses and inertia tensors from each part's voxels instead of `density`."""
    workers: int = 2
    slabs: int = 4
    error_samples: int = 500
    bin: int = 1
    """Mesh N x N x N blocks of the thresholded scan (the binned route, streamed); 1 = full resolution."""
    voxel_m: float = 0.0
    """The smallest voxel edge (m), set from the scan: --max-error's voxel."""
    surface: str = "grey"
    """'grey': sub-voxel surface from the grey values where they agree with the mask;
    'mask': the mask's own surface (mask_surface: compiled, vertices at voxel-edge midpoints)."""


SURFACES = ("grey", "mask")


@dataclass
class PartSummary:
    name: str
    file: str
    faces: int
    faces_before: int
    volume_m3: float
    mass_kg: float
    watertight: bool
    hausdorff_m: float
    mean_error_m: float
    label: int | None = None
    com_m: list[float] | None = None
    """Centre of mass (model frame) from the calibrated voxels; None: from the mesh at `density`."""
    inertia_kg_m2: list[float] | None = None
    """(ixx, iyy, izz, ixy, ixz, iyz) about com_m, from the calibrated voxels."""


@dataclass
class Summary:
    source: str
    voxel_size_m: list[float]
    shape_zyx: list[int]
    density: float | None
    """kg/m^3 of every part; None when a density calibration gave each voxel its own."""
    threshold: float | None
    parts: list[PartSummary] = field(default_factory=list)
    fill_holes: str = "3d"
    fill_holes_max_m3: float | None = None
    density_calibration: dict | None = None
    surface: str = "grey"
    """How the surface was placed: 'grey' (sub-voxel, from the grey values) or 'mask'."""
    classes: dict | None = None
    """Tissue classes, name -> threshold, when --classes split the body."""
    max_error_voxels: float | None = None
    """The decimation's bound on each part's Hausdorff distance (voxels of the smallest edge), if any."""

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1) + "\n"

    @classmethod
    def read(cls, folder: str | Path) -> "Summary":
        path = Path(folder) / SUMMARY
        if not Path(folder).is_dir():
            raise UserError(f"parts folder {folder} does not exist; run `scan2sim mesh` to make it")
        text = read_input_text(path, "parts summary", "summary")
        try:
            d = json.loads(text)
            parts = [PartSummary(**p) for p in d.pop("parts")]
            return cls(**d, parts=parts)
        except (OSError, ValueError, TypeError, KeyError) as e:
            raise UserError(f"{path}: cannot read the parts summary ({e}); run `scan2sim mesh` to make it") from None


def _labels_for(vol: Volume, opts: MeshOptions, roi: ROI) -> tuple[np.ndarray | None, dict[int, str]]:
    if opts.labels is None:
        return None, {}
    lab = read_volume(opts.labels, roi, spacing=vol.spacing, kind="labels")
    if lab.data.shape != vol.data.shape:
        raise UserError(f"{opts.labels}: label volume is {lab.data.shape} (z, y, x) but the scan is "
                        f"{vol.data.shape}; they must cover the same voxels")
    names = read_names(opts.names) if opts.names else lab.names
    return np.asarray(lab.data), names or _default_names(lab.data)


def _default_names(labels: np.ndarray) -> dict[int, str]:
    return {int(k): f"part_{int(k)}" for k in np.unique(labels) if k > 0}


def _check_binned(vol: Volume, opts: MeshOptions) -> None:
    unsupported = [what for what, used in (("a label volume as input", vol.kind == "labels"),
                                           ("--labels", opts.labels is not None), ("--rig cuts", bool(opts.cuts)),
                                           ("--symmetrize", opts.symmetrize is not None)) if used]
    if unsupported:
        raise UserError(f"--bin {opts.bin} meshes the whole body as one part and cannot be combined with "
                        f"{', '.join(unsupported)}; drop --bin (full resolution) or those options")


def check_classes(opts: MeshOptions, kind: str | None) -> None:
    if not opts.classes:
        return
    used = [what for what, on in (("--labels", opts.labels is not None), ("--bin", opts.bin > 1),
                                  ("--second-threshold", opts.binarize.second_threshold is not None),
                                  ("--rig cuts", bool(opts.cuts)), ("--symmetrize", opts.symmetrize is not None),
                                  ("a label volume as input", kind == "labels")) if on]
    if used:
        raise UserError(f"--classes splits the body by grey value and cannot be combined with {', '.join(used)}; "
                        "drop one of them")


def check_surface(opts: MeshOptions) -> None:
    if opts.surface not in SURFACES:
        raise UserError(f"--surface {opts.surface!r} is unknown; use one of {', '.join(SURFACES)}")
    if opts.surface != "mask":
        return
    if opts.bin > 1:
        raise UserError(f"--bin {opts.bin} meshes the block counts, not the mask, and cannot be combined with "
                        "--surface mask; drop one of them")
    if opts.symmetrize:
        raise UserError("--symmetrize mirrors the grey-value field and cannot be combined with --surface mask; "
                        "drop one of them")


def _check_calibration(vol: Volume, opts: MeshOptions) -> None:
    unsupported = [what for what, used in (("a label volume as input (it has no grey values)", vol.kind == "labels"),
                                           (f"--bin {opts.bin}", opts.bin > 1),
                                           ("--symmetrize", opts.symmetrize is not None)) if used]
    if unsupported:
        raise UserError(f"--density-calibration reads each voxel's grey value and cannot be combined with "
                        f"{', '.join(unsupported)}; give the grey scan at full resolution, or use --density")


def surfaces_from_volume(vol: Volume, opts: MeshOptions, roi: ROI = ROI(), progress: bool = True):
    """Meshes per part name (metres, model frame), label ids, the threshold used, and
    with a density calibration each part's inertial from its voxels (else {})."""
    cal = opts.calibration
    if cal is not None:
        _check_calibration(vol, opts)
    check_surface(opts)
    check_classes(opts, vol.kind)
    on_mask = opts.surface == "mask"
    if binned.check_bin(opts.bin) > 1:
        _check_binned(vol, opts)
        mesh, t = binned.binned_surface(vol.data, vol.spacing, opts.bin, opts.binarize, opts.slabs, opts.workers,
                                        vol.source, progress)
        return {"body": mesh}, {"body": None}, t, {}
    if vol.kind == "labels":
        labels = np.asarray(vol.data)
        names = read_names(opts.names) if opts.names else (vol.names or _default_names(labels))
        mask = labels > 0
        if not mask.any():
            raise UserError(f"{vol.source}: the label volume holds no segment (all zero)")
        field = None if on_mask else surface.mask_field(mask)
        t = None
    else:
        t = opts.classes[-1].threshold if opts.classes else threshold_value(vol.data, opts.binarize.threshold)
        bopts = BinarizeOptions(**{**asdict(opts.binarize), "threshold": t})
        mask = binarize(vol.data, bopts, where=vol.source, spacing=vol.spacing)
        tmap = threshold_map(vol.data.shape, t, bopts.second_threshold, bopts.second_box)
        if opts.classes:
            from .classes import class_labels
            labels = class_labels(vol.data, opts.classes, mask)
            meshes = class_surfaces(vol, labels, opts, progress)
            inertials = {} if cal is None else part_inertials(
                vol.data, mask, labels, {k + 1: c.name for k, c in enumerate(opts.classes)}, vol.spacing, cal)
            return meshes, {n: k + 1 for k, c in enumerate(opts.classes) for n in [c.name] if n in meshes}, t, inertials
        labels, names = _labels_for(vol, opts, roi)
        if labels is None and not (opts.cuts or opts.symmetrize):
            # The one-body route: the compiled surface of the mask, its vertices placed by the
            # grey values (as Lewiner's on surface.signed_field) unless --surface mask, closed
            # half a voxel beyond the scan's faces where the body runs out of it.
            from .mask_surface import grey_levels, mask_surface  # numba: not in the add-on's Python
            from .runs import find_runs
            grey = {} if on_mask else dict(grey=np.asarray(vol.data), levels=grey_levels(
                t, bopts.second_threshold, bopts.second_box))
            inertials = {} if cal is None else part_inertials(vol.data, mask, None, {}, vol.spacing, cal)
            body = find_runs(mask, True)
            del mask  # the surface reads the runs: the mask's memory goes before it is made
            v, f = mask_surface(None, max(opts.slabs, 2 * opts.workers), opts.workers, progress, closed=True,
                                runs=body, **grey)
            return {"body": surface.to_trimesh(v, f, vol.spacing)}, {"body": None}, t, inertials
        field = None if on_mask else surface.signed_field(vol.data, mask, tmap)
        if labels is None:
            labels, names = mask.astype(np.int32), {1: "body"}
    if opts.cuts:
        labels, names = apply_cuts(labels, names, list(opts.cuts), vol.spacing)
    if opts.symmetrize:
        field, labels, names = symmetrize(field, labels, names, opts.sagittal_centre, opts.symmetrize)
        names = {k: v for k, v in names.items() if k in set(np.unique(labels).tolist())}
    if vol.kind == "labels" or on_mask:
        near = np.where(mask, labels, 0)
    else:
        near = surface.nearest_labels(labels, mask)
    meshes = surface.part_surfaces(field, near, names, vol.spacing, opts.workers, progress,
                                   "mask" if on_mask else "lewiner")
    inertials = {} if cal is None else part_inertials(vol.data, mask, near, names, vol.spacing, cal)
    return meshes, {v: k for k, v in names.items()}, t, inertials


def class_surfaces(vol: Volume, labels: np.ndarray, opts: MeshOptions, progress: bool) -> dict[str, trimesh.Trimesh]:
    """One closed surface per tissue class (labels: classes.class_labels): the compiled
    surface of its voxels, each vertex where the grey value crosses the threshold that
    edge crosses, so neighbouring classes meet on the same faces."""
    from .mask_surface import grey_levels, mask_surface
    out = {}
    for k, c in enumerate(tqdm(opts.classes, desc="class surfaces", unit="class", file=sys.stderr,
                               disable=not progress)):
        mine = labels == k + 1
        if not mine.any():
            continue
        grey = {} if opts.surface == "mask" else dict(grey=np.asarray(vol.data), levels=grey_levels(
            c.threshold, above=[h.threshold for h in opts.classes[:k]]))
        # The highest class joins its diagonal corners, the others split theirs, so a class
        # and the one above it cut an ambiguous face alike (two lower ones may leave a sliver).
        v, f = mask_surface(mine, max(opts.slabs, 2 * opts.workers), opts.workers, False, closed=True,
                            join=k == 0, **grey)
        out[c.name] = surface.to_trimesh(v, f, vol.spacing)
    if not out:
        raise UserError("no voxel of the body reaches any --classes threshold; check the class values")
    return out


def finish_part(name: str, mesh: trimesh.Trimesh, opts: MeshOptions,
                workers: int = 1) -> tuple[trimesh.Trimesh, float, float, int]:
    """clean -> smooth -> decimate (on `workers` processes) -> repair; returns the part,
    its surface error and faces before."""
    mesh = keep_components(mesh, keep=opts.keep_components)
    before = len(mesh.faces)
    if opts.smooth > 0:
        mesh = taubin_smooth(mesh, opts.smooth)
    reference = mesh
    if opts.max_error is not None and (opts.decimate_ratio is not None or opts.decimate_faces is not None):
        mesh = decimate_within(mesh, opts.max_error * opts.voxel_m, opts.decimate_ratio, opts.decimate_faces,
                               opts.error_samples, lambda m: repair(m, name))
    else:
        if opts.decimate_ratio is not None or opts.decimate_faces is not None:
            mesh = decimate(mesh, opts.decimate_ratio, opts.decimate_faces, workers)
        mesh = repair(mesh, name)
    # Not trimesh's closest point, which is many times slower on a full-resolution
    # reference; this is exact to rounding on the same kind of samples (vertices and area).
    err = sampled_distance(reference, mesh, opts.error_samples, vertices=True)
    return mesh, err.hausdorff, err.mean, before


def _finish_job(name: str):
    mesh, opts = surface._SHARED["meshes"][name], surface._SHARED["opts"]
    m, h, e, before = finish_part(name, mesh, opts)
    return name, np.asarray(m.vertices), np.asarray(m.faces), h, e, before


def finish_parts(meshes: dict[str, trimesh.Trimesh], opts: MeshOptions, progress: bool = True):
    surface._SHARED.update(meshes=meshes, opts=opts)
    out = {}
    try:
        bar = tqdm(total=len(meshes), desc="clean, decimate, repair", unit="part", file=sys.stderr,
                   disable=not progress)
        order = sorted(meshes, key=lambda n: -len(meshes[n].faces))
        with contextlib.ExitStack() as stack:
            if len(order) == 1:
                # One part (the one-body route): its decimation uses the workers instead.
                m, h, e, before = finish_part(order[0], meshes[order[0]], opts, opts.workers)
                results = iter([(order[0], m.vertices, m.faces, h, e, before)])
            elif opts.workers <= 1:
                results = map(_finish_job, order)
            else:
                results = stack.enter_context(worker_pool(opts.workers)).map(_finish_job, order)
            for name, v, f, h, e, before in results:
                out[name] = (trimesh.Trimesh(v, f, process=False), h, e, before)
                bar.update()
        bar.close()
    finally:
        surface._SHARED.clear()
    return {n: out[n] for n in meshes}


def mesh_volume(input_path: str | Path, out: str | Path, opts: MeshOptions = MeshOptions(), roi: ROI = ROI(),
                spacing=None, kind: str | None = None, force: bool = False, progress: bool = True) -> Summary:
    """Run the whole chain and write `out`/NAME.stl + summary.json (all or nothing)."""
    inputs = [input_path, opts.labels, opts.names, opts.calibration.source if opts.calibration else None]
    check_surface(opts)
    check_classes(opts, kind)
    out = check_output(out, "parts", inputs, force)
    vol = read_volume(input_path, roi, spacing=spacing, kind=kind, progress=progress, lazy=opts.bin > 1)
    meshes, ids, t, inertials = surfaces_from_volume(vol, opts, roi, progress)
    spacing, shape = list(vol.spacing), list(vol.data.shape)
    del vol  # the scan is not needed past its surfaces: its memory goes before decimation
    opts = replace(opts, voxel_m=float(min(spacing)))
    if opts.bin > 1 and opts.decimate_ratio is not None:
        # A binned surface has about 1/N^2 of the full-resolution faces: the ratio stays one of those.
        opts = replace(opts, decimate_ratio=min(1.0, opts.decimate_ratio * opts.bin ** 2))
    done = finish_parts(meshes, opts, progress)
    cal = opts.calibration
    summary = Summary(str(input_path), spacing, shape, None if cal else opts.density, t,
                      fill_holes=check_fill_mode(opts.binarize.fill_holes),
                      fill_holes_max_m3=opts.binarize.fill_holes_max,
                      density_calibration=cal.to_json() if cal else None, surface=opts.surface,
                      max_error_voxels=opts.max_error,
                      classes={c.name: c.threshold for c in opts.classes} or None)
    stems = unique_stems(done)
    with output_dir(out, "parts", inputs, force) as stage:
        for name, (mesh, h, e, before) in done.items():
            mesh.export(stage / f"{stems[name]}.stl")
            part = PartSummary(name, f"{stems[name]}.stl", len(mesh.faces), before, float(mesh.volume),
                               float(mesh.volume * opts.density), bool(mesh.is_watertight), h, e, ids.get(name))
            if cal is not None:
                inertial = inertials[name]
                part.mass_kg, part.com_m, part.inertia_kg_m2 = inertial.mass, list(inertial.com), list(inertial.inertia)
            summary.parts.append(part)
        (stage / SUMMARY).write_text(summary.to_json())
    return summary


def summary_table(summary: Summary) -> str:
    rows = [("part", "faces", "volume mm3", "mass mg", "watertight", "Hausdorff um", "mean um")]
    for p in summary.parts:
        rows.append((p.name, f"{p.faces}", f"{p.volume_m3 * 1e9:.5f}", f"{p.mass_kg * 1e6:.5f}",
                     "yes" if p.watertight else "NO", f"{p.hausdorff_m * 1e6:.2f}", f"{p.mean_error_m * 1e6:.2f}"))
    total_mass = sum(p.mass_kg for p in summary.parts)
    total_faces = sum(p.faces for p in summary.parts)
    rows.append(("total", f"{total_faces}", f"{sum(p.volume_m3 for p in summary.parts) * 1e9:.5f}",
                 f"{total_mass * 1e6:.5f}", "", "", ""))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.insert(len(lines) - 1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
