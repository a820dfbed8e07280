"""From CT/MRI voxels to a multi-tissue particle model (Lu et al. §3.1): read, reduce, segment, make particles.

The chain, each step usable on its own:

1. read a volume: a folder (or glob) of 2D slice images (`read_slices`, PNG/TIFF, 8/16 bit, via OpenCV), a `.npy`
   array (`read_npy`) or a DICOM series (`read_dicom_series`, needs the optional package pydicom); `read_volume`
   dispatches on a case-file table;
2. reduce the resolution by the 3D Haar wavelet approximation, on the device (`haar_downsample`, Lu et al. eq (29));
3. segment by brightness windows (HU ranges) into tissue labels, optionally removing floating islands, filling
   enclosed holes and absorbing small specks (`segment`; connected components on the device);
4. one particle per labelled voxel at its centre, with material index, voxel volume and mass (`voxel_particles`).

`voxel_body(spec, base_dir)` runs the whole chain from one case-file shape table.

Conventions (the same as SimpleITK's):

- `Volume.data` is a float32 array of shape (nz, ny, nx) indexed [z, y, x]: z the slice, y the image row, x the
  image column.
- Every vector of physical quantities is in (x, y, z) order: `spacing` = (dx, dy, dz) [m] (dx between columns,
  dy between rows, dz between slice centres), `origin` = (x0, y0, z0) [m], the position of the centre of voxel
  [0, 0, 0], and particle positions (n, 3) [m]. The centre of voxel [k, j, i] is origin + (i dx, j dy, k dz).
- Positions are in the volume's grid frame. For DICOM the grid axes are the row direction, the column direction and
  the slice normal of ImageOrientationPatient (`Volume.direction`, rows = unit vectors of x, y, z in patient
  coordinates), so patient coordinates are `direction.T @ position`.
- Slice images carry no spacing: give it, or put it in a JSON sidecar `volume.json` beside the slices (written by
  `sph_warp.phantom.write_slice_stack`): {"spacing": [dx, dy, dz] (m), "origin": [...] (m), "rescale_slope": a,
  "rescale_intercept": b, "units": "HU", "num_slices": n, "description": "...", "windows": {...}}. Values are
  rescale_slope * stored + rescale_intercept (the phantom stores HU + 1024 as 16-bit: slope 1, intercept -1024).

Every bad input raises `sph_warp.errors.InputError` naming the file (and the key where a case-file key is at fault).
"""

import dataclasses
import glob as _glob
import json
import math
import os
import re
import warnings

import numpy as np
import warp as wp

from .errors import InputError
from .kernels.voxels import make_ccl_kernels, make_haar_kernels, make_window_kernels
from .kernels import forward_module
from .devices import resolve_device

__all__ = [
    "Volume",
    "Segmentation",
    "VoxelParticles",
    "SIDECAR_NAME",
    "IMAGE_EXTENSIONS",
    "read_slices",
    "read_npy",
    "read_dicom_series",
    "read_volume",
    "haar_approximation",
    "haar_downsample",
    "connected_components",
    "segment",
    "voxel_particles",
    "voxel_body",
]

SIDECAR_NAME = "volume.json"
"""File name of the JSON sidecar of a slice stack (spacing, origin, rescale slope/intercept, ...)."""

IMAGE_EXTENSIONS = (".png", ".tif", ".tiff")
"""Slice image formats that `read_slices` picks up from a folder or a glob."""

_CACHE = {}


# --------------------------------------------------------------------------------------------------------- volume


@dataclasses.dataclass
class Volume:
    """A scalar field on a regular voxel grid.

    data: float32 array (nz, ny, nx) indexed [z, y, x] (slice, row, column), values in `units` (HU for CT).
    spacing: (dx, dy, dz) [m], voxel size along x (columns), y (rows) and z (slices).
    origin: (x0, y0, z0) [m], position of the centre of voxel [0, 0, 0].
    direction: optional (3, 3) array whose rows are the grid's x, y, z axes as unit vectors in patient
    coordinates (DICOM); None: the grid frame is the frame of reference.
    source: the file or folder it was read from (named in error messages).
    meta: anything else the reader found (the sidecar's description and suggested windows, DICOM files, ...).
    """

    data: np.ndarray
    spacing: tuple
    origin: tuple = (0.0, 0.0, 0.0)
    units: str = "HU"
    source: str | None = None
    direction: np.ndarray | None = None
    meta: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        self.data = np.ascontiguousarray(self.data, dtype=np.float32)
        if self.data.ndim != 3:
            raise ValueError(f"Volume.data must be 3D (nz, ny, nx), got shape {self.data.shape}")
        self.spacing = _as_spacing(self.spacing)
        self.origin = tuple(float(v) for v in self.origin)
        if len(self.origin) != 3:
            raise ValueError(f"Volume.origin must have 3 components (x0, y0, z0), got {self.origin}")

    @property
    def shape(self):
        """(nz, ny, nx)"""
        return self.data.shape

    @property
    def voxel_volume(self):
        """dx dy dz [m^3]"""
        dx, dy, dz = self.spacing
        return dx * dy * dz

    def axes(self):
        """Coordinates of the voxel centres along x, y and z [m]: three 1D arrays of lengths nx, ny, nz."""
        nz, ny, nx = self.shape
        return tuple(self.origin[k] + self.spacing[k] * np.arange(n) for k, n in enumerate((nx, ny, nz)))

    def bounds(self):
        """(lower, upper) corners of the voxel grid [m], (x, y, z), the outer faces of the end voxels."""
        nz, ny, nx = self.shape
        o, d = np.asarray(self.origin), np.asarray(self.spacing)
        lo = o - 0.5 * d
        return lo, lo + d * np.array([nx, ny, nz])

    def slice_at(self, k):
        """The one-slice Volume of slice k (shape (1, ny, nx)), for 2D models."""
        nz = self.shape[0]
        if not -nz <= k < nz:
            raise IndexError(f"slice {k} out of range for {nz} slices")
        k %= nz
        origin = (self.origin[0], self.origin[1], self.origin[2] + k * self.spacing[2])
        return dataclasses.replace(self, data=self.data[k : k + 1].copy(), origin=origin, meta=dict(self.meta))


def _as_spacing(value, path=None, key=None):
    """(dx, dy, dz) [m] from 3 positive numbers, or one for isotropic voxels."""
    try:
        v = np.atleast_1d(np.asarray(value, dtype=np.float64))
    except (TypeError, ValueError):
        v = None
    if v is None or v.ndim != 1 or v.size not in (1, 3) or not np.all(np.isfinite(v)) or not np.all(v > 0.0):
        msg = f"must be 3 positive numbers (dx, dy, dz) in m, or one for isotropic voxels; got {value!r}"
        if path is None and key is None:
            raise ValueError(f"spacing {msg}")
        raise InputError(path, msg, key=key)
    if v.size == 1:
        v = np.repeat(v, 3)
    return tuple(float(c) for c in v)


