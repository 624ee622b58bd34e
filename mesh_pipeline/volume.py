"""Reading volumes: a folder of TIFF slices, a multi-page TIFF, .npy/.npz, NRRD,
NIfTI and DICOM series, 8/16-bit signed or unsigned, with a region of interest.
Arrays are (z, y, x); voxel sizes are metres (z, y, x). Slice folders are read
slice by slice into the region only, and .npy and uncompressed TIFF are
memory-mapped, so a volume larger than memory can still be cropped."""

from __future__ import annotations

import csv
import json
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scan2sim.progress import tqdm

from scan2sim.errors import UserError
from scan2sim.inputs import check_input, read_input_text

from .units import unit_factor

Spacing = tuple[float, float, float]


@dataclass(frozen=True)
class ROI:
    """Slice range [z0, z1) and crop box [y0, y1) x [x0, x1); None means the whole axis."""

    z: tuple[int | None, int | None] = (None, None)
    y: tuple[int | None, int | None] = (None, None)
    x: tuple[int | None, int | None] = (None, None)

    @property
    def slices(self) -> tuple[slice, slice, slice]:
        return slice(*self.z), slice(*self.y), slice(*self.x)

    def check(self, shape: tuple[int, ...], source) -> None:
        """Every range lies inside a volume of `shape` (z, y, x) and holds at least two
        voxels: a range past the end is a typo, not a request for less."""
        for (lo, hi), n, what, axis in zip((self.z, self.y, self.x), shape, ("--slices", "--crop y", "--crop x"),
                                           "zyx"):
            if lo is None and hi is None and n < 2:
                raise UserError(f"{source}: the volume is {n} voxel along {axis} ({' x '.join(map(str, shape))}); "
                                "a surface needs at least 2 slices along each axis: give a stack, not one image")
            a = 0 if lo is None else lo
            b = n if hi is None else hi
            if not 0 <= a < b <= n or b - a < 2:
                raise UserError(f"{source}: {what} {'' if lo is None else lo}:{'' if hi is None else hi} is outside "
                                f"its 0:{n} voxels or holds fewer than 2; give START:STOP within 0:{n}")

    def cut(self, data, source):
        self.check(data.shape, source)
        return data[self.slices]

    @classmethod
    def parse(cls, slices: str | None, crop: str | None) -> "ROI":
        """`--slices 10:200`, `--crop y0:y1,x0:x1` (empty ends allowed)."""
        def rng(text: str, what: str) -> tuple[int | None, int | None]:
            m = re.fullmatch(r"\s*(-?\d*)\s*:\s*(-?\d*)\s*", text)
            if not m:
                raise UserError(f"{what}: cannot read {text!r}; write START:STOP in voxels, e.g. 10:200")
            return tuple(int(v) if v else None for v in m.groups())  # type: ignore[return-value]
        z = rng(slices, "--slices") if slices else (None, None)
        y = x = (None, None)
        if crop:
            parts = crop.split(",")
            if len(parts) != 2:
                raise UserError(f"--crop: {crop!r} needs two ranges y0:y1,x0:x1")
            y, x = rng(parts[0], "--crop"), rng(parts[1], "--crop")
        return cls(z, y, x)


@dataclass
class Volume:
    data: np.ndarray
    """(z, y, x), any integer or float dtype; may be a memory map."""
    spacing: Spacing | None
    """Voxel size (z, y, x) in metres; None when the file does not say."""
    source: str
    kind: str = "grey"
    """'grey' (a scan) or 'labels' (integer segment ids, 0 = background)."""
    names: dict[int, str] = field(default_factory=dict)
    """Segment id -> part name, for label volumes."""


TIFF_SUFFIXES = (".tif", ".tiff")


def _natural_key(p: Path):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", p.name)]


def _check_dtype(arr: np.ndarray, where: str) -> None:
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise UserError(f"{where}: voxel type {arr.dtype} is not a number; save the scan as 8/16-bit integers or floats")


def _tiff_spacing(tif) -> Spacing | None:
    """Voxel size from ImageJ metadata (spacing, unit) and the resolution tags."""
    try:
        ij = tif.imagej_metadata or {}
        page = tif.pages[0]
        unit = ij.get("unit")
        xres = page.tags.get("XResolution")
        yres = page.tags.get("YResolution")
        if not unit or xres is None or yres is None:
            return None
        f = unit_factor(str(unit))
        sx = xres.value[1] / xres.value[0] * f
        sy = yres.value[1] / yres.value[0] * f
        sz = float(ij.get("spacing", sx / f)) * f
        return (sz, sy, sx)
    except (UserError, ZeroDivisionError, KeyError, AttributeError, TypeError):
        return None


