"""Volume input: every format reads to the same (z, y, x) array and voxel size;
bad inputs get one clear error and leave no output folder."""

from __future__ import annotations

import json

import numpy as np
import pytest
import tifffile

from scan2sim.cli import main
from scan2sim.errors import UserError
from scan2sim.mesh_pipeline.binarize import BinarizeOptions, binarize
from scan2sim.mesh_pipeline.units import parse_voxel_size
from scan2sim.mesh_pipeline.volume import ROI, read_names, read_volume

SPACING = (2e-6, 3e-6, 4e-6)  # z, y, x


@pytest.fixture(scope="module")
def volume():
    rng = np.random.default_rng(0)
    return rng.integers(0, 4000, (6, 7, 9)).astype(np.uint16)


def _ij(spacing=SPACING):
    return dict(imagej=True, resolution=(1 / (spacing[2] * 1e6), 1 / (spacing[1] * 1e6)),
                metadata={"spacing": spacing[0] * 1e6, "unit": "um"})


def test_voxel_size_text():
    assert parse_voxel_size("3.27683um") == pytest.approx((3.27683e-6,) * 3)
    assert parse_voxel_size("1.5mm,0.957mm,0.957mm") == pytest.approx((1.5e-3, 0.957e-3, 0.957e-3))
    for bad in ("3.2", "3 parsecs", "1mm,2mm", "-1um"):
        with pytest.raises(UserError):
            parse_voxel_size(bad)


def test_slice_folder_with_imagej_voxel_size(tmp_path, volume):
    for z, img in enumerate(volume):
        tifffile.imwrite(tmp_path / f"s{z}.tif", img, **_ij())
    vol = read_volume(tmp_path)
    assert np.array_equal(vol.data, volume)
    assert vol.spacing == pytest.approx(SPACING)
    roi = read_volume(tmp_path, ROI.parse("1:4", "2:5,0:3"))
    assert np.array_equal(roi.data, volume[1:4, 2:5, 0:3])


def test_slices_sort_naturally(tmp_path, volume):
    for z, img in enumerate(volume):
        tifffile.imwrite(tmp_path / f"slice{z}.tif", img)  # slice10 after slice9, not after slice1
    vol = read_volume(tmp_path, spacing=(1e-6,) * 3)
    assert np.array_equal(vol.data, volume)


def test_multipage_tiff_npy_npz(tmp_path, volume):
    tifffile.imwrite(tmp_path / "s.tif", volume, **_ij())
    v = read_volume(tmp_path / "s.tif")
    assert np.array_equal(v.data, volume) and v.spacing == pytest.approx(SPACING)
    np.save(tmp_path / "s.npy", volume.astype(np.int16) - 2000)  # signed, like Hounsfield units
    v = read_volume(tmp_path / "s.npy", spacing=SPACING)
    assert v.data.dtype == np.int16 and v.data.min() < 0
    np.savez(tmp_path / "l.npz", labels=(volume % 3).astype(np.uint8), spacing=np.array(SPACING),
             names=json.dumps({"1": "a", "2": "b"}))
    v = read_volume(tmp_path / "l.npz")
    assert v.kind == "labels" and v.names == {1: "a", 2: "b"} and v.spacing == pytest.approx(SPACING)


def test_nrrd_and_nifti(tmp_path, volume):
    import nibabel
    import nrrd
    nrrd.write(str(tmp_path / "s.nrrd"), volume, {"spacings": [s * 1e3 for s in SPACING[::-1]]}, index_order="C")
    v = read_volume(tmp_path / "s.nrrd")
    assert np.array_equal(v.data, volume) and v.spacing == pytest.approx(SPACING)
    img = nibabel.Nifti1Image(volume.transpose(2, 1, 0), np.diag([SPACING[2] * 1e3, SPACING[1] * 1e3,
                                                                   SPACING[0] * 1e3, 1]))
    img.header.set_zooms([SPACING[2] * 1e3, SPACING[1] * 1e3, SPACING[0] * 1e3])
    nibabel.save(img, str(tmp_path / "s.nii.gz"))
    v = read_volume(tmp_path / "s.nii.gz")
    assert np.array_equal(v.data, volume) and v.spacing == pytest.approx(SPACING)


