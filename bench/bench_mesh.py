"""Mesh pipeline benchmark at the published scale (a 362 x 1048 x 1638 uint8
synthetic fly, 621 M voxels) or smaller with --scale (per axis). Each step is
timed against its one-call baseline in the same process, with peak memory
(proportional set size of this process and its workers, sampled every 0.1 s, so
pages forked workers share are counted once; needs psutil: `pip install psutil`,
which the `sim` extra brings through dask's distributed).

    python bench/bench_mesh.py --scale 0.5

Steps at full resolution (run first), each beside the previous commit's route
and the one-call reference: read TIFF slices; binarize (ours: threshold, hole
filling and dust removal on the mask's runs, mesh_pipeline/runs.py; previous:
fill_voids + cc3d; reference: scipy's binary_fill_holes + label, masks asserted
equal); marching cubes on the mask (ours: mask_surface on threads; previous:
Lewiner in z slabs on 2 processes; reference: one skimage Lewiner call on the
+-0.5 float field, vertex sets compared, volume and Hausdorff; VTK flying edges
on the uint8 mask beside it); clean (components by union-find against the
previous sparse product); decimation to 1 % in pieces (against one piece) and
repair. The total is our chain from the TIFF folder to the repaired 1 % mesh.
Beside the chain: the default grey route's surface (mask_surface with the grey
values) against one Lewiner call on the signed field; then the whole `scan2sim
mesh` command, with `--surface mask` and with the default, in a subprocess.

`--repair` runs only the repair benchmark: local repair against the previous
route (pymeshfix on each open piece) on a 500 k-face surface of boxes touching
along edges and at corners.

The binned route (--bin N, default 2; run after the full-resolution chain) streams
the TIFF folder, thresholds at full resolution and counts inside voxels per N^3
block, cleans the binned mask and meshes the counts at level N^3/2, then
decimates to N^2 % (about the full-resolution 1 % face count) and repairs. Its
baselines: the whole volume read, thresholded and block-summed by numpy; scipy's
fill-holes + label on the binned mask; one skimage call on the counts. Surface
errors (Hausdorff and mean, voxels) against the full-resolution undecimated
surface and its 1 % mesh come from mesh_pipeline.distance (area samples,
exact distance to the nearest-centroid triangles)."""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

try:
    import psutil
except ImportError:
    sys.exit("bench_mesh needs psutil for peak memory: pip install psutil")

from scan2sim.mesh_pipeline import synthetic

FULL = (362, 1048, 1638)


class Peak:
    """Peak memory (PSS) of this process and its children while the block runs
    (children only with `children_only`, for a command run in a subprocess)."""

    def __init__(self, children_only: bool = False):
        self.children_only = children_only

    def __enter__(self):
        self.proc = psutil.Process()
        self.base = self._rss()
        self.peak = self.base
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()
        self.t0 = time.perf_counter()
        return self

    def _rss(self) -> int:
        total = 0
        procs = self.proc.children(recursive=True)
        for p in procs if self.children_only else [self.proc, *procs]:
            try:
                total += p.memory_full_info().pss
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                pass
        return total

    def _run(self):
        while not self._stop.wait(0.1):
            self.peak = max(self.peak, self._rss())

    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self.t0
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, self._rss())
        self.gb = self.peak / 1e9


def fly_spacing(shape) -> tuple[float, float, float]:
    """Voxel size (m) of the synthetic insect stretched to `shape`."""
    extent = np.array(synthetic.SHAPE) * synthetic.VOXEL
    return tuple(float(e / n) for e, n in zip(extent, shape))


