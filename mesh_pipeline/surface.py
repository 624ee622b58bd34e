"""Marching cubes (Lewiner, scikit-image) over overlapping z slabs in parallel
processes, stitched exactly; per-label surfaces sharing their boundaries.
`backend="vtk"` uses VTK's flying edges instead (multi-threaded, one call):
the same vertices, a different triangulation where a cube is ambiguous (see
docs/mesh-pipeline.md); its x, y, z output is turned into the z, y, x order
and winding that scikit-image gives.

Slabs share one voxel plane. Every cube belongs to exactly one slab, so faces are
never duplicated; vertices on a shared plane are computed by both slabs from the
same two voxel values and welded by their (identical) coordinates. The result is
one whole-volume call's surface up to vertex order."""

from __future__ import annotations

import sys

import numpy as np
import trimesh
from scan2sim.progress import tqdm

from scan2sim.errors import UserError
from scan2sim.processes import worker_pool

from .slabs import slab_bounds, weld

# Fork children inherit the arrays here instead of receiving pickled copies.
_SHARED: dict = {}


def _pool(workers: int):
    return worker_pool(workers, "fork")


BACKENDS = ("lewiner", "vtk", "mask")
"""mask: mesh_pipeline.mask_surface on the mask itself (part surfaces without a field only)."""


def _check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise UserError(f"marching cubes backend {backend!r} is unknown; use one of {', '.join(BACKENDS)}")
    if backend == "vtk":
        try:
            import vtkmodules.vtkFiltersCore  # noqa: F401
        except ImportError:
            raise UserError("the vtk marching cubes backend needs VTK: pip install vtk") from None