def test_dicom_series_in_hounsfield_units(tmp_path, volume):
    from pydicom.dataset import FileDataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid
    for z, img in enumerate(volume):
        meta = FileMetaDataset()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.2"
        meta.MediaStorageSOPInstanceUID = generate_uid()
        ds = FileDataset(str(tmp_path / f"{z}.dcm"), {}, file_meta=meta, preamble=b"\0" * 128)
        ds.Rows, ds.Columns = img.shape
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
        ds.PixelSpacing = [SPACING[1] * 1e3, SPACING[2] * 1e3]
        ds.ImagePositionPatient = [0.0, 0.0, (len(volume) - z) * SPACING[0] * 1e3]  # stored in reverse
        ds.RescaleSlope, ds.RescaleIntercept = 1, -1024
        ds.PixelData = img.tobytes()
        ds.save_as(str(tmp_path / f"{z}.dcm"), enforce_file_format=True)
    v = read_volume(tmp_path)
    assert np.array_equal(v.data, volume[::-1].astype(np.int32) - 1024)
    assert v.spacing == pytest.approx(SPACING)


def test_names_table_csv_and_json(tmp_path):
    (tmp_path / "n.csv").write_text("id,name\n1,Thorax\n2,Head\n")
    (tmp_path / "n.json").write_text('{"1": "Thorax", "2": "Head"}')
    assert read_names(tmp_path / "n.csv") == read_names(tmp_path / "n.json") == {1: "Thorax", 2: "Head"}


def _errors(capsys, argv, out):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert not out.exists(), "a failed run left its output folder"
    assert not list(out.parent.glob(f".{out.name}*")), "a failed run left its staging folder"
    return err


def test_unreadable_slice(tmp_path, capsys, volume):
    d = tmp_path / "scan"
    d.mkdir()
    for z, img in enumerate(volume):
        tifffile.imwrite(d / f"s{z}.tif", img, **_ij())
    (d / "s3.tif").write_bytes(b"not a tiff at all")
    err = _errors(capsys, ["mesh", str(d), "--threshold", "100", "--out", str(tmp_path / "parts")], tmp_path / "parts")
    assert "s3.tif" in err and "cannot read this slice" in err and err.count("\n") == 0


def test_slices_of_different_sizes(tmp_path, capsys, volume):
    d = tmp_path / "scan"
    d.mkdir()
    for z, img in enumerate(volume):
        tifffile.imwrite(d / f"s{z}.tif", img if z != 4 else img[:, :-1], **_ij())
    err = _errors(capsys, ["mesh", str(d), "--threshold", "100", "--out", str(tmp_path / "parts")], tmp_path / "parts")
    assert "s4.tif" in err and "same size" in err


def test_empty_threshold(tmp_path, capsys, volume):
    np.save(tmp_path / "s.npy", volume)
    err = _errors(capsys, ["mesh", str(tmp_path / "s.npy"), "--voxel-size", "3um", "--threshold", "5000",
                           "--out", str(tmp_path / "parts")], tmp_path / "parts")
    assert "threshold 5000 keeps no voxel" in err
    with pytest.raises(UserError, match="keeps no voxel"):
        binarize(volume, BinarizeOptions(threshold=99999))


def test_missing_voxel_size(tmp_path, capsys, volume):
    np.save(tmp_path / "s.npy", volume)
    err = _errors(capsys, ["mesh", str(tmp_path / "s.npy"), "--threshold", "100", "--out", str(tmp_path / "p")],
                  tmp_path / "p")
    assert "--voxel-size" in err