class SliceStack:
    """A TIFF slice folder read lazily: `stack[z0:z1]` (any z step, y and x
    slices too) reads only those slices, cropped to the ROI, so a binned route
    can stream a volume larger than memory. Slices are checked as they are read
    (2-D, same size and bit depth as the first)."""

    def __init__(self, folder: Path, roi: ROI):
        files = sorted((check_input(p, "slice", "volume") for p in folder.iterdir()
                        if p.suffix.lower() in TIFF_SUFFIXES), key=_natural_key)
        if not files:
            raise UserError(f"{folder}: no .tif/.tiff slices in this folder; point INPUT at the slice folder or a stack file")
        self.spacing = None
        first = self._read_file(files[0], keep_spacing=True)
        roi.check((len(files), *first.shape[:2]), folder)
        self.files = files[slice(*roi.z)]
        self.folder, self.crop = folder, roi.slices[1:]
        _check_dtype(first, str(files[0]))
        self.first_shape, self.dtype = first.shape, first.dtype
        crop = first[self.crop]
        self.shape = (len(self.files), *crop.shape)

    ndim = 3

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def _read_file(self, path: Path, keep_spacing: bool = False) -> np.ndarray:
        import tifffile
        try:
            with tifffile.TiffFile(path) as tif:
                img = tif.asarray()
                if keep_spacing:
                    self.spacing = _tiff_spacing(tif)
        except Exception as e:  # tifffile raises many types for a broken file
            raise UserError(f"{path}: cannot read this slice ({type(e).__name__}: {e}); "
                            "replace or remove it, or leave it out with --slices") from None
        if img.ndim != 2:
            raise UserError(f"{path}: a slice must be a 2-D image, this one has shape {img.shape}")
        if keep_spacing:
            return img
        first = self.files[0]
        if img.shape != self.first_shape:
            raise UserError(f"{path}: slice is {img.shape[1]}x{img.shape[0]} pixels but {first.name} is "
                            f"{self.first_shape[1]}x{self.first_shape[0]}; all slices of a stack must have the same size")
        if img.dtype != self.dtype:
            raise UserError(f"{path}: slice is {img.dtype} but {first.name} is {self.dtype}; "
                            "all slices of a stack must have the same bit depth")
        return img

    def __getitem__(self, key) -> np.ndarray:
        key = key if isinstance(key, tuple) else (key,)
        if len(key) > 3 or not all(isinstance(k, slice) for k in key):
            raise TypeError("a SliceStack is read by slices only, e.g. stack[z0:z1, y0:y1]")
        zs, rest = key[0], key[1:]
        chosen = range(len(self.files))[zs]
        ny, nx = self.shape[1:]
        probe = np.empty((0, ny, nx), self.dtype)[(slice(None), *rest)]
        out = np.empty((len(chosen), *probe.shape[1:]), self.dtype)
        for k, i in enumerate(chosen):
            out[k] = self._read_file(self.files[i])[self.crop][rest]
        return out

    def __array__(self, *args, **kwargs):
        raise TypeError("a SliceStack is not read whole; read z slabs with stack[z0:z1]")

    def read_all(self, progress: bool = True) -> np.ndarray:
        out = np.empty(self.shape, self.dtype)
        for k in tqdm(range(len(self.files)), desc="read slices", unit="slice", file=sys.stderr,
                      disable=not progress or len(self.files) < 50):
            out[k] = self._read_file(self.files[k])[self.crop]
        return out


def _read_slice_folder(folder: Path, roi: ROI, progress: bool = True, lazy: bool = False) -> Volume:
    stack = SliceStack(folder, roi)
    return Volume(stack if lazy else stack.read_all(progress), stack.spacing, str(folder))


def _read_tiff_stack(path: Path, roi: ROI) -> Volume:
    import tifffile
    try:
        with tifffile.TiffFile(path) as tif:
            spacing = _tiff_spacing(tif)
            try:
                data = tifffile.memmap(path, mode="r")
            except (ValueError, OSError):
                data = tif.asarray()
    except UserError:
        raise
    except Exception as e:
        raise UserError(f"{path}: cannot read this TIFF ({type(e).__name__}: {e})") from None
    data = np.squeeze(data)
    if data.ndim == 2:
        data = data[None]
    if data.ndim != 3:
        raise UserError(f"{path}: expected a 3-D stack (z, y, x), got shape {data.shape}; "
                        "save a single-channel stack")
    return Volume(roi.cut(data, path), spacing, str(path))