def _as_vec3(value, path, key, what):
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (3,) or not np.all(np.isfinite(v)):
        raise InputError(path, f"{what} must be 3 finite numbers, got {value!r}", key=key)
    return tuple(float(c) for c in v)


def _as_number(value, path, key):
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not math.isfinite(value)
    ):
        raise InputError(path, f"must be a finite number, got {value!r}", key=key)
    return float(value)


# -------------------------------------------------------------------------------------------------------- readers


def _natural_key(name):
    """Sort key: runs of digits compare as numbers ("s2" < "s10"); ties (such as "s1", "s01") by the plain name."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)], name


def _slice_files(source):
    """(folder, sorted image files) of a folder or a glob pattern."""
    source = os.fspath(source)
    if os.path.isdir(source):
        folder = source
        names = [n for n in os.listdir(folder) if os.path.splitext(n)[1].lower() in IMAGE_EXTENSIONS]
        files = [os.path.join(folder, n) for n in names if os.path.isfile(os.path.join(folder, n))]
        if not files:
            raise InputError(source, f"no slice images ({', '.join(IMAGE_EXTENSIONS)}) in this folder")
    else:
        files = [
            f for f in _glob.glob(source) if os.path.isfile(f) and os.path.splitext(f)[1].lower() in IMAGE_EXTENSIONS
        ]
        if not files:
            if any(c in source for c in "*?["):
                raise InputError(source, f"the pattern matches no slice image ({', '.join(IMAGE_EXTENSIONS)})")
            raise InputError(source, "no such folder or file")
        folders = {os.path.dirname(os.path.abspath(f)) for f in files}
        if len(folders) > 1:
            raise InputError(source, f"the pattern matches slices in {len(folders)} folders; use one folder")
        folder = folders.pop()
    files.sort(key=lambda f: _natural_key(os.path.basename(f)))
    return folder, files


def _check_numbering(files, source):
    """Slice numbers (the last number in each file name) must run without gaps or repeats."""
    numbers = []
    for f in files:
        found = re.findall(r"\d+", os.path.splitext(os.path.basename(f))[0])
        numbers.append(int(found[-1]) if found else None)
    have = [n is not None for n in numbers]
    if not any(have) or len(files) == 1:
        return
    if not all(have):
        raise InputError(
            files[have.index(False)], f"{source} mixes numbered and unnumbered slice names; cannot order the slices"
        )
    order = sorted(range(len(files)), key=lambda i: numbers[i])
    nums = [numbers[i] for i in order]
    diffs = np.diff(nums)
    for k, d in enumerate(diffs):
        if d == 0:
            raise InputError(files[order[k + 1]], f"has the same slice number {nums[k]} as {files[order[k]]}")
    step = int(diffs.min())
    for k, d in enumerate(diffs):
        if d != step:
            missing = nums[k] + step
            raise InputError(
                files[order[k + 1]],
                f"slice number {nums[k + 1]} follows {nums[k]} ({os.path.basename(files[order[k]])}): "
                f"slice {missing} is missing",
            )


def _read_sidecar(folder):
    path = os.path.join(folder, SIDECAR_NAME)
    if not os.path.isfile(path):
        return None, None
    try:
        with open(path, encoding="utf-8") as f:
            side = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(path, f"is not a readable JSON sidecar ({e})") from None
    if not isinstance(side, dict):
        raise InputError(path, "must hold a JSON object")
    return path, side


def _read_image(path):
    import cv2  # optional dependency (opencv-python-headless), needed only to read slice images

    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(path, "cannot be read as an image (missing, corrupt or of an unsupported format)")
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = img[:, :, :3]
        if not np.all(img == img[:, :, :1]):
            raise InputError(path, f"is a colour image ({img.shape[2]} differing channels); slices must be grey-scale")
        img = img[:, :, 0]
    if img.dtype not in (np.uint8, np.uint16, np.int16, np.float32):
        raise InputError(path, f"has pixel type {img.dtype}; expected 8 or 16 bit grey (or 32-bit float TIFF)")
    return img


def read_slices(source, spacing=None, rescale_slope=None, rescale_intercept=None, origin=None):
    """Volume from a folder (or glob pattern) of 2D slice images, one image per z, in natural file-name order.

    PNG or TIFF, 8 or 16 bit grey (read with cv2.IMREAD_UNCHANGED, so 16-bit values are kept); values become
    rescale_slope * stored + rescale_intercept. spacing (dx, dy, dz) [m] (dx between columns, dy between rows, dz
    between slices), origin (x0, y0, z0) [m], slope and intercept come from the arguments, else from the folder's
    `volume.json` sidecar, else slope 1, intercept 0, origin 0 (spacing has no default).

    Raises InputError naming the file: no slices, an unreadable or colour image, slices of differing size or bit
    depth, a gap or a repeat in the numbering of the file names, a slice count that differs from the sidecar's.
    """
    folder, files = _slice_files(source)
    _check_numbering(files, os.fspath(source))
    side_path, side = _read_sidecar(folder)
    side = side or {}
    where = side_path or os.fspath(source)
    if spacing is None:
        if "spacing" not in side:
            raise InputError(
                source, f"slice images carry no voxel size: give spacing (dx, dy, dz) in m or a {SIDECAR_NAME} sidecar"
            )
        spacing = _as_spacing(side["spacing"], where, "spacing")
    else:
        spacing = _as_spacing(spacing, os.fspath(source), "spacing")
    origin = _as_vec3(side.get("origin", (0.0, 0.0, 0.0)) if origin is None else origin, where, "origin", "origin")
    slope = _as_number(
        side.get("rescale_slope", 1.0) if rescale_slope is None else rescale_slope, where, "rescale_slope"
    )
    intercept = _as_number(
        side.get("rescale_intercept", 0.0) if rescale_intercept is None else rescale_intercept,
        where,
        "rescale_intercept",
    )
    if slope == 0.0:
        raise InputError(where, "must not be 0", key="rescale_slope")
    if "num_slices" in side and side["num_slices"] != len(files):
        raise InputError(
            where,
            f"lists {side['num_slices']} slices but {len(files)} slice images are present in {folder}",
            key="num_slices",
        )

    first = _read_image(files[0])
    data = np.empty((len(files),) + first.shape, dtype=np.float32)
    for k, f in enumerate(files):
        img = first if k == 0 else _read_image(f)
        if img.shape != first.shape:
            raise InputError(
                f,
                f"is {img.shape[1]}x{img.shape[0]} pixels, "
                f"but {os.path.basename(files[0])} is {first.shape[1]}x{first.shape[0]}",
            )
        if img.dtype != first.dtype:
            raise InputError(f, f"has pixel type {img.dtype}, but {os.path.basename(files[0])} has {first.dtype}")
        data[k] = img.astype(np.float32) * np.float32(slope) + np.float32(intercept)
    meta = {k: v for k, v in side.items() if k not in ("spacing", "origin", "rescale_slope", "rescale_intercept")}
    meta["files"] = tuple(files)
    meta["bit_depth"] = int(first.dtype.itemsize * 8)
    return Volume(data, spacing, origin, units=str(side.get("units", "")), source=os.fspath(source), meta=meta)


def read_npy(path, spacing, origin=(0.0, 0.0, 0.0), rescale_slope=1.0, rescale_intercept=0.0, units="HU"):
    """Volume from a `.npy` array of shape (nz, ny, nx) (a 2D array is one slice); spacing (dx, dy, dz) [m],
    origin (x0, y0, z0) [m]; values become rescale_slope * stored + rescale_intercept."""
    path = os.fspath(path)
    try:
        arr = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except (OSError, ValueError, EOFError) as e:
        raise InputError(path, f"is not a readable .npy array ({e})") from None
    if not isinstance(arr, np.ndarray):
        raise InputError(path, "holds several arrays (.npz); save one array with numpy.save")
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3:
        raise InputError(path, f"must hold a 3D array (nz, ny, nx), got shape {arr.shape}")
    if arr.size == 0:
        raise InputError(path, f"holds an empty array of shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating) or arr.dtype == np.bool_):
        raise InputError(path, f"must hold real numbers, got dtype {arr.dtype}")
    data = arr.astype(np.float32) * np.float32(_as_number(rescale_slope, path, "rescale_slope")) + np.float32(
        _as_number(rescale_intercept, path, "rescale_intercept")
    )
    if not np.all(np.isfinite(data)):
        raise InputError(path, "holds NaN or infinite values")
    return Volume(
        data,
        _as_spacing(spacing, path, "spacing"),
        _as_vec3(origin, path, "origin", "origin"),
        units=units,
        source=path,
    )


def _dicom_files(source):
    if os.path.isfile(source):
        return [source]
    if not os.path.isdir(source):
        raise InputError(source, "no such folder or file")
    files = sorted(
        (os.path.join(source, n) for n in os.listdir(source) if not n.startswith(".") and n.upper() != "DICOMDIR"),
        key=lambda f: _natural_key(os.path.basename(f)),
    )
    files = [f for f in files if os.path.isfile(f)]
    if not files:
        raise InputError(source, "holds no files")
    return files


def _floats(ds, attr, n, f):
    """DICOM attribute `attr` of dataset ds (read from file f) as n floats, or InputError naming f."""
    value = ds.get(attr)
    try:
        out = np.asarray([float(v) for v in value], dtype=np.float64)
    except (TypeError, ValueError):
        out = None
    if out is None or out.shape != (n,) or not np.all(np.isfinite(out)):
        raise InputError(f, f"has a malformed {attr} ({value!r}); expected {n} numbers", key=attr)
    return out


def read_dicom_series(source, series_uid=None):
    """Volume in HU from a DICOM series: a folder of single-frame slices (or one file).

    Needs the optional package pydicom. Slices are sorted by their position along the slice normal
    (ImagePositionPatient projected on row x column of ImageOrientationPatient), not by file name; values are
    RescaleSlope * stored + RescaleIntercept per slice (HU for CT). spacing = (PixelSpacing[1], PixelSpacing[0],
    distance between slice positions) converted from mm to m: DICOM's PixelSpacing lists the spacing between rows
    (dy) first, then between columns (dx). A single slice uses SpacingBetweenSlices, else SliceThickness, as dz.
    origin is the first slice's position in the grid frame (`Volume.direction`).

    Raises InputError naming the file: not DICOM, missing attributes, undecodable pixels, slices of differing size,
    pixel spacing or orientation, a tilted (sheared) stack, two slices at one position, a gap in the positions,
    several series in the folder without `series_uid`.
    """
    source = os.fspath(source)
    try:
        import pydicom
        from pydicom.errors import InvalidDicomError
    except ImportError:
        raise InputError(source, "reading DICOM needs the optional package pydicom (pip install pydicom)") from None

    slices = []
    for f in _dicom_files(source):
        try:
            ds = pydicom.dcmread(f)
        except (InvalidDicomError, OSError, EOFError, ValueError, TypeError, AttributeError) as e:
            raise InputError(f, f"is not a readable DICOM file ({e})") from None
        for attr in ("ImagePositionPatient", "ImageOrientationPatient", "PixelSpacing", "Rows", "Columns", "PixelData"):
            if attr not in ds:
                raise InputError(f, f"lacks the DICOM attribute {attr}", key=attr)
        slices.append((f, ds))

    uids = {str(ds.get("SeriesInstanceUID", "")) for _, ds in slices}
    if series_uid is not None:
        slices = [(f, ds) for f, ds in slices if str(ds.get("SeriesInstanceUID", "")) == series_uid]
        if not slices:
            raise InputError(
                source,
                f"holds no slice of series {series_uid}; series present: {', '.join(sorted(uids))}",
                key="series_uid",
            )
    elif len(uids) > 1:
        raise InputError(
            source,
            f"holds {len(uids)} series ({', '.join(sorted(uids))}); choose one with series_uid",
            key="series_uid",
        )

    f0, ds0 = slices[0]
    iop0 = _floats(ds0, "ImageOrientationPatient", 6, f0)
    if not (
        np.isclose(np.linalg.norm(iop0[:3]), 1.0, atol=1e-3)
        and np.isclose(np.linalg.norm(iop0[3:]), 1.0, atol=1e-3)
        and abs(iop0[:3] @ iop0[3:]) < 1e-3
    ):
        raise InputError(
            f0,
            f"has an ImageOrientationPatient {iop0.tolist()} whose directions are not orthonormal",
            key="ImageOrientationPatient",
        )
    ex, ey = iop0[:3], iop0[3:]
    ex, ey = ex / np.linalg.norm(ex), ey / np.linalg.norm(ey)
    ez = np.cross(ex, ey)
    positions = []
    for f, ds in slices:
        if int(ds.get("NumberOfFrames", 1) or 1) > 1:
            raise InputError(f, "is a multi-frame image; only single-frame slices are supported", key="NumberOfFrames")
        if not np.allclose(_floats(ds, "ImageOrientationPatient", 6, f), iop0, atol=1e-4):
            raise InputError(
                f,
                f"has an ImageOrientationPatient different from {os.path.basename(f0)}'s",
                key="ImageOrientationPatient",
            )
        positions.append(_floats(ds, "ImagePositionPatient", 3, f))
    positions = np.asarray(positions)
    s = positions @ ez
    order = np.argsort(s, kind="stable")
    slices = [slices[i] for i in order]
    positions, s = positions[order], s[order]
    # sizes and pixel spacing are compared with the first slice in position order
    f0, ds0 = slices[0]
    ps0 = _floats(ds0, "PixelSpacing", 2, f0)
    shape0 = (int(ds0.Rows), int(ds0.Columns))
    if not np.all(ps0 > 0.0):
        raise InputError(f0, f"has a non-positive PixelSpacing {ps0.tolist()}", key="PixelSpacing")
    for f, ds in slices[1:]:
        if (int(ds.Rows), int(ds.Columns)) != shape0:
            raise InputError(
                f, f"is {int(ds.Columns)}x{int(ds.Rows)} pixels, but {os.path.basename(f0)} is {shape0[1]}x{shape0[0]}"
            )
        if not np.allclose(_floats(ds, "PixelSpacing", 2, f), ps0, rtol=1e-4):
            raise InputError(f, f"has a PixelSpacing different from {os.path.basename(f0)}'s", key="PixelSpacing")

    if len(slices) > 1:
        inplane = positions @ np.stack([ex, ey], axis=1)
        tilt = np.abs(inplane - inplane[0]).max(axis=1)
        ds_ = np.diff(s)
        dz = float(np.median(ds_))
        tol = max(1e-3, 1e-2 * dz)  # mm
        for k, d in enumerate(ds_):
            f_prev, f = slices[k][0], slices[k + 1][0]
            if d < tol:
                raise InputError(f, f"lies at the same slice position ({s[k + 1]:.4g} mm) as {f_prev}")
            if abs(d - dz) > tol:
                raise InputError(
                    f,
                    f"is {d:.4g} mm from the previous slice {os.path.basename(f_prev)}, but the series spacing is "
                    f"{dz:.4g} mm: a slice is missing or the spacing is irregular",
                )
        k = int(np.argmax(tilt))
        if tilt[k] > tol:
            raise InputError(
                slices[k][0], "is shifted in its own plane relative to the first slice (gantry tilt); not supported"
            )
        dz = float(s[-1] - s[0]) / (len(s) - 1)  # the mean spacing: less rounding than any single difference
    else:
        ds1 = slices[0][1]
        dz = ds1.get("SpacingBetweenSlices", None) or ds1.get("SliceThickness", None)
        if dz is None or float(dz) <= 0.0:
            raise InputError(
                slices[0][0],
                "a single slice needs SliceThickness or SpacingBetweenSlices for its depth",
                key="SliceThickness",
            )
        dz = float(dz)

    data = np.empty((len(slices),) + shape0, dtype=np.float32)
    for k, (f, ds) in enumerate(slices):
        try:
            raw = ds.pixel_array
        except Exception as e:  # pydicom raises many kinds (missing decoder, truncated data)
            raise InputError(f, f"pixel data cannot be decoded ({e})", key="PixelData") from None
        if raw.shape != shape0:
            raise InputError(f, f"pixel data has shape {raw.shape}, expected {shape0}", key="PixelData")
        slope = float(ds.get("RescaleSlope", 1.0) or 1.0)
        intercept = float(ds.get("RescaleIntercept", 0.0) or 0.0)
        data[k] = (raw.astype(np.float64) * slope + intercept).astype(np.float32)

    mm = 1.0e-3
    spacing = (float(ps0[1]) * mm, float(ps0[0]) * mm, dz * mm)
    p0 = positions[0]
    origin = (float(p0 @ ex) * mm, float(p0 @ ey) * mm, float(p0 @ ez) * mm)
    modality = str(ds0.get("Modality", ""))
    meta = {
        "files": tuple(f for f, _ in slices),
        "modality": modality,
        "series_uid": str(ds0.get("SeriesInstanceUID", "")),
    }
    return Volume(
        data,
        spacing,
        origin,
        units="HU" if modality == "CT" else "",
        source=source,
        direction=np.stack([ex, ey, ez]),
        meta=meta,
    )


def _detect_format(path):
    if os.path.isfile(path):
        ext = os.path.splitext(path)[1].lower()
        if ext == ".npy":
            return "npy"
        if ext in IMAGE_EXTENSIONS:
            return "slices"
        return "dicom"
    if os.path.isdir(path):
        names = os.listdir(path)
        if any(os.path.splitext(n)[1].lower() in IMAGE_EXTENSIONS for n in names):
            return "slices"
        return "dicom"
    return "slices"  # a glob pattern (or a missing path: read_slices names it)


def read_volume(spec, base_dir=".", source=None, key="shape"):
    """Volume described by a case-file table `spec` (a voxels shape); relative paths are taken from base_dir.

    Keys: path (folder, glob, .npy file or DICOM folder/file), format ("auto" | "slices" | "npy" | "dicom",
    default auto: .npy -> npy, a folder of PNG/TIFF or a glob -> slices, else dicom), spacing (dx, dy, dz) [m]
    (slices without sidecar and npy; not allowed for dicom, which has its own), origin (x0, y0, z0) [m],
    rescale_slope, rescale_intercept (slices, npy), series_uid (dicom). `source` (the case file) and `key` (the
    table's dotted key) name the culprit of a bad key; bad image files are named themselves."""
    where = source

    def k(name):
        return f"{key}.{name}" if key else name

    if not isinstance(spec, dict):
        raise InputError(where, "must be a table", key=key)
    if "path" not in spec:
        raise InputError(where, "missing required key", key=k("path"))
    if not isinstance(spec["path"], str) or not spec["path"]:
        raise InputError(where, f"must be a non-empty string, got {spec['path']!r}", key=k("path"))
    path = spec["path"] if os.path.isabs(spec["path"]) else os.path.join(base_dir, spec["path"])
    fmt = spec.get("format", "auto")
    if fmt not in ("auto", "slices", "npy", "dicom"):
        raise InputError(where, f"must be one of auto, slices, npy, dicom; got {fmt!r}", key=k("format"))
    if fmt == "auto":
        fmt = _detect_format(path)
    spacing = _as_spacing(spec["spacing"], where, k("spacing")) if spec.get("spacing") is not None else None
    origin = _as_vec3(spec["origin"], where, k("origin"), "origin") if spec.get("origin") is not None else None
    slope = (
        _as_number(spec["rescale_slope"], where, k("rescale_slope")) if spec.get("rescale_slope") is not None else None
    )
    intercept = (
        _as_number(spec["rescale_intercept"], where, k("rescale_intercept"))
        if spec.get("rescale_intercept") is not None
        else None
    )
    if fmt == "dicom":
        for name, val in (("spacing", spacing), ("rescale_slope", slope), ("rescale_intercept", intercept)):
            if val is not None:
                raise InputError(where, "is read from the DICOM files; remove it", key=k(name))
        vol = read_dicom_series(path, series_uid=spec.get("series_uid"))
        if origin is not None:
            vol.origin = origin
        return vol
    if fmt == "npy":
        if spacing is None:
            raise InputError(where, "missing required key for a .npy volume", key=k("spacing"))
        return read_npy(
            path,
            spacing,
            origin or (0.0, 0.0, 0.0),
            1.0 if slope is None else slope,
            0.0 if intercept is None else intercept,
        )
    return read_slices(path, spacing=spacing, rescale_slope=slope, rescale_intercept=intercept, origin=origin)


# ---------------------------------------------------------------------------------------------- Haar downsampling


def _real(precision):
    if precision not in ("f32", "f64"):
        raise ValueError(f"precision must be 'f32' or 'f64', got {precision!r}")
    return wp.float64 if precision == "f64" else wp.float32


def _haar_kernels(real):
    key = ("haar", real.__name__)
    if key not in _CACHE:
        _CACHE[key] = make_haar_kernels(real, forward_module(f"sph_warp_voxels_haar_{real.__name__}"))
    return _CACHE[key]


def _levels_zyx(levels):
    """Per-axis level counts (lz, ly, lx) from an int or an (lx, ly, lz) sequence."""
    if isinstance(levels, (int, np.integer)) and not isinstance(levels, bool):
        lv = (int(levels),) * 3
    else:
        try:
            lv = tuple(int(v) for v in levels)
        except (TypeError, ValueError):
            lv = ()
        if len(lv) != 3 or any(int(a) != a for a in levels):
            raise ValueError(f"levels must be an integer or 3 integers (lx, ly, lz), got {levels!r}")
        lv = lv[::-1]
    if any(v < 0 for v in lv):
        raise ValueError(f"levels must be >= 0, got {levels!r}")
    return lv


def _haar(data, levels_zyx, device, precision, mean):
    real = _real(precision)
    k = _haar_kernels(real)
    npr = np.float64 if precision == "f64" else np.float32
    src = wp.array(np.ascontiguousarray(data, dtype=npr), dtype=real, device=device)
    for level in range(max(levels_zyx)):
        f = tuple(2 if level < lv else 1 for lv in levels_zyx)
        m = sum(1 for v in f if v == 2)
        scale = 1.0 / 2.0**m if mean else 2.0 ** (-0.5 * m)  # block mean or orthonormal Haar, Lu et al. eq (29)
        shape = tuple(-(-n // fk) for n, fk in zip(src.shape, f))
        dst = wp.empty(shape, dtype=real, device=device)
        wp.launch(
            k.haar_approximation, dim=shape, inputs=[src, f[0], f[1], f[2], real(scale)], outputs=[dst], device=device
        )
        src = dst
    return src.numpy()


def haar_approximation(data, levels=1, device=None, precision="f64"):
    """Orthonormal 3D Haar approximation coefficients of an array (nz, ny, nx) after `levels` levels, on the device.

    levels: an int, or (lx, ly, lz) levels per axis (an axis stops being reduced after its count). Each level
    multiplies each 2x2x2 block sum by 2^(-3/2) (2^(-m/2) when m axes are reduced); odd sizes are edge-padded, which
    for Haar equals PyWavelets' approximation `pywt.wavedecn(data, 'haar', mode='symmetric' or 'periodization',
    level=L)[0]` (see sph_warp.kernels.voxels). Returns a numpy array of shape ceil(n / 2^level) per axis."""
    device = resolve_device(device)
    data = np.asarray(data)
    if data.ndim != 3:
        raise ValueError(f"data must be 3D (nz, ny, nx), got shape {data.shape}")
    return _haar(data, _levels_zyx(levels), device, precision, mean=False)


def haar_downsample(volume, levels=1, device=None, precision="f32"):
    """Volume reduced by `levels` levels of the 3D Haar approximation, on the device (Lu et al. §3.1, eq (29)).

    The values are the approximation coefficients scaled back to mean intensity: each level divides by 2^(3/2)
    more than the orthonormal transform (2^(m/2) for m reduced axes), i.e. each coarse voxel holds the mean of the
    fine voxels it covers, so HU windows apply unchanged. Equivalently, after L isotropic levels the value is
    2^(-3L/2) times PyWavelets' approximation coefficient. levels: an int, or (lx, ly, lz) per axis (e.g. (2, 2, 0)
    for thin pixels and thick slices). Each reduced axis gets ceil(n / 2) voxels (odd sizes: the last voxel is
    repeated), its spacing doubles, and the origin (centre of the first voxel) moves by half a fine voxel:
    x0' = x0 + dx / 2 per level."""
    device = resolve_device(device)
    lz, ly, lx = _levels_zyx(levels)
    data = _haar(volume.data, (lz, ly, lx), device, precision, mean=True).astype(np.float32)
    lv = (lx, ly, lz)
    spacing = tuple(d * 2.0**n for d, n in zip(volume.spacing, lv))
    origin = tuple(o + 0.5 * d * (2.0**n - 1.0) for o, d, n in zip(volume.origin, volume.spacing, lv))
    meta = dict(volume.meta)
    meta["haar_levels"] = lv
    return dataclasses.replace(volume, data=data, spacing=spacing, origin=origin, meta=meta)


# ------------------------------------------------------------------------------------------ connected components


def _ccl_kernels(connectivity):
    key = ("ccl", connectivity)
    if key not in _CACHE:
        _CACHE[key] = make_ccl_kernels(connectivity, forward_module(f"sph_warp_voxels_ccl{connectivity}"))
    return _CACHE[key]


def _components(classes, connectivity, device, min_size=None):
    """(roots, small) of a class array (nz, ny, nx): roots, int32 of the same shape, the smallest flat index of each
    voxel's component (-1 where class < 0); small (when min_size is given), bool of the same shape, True where the
    voxel's component has fewer than min_size voxels."""
    k = _ccl_kernels(connectivity)
    nz, ny, nx = classes.shape
    n = classes.size
    if n >= 2**31:
        raise ValueError(f"{classes.shape} has {n} voxels; labels are int32 (at most 2^31 - 1 voxels): reduce it first")
    cls = wp.array(np.ascontiguousarray(classes, dtype=np.int32).ravel(), dtype=wp.int32, device=device)
    parent = wp.empty(n, dtype=wp.int32, device=device)
    changed = wp.zeros(1, dtype=wp.int32, device=device)
    wp.launch(k.ccl_init, dim=n, inputs=[cls], outputs=[parent], device=device)
    for _ in range(n + 1):  # each sweep lowers at least one root while anything changes; a few sweeps in practice
        changed.zero_()
        wp.launch(k.ccl_scan, dim=n, inputs=[cls, nz, ny, nx], outputs=[parent, changed], device=device)
        wp.launch(k.ccl_analyse, dim=n, inputs=[parent], device=device)
        if int(changed.numpy()[0]) == 0:
            break
    small = None
    if min_size is not None:
        count = wp.zeros(n, dtype=wp.int32, device=device)
        wp.launch(k.ccl_sizes, dim=n, inputs=[parent], outputs=[count], device=device)
        flag = wp.empty(n, dtype=wp.int32, device=device)
        wp.launch(k.ccl_small, dim=n, inputs=[parent, count, int(min_size)], outputs=[flag], device=device)
        small = flag.numpy().reshape(classes.shape).astype(bool)
    return parent.numpy().reshape(classes.shape), small


def connected_components(classes, connectivity=26, device=None):
    """Connected components of equal-class voxels, on the device.

    classes: int array (nz, ny, nx); voxels of class < 0 belong to no component. Two voxels are connected when they
    share a face (connectivity 6) or a face, edge or corner (26) and have the same class. Returns an int32 array of
    the same shape: for each voxel, the smallest flat (C-order) index of its component, -1 where class < 0."""
    device = resolve_device(device)
    classes = np.asarray(classes)
    if classes.ndim != 3:
        raise ValueError(f"classes must be 3D (nz, ny, nx), got shape {classes.shape}")
    return _components(classes, connectivity, device)[0]


def _absorb(labels, comp, target):
    """Relabel the voxels flagged in `target`: each component (of `comp`) of flagged voxels takes the label most
    frequent among the face neighbours outside it (ties: the smallest label). Decisions use the input labels only
    (one simultaneous pass). Returns the new labels."""
    votes_c, votes_l = [], []
    for axis in range(3):
        for a, b in ((slice(None, -1), slice(1, None)), (slice(1, None), slice(None, -1))):
            ia = [slice(None)] * 3
            ib = [slice(None)] * 3
            ia[axis], ib[axis] = a, b
            ia, ib = tuple(ia), tuple(ib)
            cp, cq = comp[ia], comp[ib]
            sel = target[ia] & (cq != cp)
            votes_c.append(cp[sel])
            votes_l.append(labels[ib][sel])
    c = np.concatenate(votes_c).astype(np.int64)
    out = labels.copy()
    if c.size == 0:
        return out
    lab = np.concatenate(votes_l).astype(np.int64)
    base = int(labels.max()) + 1
    uk, cnt = np.unique(c * base + lab, return_counts=True)
    uc, ul = uk // base, uk % base
    order = np.lexsort((ul, -cnt, uc))
    uc, ul = uc[order], ul[order]
    first = np.r_[True, uc[1:] != uc[:-1]]
    win_c, win_l = uc[first], ul[first]
    tc = comp[target].astype(np.int64)
    pos = np.minimum(np.searchsorted(win_c, tc), len(win_c) - 1)
    found = win_c[pos] == tc
    vals = out[target]
    vals[found] = win_l[pos[found]]
    out[target] = vals
    return out


# -------------------------------------------------------------------------------------------------- segmentation


@dataclasses.dataclass
class Segmentation:
    """Tissue labels of a volume.

    labels: int32 (nz, ny, nx) indexed [z, y, x]; 0 background, k > 0 the tissue names[k - 1].
    names: tissue names in window order. windows: name -> (lo, hi) in the volume's units (HU).
    spacing (dx, dy, dz) [m], origin (x0, y0, z0) [m] as in the volume; source: the volume's file.
    removed_island_voxels, filled_hole_voxels, absorbed_voxels, single_region_voxels: what the clean-up changed.
    """

    labels: np.ndarray
    names: tuple
    windows: dict
    spacing: tuple
    origin: tuple
    source: str | None = None
    removed_island_voxels: int = 0
    filled_hole_voxels: int = 0
    absorbed_voxels: int = 0
    single_region_voxels: int = 0

    def counts(self):
        """Voxel count of every tissue, name -> int."""
        c = np.bincount(self.labels.ravel(), minlength=len(self.names) + 1)
        return {name: int(c[k + 1]) for k, name in enumerate(self.names)}

    def label_id(self, name):
        """The integer label of tissue `name`."""
        return self.names.index(name) + 1

    def voxel_index(self, points):
        """Index [z, y, x] of the voxel holding each point (n, 3) [m], shape (n, 3) int64, and whether it lies
        inside the grid, (n,) bool."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        ijk = np.floor((p - np.asarray(self.origin)) / np.asarray(self.spacing) + 0.5).astype(np.int64)
        kji = ijk[:, ::-1]
        inside = np.all((kji >= 0) & (kji < np.asarray(self.labels.shape)), axis=1)
        return kji, inside

    def contains(self, points, name=None):
        """Whether each point (n, 3) [m] lies in a labelled voxel (of tissue `name` if given), (n,) bool."""
        kji, inside = self.voxel_index(points)
        out = np.zeros(len(kji), dtype=bool)
        k = kji[inside]
        lab = self.labels[k[:, 0], k[:, 1], k[:, 2]]
        out[inside] = lab > 0 if name is None else lab == self.label_id(name)
        return out

    def bounds(self):
        """(lower, upper) corners [m], (x, y, z), of the box around the labelled voxels (their outer faces)."""
        kji = np.argwhere(self.labels > 0)
        if kji.size == 0:
            raise ValueError("the segmentation is empty")
        d, o = np.asarray(self.spacing), np.asarray(self.origin)
        return o + (kji.min(axis=0)[::-1] - 0.5) * d, o + (kji.max(axis=0)[::-1] + 0.5) * d


def _f32_ceil(v):
    """The smallest float32 >= v, so that for float32 data x, x >= v  <=>  x >= _f32_ceil(v) (exact windows)."""
    if math.isinf(v):
        return np.float32(v)
    f = np.float32(v)
    if float(f) < v:
        f = np.nextafter(f, np.float32(np.inf))
    return f


def _windows(windows, source, key):
    if not isinstance(windows, dict) or not windows:
        raise InputError(source, "must map tissue names to [lo, hi) brightness windows (at least one)", key=key)
    out = {}
    for name, w in windows.items():
        kk = f"{key}.{name}"
        if not isinstance(name, str) or not name:
            raise InputError(source, "tissue names must be non-empty strings", key=key)
        try:
            lo, hi = (float(v) for v in w)
            ok = not (isinstance(w, str) or any(isinstance(v, bool) for v in w))
        except (TypeError, ValueError):
            ok = False
        if not ok or math.isnan(lo) or math.isnan(hi):
            raise InputError(source, f"must be [lo, hi), two numbers, got {w!r}", key=kk)
        if not lo < hi:
            raise InputError(source, f"lower bound {lo} must be below the upper bound {hi}", key=kk)
        out[name] = (lo, hi)
    ranked = sorted(out.items(), key=lambda t: t[1][0])
    for (n1, (lo1, hi1)), (n2, (lo2, hi2)) in zip(ranked, ranked[1:]):
        if lo2 < hi1:
            raise InputError(source, f"[{lo2:g}, {hi2:g}) overlaps {n1!r} [{lo1:g}, {hi1:g})", key=f"{key}.{n2}")
    return out


def segment(
    volume,
    windows,
    fill_holes=False,
    min_island_voxels=0,
    min_region_voxels=0,
    single_region=(),
    connectivity=26,
    device=None,
    key="labels",
):
    """Tissue labels by brightness windows, with optional clean-up; thresholds and components on the device.

    windows: tissue name -> [lo, hi) in the volume's units (HU for CT); windows must not overlap; a voxel in no
    window is background (0). Tissue k (1-based) is the k-th window. Then, in this order:

    - single_region: names of tissues that are one connected region (a brain): every component of such a tissue
      but the largest (ties: the one holding the smallest flat index) takes the label most frequent across its
      faces, background included, however large; a warning names the file when the tissue is empty or its second
      region is at least a tenth of the largest. For specks that a size threshold would only catch by also
      dissolving a thin layer elsewhere (e.g. scalp voxels that noise puts in the brain window);
    - min_island_voxels: foreground islands (components of non-background voxels under `connectivity`) of fewer
      voxels are removed, so a noisy scan does not leave floating particles;
    - fill_holes: background regions that do not reach the volume's border (components under the dual
      connectivity: 6 when `connectivity` is 26, 26 when it is 6) are filled, each with the tissue most frequent
      across its faces;
    - min_region_voxels: components of one tissue of fewer voxels (specks of noise) take the label most frequent
      across their faces, background included.

    `key` is the case-file key of the windows in error messages. Raises InputError naming the volume's file when
    a window is malformed or overlaps another, when single_region names no tissue of the windows, and when no voxel
    is left (empty segmentation)."""
    device = resolve_device(device)
    src = volume.source
    win = _windows(windows, src, key)
    if connectivity not in (6, 26):
        raise ValueError(f"connectivity must be 6 or 26, got {connectivity}")
    names = tuple(win)
    k = _CACHE.get(("windows",))
    if k is None:
        k = _CACHE[("windows",)] = make_window_kernels(wp.float32, forward_module("sph_warp_voxels_windows_float32"))
    lo = np.array([_f32_ceil(win[n][0]) for n in names], dtype=np.float32)
    hi = np.array([_f32_ceil(win[n][1]) for n in names], dtype=np.float32)
    n = volume.data.size
    out = wp.empty(n, dtype=wp.int32, device=device)
    wp.launch(
        k.apply_windows,
        dim=n,
        inputs=[
            wp.array(volume.data.ravel(), dtype=wp.float32, device=device),
            wp.array(lo, dtype=wp.float32, device=device),
            wp.array(hi, dtype=wp.float32, device=device),
        ],
        outputs=[out],
        device=device,
    )
    labels = out.numpy().reshape(volume.shape)

    def empty_error(after=""):
        d = volume.data
        ranges = ", ".join(f"{n} [{a:g}, {b:g})" for n, (a, b) in win.items())
        raise InputError(
            src,
            f"empty segmentation{after}: no voxel falls in any window ({ranges}); the data range is "
            f"[{float(d.min()):g}, {float(d.max()):g}] {volume.units}",
            key=key,
        )

    if not labels.any():
        empty_error()
    removed = filled = absorbed = 0
    dual = 6 if connectivity == 26 else 26
    single = 0
    for tissue in single_region:  # first: what it absorbs into the background can leave islands for the next step
        if tissue not in names:
            raise InputError(src, f"single_region names {tissue!r}, which is not a tissue of the windows "
                                  f"({', '.join(names)})", key=key)
        cls = np.where(labels == names.index(tissue) + 1, 0, -1)
        roots, _ = _components(cls, connectivity, device)
        ids, sizes = np.unique(roots[roots >= 0], return_counts=True)
        if len(ids) == 0:
            warnings.warn(f"{src}: single_region: tissue {tissue!r} has no voxel", stacklevel=2)
            continue
        if len(ids) > 1:
            order = np.argsort(-sizes, kind="stable")  # ties: the component of the smallest flat index stays
            if sizes[order[1]] >= 0.1 * sizes[order[0]]:
                warnings.warn(f"{src}: single_region: tissue {tissue!r} has a second region of {int(sizes[order[1]])} "
                              f"voxels beside its largest of {int(sizes[order[0]])}; it is absorbed too. Is the tissue "
                              "really one connected region here?", stacklevel=2)
            small = (roots >= 0) & (roots != ids[order[0]])
            before = labels
            labels = _absorb(labels, roots, small)
            single += int(np.count_nonzero(labels != before))
    if min_island_voxels > 0:
        fg = np.where(labels > 0, 1, -1)
        _, small = _components(fg, connectivity, device, min_size=min_island_voxels)
        removed = int(small.sum())
        labels[small] = 0
        if not labels.any():
            empty_error(f" after removing islands of fewer than {min_island_voxels} voxels")
    if fill_holes:
        bg = np.where(labels == 0, 0, -1)
        roots, _ = _components(bg, dual, device)
        border = np.concatenate([roots[[0, -1]].ravel(), roots[:, [0, -1]].ravel(), roots[:, :, [0, -1]].ravel()])
        border = np.unique(border[border >= 0])
        holes = (roots >= 0) & ~np.isin(roots, border)
        if holes.any():
            labels = _absorb(labels, roots, holes)
            filled = int(holes.sum())
    if min_region_voxels > 0:
        cls = np.where(labels > 0, labels, -1)
        roots, small = _components(cls, connectivity, device, min_size=min_region_voxels)
        if small.any():
            before = labels
            labels = _absorb(labels, roots, small)
            absorbed = int(np.count_nonzero(labels != before))
        if not labels.any():
            empty_error(f" after absorbing regions of fewer than {min_region_voxels} voxels")
    return Segmentation(
        labels.astype(np.int32), names, win, volume.spacing, volume.origin, src, removed, filled, absorbed, single
    )


# ------------------------------------------------------------------------------------------------------ particles


@dataclasses.dataclass
class VoxelParticles:
    """One particle per labelled voxel, at the voxel centre.

    points: (n, 3) float64 [m], (x, y, z) (z = 0 in 2D). material_id: (n,) int32 index into material_names.
    label_id: (n,) int32 tissue label (1-based into label_names). spacing (dx, dy, dz) [m]. voxel_volume [m^3]
    (dx dy [m^2] in 2D). mass: (n,) float64 [kg] (kg/m in 2D) = density of the particle's material x voxel_volume,
    or None when no densities were given. anisotropy: max / min of the spacing (1 for cubic voxels; the solver uses
    one smoothing length, so keep it near 1, e.g. with per-axis Haar levels).
    """

    points: np.ndarray
    material_id: np.ndarray
    label_id: np.ndarray
    material_names: tuple
    label_names: tuple
    spacing: tuple
    voxel_volume: float
    mass: np.ndarray | None = None

    @property
    def n(self):
        return len(self.points)

    @property
    def anisotropy(self):
        d = [v for v in self.spacing if v > 0.0]
        return max(d) / min(d)

    def counts(self):
        """Particle count per tissue label, name -> int."""
        c = np.bincount(self.label_id, minlength=len(self.label_names) + 1)
        return {name: int(c[k + 1]) for k, name in enumerate(self.label_names)}


def voxel_particles(segmentation, label_to_material=None, material_names=None, densities=None, dim=3, key="materials"):
    """Particles at the centres of the labelled voxels of `segmentation` (C order over [z, y, x]).

    label_to_material: tissue name -> material name (default: each tissue is the material of its own name); every
    tissue must be mapped. material_names: the order of the material table (material_id indexes it; default: the
    mapped materials in order of first appearance). densities: material name -> density [kg/m^3], for `mass`.
    dim: 3, or 2 for a one-slice segmentation (plane strain, z = 0, areas and masses per metre).
    Raises InputError naming the volume's file for an unmapped or unknown tissue, a material missing from
    material_names or densities, a 2D request on several slices, or an empty segmentation."""
    seg = segmentation
    src = seg.source
    mapping = {n: n for n in seg.names} if label_to_material is None else dict(label_to_material)
    for name in mapping:
        if name not in seg.names:
            raise InputError(
                src, f"unknown tissue {name!r}; the segmentation has {', '.join(seg.names)}", key=f"{key}.{name}"
            )
    for name in seg.names:
        if name not in mapping:
            raise InputError(src, f"tissue {name!r} has no material", key=f"{key}.{name}")
        if not isinstance(mapping[name], str) or not mapping[name]:
            raise InputError(src, f"must name a material, got {mapping[name]!r}", key=f"{key}.{name}")
    if material_names is None:
        material_names = tuple(dict.fromkeys(mapping[n] for n in seg.names))
    material_names = tuple(material_names)
    for name in seg.names:
        if mapping[name] not in material_names:
            raise InputError(
                src,
                f"material {mapping[name]!r} is not defined; defined: {', '.join(material_names)}",
                key=f"{key}.{name}",
            )
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim}")
    if dim == 2 and seg.labels.shape[0] != 1:
        raise InputError(
            src, f"a 2D model needs a single slice, the volume has {seg.labels.shape[0]} (use Volume.slice_at(k))"
        )
    kz, ky, kx = np.nonzero(seg.labels)
    if kz.size == 0:
        raise InputError(src, "empty segmentation: no labelled voxel to turn into particles")
    dx, dy, dz = seg.spacing
    x0, y0, z0 = seg.origin
    pts = np.stack([x0 + kx * dx, y0 + ky * dy, z0 + kz * dz], axis=1).astype(np.float64)
    if dim == 2:
        pts[:, 2] = 0.0
    label_id = seg.labels[kz, ky, kx].astype(np.int32)
    lut = np.array([-1] + [material_names.index(mapping[n]) for n in seg.names], dtype=np.int32)
    material_id = lut[label_id]
    vv = dx * dy * (dz if dim == 3 else 1.0)
    mass = None
    if densities is not None:
        rho = np.zeros(len(material_names))
        for i, m in enumerate(material_names):
            if m in set(mapping.values()):
                if m not in densities:
                    raise InputError(src, f"no density given for material {m!r}", key=f"{key}")
                rho[i] = float(densities[m])
        mass = rho[material_id] * vv
    return VoxelParticles(pts, material_id, label_id, material_names, seg.names, seg.spacing, vv, mass)


def voxel_body(spec, base_dir=".", source=None, key="shape", material_names=None, densities=None, dim=3, device=None):
    """Particles of one voxel body from a case-file shape table, the whole chain of this module.

    spec keys: those of `read_volume` (path, format, spacing, origin, rescale_slope, rescale_intercept,
    series_uid), levels (Haar levels: an int or (lx, ly, lz), default 0), labels (tissue -> [lo, hi) window,
    required), materials (tissue -> material name, default the tissue's own name), fill_holes (default false),
    min_island_voxels, min_region_voxels (default 0), single_region (tissue names, default none), connectivity
    (6 or 26, default 26), slice (the slice index of a 2D model). Errors name the case file `source` and the dotted key under `key`, or the image file."""
    device = resolve_device(device)

    def kk(name):
        return f"{key}.{name}" if key else name

    vol = read_volume(spec, base_dir, source=source, key=key)
    levels = spec.get("levels", 0)
    try:
        lv = _levels_zyx(levels)
    except ValueError as e:
        raise InputError(source, str(e), key=kk("levels")) from None
    if any(lv):
        vol = haar_downsample(vol, levels, device=device)
    if dim == 2:
        k = spec.get("slice", vol.shape[0] // 2)
        if isinstance(k, bool) or not isinstance(k, int) or not -vol.shape[0] <= k < vol.shape[0]:
            raise InputError(source, f"must be a slice index in [0, {vol.shape[0]}), got {k!r}", key=kk("slice"))
        vol = vol.slice_at(k)
    if "labels" not in spec:
        raise InputError(source, "missing required key (tissue -> [lo, hi) brightness window)", key=kk("labels"))
    conn = spec.get("connectivity", 26)
    if conn not in (6, 26) or isinstance(conn, bool):
        raise InputError(source, f"must be 6 or 26, got {conn!r}", key=kk("connectivity"))
    counts = {}
    for name in ("min_island_voxels", "min_region_voxels"):
        v = spec.get(name, 0)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise InputError(source, f"must be an integer >= 0, got {v!r}", key=kk(name))
        counts[name] = v
    fill = spec.get("fill_holes", False)
    if not isinstance(fill, bool):
        raise InputError(source, f"must be true or false, got {fill!r}", key=kk("fill_holes"))
    windows = _windows(spec["labels"], source, kk("labels"))  # a bad window is the case file's fault
    single = spec.get("single_region", [])
    if not isinstance(single, (list, tuple)) or not all(isinstance(t, str) for t in single):
        raise InputError(source, f"must be an array of tissue names, got {single!r}", key=kk("single_region"))
    for t in single:
        if t not in windows:
            raise InputError(source, f"names {t!r}, which is not a tissue of labels ({', '.join(windows)})",
                             key=kk("single_region"))
    seg = segment(vol, windows, fill_holes=fill, connectivity=conn, device=device, key=kk("labels"),
                  single_region=tuple(single), **counts)
    return voxel_particles(seg, spec.get("materials"), material_names, densities, dim=dim, key=kk("materials"))
