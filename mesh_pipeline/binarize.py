"""Grey scan -> body mask: global threshold (value or Otsu), a second threshold
inside its own box (thin wings are dimmer than cuticle), closing, hole filling,
and removal of small components.

Hole filling closes by default only cavities enclosed in 3-D (background that
cannot reach the volume's border), so shells stay shells: a skull keeps its
cranial cavity, lungs inside a chest wall stay air. Filling each 2-D slice is an
explicit choice ("slices"): every axial slice through a closed shell is a ring,
so it fills the cavity of any hollow organ or bone the slices cut across."""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scan2sim.progress import tqdm

from scan2sim.errors import UserError

Box = tuple[tuple[int, int], tuple[int, int], tuple[int, int]]
"""(z0, z1), (y0, y1), (x0, x1) in voxels of the volume as read."""


@dataclass(frozen=True)
class BinarizeOptions:
    threshold: float | str = "otsu"
    second_threshold: float | None = None
    second_box: Box | None = None
    closing: int = 0
    """Radius in voxels of the closing ball; 0 = none."""
    fill_holes: str = "3d"
    """'3d' (cavities enclosed in 3-D), 'slices' (per 2-D slice, then 3-D: fills hollow
    structures that slices cut as rings) or 'none'."""
    fill_holes_max: float | None = None
    """Largest cavity filled, in m^3 (None: every enclosed cavity); needs the voxel size."""
    min_component: int = 64
    """Components smaller than this many voxels are dropped."""
    keep_largest: int = 0
    """Keep only the k largest components (0: keep all above min_component)."""


def otsu(data: np.ndarray) -> float:
    """Otsu's threshold on a subsample, as a value for `data >= t`: scikit-image's
    is for `data > t` (on a two-level scan it is the dark level itself)."""
    from skimage.filters import threshold_otsu
    step = max(1, int(round((data.size / 4e6) ** (1 / 3))))
    t = float(threshold_otsu(np.asarray(data[::step, ::step, ::step])))
    return float(np.floor(t) + 1) if np.issubdtype(data.dtype, np.integer) else float(np.nextafter(t, np.inf))


def threshold_value(data: np.ndarray, threshold: float | str) -> float:
    return otsu(data) if threshold == "otsu" else float(threshold)


def parse_box(text: str) -> Box:
    """`z0:z1,y0:y1,x0:x1`."""
    try:
        parts = [tuple(int(v) for v in p.split(":")) for p in text.split(",")]
        if len(parts) != 3 or any(len(p) != 2 or p[0] >= p[1] or p[0] < 0 for p in parts):
            raise ValueError
    except ValueError:
        raise UserError(f"--second-box: cannot read {text!r}; write z0:z1,y0:y1,x0:x1 in voxels, "
                        "0 <= start < stop") from None
    return tuple(parts)  # type: ignore[return-value]


def threshold_map(shape, t1: float, t2: float | None, box: Box | None):
    """The threshold at each voxel, as a function applied to a z slab (no full-size array)."""
    def for_slab(z0: int, z1: int) -> np.ndarray | float:
        if t2 is None or box is None:
            return t1
        t = np.full((z1 - z0, shape[1], shape[2]), t1, dtype=np.float32)
        (bz0, bz1), (by0, by1), (bx0, bx1) = box
        a, b = max(bz0, z0), min(bz1, z1)
        if a < b:
            t[a - z0:b - z0, by0:by1, bx0:bx1] = t2
        return t
    return for_slab


FILL_MODES = ("3d", "slices", "none")


def check_fill_mode(mode) -> str:
    """The fill mode as a string; booleans of older callers read True as '3d'."""
    if mode is True:
        return "3d"
    if mode is False or mode is None:
        return "none"
    if mode not in FILL_MODES:
        raise UserError(f"--fill-holes {mode!r} is unknown; use one of {', '.join(FILL_MODES)}")
    return mode


def binarize(data: np.ndarray, opts: BinarizeOptions = BinarizeOptions(), where: str = "volume",
             spacing=None) -> np.ndarray:
    """Boolean mask (z, y, x) of the body. Raises UserError for a threshold that keeps nothing."""
    t1 = threshold_value(data, opts.threshold)
    tmap = threshold_map(data.shape, t1, opts.second_threshold, opts.second_box)
    mask = np.empty(data.shape, dtype=bool)

    def slab(z0: int) -> None:
        z1 = min(z0 + 16, data.shape[0])
        np.greater_equal(np.asarray(data[z0:z1]), tmap(z0, z1), out=mask[z0:z1])

    starts = range(0, data.shape[0], 16)
    if isinstance(data, np.ndarray):
        # numpy compares without the GIL; a lazy reader is read in order, on one thread.
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(2) as pool:
            list(pool.map(slab, starts))
    else:
        for z0 in starts:
            slab(z0)
    if not mask.any():
        lo, hi = float(np.min(data)), float(np.max(data))
        raise UserError(f"{where}: threshold {t1:g} keeps no voxel (values range {lo:g} to {hi:g}); "
                        "lower --threshold or use --threshold otsu")
    if mask.all():
        raise UserError(f"{where}: threshold {t1:g} keeps every voxel; raise --threshold")
    return clean_mask(mask, opts, spacing)


def fill_holes(mask: np.ndarray, mode: str = "3d", max_voxels: float | None = None) -> np.ndarray:
    """`mask` with its holes filled, in place. `max_voxels`: only cavities of at most
    this many voxels are filled (per cavity, 6-connected background, as scipy's
    binary_fill_holes sees it)."""
    from . import runs
    mode = check_fill_mode(mode)
    if mode == "none":
        return mask
    mask = np.ascontiguousarray(mask, dtype=bool)
    if mode == "3d":
        runs.fill_enclosed(mask, max_voxels)
        return mask
    before = mask.copy() if max_voxels is not None else None
    runs.fill_enclosed(mask, planar=True)
    runs.fill_enclosed(mask)
    if before is not None:
        np.greater(mask, before, out=before)
        added = runs.find_runs(before, True)
        labels, n = runs.label_runs(added, 6)
        too_big = runs.sizes(added, labels, n) > max_voxels
        runs.paint(mask, added, too_big[labels], False)
    return mask


def clean_mask(mask: np.ndarray, opts: BinarizeOptions, spacing=None) -> np.ndarray:
    from . import runs
    if opts.closing > 0:
        r = opts.closing
        ball = np.linalg.norm(np.mgrid[-r:r + 1, -r:r + 1, -r:r + 1], axis=0) <= r
        # Pad so the closing does not glue the body to the volume's border.
        padded = np.pad(mask, r)
        mask = ndimage.binary_closing(padded, structure=ball)[r:-r, r:-r, r:-r]
    max_voxels = None
    if opts.fill_holes_max is not None:
        if spacing is None:
            raise UserError("--fill-holes-max needs the voxel size; pass --voxel-size")
        max_voxels = opts.fill_holes_max / float(np.prod(spacing))
    mask = fill_holes(mask, opts.fill_holes, max_voxels)
    mask = np.ascontiguousarray(mask, dtype=bool)
    if opts.keep_largest > 0:
        runs.keep_largest(mask, opts.keep_largest, connectivity=26)
    if opts.min_component > 1:
        runs.remove_small(mask, opts.min_component, connectivity=26)
    if not mask.any():
        raise UserError(f"every component is smaller than {opts.min_component} voxels; lower --min-component")
    return mask.astype(bool, copy=False)