def _vtk_mc(block: np.ndarray, level: float, threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    from vtkmodules.util import numpy_support
    from vtkmodules.vtkCommonCore import vtkSMPTools
    from vtkmodules.vtkCommonDataModel import vtkImageData
    from vtkmodules.vtkFiltersCore import vtkFlyingEdges3D
    smp = vtkSMPTools()
    # A forked worker must not touch a thread pool its parent started: run it sequentially.
    if threads <= 1:
        smp.SetBackend("Sequential")
    else:
        smp.SetBackend("STDThread")
        smp.Initialize(threads)
    # Flying edges reads integer voxels as they are: a uint8 mask needs no float copy.
    if block.dtype == bool:
        block = block.view(np.uint8)
    if block.dtype not in (np.uint8, np.int16, np.uint16, np.float32, np.float64):
        block = block.astype(np.float32)
    block = np.ascontiguousarray(block)
    image = vtkImageData()
    image.SetDimensions(block.shape[2], block.shape[1], block.shape[0])
    image.GetPointData().SetScalars(numpy_support.numpy_to_vtk(block.ravel(), deep=False))
    fe = vtkFlyingEdges3D()
    fe.SetInputData(image)
    fe.SetValue(0, level)
    fe.ComputeNormalsOff()
    fe.ComputeGradientsOff()
    fe.ComputeScalarsOff()
    fe.Update()
    out = fe.GetOutput()
    if out.GetNumberOfPoints() == 0:
        return np.empty((0, 3)), np.empty((0, 3), dtype=np.int64)
    xyz = numpy_support.vtk_to_numpy(out.GetPoints().GetData())
    faces = numpy_support.vtk_to_numpy(out.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    # Reading x, y, z as z, y, x mirrors the surface; keeping VTK's winding then
    # gives the same (inward) orientation as scikit-image's z, y, x output.
    return xyz[:, ::-1].astype(np.float64), faces.astype(np.int64)


def _mc(block: np.ndarray, level: float, backend: str = "lewiner", threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    from skimage.measure import marching_cubes
    if block.size == 0 or not (block.min() < level < block.max()):
        return np.empty((0, 3)), np.empty((0, 3), dtype=np.int64)
    if backend == "vtk":
        return _vtk_mc(block, level, threads)
    verts, faces, _, _ = marching_cubes(block, level=level, method="lewiner")
    return verts.astype(np.float64), faces.astype(np.int64)


def _slab_job(z0: int, z1: int):
    field, level = _SHARED["field"], _SHARED["level"]
    block = np.asarray(field[z0:z1 + 1], dtype=np.float32)
    verts, faces = _mc(block, level, _SHARED.get("backend", "lewiner"))
    verts[:, 0] += z0
    return verts, faces


def marching_cubes_chunked(field: np.ndarray, level: float, slabs: int = 2, workers: int = 2,
                           progress: bool = True, backend: str = "lewiner") -> tuple[np.ndarray, np.ndarray]:
    """Vertices (z, y, x in voxel units, float64) and faces, as skimage's Lewiner gives.
    The vtk backend ignores `slabs`: one call on `workers` threads, no copy of the field."""
    _check_backend(backend)
    if backend == "vtk":
        with tqdm(total=1, desc="marching cubes (vtk)", unit="call", file=sys.stderr, disable=not progress) as bar:
            out = _mc(field, level, "vtk", workers)
            bar.update()
        return out
    bounds = slab_bounds(field.shape[0], slabs)
    _SHARED.update(field=field, level=level, backend=backend)
    try:
        if workers <= 1 or len(bounds) == 1:
            parts = [_slab_job(a, b) for a, b in tqdm(bounds, desc="marching cubes", unit="slab",
                                                      file=sys.stderr, disable=not progress)]
        else:
            with _pool(workers) as pool:
                futures = [pool.submit(_slab_job, a, b) for a, b in bounds]
                parts = [f.result() for f in tqdm(futures, desc="marching cubes", unit="slab",
                                                   file=sys.stderr, disable=not progress)]
    finally:
        _SHARED.clear()
    return weld(parts, [a for a, _ in bounds[1:]])


def to_trimesh(verts: np.ndarray, faces: np.ndarray, spacing, offset=(0, 0, 0)) -> trimesh.Trimesh:
    """Voxel-index (z, y, x) vertices -> a mesh in metres (x, y, z), outward normals.
    Reversing the axes mirrors the surface, so the winding is reversed too."""
    from .repair import signed_volume
    xyz = (verts + np.asarray(offset, float))[:, ::-1] * np.asarray(spacing, float)[::-1]
    faces = np.ascontiguousarray(faces[:, ::-1])
    # Not trimesh's volume: its mass properties cost seconds and gigabytes on a full-resolution surface.
    if len(faces) and signed_volume(xyz, faces) < 0:
        faces = np.ascontiguousarray(faces[:, ::-1])
    return trimesh.Trimesh(xyz, faces, process=False)


def signed_field(data: np.ndarray, mask: np.ndarray, threshold) -> np.ndarray:
    """A float field, level 0, positive exactly inside `mask`: the grey values keep
    the sub-voxel surface position where they agree with the mask, and the mask
    decides wherever closing or hole filling changed the answer."""
    eps = np.float32(1e-3)
    out = np.empty(data.shape, np.float32)
    step = 64
    for z0 in range(0, data.shape[0], step):
        z1 = min(z0 + step, data.shape[0])
        g = np.asarray(data[z0:z1], np.float32) - np.asarray(threshold(z0, z1), np.float32)
        m = mask[z0:z1]
        out[z0:z1] = np.where(m, np.maximum(g, eps), np.minimum(g, -eps))
    return out


def mask_field(mask: np.ndarray) -> np.ndarray:
    """The level-0 field of a mask without grey values: surfaces halfway between voxel centres."""
    return np.where(mask, np.float32(0.5), np.float32(-0.5))


def nearest_labels(labels: np.ndarray, mask: np.ndarray, reach: int = 3) -> np.ndarray:
    """Every voxel within `reach` of the body gets the label of the nearest labelled
    body voxel (so grey-value partial volumes outside belong to a part). An overlap
    id spreads like any other: the voxels it reaches belong to every part it lists."""
    from scipy import ndimage
    lab = np.where(mask, labels, 0)
    if not lab.any():
        raise UserError("the label volume has no segment inside the body mask; check the labels match the scan")
    dist, idx = ndimage.distance_transform_edt(lab == 0, return_indices=True)
    out = lab[tuple(idx)]
    out[dist > reach] = 0
    return out


def _part_job(name: str, ids: list[int], box: tuple[slice, slice, slice]):
    from .labels import member_mask
    field, lab = _SHARED["field"], _SHARED["labels"]
    mine = member_mask(lab[box], ids)
    if _SHARED.get("backend") == "mask":
        from .mask_surface import mask_surface
        verts, faces = mask_surface(mine, slabs=1, workers=1, progress=False, closed=True)
        return name, verts + np.array([s.start for s in box], float), faces
    if field is None:
        fk = np.where(mine, np.float32(0.5), np.float32(-0.5))
    else:
        f = field[box]
        # Mirroring the field in a neighbour part puts the shared face exactly halfway,
        # seen the same from both sides (t_k + t_j = 1), so adjacent parts meet without gap or overlap.
        # Overlap voxels are "mine" for every part they list, so overlapping parts keep their overlap.
        fk = np.where(~mine & (f > 0), -f, f)
    del mine
    fk = np.pad(fk, 1, constant_values=-1.0)
    verts, faces = _mc(fk, 0.0, _SHARED.get("backend", "lewiner"))
    verts += np.array([s.start for s in box], float) - 1.0
    return name, verts, faces


def part_surfaces(field: np.ndarray | None, labels: np.ndarray, names: dict[int, str], spacing,
                  workers: int = 2, progress: bool = True, backend: str = "lewiner") -> dict[str, trimesh.Trimesh]:
    """One surface per part in `names` (level 0 of `field`, split where labels meet).
    An overlap entry ("A3+A4", see labels.py) adds its voxels to each part it lists.
    With `field` None the labels alone decide (the surface of `mask_field(labels > 0)`),
    and no volume-sized float copy is made."""
    from scipy import ndimage

    from .labels import check_names, part_ids
    check_names(names, "names table")
    present = ndimage.find_objects(labels if field is None else np.where(field > 0, labels, 0).astype(np.int32))
    jobs = []
    for name, ids in part_ids(names).items():
        boxes = [present[k - 1] for k in ids if 0 < k <= len(present) and present[k - 1] is not None]
        if not boxes:
            raise UserError(f"part {name!r} (label {ids[0]}) has no voxel in the body; "
                            "remove it from the names table or check the threshold")
        box = tuple(slice(max(0, min(b[d].start for b in boxes) - 2), min(n, max(b[d].stop for b in boxes) + 2))
                    for d, n in enumerate(labels.shape))
        jobs.append((name, ids, box))
    _check_backend(backend)
    if backend == "mask" and field is not None:
        raise ValueError("the mask backend meshes the labels themselves: pass field=None")
    _SHARED.update(field=field, labels=labels, backend=backend)
    out: dict[str, trimesh.Trimesh] = {}
    try:
        bar = tqdm(total=len(jobs), desc="part surfaces", unit="part", file=sys.stderr, disable=not progress)
        if workers <= 1:
            for name, v, f in (_part_job(*job) for job in jobs):
                out[name] = to_trimesh(v, f, spacing)
                bar.update()
        else:
            with _pool(workers) as pool:
                for name, v, f in (fut.result() for fut in [pool.submit(_part_job, *job) for job in jobs]):
                    out[name] = to_trimesh(v, f, spacing)
                    bar.update()
        bar.close()
    finally:
        _SHARED.clear()
    for name, m in out.items():
        if len(m.faces) == 0:
            raise UserError(f"part {name!r} has no surface at this threshold; check its label and the threshold")
    return out