def fly_volume(shape, seed: int = 0) -> tuple[np.ndarray, tuple[float, float, float]]:
    """The synthetic insect's shapes stretched to `shape`, uint8 with noise, built slab by slab."""
    spacing = fly_spacing(shape)
    out = np.empty(shape, np.uint8)
    rng = np.random.default_rng(seed)
    shapes = synthetic.shapes()
    ys, xs = np.arange(shape[1]) * spacing[1], np.arange(shape[2]) * spacing[2]
    for z0 in range(0, shape[0], 8):
        z1 = min(z0 + 8, shape[0])
        best = np.full((z1 - z0, shape[1], shape[2]), np.inf, np.float32)
        zs = np.arange(z0, z1) * spacing[0]
        for s in shapes:
            lo, hi = _bounds(s)
            if zs[-1] < lo[2] or zs[0] > hi[2]:
                continue
            yi = np.nonzero((ys >= lo[1]) & (ys <= hi[1]))[0]
            xi = np.nonzero((xs >= lo[0]) & (xs <= hi[0]))[0]
            if not len(yi) or not len(xi):
                continue
            zz, yy, xx = np.meshgrid(zs, ys[yi], xs[xi], indexing="ij")
            d = synthetic._sdf(s, np.stack([xx, yy, zz], -1)).astype(np.float32)
            sub = best[:, yi[0]:yi[-1] + 1, xi[0]:xi[-1] + 1]
            np.minimum(sub, d, out=sub)
        occ = np.clip(0.5 - best / min(spacing), 0, 1)
        grey = synthetic.BACKGROUND + (synthetic.CUTICLE - synthetic.BACKGROUND) * occ
        grey += rng.integers(-12, 13, grey.shape)
        out[z0:z1] = np.clip(grey, 0, 255).astype(np.uint8)
    return out, spacing


def _bounds(s):
    if s.kind == "ellipsoid":
        r = max(s.b)
        return np.asarray(s.a) - r - 2e-5, np.asarray(s.a) + r + 2e-5
    return (np.minimum(s.a, s.b) - s.radius - 2e-5, np.maximum(s.a, s.b) + s.radius + 2e-5)


def report(name, ours, base=None, total=None):
    line = f"{name:<40} {ours.seconds:8.2f} s  peak {ours.gb:6.2f} GB"
    if base is not None:
        line += (f"   baseline {base.seconds:8.2f} s  peak {base.gb:6.2f} GB   "
                 f"time ratio x{base.seconds / ours.seconds:.2f}  memory ratio x{base.gb / ours.gb:.2f}")
    print(line, flush=True)
    if total is not None:
        total.append(ours)


def compare_surfaces(name, v1, f1, v2, f2, spacing) -> None:
    """Vertex set, faces, volume and Hausdorff of a surface against the one-call Lewiner one."""
    from scipy.spatial import cKDTree

    from scan2sim.mesh_pipeline.distance import exact_distance
    from scan2sim.mesh_pipeline.surface import to_trimesh
    u1 = np.unique(np.round(v1, 4), axis=0)
    d, idx = cKDTree(u1).query(v2, workers=-1)
    u2 = np.unique(idx)
    same = d.max() < 1e-4 and len(u2) == len(u1) and len(np.unique(np.round(v2, 4), axis=0)) == len(u2)
    _, id1 = cKDTree(u1).query(v1, workers=-1)
    keys = np.concatenate([np.unique(np.sort(id1[f1], 1), axis=0), np.unique(np.sort(idx[f2], 1), axis=0)])
    _, counts = np.unique(keys, axis=0, return_counts=True)
    a, b = to_trimesh(v1, f1, spacing), to_trimesh(v2, f2, spacing)
    line = (f"  {name}: welded vertices {len(u2)} vs {len(u1)} (max offset {d.max():.2g} voxel, same set: {same}), "
            f"faces {len(f2)} vs {len(f1)}, {int((counts == 1).sum())} faces in one only, "
            f"volume ratio {b.volume / a.volume:.6f}")
    if len(f1) < 2_000_000:
        # trimesh's closest point needs minutes and gigabytes on the full-scale surface.
        err = exact_distance(a, b, samples=20000)
        line += f", Hausdorff {err.hausdorff / min(spacing):.3f} voxel, mean {err.mean / min(spacing):.4f} voxel"
    print(line, flush=True)


