"""Imaging: Haar reduction against PyWavelets, phantom -> slices -> reader -> segmentation round trip, DICOM
ordering and HU, connected-component clean-up with exact counts, and every bad-input path naming its file."""

import json
import os
import random
import sys
import warnings

import numpy as np
import pytest

from sph_warp import imaging, phantom
from sph_warp.errors import InputError
from sph_warp.imaging import (
    Volume,
    connected_components,
    haar_approximation,
    haar_downsample,
    read_dicom_series,
    read_npy,
    read_slices,
    read_volume,
    segment,
    voxel_body,
    voxel_particles,
)


def _raises_naming(path, fn, *args, expect_key=None, **kwargs):
    """fn(*args, **kwargs) raises InputError whose path is `path` (and key `expect_key` if given); returns it."""
    with pytest.raises(InputError) as info:
        fn(*args, **kwargs)
    err = info.value
    assert err.path == os.fspath(path), str(err)
    assert os.fspath(path) in str(err)
    if expect_key is not None:
        assert err.key == expect_key, str(err)
    return err


# ------------------------------------------------------------------------------------------------- Haar vs pywt


HAAR_SHAPES = [(8, 8, 8), (9, 12, 17), (11, 8, 13)]


@pytest.mark.parametrize("shape", HAAR_SHAPES)
def test_haar_equals_pywavelets_approximation(shape, device):
    """fp64: L levels of the kernel equal pywt.wavedecn(V, 'haar', mode, level=L)[0] to 1e-12 relative, for
    L = 1..3, even and odd sizes, modes 'symmetric' and 'periodization' (equal for Haar with edge padding)."""
    pywt = pytest.importorskip("pywt")
    rng = np.random.default_rng(sum(shape))
    v = rng.normal(size=shape)
    for level in (1, 2, 3):
        got = haar_approximation(v, level, device=device, precision="f64")
        for mode in ("symmetric", "periodization"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # pywt warns when a level exceeds its 'useful' maximum
                ref = pywt.wavedecn(v, "haar", mode=mode, level=level)[0]
            assert got.shape == ref.shape == tuple(-(-n // 2**level) for n in shape)
            np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_haar_per_axis_levels_and_float32(device):
    """Per-axis levels (lx, ly, lz) = (2, 1, 0) equal pywt.dwtn over axes (y, x) then x alone (fp64, 1e-12); the
    fp32 kernel matches pywt to 2e-6 relative for 2 isotropic levels."""
    pywt = pytest.importorskip("pywt")
    v = np.random.default_rng(5).normal(size=(6, 10, 13))
    ref = pywt.dwtn(pywt.dwtn(v, "haar", mode="symmetric", axes=(1, 2))["aa"], "haar", mode="symmetric", axes=(2,))["a"]
    got = haar_approximation(v, (2, 1, 0), device=device, precision="f64")
    assert got.shape == ref.shape == (6, 5, 4)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
    ref2 = pywt.wavedecn(v, "haar", mode="symmetric", level=2)[0]
    got32 = haar_approximation(v.astype(np.float32), 2, device=device, precision="f32")
    np.testing.assert_allclose(got32, ref2, rtol=2e-6, atol=2e-6 * np.abs(ref2).max())


def test_haar_downsample_is_the_block_mean(device):
    """haar_downsample = 2^(-3L/2) x the orthonormal approximation (block mean; a constant stays constant), the
    spacing doubles per level and the origin moves to the centre of the first coarse voxel."""
    v = np.random.default_rng(2).uniform(-1000.0, 2000.0, size=(10, 7, 12)).astype(np.float32)
    vol = Volume(v, (0.5e-3, 0.6e-3, 1.0e-3), origin=(0.01, -0.02, 0.03))
    out = haar_downsample(vol, 2, device=device, precision="f32")
    ref = haar_approximation(v.astype(np.float64), 2, device=device, precision="f64") * 2.0 ** (-3.0)
    np.testing.assert_allclose(out.data, ref, rtol=1e-5, atol=1e-3)
    assert out.shape == (3, 2, 3)
    np.testing.assert_allclose(out.spacing, (2.0e-3, 2.4e-3, 4.0e-3), rtol=1e-15)
    # four fine voxels per coarse voxel: centre at origin + 1.5 fine spacings
    np.testing.assert_allclose(out.origin, (0.01 + 0.75e-3, -0.02 + 0.9e-3, 0.03 + 1.5e-3), rtol=1e-14)
    const = haar_downsample(Volume(np.full((5, 6, 7), 40.0), 1e-3), 3, device=device)
    assert const.shape == (1, 1, 1) and const.data[0, 0, 0] == 40.0
    thick = haar_downsample(vol, (1, 1, 0), device=device)  # thin pixels, thick slices: reduce x and y only
    assert thick.shape == (10, 4, 6)
    np.testing.assert_allclose(thick.spacing, (1.0e-3, 1.2e-3, 1.0e-3), rtol=1e-15)


# ------------------------------------------------------------------------------------- phantom round trip


PHANTOM_SHAPE = (64, 56, 48)  # 3.8 mm voxels: every tissue (ventricles, 2.5 mm CSF, 1.5 mm tables) is sampled


@pytest.mark.parametrize("grey_white", [False, True])
def test_phantom_slices_reader_segmentation_round_trip(grey_white, tmp_path, device):
    """Noise-free phantom -> 16-bit PNG stack (HU + 1024) -> read_slices (spacing, origin, rescale from the
    sidecar) -> segment with the phantom's windows: the HU values come back exactly and every voxel's tissue
    equals the generator's label, so each tissue's voxel count is recovered exactly."""
    pytest.importorskip("cv2")
    truth, names, spacing, origin = phantom.phantom_labels(PHANTOM_SHAPE, grey_white=grey_white)
    vol = phantom.make_head_phantom(PHANTOM_SHAPE, grey_white=grey_white)
    paths = phantom.write_slice_stack(vol, tmp_path / "head")
    assert len(paths) == PHANTOM_SHAPE[0]
    back = read_slices(tmp_path / "head")
    assert back.shape == PHANTOM_SHAPE and back.meta["bit_depth"] == 16
    assert np.array_equal(back.data, vol.data)
    assert back.spacing == pytest.approx(spacing, rel=1e-15) and back.origin == pytest.approx(origin, rel=1e-15)
    seg = segment(back, phantom.phantom_windows(grey_white), device=device)
    assert seg.names == names
    assert np.array_equal(seg.labels, truth)
    expected = np.bincount(truth.ravel(), minlength=len(names) + 1)
    counts = seg.counts()
    for k, name in enumerate(names):
        assert counts[name] == expected[k + 1] > 0, name


def test_phantom_dimensions_and_particles(device):
    """The phantom head spans 0.15 x 0.19 x 0.22 m within one voxel; particles sit at voxel centres with
    material ids from the tissue -> material map and mass = density x voxel volume."""
    truth, names, spacing, origin = phantom.phantom_labels(PHANTOM_SHAPE)
    kz, ky, kx = np.nonzero(truth)
    d = spacing[0]
    extent = [(k.max() - k.min() + 1) * d for k in (kx, ky, kz)]
    for got, want in zip(extent, phantom.HEAD_EXTENT):
        assert abs(got - want) <= d, (extent, phantom.HEAD_EXTENT)
    # skull of 6.5 mm and CSF of 2.5 mm on the axis through the vertex, at 0.5 mm voxels (1D line through the top)
    fine = phantom.phantom_labels((440, 1, 1), spacing=0.5e-3)[0]
    col = fine[:, 0, 0]
    ids = {n: i + 1 for i, n in enumerate(phantom.phantom_tissues())}
    z_bone = np.nonzero((col == ids["cortical_bone"]) | (col == ids["cancellous_bone"]))[0]
    top = z_bone[z_bone > 300]  # the skull cap, not the neck's vertebra
    assert (top.max() - top.min() + 1) * 0.5e-3 == pytest.approx(6.5e-3, abs=0.5e-3)
    z_csf = np.nonzero(col == ids["csf"])[0]
    assert (z_csf[z_csf > 300].size) * 0.5e-3 == pytest.approx(2.5e-3, abs=0.5e-3)

    seg = segment(phantom.make_head_phantom(PHANTOM_SHAPE), phantom.phantom_windows(), device=device)
    mapping = {
        "soft_tissue": "scalp",
        "cortical_bone": "bone",
        "cancellous_bone": "bone",
        "csf": "csf",
        "brain": "brain",
    }
    dens = {"scalp": 1100.0, "bone": 1900.0, "csf": 1000.0, "brain": 1040.0}
    p = voxel_particles(seg, mapping, material_names=("brain", "bone", "csf", "scalp"), densities=dens)
    assert p.n == np.count_nonzero(truth)
    assert p.voxel_volume == pytest.approx(d**3, rel=1e-15)
    # particle i is the i-th labelled voxel in C order over [z, y, x], at origin + (x, y, z) index * spacing
    kji = np.argwhere(truth > 0)
    np.testing.assert_allclose(p.points, np.asarray(origin) + kji[:, ::-1] * d, rtol=0, atol=1e-15)
    assert np.array_equal(p.label_id, truth[truth > 0])
    want_mid = {"soft_tissue": 3, "cortical_bone": 1, "cancellous_bone": 1, "csf": 2, "brain": 0}
    for name, mid in want_mid.items():
        assert np.all(p.material_id[p.label_id == seg.label_id(name)] == mid)
    expected_mass = sum(dens[mapping[n]] * c for n, c in seg.counts().items()) * d**3
    assert p.mass.sum() == pytest.approx(expected_mass, rel=1e-12)
    # the segmentation as a shape: its particles are inside, the air around the head and far points are not
    assert np.all(seg.contains(p.points)) and np.all(seg.contains(p.points[p.label_id == seg.label_id("csf")], "csf"))
    assert not np.any(seg.contains([[0.0, 0.0, 0.2], [0.07, 0.09, 0.08], [5.0, 5.0, 5.0]]))
    lo, hi = seg.bounds()
    np.testing.assert_allclose(hi - lo, extent, rtol=1e-12)


def test_phantom_command_line_and_voxel_body(tmp_path, device, capsys):
    """`python3 -m sph_warp.phantom` writes a readable stack; voxel_body runs the chain from a case-file table
    (levels = 1 halves each axis and doubles the spacing); a 2D body takes one slice at z = 0."""
    pytest.importorskip("cv2")
    assert phantom.main(["--out", str(tmp_path / "cli"), "--shape", "32", "24", "20"]) == 0
    assert "wrote 32 slices" in capsys.readouterr().out
    assert sorted(os.listdir(tmp_path / "cli"))[-1] == imaging.SIDECAR_NAME
    spec = {
        "type": "voxels",
        "path": "cli",
        "levels": 1,
        "labels": phantom.phantom_windows(),
        "materials": {
            "soft_tissue": "scalp",
            "cortical_bone": "bone",
            "cancellous_bone": "bone",
            "csf": "csf",
            "brain": "brain",
        },
    }
    body = voxel_body(spec, base_dir=str(tmp_path), device=device)
    vol = read_slices(tmp_path / "cli")
    assert body.spacing == pytest.approx(tuple(2 * s for s in vol.spacing), rel=1e-15)
    reduced = segment(haar_downsample(vol, 1, device=device), phantom.phantom_windows(), device=device)
    assert body.n == int(np.count_nonzero(reduced.labels)) > 0
    assert body.material_names == ("scalp", "bone", "csf", "brain")
    flat = voxel_body(dict(spec, slice=8), base_dir=str(tmp_path), dim=2, device=device)
    assert np.all(flat.points[:, 2] == 0.0) and flat.voxel_volume == pytest.approx(body.spacing[0] ** 2, rel=1e-14)
    assert flat.n == int(np.count_nonzero(reduced.labels[8]))


# ------------------------------------------------------------------------------------------------------- DICOM


def _write_dicom(
    path,
    raw,
    position,
    orientation=(1, 0, 0, 0, 1, 0),
    pixel_spacing=(0.6, 0.4),
    slope=0.5,
    intercept=-1024.0,
    series="1.2.826.0.1.3680043.8.498.1",
    thickness=2.5,
):
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = CTImageStorage
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = CTImageStorage
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.Modality = "CT"
    ds.StudyInstanceUID = "1.2.826.0.1.3680043.8.498.2"
    ds.SeriesInstanceUID = series
    ds.Rows, ds.Columns = raw.shape
    ds.PixelSpacing = [f"{v:g}" for v in pixel_spacing]
    ds.SliceThickness = f"{thickness:g}"
    ds.ImagePositionPatient = [f"{v:g}" for v in position]
    ds.ImageOrientationPatient = [f"{v:g}" for v in orientation]
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated = ds.BitsStored = 16
    ds.HighBit = 15
    ds.PixelRepresentation = 0
    ds.RescaleSlope = f"{slope:g}"
    ds.RescaleIntercept = f"{intercept:g}"
    ds.PixelData = raw.astype("<u2").tobytes()
    ds.save_as(path, enforce_file_format=True)


def _dicom_series(folder, n=6, rows=3, cols=4, dz=2.5, shuffle_seed=3, **kw):
    """n slices of a coronal series (rows along -z, normal +y) written under shuffled names; returns
    (raw slices in position order, first position, orientation, file of each slice in position order)."""
    orientation = (1, 0, 0, 0, 0, -1)  # row direction +x, column direction -z: normal = x cross (-z) = +y
    normal = np.array([0.0, 1.0, 0.0])
    p0 = np.array([-100.5, 20.25, 30.0])
    os.makedirs(folder, exist_ok=True)
    names = [f"IM{k:03d}.dcm" for k in range(n)]
    random.Random(shuffle_seed).shuffle(names)
    raws, files = [], []
    for k in range(n):
        raw = (np.arange(rows * cols).reshape(rows, cols) * 7 + 1000 * k).astype(np.uint16)
        f = os.path.join(folder, names[k])
        _write_dicom(f, raw, p0 + k * dz * normal, orientation=orientation, **kw)
        raws.append(raw)
        files.append(f)
    return raws, p0, orientation, files


def test_dicom_series_ordering_hu_and_anisotropic_spacing(tmp_path):
    """Six coronal slices in shuffled files: sorted by position along the normal, HU = 0.5 raw - 1024,
    spacing (0.4, 0.6, 2.5) mm from PixelSpacing (row spacing first) and positions, origin in the grid frame."""
    pytest.importorskip("pydicom")
    raws, p0, orientation, files = _dicom_series(tmp_path / "ct")
    assert [os.path.basename(f) for f in sorted(files)] != [os.path.basename(f) for f in files]  # really shuffled
    vol = read_dicom_series(tmp_path / "ct")
    assert vol.shape == (6, 3, 4) and vol.units == "HU"
    for k, raw in enumerate(raws):
        np.testing.assert_array_equal(vol.data[k], 0.5 * raw.astype(np.float64) - 1024.0)
    assert vol.meta["files"] == tuple(files)
    np.testing.assert_allclose(vol.spacing, (0.4e-3, 0.6e-3, 2.5e-3), rtol=1e-12)
    ex, ey, ez = np.array([1.0, 0, 0]), np.array([0.0, 0, -1]), np.array([0.0, 1, 0])
    np.testing.assert_allclose(vol.direction, np.stack([ex, ey, ez]), atol=1e-15)
    np.testing.assert_allclose(vol.origin, (p0 @ ex * 1e-3, p0 @ ey * 1e-3, p0 @ ez * 1e-3), rtol=1e-12)


def test_dicom_bad_series(tmp_path, monkeypatch):
    """A missing slice, two files at one position, a slice of another size, a non-DICOM file, two series and a
    missing pydicom each raise InputError naming the file (or folder) at fault."""
    pytest.importorskip("pydicom")
    raws, p0, orientation, files = _dicom_series(tmp_path / "gap")
    os.remove(files[3])
    _raises_naming(files[4], read_dicom_series, tmp_path / "gap")

    raws, p0, orientation, files = _dicom_series(tmp_path / "dup", n=3)
    copy = os.fspath(tmp_path / "dup" / "copy.dcm")
    _write_dicom(copy, raws[1], p0 + 2.5 * np.array([0.0, 1.0, 0.0]), orientation)
    with pytest.raises(InputError) as info:
        read_dicom_series(tmp_path / "dup")
    pair = {info.value.path, info.value.message.rsplit(" as ", 1)[-1]}
    assert "same slice position" in info.value.message and pair == {copy, files[1]}

    raws, p0, orientation, files = _dicom_series(tmp_path / "size", n=3)
    _write_dicom(files[2], np.zeros((5, 4), np.uint16), p0 + 5.0 * np.array([0.0, 1.0, 0.0]), orientation)
    _raises_naming(files[2], read_dicom_series, tmp_path / "size")

    raws, p0, orientation, files = _dicom_series(tmp_path / "junk", n=2)
    (tmp_path / "junk" / "notes.txt").write_text("not an image\n")
    _raises_naming(tmp_path / "junk" / "notes.txt", read_dicom_series, tmp_path / "junk")

    _dicom_series(tmp_path / "two", n=2)
    _write_dicom(str(tmp_path / "two" / "other.dcm"), raws[0], p0, orientation, series="1.2.826.0.1.3680043.8.498.9")
    _raises_naming(tmp_path / "two", read_dicom_series, tmp_path / "two", expect_key="series_uid")
    assert read_dicom_series(tmp_path / "two", series_uid="1.2.826.0.1.3680043.8.498.9").shape == (1, 3, 4)

    monkeypatch.setitem(sys.modules, "pydicom", None)
    err = _raises_naming(tmp_path / "gap", read_dicom_series, tmp_path / "gap")
    assert "pydicom" in err.message


def test_pydicom_bundled_ct_slice(device):
    """pydicom's CT_small.dcm (a real 128 x 128 CT slice): HU = raw + RescaleIntercept, 0.661468 mm pixels, 5 mm
    slice thickness as depth, origin at its ImagePositionPatient (axial, identity orientation)."""
    pydicom = pytest.importorskip("pydicom")
    from pydicom.data import get_testdata_file

    path = get_testdata_file("CT_small.dcm")
    if path is None:
        pytest.skip("pydicom's test data is not installed")
    ds = pydicom.dcmread(path)
    vol = read_dicom_series(path)
    assert vol.shape == (1, int(ds.Rows), int(ds.Columns)) == (1, 128, 128)
    hu = ds.pixel_array.astype(np.float64) * float(ds.RescaleSlope) + float(ds.RescaleIntercept)
    np.testing.assert_array_equal(vol.data[0], hu)
    assert (float(vol.data.min()), float(vol.data.max())) == (-896.0, 1167.0)
    np.testing.assert_allclose(vol.spacing, (0.661468e-3, 0.661468e-3, 5.0e-3), rtol=1e-12)
    np.testing.assert_allclose(vol.origin, np.asarray([float(v) for v in ds.ImagePositionPatient]) * 1e-3, rtol=1e-12)
    seg = segment(vol, {"soft": [-200.0, 300.0], "bone": [300.0, 3000.0]}, device=device)
    counts = seg.counts()
    assert counts["soft"] == int(np.count_nonzero((hu >= -200) & (hu < 300)))
    assert counts["bone"] == int(np.count_nonzero(hu >= 300)) > 0


# --------------------------------------------------------------------------------------- clean-up, components


def _cleanup_volume():
    """A 10^3 cube of tissue A (100 HU) in air with an enclosed 2^3 cavity, a one-voxel speck of B (1000 HU), a dent
    open to the outside, a 3-voxel floating island and one voxel touching the cube only at a corner."""
    v = np.full((16, 16, 16), -1000.0, dtype=np.float32)
    v[3:13, 3:13, 3:13] = 100.0
    v[6:8, 6:8, 6:8] = -1000.0  # enclosed hole: 8 voxels
    v[10, 10, 10] = 1000.0  # speck of B inside A
    v[12, 5, 5] = -1000.0  # dent on the top face (6-connected to the outside)
    v[0, 0, 0:3] = 100.0  # floating island: 3 voxels
    v[2, 2, 2] = 100.0  # touches the cube's corner voxel [3, 3, 3] only diagonally
    return Volume(v, 1.0e-3, source="cube.npy")


WINDOWS = {"A": [0.0, 500.0], "B": [500.0, 2000.0]}


def test_island_removal_and_hole_filling_exact_counts(device):
    """Without clean-up A = 994, B = 1. With islands < 5 removed, holes filled and specks < 2 absorbed: 26-connected,
    the island (3) goes, the corner voxel stays, the cavity (8) becomes A, the speck becomes A, the dent stays open:
    A = 1000, B = 0. 6-connected, the corner voxel is an island too: A = 999."""
    vol = _cleanup_volume()
    raw = segment(vol, WINDOWS, device=device)
    assert raw.counts() == {"A": 994, "B": 1}
    seg = segment(
        vol, WINDOWS, fill_holes=True, min_island_voxels=5, min_region_voxels=2, connectivity=26, device=device
    )
    assert seg.counts() == {"A": 1000, "B": 0}
    assert (seg.removed_island_voxels, seg.filled_hole_voxels, seg.absorbed_voxels) == (3, 8, 1)
    assert seg.labels[2, 2, 2] == 1 and seg.labels[12, 5, 5] == 0 and np.all(seg.labels[6:8, 6:8, 6:8] == 1)
    seg6 = segment(
        vol, WINDOWS, fill_holes=True, min_island_voxels=5, min_region_voxels=2, connectivity=6, device=device
    )
    assert seg6.counts() == {"A": 999, "B": 0}
    assert (seg6.removed_island_voxels, seg6.filled_hole_voxels, seg6.absorbed_voxels) == (4, 8, 1)
    holes_only = segment(vol, WINDOWS, fill_holes=True, device=device)
    assert holes_only.counts() == {"A": 1002, "B": 1}  # 994 + 8; island, corner voxel and speck kept


def test_single_region_keeps_the_largest_component_only(device):
    """Tissue A: a 10^3 cube, a 3^3 blob in the background and a 2^3 blob inside a 6^3 block of B. With A a single
    region the background blob goes (its faces see background only) and the enclosed one becomes B, whatever a
    size threshold would say: A = 1000, B = 216, 35 voxels absorbed; B (two regions would be fine) is untouched.
    It runs before the island removal: a B voxel that only the A speck tied to the B block is then an island."""
    v = np.full((20, 20, 20), -1000.0)
    v[2:12, 2:12, 2:12] = 100.0  # A
    v[15:18, 15:18, 15:18] = 100.0  # A, separate
    v[14:20, 2:8, 2:8] = 1000.0  # B
    v[16:18, 4:6, 4:6] = 100.0  # A inside B
    vol = Volume(v, 1.0e-3, source="blobs.npy")
    assert segment(vol, WINDOWS, device=device).counts() == {"A": 1035, "B": 208}
    seg = segment(vol, WINDOWS, single_region=("A",), device=device)
    assert seg.counts() == {"A": 1000, "B": 216}
    assert (seg.single_region_voxels, seg.absorbed_voxels) == (35, 0)
    assert np.all(seg.labels[2:12, 2:12, 2:12] == 1) and np.all(seg.labels[15:18, 15:18, 15:18] == 0)
    assert segment(vol, WINDOWS, single_region=("B",), device=device).counts() == {"A": 1035, "B": 208}
    v[18, 18, 18] = 1000.0  # a B voxel touching only the background A blob
    vol = Volume(v, 1.0e-3, source="blobs.npy")
    assert segment(vol, WINDOWS, single_region=("A",), device=device).counts()["B"] == 217
    seg = segment(vol, WINDOWS, single_region=("A",), min_island_voxels=2, device=device)
    assert seg.counts() == {"A": 1000, "B": 216} and seg.removed_island_voxels == 1
    with pytest.raises(InputError, match="blobs.npy.*'C'"):
        segment(vol, WINDOWS, single_region=("C",), device=device)
    with pytest.warns(UserWarning, match="blobs.npy: single_region: tissue 'B' has no voxel"):
        segment(Volume(np.full((4, 4, 4), 100.0), 1.0e-3, source="blobs.npy"), WINDOWS, single_region=("B",),
                device=device)
    v[2:12, 14:20, 2:12] = 100.0  # a second A region of 600 voxels: absorbed, with a warning
    with pytest.warns(UserWarning, match="second region of 600 voxels"):
        seg = segment(Volume(v, 1.0e-3, source="blobs.npy"), WINDOWS, single_region=("A",), device=device)
    assert seg.counts()["A"] == 1000


def test_connected_components_equal_scipy(device):
    """Random two-class volumes with unlabelled voxels: every component of scipy.ndimage.label (6 and 26
    neighbours) gets one id, the smallest flat index in it; unlabelled voxels get -1."""
    ndimage = pytest.importorskip("scipy.ndimage")
    rng = np.random.default_rng(1)
    for conn, structure, fill in ((6, 1, 0.6), (26, 3, 0.3)):  # fill: fraction of labelled voxels
        cls = np.where(rng.random((9, 11, 13)) < fill, rng.integers(0, 2, (9, 11, 13)), -1)
        roots = connected_components(cls, conn, device=device)
        assert np.all(roots[cls < 0] == -1)
        n_total = 0
        for c in (0, 1):
            lab, n = ndimage.label(cls == c, structure=ndimage.generate_binary_structure(3, structure))
            n_total += n
            for k in range(1, n + 1):
                m = lab == k
                assert np.all(roots[m] == np.flatnonzero(m.ravel()).min())
        assert len(np.unique(roots[roots >= 0])) == n_total > 20


# ------------------------------------------------------------------------------------------------- bad inputs


def _stack(folder, n=4, shape=(6, 5), dtype=np.uint16, names=None):
    cv2 = pytest.importorskip("cv2")
    os.makedirs(folder, exist_ok=True)
    paths = []
    for k in range(n):
        p = os.path.join(folder, names[k] if names else f"s_{k:03d}.png")
        cv2.imwrite(p, np.full(shape, 100 + k, dtype=dtype))
        paths.append(p)
    return paths


def test_bad_slice_stacks_name_the_file(tmp_path):
    """Empty folder, no match, a corrupt image, a slice of another size or bit depth, a colour slice, a gap or a
    repeat in the numbering, no spacing, a sidecar that is not JSON or counts other slices: InputError naming it."""
    cv2 = pytest.importorskip("cv2")
    empty = tmp_path / "empty"
    empty.mkdir()
    _raises_naming(empty, read_slices, empty, spacing=1e-3)
    _raises_naming(str(tmp_path / "nothing_*.png"), read_slices, str(tmp_path / "nothing_*.png"), spacing=1e-3)
    _raises_naming(str(tmp_path / "missing"), read_slices, str(tmp_path / "missing"), spacing=1e-3)

    p = _stack(tmp_path / "corrupt")
    with open(p[2], "wb") as f:
        f.write(b"\x89PNG not really")
    _raises_naming(p[2], read_slices, tmp_path / "corrupt", spacing=1e-3)

    p = _stack(tmp_path / "size")
    cv2.imwrite(p[1], np.zeros((6, 7), np.uint16))
    _raises_naming(p[1], read_slices, tmp_path / "size", spacing=1e-3)

    p = _stack(tmp_path / "depth")
    cv2.imwrite(p[3], np.zeros((6, 5), np.uint8))
    _raises_naming(p[3], read_slices, tmp_path / "depth", spacing=1e-3)

    p = _stack(tmp_path / "colour", dtype=np.uint8)
    img = np.zeros((6, 5, 3), np.uint8)
    img[..., 2] = 200
    cv2.imwrite(p[0], img)
    _raises_naming(p[0], read_slices, tmp_path / "colour", spacing=1e-3)

    p = _stack(tmp_path / "gap", names=["s_001.png", "s_002.png", "s_004.png", "s_005.png"])
    err = _raises_naming(p[2], read_slices, tmp_path / "gap", spacing=1e-3)
    assert "slice 3 is missing" in err.message
    p = _stack(tmp_path / "repeat", n=3, names=["s_1.png", "s_01.png", "s_2.png"])
    err = _raises_naming(p[0], read_slices, tmp_path / "repeat", spacing=1e-3)  # s_01 sorts before s_1
    assert "s_01.png" in err.message

    _stack(tmp_path / "nospacing")
    _raises_naming(tmp_path / "nospacing", read_slices, tmp_path / "nospacing")
    _raises_naming(
        tmp_path / "nospacing", read_slices, tmp_path / "nospacing", spacing=[1e-3, -1e-3, 1e-3], expect_key="spacing"
    )

    _stack(tmp_path / "badjson")
    (tmp_path / "badjson" / imaging.SIDECAR_NAME).write_text("{spacing: oops")
    _raises_naming(tmp_path / "badjson" / imaging.SIDECAR_NAME, read_slices, tmp_path / "badjson")

    vol = phantom.make_head_phantom((6, 8, 8))
    paths = phantom.write_slice_stack(vol, tmp_path / "short")
    os.remove(paths[-1])  # the last slice is gone: the numbering has no gap, but the sidecar counts 6
    _raises_naming(tmp_path / "short" / imaging.SIDECAR_NAME, read_slices, tmp_path / "short", expect_key="num_slices")
    with pytest.raises(FileExistsError):
        phantom.write_slice_stack(vol, tmp_path / "short")
    assert len(phantom.write_slice_stack(vol, tmp_path / "short", overwrite=True)) == 6
    # 8-bit slices and an explicit rescale read fine
    _stack(tmp_path / "eight", dtype=np.uint8, shape=(3, 2))
    v8 = read_slices(
        str(tmp_path / "eight" / "*.png"), spacing=(1e-3, 1e-3, 2e-3), rescale_slope=2.0, rescale_intercept=-10.0
    )
    assert v8.meta["bit_depth"] == 8 and v8.data[:, 0, 0].tolist() == [2.0 * (100 + k) - 10.0 for k in range(4)]


def test_bad_npy_segmentation_and_particles_name_the_file(tmp_path, device):
    """npy: missing, 4D, pickled objects; segmentation: empty, overlapping or malformed windows; particles:
    unknown or unmapped tissue, undefined material, missing density; case tables: missing path, bad format,
    spacing given for DICOM. Each raises InputError naming the file (and the key)."""
    _raises_naming(tmp_path / "none.npy", read_npy, tmp_path / "none.npy", 1e-3)
    np.save(tmp_path / "four.npy", np.zeros((2, 2, 2, 2)))
    _raises_naming(tmp_path / "four.npy", read_npy, tmp_path / "four.npy", 1e-3)
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    _raises_naming(tmp_path / "obj.npy", read_npy, tmp_path / "obj.npy", 1e-3)

    np.save(tmp_path / "cube.npy", _cleanup_volume().data)
    vol = read_npy(tmp_path / "cube.npy", (1e-3, 1e-3, 2e-3))
    src = os.fspath(tmp_path / "cube.npy")
    err = _raises_naming(src, segment, vol, {"metal": [3000.0, 4000.0]}, device=device, expect_key="labels")
    assert "empty segmentation" in err.message and "[-1000, 1000]" in err.message
    _raises_naming(src, segment, vol, {"A": [0.0, 500.0], "B": [400.0, 600.0]}, device=device, expect_key="labels.B")
    _raises_naming(src, segment, vol, {"A": [500.0, 0.0]}, device=device, expect_key="labels.A")
    _raises_naming(src, segment, vol, {"A": "soft"}, device=device, expect_key="labels.A")
    _raises_naming(src, segment, vol, {"A": [0.0, 500.0]}, min_island_voxels=2000, device=device, expect_key="labels")

    seg = segment(vol, WINDOWS, device=device)
    _raises_naming(src, voxel_particles, seg, {"A": "a", "B": "b", "C": "c"}, expect_key="materials.C")
    _raises_naming(src, voxel_particles, seg, {"A": "a"}, expect_key="materials.B")
    _raises_naming(src, voxel_particles, seg, {"A": "a", "B": "b"}, material_names=("a",), expect_key="materials.B")
    _raises_naming(src, voxel_particles, seg, {"A": "a", "B": "b"}, densities={"a": 1000.0}, expect_key="materials")
    _raises_naming(src, voxel_particles, seg, dim=2)
    p = voxel_particles(seg, densities={"A": 1000.0, "B": 2000.0})
    assert p.n == 995 and p.voxel_volume == pytest.approx(2e-9, rel=1e-15) and p.anisotropy == pytest.approx(2.0)
    assert p.mass.sum() == pytest.approx((994 * 1000.0 + 2000.0) * 2e-9, rel=1e-12)

    case = str(tmp_path / "head.toml")
    _raises_naming(
        case,
        read_volume,
        {"type": "voxels"},
        str(tmp_path),
        source=case,
        key="bodies[0].shape",
        expect_key="bodies[0].shape.path",
    )
    _raises_naming(
        case,
        read_volume,
        {"path": "cube.npy", "format": "raw"},
        str(tmp_path),
        source=case,
        key="bodies[0].shape",
        expect_key="bodies[0].shape.format",
    )
    _raises_naming(
        case,
        read_volume,
        {"path": "cube.npy"},
        str(tmp_path),
        source=case,
        key="bodies[0].shape",
        expect_key="bodies[0].shape.spacing",
    )
    assert read_volume({"path": "cube.npy", "spacing": [1e-3, 1e-3, 2e-3]}, str(tmp_path)).shape == (16, 16, 16)
    _raises_naming(
        case,
        read_volume,
        {"path": "ct", "format": "dicom", "spacing": [1e-3] * 3},
        str(tmp_path),
        source=case,
        key="bodies[0].shape",
        expect_key="bodies[0].shape.spacing",
    )
    spec = {"path": "cube.npy", "spacing": 1e-3}
    _raises_naming(
        case, voxel_body, spec, str(tmp_path), source=case, key="bodies[0].shape", expect_key="bodies[0].shape.labels"
    )
    _raises_naming(
        case,
        voxel_body,
        dict(spec, labels={"A": [1.0]}),
        str(tmp_path),
        source=case,
        key="bodies[0].shape",
        expect_key="bodies[0].shape.labels.A",
    )
    _raises_naming(
        case,
        voxel_body,
        dict(spec, labels=WINDOWS, levels=-1),
        str(tmp_path),
        source=case,
        key="bodies[0].shape",
        expect_key="bodies[0].shape.levels",
    )
    _raises_naming(
        case,
        voxel_body,
        dict(spec, labels=WINDOWS, connectivity=8),
        str(tmp_path),
        source=case,
        key="bodies[0].shape",
        expect_key="bodies[0].shape.connectivity",
    )
    _raises_naming(
        src,
        voxel_body,
        dict(spec, labels={"metal": [3000.0, 4000.0]}),
        str(tmp_path),
        source=case,
        key="bodies[0].shape",
        expect_key="bodies[0].shape.labels",
        device=device,
    )
    with open(tmp_path / "ok.json", "w") as f:
        json.dump({"unused": True}, f)  # a stray JSON file does not disturb a .npy read
    assert voxel_body(dict(spec, labels=WINDOWS, fill_holes=True), str(tmp_path), source=case, device=device).n == 1003
