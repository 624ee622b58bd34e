"""The binned route (`scan2sim mesh --bin N`): the scan is streamed slab by slab
and thresholded at full resolution, and each N x N x N block keeps only its
count of inside voxels (0..N^3, uint8). Morphology runs on the binned mask
(count >= N^3/2); marching cubes runs on count - N^3/2 at level 0, so the
surface sits at half occupancy of the full-resolution mask, placed where the
full-resolution mesh sits. The volume is never held whole: peak memory is one
slab plus the binned counts (1/N^3 of the volume)."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, replace

import numpy as np
from scan2sim.progress import tqdm

from scan2sim.errors import UserError

from .binarize import BinarizeOptions, clean_mask

MAX_BIN = 6
"""N^3 must fit in uint8."""

EXACTLY_HALF = 0.25
"""Field value of a block with exactly N^3/2 inside voxels (even N): inside, as the
mask says, but not 0, which would put a vertex on the block centre and leave
slivers that fast-simplification cannot collapse (decimation stalls and pymeshfix
then fails). Of the values tried, 0.25 moved the volume least (docs/mesh-pipeline.md, "The binned route")."""


@dataclass(frozen=True)
class BinnedCounts:
    counts: np.ndarray
    """(z, y, x) uint8, inside voxels per N^3 block; blocks past the volume's end count only real voxels."""
    n: int
    threshold: float


def check_bin(n: int) -> int:
    if not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_BIN:
        raise UserError(f"--bin {n!r}: give a whole number of voxels per block from 1 (no binning) to {MAX_BIN}")
    return int(n)


def count_field(counts: np.ndarray, n: int) -> np.ndarray:
    """float32 field, level 0, positive exactly where count >= N^3/2: the count minus
    N^3/2, so the surface sits at half occupancy of the full-resolution mask."""
    half = np.float32(n ** 3 / 2)
    out = np.empty(counts.shape, np.float32)
    for z0 in range(0, len(counts), 64):
        c = counts[z0:z0 + 64]
        out[z0:z0 + 64] = c.astype(np.float32) - half
        if n % 2 == 0:
            out[z0:z0 + 64][c == half] = EXACTLY_HALF
    return out


def _block_sum(m: np.ndarray, n: int) -> np.ndarray:
    """Sum of n x n x n blocks of a uint8 array whose shape is a multiple of n."""
    for axis in range(3):
        parts = [m[(slice(None),) * axis + (slice(i, None, n),)] for i in range(n)]
        out = parts[0].copy()
        for p in parts[1:]:
            out += p
        m = out
    return m


def _slab_mask(block: np.ndarray, z0: int, t1: float, t2: float | None, box) -> np.ndarray:
    mask = block >= t1
    if t2 is not None and box is not None:
        (bz0, bz1), (by0, by1), (bx0, bx1) = box
        a, b = max(bz0, z0), min(bz1, z0 + len(block))
        if a < b:
            mask[a - z0:b - z0, by0:by1, bx0:bx1] = block[a - z0:b - z0, by0:by1, bx0:bx1] >= t2
    return mask


def stream_counts(data, n: int, t1: float, t2: float | None = None, box=None, where: str = "volume",
                  slab_blocks: int = 16, progress: bool = True) -> BinnedCounts:
    """Threshold `data` (any array-like read by z slabs: a SliceStack, a memory map)
    and count inside voxels per n^3 block, one slab of `slab_blocks` x n slices at a time."""
    nz, ny, nx = data.shape
    out = np.zeros((math.ceil(nz / n), math.ceil(ny / n), math.ceil(nx / n)), np.uint8)
    pad_y, pad_x = out.shape[1] * n - ny, out.shape[2] * n - nx
    step = slab_blocks * n
    lo, hi, inside = np.inf, -np.inf, 0
    for z0 in tqdm(range(0, nz, step), desc=f"threshold + bin {n}", unit="slab", file=sys.stderr,
                   disable=not progress or nz < 4 * step):
        z1 = min(z0 + step, nz)
        block = np.asarray(data[z0:z1])
        lo, hi = min(lo, float(block.min())), max(hi, float(block.max()))
        mask = _slab_mask(block, z0, t1, t2, box)
        del block
        inside += int(np.count_nonzero(mask))
        pad_z = -(z1 - z0) % n
        m = np.pad(mask.view(np.uint8), ((0, pad_z), (0, pad_y), (0, pad_x))) if pad_z or pad_y or pad_x \
            else mask.view(np.uint8)
        out[z0 // n:z0 // n + m.shape[0] // n] = _block_sum(m, n)
    if inside == 0:
        raise UserError(f"{where}: threshold {t1:g} keeps no voxel (values range {lo:g} to {hi:g}); "
                        "lower --threshold or use --threshold otsu")
    if inside == nz * ny * nx:
        raise UserError(f"{where}: threshold {t1:g} keeps every voxel; raise --threshold")
    return BinnedCounts(out, n, t1)


def binned_options(opts: BinarizeOptions, n: int) -> BinarizeOptions:
    """Morphology sizes given in full-resolution voxels, in binned voxels."""
    return replace(opts, closing=max(1, round(opts.closing / n)) if opts.closing > 0 else 0,
                   min_component=math.ceil(opts.min_component / n ** 3))


def clean_counts(binned: BinnedCounts, opts: BinarizeOptions, spacing=None) -> np.ndarray:
    """The counts after morphology on the binned mask: blocks it adds become full
    (N^3), blocks it removes empty (0); `counts >= N^3/2` is the cleaned mask."""
    n3 = binned.n ** 3
    counts = binned.counts
    raw = counts >= n3 / 2
    if not raw.any():
        raise UserError(f"threshold {binned.threshold:g} leaves no {binned.n}^3 block at least half inside; "
                        "use a smaller --bin or lower --threshold")
    block = None if spacing is None else tuple(binned.n * float(s) for s in spacing)
    clean = clean_mask(raw.copy(), binned_options(opts, binned.n), block)
    counts = counts.copy()
    counts[clean & ~raw] = n3
    counts[raw & ~clean] = 0
    return counts


def to_full_resolution(verts: np.ndarray, n: int) -> np.ndarray:
    """Binned voxel indices -> full-resolution voxel indices: block i's centre is
    at n*i + (n-1)/2."""
    return verts * n + (n - 1) / 2


def binned_surface(data, spacing, n: int, opts: BinarizeOptions, slabs: int = 4, workers: int = 2,
                   where: str = "volume", progress: bool = True):
    """The body's surface (metres) from a grey scan through the binned route, and the threshold used."""
    from . import surface
    from .binarize import threshold_value
    t = threshold_value(data, opts.threshold)
    binned = stream_counts(data, n, t, opts.second_threshold, opts.second_box, where, progress=progress)
    field = count_field(clean_counts(binned, opts, spacing), n)
    del binned
    v, f = surface.marching_cubes_chunked(field, 0.0, slabs, workers, progress)
    return surface.to_trimesh(to_full_resolution(v, n), f, spacing), t