def binned_route(folder: Path, spacing, n: int, workers: int, baseline: bool):
    """TIFF folder -> repaired mesh through the binned route, step by step: (clean
    full-surface mesh, repaired mesh, step timings)."""
    from scipy import ndimage
    from skimage.measure import marching_cubes

    from scan2sim.mesh_pipeline import binned
    from scan2sim.mesh_pipeline.binarize import BinarizeOptions
    from scan2sim.mesh_pipeline.clean import keep_components
    from scan2sim.mesh_pipeline.decimate import decimate
    from scan2sim.mesh_pipeline.repair import repair
    from scan2sim.mesh_pipeline.surface import marching_cubes_chunked, to_trimesh
    from scan2sim.mesh_pipeline.volume import read_volume
    total: list = []
    opts = BinarizeOptions(threshold=115, min_component=1000)
    with Peak() as ours:
        vol = read_volume(folder, spacing=spacing, progress=False, lazy=True)
        counts = binned.stream_counts(vol.data, n, 115, progress=False)
    base = None
    if baseline:
        with Peak() as base:
            data = read_volume(folder, spacing=spacing, progress=False).data
            nz, ny, nx = (-(-k // n) * n for k in data.shape)
            m = np.zeros((nz, ny, nx), np.uint8)
            m[:data.shape[0], :data.shape[1], :data.shape[2]] = data >= 115
            del data
            c = m.reshape(nz // n, n, ny // n, n, nx // n, n).sum(axis=(1, 3, 5))
            del m
        assert np.array_equal(c, counts.counts), "streamed counts differ from the whole-volume counts"
        del c
    report(f"bin {n}: read + threshold + count, streamed", ours, base, total)
    with Peak() as ours:
        clean = binned.clean_counts(counts, opts)
    base = None
    if baseline:
        with Peak() as base:
            m = ndimage.binary_fill_holes(counts.counts >= n ** 3 / 2)
            lab, _ = ndimage.label(m)
            sizes = np.bincount(lab.ravel())
            sizes[0] = 0
            m = lab == int(np.argmax(sizes))
            del lab
        print(f"  binned masks agree on {np.mean(m == (clean >= n ** 3 / 2)) * 100:.4f} % of blocks", flush=True)
        del m
    report(f"bin {n}: binarize on the {np.prod(clean.shape) / 1e6:.0f} M-block mask", ours, base, total)
    del counts
    with Peak() as ours:
        field = binned.count_field(clean, n)
        del clean
        v, f = marching_cubes_chunked(field, 0.0, slabs=2 * workers, workers=workers, progress=False)
    base = None
    if baseline:
        with Peak() as base:
            v1, f1, _, _ = marching_cubes(field, 0.0, method="lewiner")
        assert len(f1) == len(f) and len(v1) == len(v), "chunked surface differs from the one-call surface"
        del v1, f1
    report(f"bin {n}: marching cubes on count - {n ** 3 / 2:g}", ours, base, total)
    del field
    with Peak() as p:
        mesh = keep_components(to_trimesh(binned.to_full_resolution(v, n), f, spacing), keep=1)
    report(f"bin {n}: clean ({len(f) / 1e6:.2f} M faces -> {len(mesh.faces) / 1e6:.2f} M)", p, total=total)
    del v, f
    with Peak() as p:
        small = decimate(mesh, ratio=min(1.0, 0.01 * n * n))
    report(f"bin {n}: decimate to {min(1.0, 0.01 * n * n) * 100:g} % ({len(small.faces)} faces)", p, total=total)
    with Peak() as p:
        fixed = repair(small, "body")
    report(f"bin {n}: repair (watertight {fixed.is_watertight})", p, total=total)
    return mesh, fixed, total


def cli_run(folder: Path, spacing, n: int, workers: int, size_gb: float, extra=()) -> None:
    """The whole `scan2sim mesh --bin N` command in a subprocess (start-up, imports,
    summary and its surface errors, STL writing included), peak over it and its workers."""
    import subprocess
    out = folder.parent / (folder.name + "_parts")
    cmd = [sys.executable, "-m", "scan2sim.cli", "mesh", str(folder), "--bin", str(n), "--threshold", "115",
           "--min-component", "1000", "--decimate", "0.01", "--workers", str(workers), *extra,
           "--voxel-size", ",".join(f"{s * 1e6:.6g}um" for s in spacing), "--out", str(out)]
    try:
        with Peak(children_only=True) as p:
            done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"scan2sim mesh failed: {done.stderr.strip()[-500:]}")
        report(f"scan2sim mesh --bin {n} {' '.join(extra)} --decimate 0.01 (whole CLI run)", p)
        print(f"  = {p.gb / size_gb:.2f} x the volume; its table: {done.stdout.splitlines()[2].strip()}", flush=True)
    finally:
        shutil.rmtree(out, ignore_errors=True)


def grey_surface(data, mask, baseline: bool) -> None:
    """The default (grey) one-body route's marching cubes: mask_surface with the grey
    values, closed at the scan's faces, against one Lewiner call on the signed field
    padded by minus its border values (the previous route's surface)."""
    from scipy.spatial import cKDTree
    from skimage.measure import marching_cubes

    from scan2sim.mesh_pipeline.binarize import threshold_map
    from scan2sim.mesh_pipeline.mask_surface import grey_levels, mask_surface
    from scan2sim.mesh_pipeline.surface import signed_field
    with Peak() as ours:
        v, f = mask_surface(mask, 8, 2, False, closed=True, grey=data, levels=grey_levels(115.0))
    if not baseline:
        report("grey route: mask_surface with grey values", ours)
        return
    with Peak() as base:
        field = signed_field(data, mask, threshold_map(data.shape, 115.0, None, None))
        padded = -np.abs(np.pad(field, 1, mode="edge"))
        padded[1:-1, 1:-1, 1:-1] = field
        del field
        v1, f1, _, _ = marching_cubes(padded, 0.0, method="lewiner")
        del padded
    d, _ = cKDTree(v1 - 1.0).query(v, workers=-1)
    print(f"  against Lewiner on the padded signed field: every vertex a Lewiner vertex to {d.max():.1g} voxel "
          f"(float32 rounding), Lewiner has {len(v1) - len(v)} more; faces {len(f)} vs {len(f1)}", flush=True)
    assert d.max() < 1e-4, "a grey mask_surface vertex that Lewiner does not have"
    report("grey route: mask_surface with grey values (vs one Lewiner call)", ours, base)


def print_total(name: str, total: list, size_gb: float) -> None:
    seconds = sum(t.seconds for t in total)
    peak = max(t.gb for t in total)
    print(f"total, {name}: {seconds:.1f} s, peak {peak:.2f} GB = {peak / size_gb:.2f} x the volume "
          f"(targets: full resolution 20 s, 3 x)", flush=True)


def print_error(name: str, a, b, spacing, samples: int) -> None:
    from scan2sim.mesh_pipeline.distance import sampled_distance
    err = sampled_distance(a, b, samples)
    print(f"  {name}: Hausdorff {err.hausdorff / min(spacing):.2f} voxel, mean {err.mean / min(spacing):.3f} voxel "
          f"({samples} area samples each way), volume ratio {b.volume / a.volume:.4f}", flush=True)


def repair_bench() -> int:
    """Local repair against the previous route (pymeshfix on each open piece) on the
    500 k-face surface with non-manifold edges; Hausdorff in box edges / 8 (the mesh's edge)."""
    import trimesh

    from scan2sim.mesh_pipeline.distance import sampled_distance
    from scan2sim.mesh_pipeline.repair import RepairReport, _fix_pieces, is_closed, repair
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from surfaces import touching_boxes
    mesh = touching_boxes()
    print(f"repair: {len(mesh.faces)} faces, watertight {mesh.is_watertight}", flush=True)
    done = RepairReport()
    cpu = time.process_time()
    with Peak() as ours:
        fixed = repair(mesh, "boxes", done)
    cpu_ours, cpu = time.process_time() - cpu, time.process_time()
    with Peak() as base:
        old = _fix_pieces(trimesh.Trimesh(mesh.vertices, mesh.faces, process=True))
    cpu_base = time.process_time() - cpu
    report_line = (f"local: closed {is_closed(fixed)}, pymeshfix used {done.pymeshfix}, Hausdorff "
                   f"{sampled_distance(mesh, fixed, 20_000).hausdorff * 8:.3f} edge; previous route: closed "
                   f"{is_closed(old)}, Hausdorff {sampled_distance(mesh, old, 20_000).hausdorff * 8:.3f} edge")
    report("repair (local vs pymeshfix per piece)", ours, base)
    print(f"CPU time: local {cpu_ours:.2f} s, previous route {cpu_base:.2f} s (x{cpu_base / cpu_ours:.2f}); "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs", flush=True)
    print(report_line, flush=True)
    return 0


def previous_binarize(data, threshold: float, min_component: int) -> np.ndarray:
    """The previous commit's binarize: threshold, fill_voids (3-D), cc3d.dust."""
    import cc3d
    import fill_voids
    m = data >= threshold
    m = fill_voids.fill(m, in_place=True)
    return cc3d.dust(m, threshold=min_component, connectivity=26, in_place=True)


def previous_components(mesh) -> np.ndarray:
    """The previous commit's mesh components: face adjacency as a sparse product."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    f = mesh.faces
    rows = np.repeat(np.arange(len(f)), 3)
    graph = coo_matrix((np.ones(len(rows)), (rows, f.ravel())), shape=(len(f), len(mesh.vertices))).tocsr()
    return connected_components(graph @ graph.T, directed=False)[1]


@dataclass
class Figure:
    """A step's time and peak, as measured in the chain's own process."""
    seconds: float
    gb: float


def chain(folder: Path, shape, spacing, workers: int, size_gb: float):
    """Our chain alone, TIFF folder -> repaired 1 % mesh at full resolution, step by
    step (run in a fresh process, so the peaks are the chain's own): ({step: Figure},
    undecimated surface, repaired mesh)."""
    from scan2sim.mesh_pipeline.binarize import BinarizeOptions, binarize
    from scan2sim.mesh_pipeline.clean import keep_components
    from scan2sim.mesh_pipeline.decimate import decimate
    from scan2sim.mesh_pipeline.mask_surface import mask_surface
    from scan2sim.mesh_pipeline.repair import closed, repair
    from scan2sim.mesh_pipeline.surface import to_trimesh
    from scan2sim.mesh_pipeline.volume import read_volume
    warm_up()
    total: list = []
    steps = {}
    with Peak() as p:
        data = read_volume(folder, spacing=spacing, progress=False).data
    report(f"read {shape[0]} TIFF slices", p, total=total)
    with Peak() as steps["binarize"]:
        mask = binarize(data, BinarizeOptions(threshold=115, min_component=1000))
    report("binarize: threshold, fill enclosed cavities, drop dust (runs)", steps["binarize"], total=total)
    del data
    with Peak() as steps["surface"]:
        v, f = mask_surface(mask, slabs=4 * workers, workers=workers, progress=False)
    report("marching cubes on the mask (mask_surface, threads)", steps["surface"], total=total)
    print(f"  {len(v)} vertices, {len(f)} faces, every edge on two faces and wound alike: "
          f"{closed(v, f[:, ::-1])}", flush=True)
    del mask
    with Peak() as steps["clean"]:
        mesh = keep_components(to_trimesh(v, f, spacing), keep=1)
    report(f"clean ({len(f) / 1e6:.2f} M faces -> {len(mesh.faces) / 1e6:.2f} M)", steps["clean"], total=total)
    del v, f
    with Peak() as steps["decimate"]:
        small = decimate(mesh, ratio=0.01, workers=workers)
    report(f"decimate to 1 % in pieces on {workers} processes ({len(small.faces)} faces)", steps["decimate"],
           total=total)
    with Peak() as p:
        fixed = repair(small, "body")
    report(f"repair (watertight {fixed.is_watertight})", p, total=total)
    print_total("full resolution, TIFF folder -> repaired 1 % mesh", total, size_gb)
    figures = {k: Figure(v.seconds, v.gb) for k, v in steps.items()}
    figures["total"] = Figure(sum(t.seconds for t in total), max(t.gb for t in total))
    return figures, mesh, fixed


def run_chain(folder: Path, args) -> tuple[dict, object, object]:
    """`chain` in a fresh process of this script; its lines are printed as they come."""
    import json
    import subprocess

    import trimesh
    out = folder.parent / "chain"
    out.mkdir(exist_ok=True)
    cmd = [sys.executable, __file__, "--scale", str(args.scale), "--workers", str(args.workers),
           "--chain", str(folder), str(out)]
    done = subprocess.run(cmd, text=True, stdout=None, stderr=subprocess.PIPE)
    if done.returncode != 0:
        raise RuntimeError(f"the chain failed: {done.stderr.strip()[-800:]}")
    figures = {k: Figure(**v) for k, v in json.loads((out / "chain.json").read_text()).items()}
    meshes = np.load(out / "meshes.npz")
    mesh = trimesh.Trimesh(meshes["v"], meshes["f"], process=False)
    fixed = trimesh.Trimesh(meshes["v_fixed"], meshes["f_fixed"], process=False)
    return figures, mesh, fixed


def chain_main(folder: Path, out: Path, shape, workers: int) -> int:
    import json
    from dataclasses import asdict
    figures, mesh, fixed = chain(folder, shape, fly_spacing(shape), workers, np.prod(shape) / 1e9)
    (out / "chain.json").write_text(json.dumps({k: asdict(v) for k, v in figures.items()}))
    np.savez(out / "meshes.npz", v=mesh.vertices, f=mesh.faces, v_fixed=fixed.vertices, f_fixed=fixed.faces)
    return 0


def baselines(folder: Path, spacing, args, ours: dict, mesh) -> None:
    """Each step of the chain beside the previous commit's route and the one-call
    reference, run in this process on the same inputs (the chain's figures are its own)."""
    from scipy import ndimage
    from skimage.measure import marching_cubes

    from scan2sim.mesh_pipeline.binarize import BinarizeOptions, binarize
    from scan2sim.mesh_pipeline.clean import components
    from scan2sim.mesh_pipeline.decimate import decimate
    from scan2sim.mesh_pipeline.mask_surface import mask_surface
    from scan2sim.mesh_pipeline.surface import marching_cubes_chunked
    from scan2sim.mesh_pipeline.volume import read_volume
    print("-- the chain's steps against the previous commit's routes and the one-call references "
          "(ours: the chain's own figures above)", flush=True)
    data = read_volume(folder, spacing=spacing, progress=False).data
    mask = binarize(data, BinarizeOptions(threshold=115, min_component=1000))
    with Peak() as prev:
        m = previous_binarize(data, 115, 1000)
    assert np.array_equal(m, mask), "the compiled binarize differs from fill_voids + cc3d"
    del m
    report("binarize vs previous commit: fill_voids + cc3d.dust (masks asserted equal)", ours["binarize"], prev)
    with Peak() as base:
        m = ndimage.binary_fill_holes(data >= 115)
        lab, _ = ndimage.label(m, np.ones((3, 3, 3)))
        sizes = np.bincount(lab.ravel())
        sizes[0] = 0
        m = sizes[lab] >= 1000
        del lab
    print(f"  scipy's masks agree on {np.mean(m == mask) * 100:.4f} % of voxels", flush=True)
    del m
    report("binarize vs scipy: binary_fill_holes + label", ours["binarize"], base)
    grey_surface(data, mask, True)
    del data
    v, f = mask_surface(mask, slabs=4 * args.workers, workers=args.workers, progress=False)
    with Peak() as prev:
        vp, fp = marching_cubes_chunked(mask, 0.5, slabs=4 * args.workers, workers=args.workers, progress=False)
    del vp, fp
    report("marching cubes vs previous commit: Lewiner in 8 slabs, 2 processes", ours["surface"], prev)
    with Peak() as base:
        field = np.where(mask, np.float32(0.5), np.float32(-0.5))
        v1, f1, _, _ = marching_cubes(field, 0.0, method="lewiner")
        del field
    report("marching cubes vs one Lewiner call on the +-0.5 field", ours["surface"], base)
    compare_vertices(v, f, v1, f1, spacing, args.error_samples)
    del v1, f1, v, f
    if not args.no_vtk:
        with Peak() as p:
            vv, fv = marching_cubes_chunked(mask, 0.5, workers=args.workers, progress=False, backend="vtk")
        report(f"marching cubes vs VTK flying edges on the uint8 mask, {args.workers} threads", ours["surface"], p)
        print(f"  VTK: {len(vv)} vertices, {len(fv)} faces", flush=True)
        del vv, fv
    del mask
    with Peak() as prev:
        old = previous_components(mesh)
    with Peak() as now:
        new = components(mesh)
    assert len(np.unique(np.stack([old, new], 1), axis=0)) == len(np.unique(old)) == len(np.unique(new))
    report("components: union-find vs previous commit's sparse product (same partition)", now, prev)
    with Peak() as prev:
        one = decimate(mesh, ratio=0.01)
    report("decimate vs previous commit: in one piece", ours["decimate"], prev)
    print_error("  one piece against the undecimated surface", mesh, one, spacing, args.error_samples)


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel once, outside the timed steps."""
    from scan2sim.mesh_pipeline.binarize import BinarizeOptions, binarize
    from scan2sim.mesh_pipeline.clean import components
    from scan2sim.mesh_pipeline.mask_surface import mask_surface
    from scan2sim.mesh_pipeline.surface import to_trimesh
    t = time.perf_counter()
    d = np.zeros((6, 6, 6), np.uint8)
    d[1:5, 1:5, 1:5] = 200
    m = binarize(d, BinarizeOptions(threshold=100, min_component=2))
    v, f = mask_surface(m, progress=False)
    components(to_trimesh(v, f, (1, 1, 1)))
    print(f"kernels compiled or loaded in {time.perf_counter() - t:.2f} s (not timed below)", flush=True)


def compare_vertices(v, f, v1, f1, spacing, samples: int) -> None:
    """mask_surface against one Lewiner call: every vertex one of Lewiner's, how many
    Lewiner adds, faces, volume and Hausdorff distance."""
    from scipy.spatial import cKDTree

    from scan2sim.mesh_pipeline.distance import sampled_distance
    from scan2sim.mesh_pipeline.surface import to_trimesh
    d, _ = cKDTree(v1).query(v, workers=-1)
    extra = len(v1) - len(np.unique(np.round(v1, 4), axis=0)) + len(v1) - len(v)
    a, b = to_trimesh(v1, f1, spacing), to_trimesh(v, f, spacing)
    err = sampled_distance(a, b, samples)
    print(f"  against Lewiner: every vertex a Lewiner vertex (max offset {d.max():.2g} voxel), Lewiner has "
          f"{len(v1) - len(v)} more; faces {len(f)} vs {len(f1)}; volume ratio {b.volume / a.volume:.6f}; "
          f"Hausdorff {err.hausdorff / min(spacing):.3f} voxel, mean {err.mean / min(spacing):.5f} voxel "
          f"({samples} samples each way)", flush=True)
    assert d.max() < 1e-4, "a mask_surface vertex that Lewiner does not have"
    del extra


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scale", type=float, default=1.0, help="per-axis scale of the 362x1048x1638 volume")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--bin", type=int, default=2, help="block size of the binned route (0: skip it)")
    ap.add_argument("--error-samples", type=int, default=200_000, help="area samples for the surface errors")
    ap.add_argument("--no-baseline", action="store_true", help="skip the one-call baselines")
    ap.add_argument("--no-vtk", action="store_true", help="skip VTK flying edges")
    ap.add_argument("--repair", action="store_true",
                    help="only the repair benchmark: a 500 k-face surface with non-manifold edges")
    ap.add_argument("--chain", nargs=2, metavar=("TIFF_FOLDER", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.repair:
        return repair_bench()
    shape = tuple(max(8, int(round(n * args.scale))) for n in FULL)
    if args.chain:
        return chain_main(Path(args.chain[0]), Path(args.chain[1]), shape, args.workers)
    import tifffile
    if not args.no_vtk:
        import vtkmodules.vtkFiltersCore  # noqa: F401  (imported before timing: it takes ~0.5 s)

    size_gb = np.prod(shape) / 1e9
    print(f"volume {shape} = {np.prod(shape) / 1e6:.0f} M voxels ({size_gb:.2f} GB as uint8), "
          f"{args.workers} workers, {psutil.cpu_count()} CPUs", flush=True)
    data, spacing = fly_volume(shape)
    root = Path(tempfile.mkdtemp(prefix="bench_mesh_"))
    tmp = root / "tiff"
    tmp.mkdir()
    try:
        for z, img in enumerate(data):
            tifffile.imwrite(tmp / f"s{z:04d}.tif", img)
        del data, img  # the loop variable is a view that keeps the whole volume alive
        # Full resolution first, while the process holds nothing else, so its peak is the chain's own;
        # the binned route's peaks then include the full-resolution meshes kept for the errors below.
        print("-- full resolution: the chain, in a fresh process", flush=True)
        figures, mesh, fixed = run_chain(tmp, args)
        if not args.no_baseline:
            baselines(tmp, spacing, args, figures, mesh)
        cli_run(tmp, spacing, 1, args.workers, size_gb, ["--surface", "mask"])
        cli_run(tmp, spacing, 1, args.workers, size_gb)
        if args.bin > 1:
            print(f"-- binned route, bin {args.bin} (streamed from the TIFF folder)", flush=True)
            binned_mesh, binned_small, binned_total = binned_route(tmp, spacing, args.bin, args.workers,
                                                                   not args.no_baseline)
            print_total(f"bin {args.bin}, TIFF folder -> repaired mesh", binned_total, size_gb)
            cli_run(tmp, spacing, args.bin, args.workers, size_gb)
        print("-- surface errors against the full-resolution undecimated surface (dense samples + cKDTree)",
              flush=True)
        print_error("full resolution 1 %", mesh, fixed, spacing, args.error_samples)
        if args.bin > 1:
            print_error(f"bin {args.bin}, undecimated", mesh, binned_mesh, spacing, args.error_samples)
            print_error(f"bin {args.bin}, decimated", mesh, binned_small, spacing, args.error_samples)
            print_error(f"bin {args.bin} decimated against full resolution 1 %", fixed, binned_small, spacing,
                        args.error_samples)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