def _read_npy(path: Path, roi: ROI) -> Volume:
    try:
        if path.suffix.lower() == ".npy":
            data = np.load(path, mmap_mode="r", allow_pickle=False)
            return Volume(roi.cut(_as3d(data, path), path), None, str(path))
        with np.load(path, allow_pickle=False) as z:
            keys = list(z.keys())
            kind = "labels" if "labels" in keys else "grey"
            key = next((k for k in ("labels", "volume", "scan", "data") if k in keys), None)
            if key is None:
                raise UserError(f"{path}: holds {keys}; name the array 'volume' (a scan) or 'labels' (segment ids)")
            data = roi.cut(_as3d(z[key], path), path)
            spacing = tuple(float(v) for v in z["spacing"]) if "spacing" in keys else None
            names = json.loads(str(z["names"])) if "names" in keys else {}
    except UserError:
        raise
    except Exception as e:
        raise UserError(f"{path}: cannot read this NumPy file ({type(e).__name__}: {e})") from None
    return Volume(np.ascontiguousarray(data), spacing, str(path), kind, {int(k): v for k, v in names.items()})


def _as3d(data: np.ndarray, path: Path) -> np.ndarray:
    if data.ndim != 3:
        raise UserError(f"{path}: expected a 3-D array (z, y, x), got shape {data.shape}")
    _check_dtype(data, str(path))
    return data


def _read_nrrd(path: Path, roi: ROI) -> Volume:
    import nrrd
    try:
        data, header = nrrd.read(str(path), index_order="C")
    except Exception as e:
        raise UserError(f"{path}: cannot read this NRRD ({type(e).__name__}: {e})") from None
    data = _as3d(np.squeeze(data), path)
    spacing = None
    f = 1e-3  # NRRD from medical tools is in mm unless it says otherwise
    units = header.get("space units")
    if units is not None and len(units) and units[0]:
        f = unit_factor(str(units[0]))
    if "space directions" in header and header["space directions"] is not None:
        d = np.asarray([r for r in header["space directions"] if r is not None and np.all(np.isfinite(r))], float)
        if d.shape == (3, 3):
            spacing = tuple(float(v) * f for v in np.linalg.norm(d, axis=1)[::-1])
    elif "spacings" in header:
        spacing = tuple(float(v) * f for v in header["spacings"][::-1])
    return Volume(roi.cut(data, path), spacing, str(path))


def _read_nifti(path: Path, roi: ROI) -> Volume:
    import nibabel
    try:
        img = nibabel.load(str(path))
        data = np.asanyarray(img.dataobj)
    except Exception as e:
        raise UserError(f"{path}: cannot read this NIfTI ({type(e).__name__}: {e})") from None
    data = _as3d(np.squeeze(data), path).transpose(2, 1, 0)
    zooms = img.header.get_zooms()[:3]
    space_unit = img.header.get_xyzt_units()[0] or "mm"
    f = {"meter": 1.0, "mm": 1e-3, "micron": 1e-6}.get(space_unit, 1e-3)
    return Volume(roi.cut(data, path), tuple(float(v) * f for v in zooms[::-1]), str(path))


def _read_dicom(folder: Path, roi: ROI, progress: bool = True) -> Volume:
    import pydicom
    files = sorted(check_input(p, "DICOM slice", "volume") for p in folder.iterdir()
                   if not p.is_dir() and not p.name.startswith("."))
    slices = []
    for p in tqdm(files, desc="read DICOM", unit="file", file=sys.stderr,
                  disable=not progress or len(files) < 50):
        try:
            ds = pydicom.dcmread(str(p))
            pixels = ds.pixel_array
        except Exception as e:
            raise UserError(f"{p}: cannot read this DICOM slice ({type(e).__name__}: {e}); remove it from the series") from None
        pos = getattr(ds, "ImagePositionPatient", None)
        key = float(pos[2]) if pos is not None else float(getattr(ds, "InstanceNumber", len(slices)))
        slope = float(getattr(ds, "RescaleSlope", 1.0))
        intercept = float(getattr(ds, "RescaleIntercept", 0.0))
        slices.append((key, ds, pixels, slope, intercept))
    slices.sort(key=lambda t: t[0])
    shapes = {s[2].shape for s in slices}
    if len(shapes) > 1:
        raise UserError(f"{folder}: DICOM slices have different sizes {sorted(shapes)}; keep one series per folder")
    stack = np.stack([s[2] for s in slices])
    if any(s[3] != 1.0 or s[4] != 0.0 for s in slices):
        # Hounsfield units: apply the rescale, which needs a signed type.
        hu = np.stack([s[2].astype(np.float32) * s[3] + s[4] for s in slices])
        stack = hu.astype(np.int16) if np.all(np.mod(hu, 1) == 0) and hu.min() >= -32768 and hu.max() < 32768 else hu
    ds0 = slices[0][1]
    spacing = None
    if hasattr(ds0, "PixelSpacing"):
        dy, dx = (float(v) * 1e-3 for v in ds0.PixelSpacing)
        if len(slices) > 1 and slices[0][0] != slices[1][0]:
            dz = abs(slices[1][0] - slices[0][0]) * 1e-3
        else:
            dz = float(getattr(ds0, "SliceThickness", dy * 1e3)) * 1e-3
        spacing = (dz, dy, dx)
    return Volume(roi.cut(stack, folder), spacing, str(folder))


def _is_dicom_folder(folder: Path) -> bool:
    for p in folder.iterdir():
        if p.is_file():
            if p.suffix.lower() == ".dcm":
                return True
            try:
                with open(p, "rb") as f:
                    head = f.read(132)
                if head[128:132] == b"DICM":
                    return True
            except OSError:
                pass
    return False


def read_volume(path: str | Path, roi: ROI = ROI(), spacing: Spacing | None = None,
                kind: str | None = None, names: dict[int, str] | None = None, progress: bool = True,
                lazy: bool = False) -> Volume:
    """Read a scan or label volume. A given `spacing` overrides the file's; a volume
    without one is an error (meshes must be in metres). `progress` False hides the
    bar that slice folders and DICOM series show. `lazy`: a slice folder comes back
    as a SliceStack that reads z slabs on demand (.npy and uncompressed TIFF stacks
    are memory-mapped either way)."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path} does not exist; give a slice folder or a .tif/.npy/.npz/.nrrd/.nii/DICOM input")
    check_input(path, "volume", "volume", allow_dir=True)
    name = path.name.lower()
    if path.is_dir():
        if any(p.suffix.lower() in TIFF_SUFFIXES for p in path.iterdir()):
            vol = _read_slice_folder(path, roi, progress, lazy)
        elif _is_dicom_folder(path):
            vol = _read_dicom(path, roi, progress)
        else:
            raise UserError(f"{path}: no TIFF slices or DICOM files in this folder")
    elif name.endswith(TIFF_SUFFIXES):
        vol = _read_tiff_stack(path, roi)
    elif name.endswith((".npy", ".npz")):
        vol = _read_npy(path, roi)
    elif name.endswith((".nrrd", ".nhdr")):
        vol = _read_nrrd(path, roi)
    elif name.endswith((".nii", ".nii.gz")):
        vol = _read_nifti(path, roi)
    elif name.endswith(".dcm"):
        vol = _read_dicom(path.parent, roi, progress)
    else:
        raise UserError(f"{path}: unknown volume format; use a TIFF slice folder, .tif, .npy, .npz, .nrrd, .nii or DICOM")
    if vol.data.size == 0 or 0 in vol.data.shape:
        raise UserError(f"{path}: the region of interest is empty (shape {vol.data.shape}); check --slices and --crop")
    if spacing is not None:
        vol.spacing = tuple(float(v) for v in spacing)  # type: ignore[assignment]
    if vol.spacing is None:
        raise UserError(f"{path}: the file does not record its voxel size; pass --voxel-size, e.g. --voxel-size 3.27683um")
    if kind:
        vol.kind = kind
    if names:
        vol.names = dict(names)
    if vol.kind == "labels" and not np.issubdtype(vol.data.dtype, np.integer):
        raise UserError(f"{path}: a label volume must hold integer segment ids, not {vol.data.dtype}")
    return vol


def read_names(path: str | Path) -> dict[int, str]:
    """A names table: JSON {"1": "Thorax", ...} or CSV/TSV lines `id,name`. An id
    standing for voxels inside several (overlapping) parts names them joined by
    "+" ("7": "A3+A4"; in JSON also a list ["A3", "A4"]); see mesh_pipeline/labels.py."""
    from .labels import SEP, check_names
    path = Path(path)
    text = read_input_text(path, "names table", "spec")
    try:
        if path.suffix.lower() == ".json":
            raw = json.loads(text)
            items = raw.items() if isinstance(raw, dict) else [(r["id"], r["name"]) for r in raw]
        else:
            dialect = "excel-tab" if "\t" in text else "excel"
            items = [(r[0], r[1]) for r in csv.reader(text.splitlines(), dialect=dialect)
                     if len(r) >= 2 and r[0].strip().lstrip("-").isdigit()]
        names = {int(k): SEP.join(str(p).strip() for p in (v if isinstance(v, list) else str(v).split(SEP)))
                 for k, v in items}
    except (ValueError, KeyError, TypeError) as e:
        raise UserError(f"{path}: cannot read the names table ({e}); write JSON {{\"1\": \"Thorax\"}} or CSV id,name") from None
    if len(set(names.values())) != len(names):
        raise UserError(f"{path}: two segment ids share a name; part names must be unique")
    check_names(names, str(path))
    return names
