"""Real-time volume rendering of particle fields on the device (Lu et al. section 3.2).

    r = VolumeRenderer.around(x_host, h=h, resolution=128, device="cuda:0")   # grid box [m] around the bodies
    r.splat(x, values, volume, h, kernel="cubic_spline")                      # Warp arrays, stays on the device
    img = r.render(Camera.orbit(r.center, 30, 20, 0.05), TransferFunction("viridis", 0.0, 3e8), 1024, 1024)
    img.numpy()                                                               # (height, width, 4) uint8 RGBA

Pipeline, all on the device (kernels in sph_warp.kernels.render): the particles' SPH sums are scattered onto
a regular grid (Shepard-normalised at every sample), a ray caster composites front to back through a 1D
transfer function with absorption per unit length, early termination and empty-space skipping, optionally
shaded by the gradient; axis-aligned slices and marching-cubes isosurfaces with outward normals read the
same grid. Only the finished image (or mesh) comes back to the host.

opencv-python-headless (annotations, movies) and pyvista (.vtp meshes) are optional: imported where used.
"""

import hashlib
import math
import os
import struct
import zlib
from typing import NamedTuple

import numpy as np
import warp as wp

from .kernels.render import BIG, BRICK, FLT_MAX, GRID_NODES, make_grid_kernels, make_raycast_kernel, make_splat_kernels
from .kernels.smoothing import KERNELS, SUPPORT_FACTOR
from .kernels import forward_module

__all__ = [
    "COLORMAPS",
    "colormap",
    "Camera",
    "TransferFunction",
    "VolumeRenderer",
    "SHADING",
    "STYLES",
    "GRID_PRECISIONS",
    "nice_length",
    "wall_table",
    "check_grid_precision",
    "shading_mode",
    "box_around",
    "Mesh",
    "save_mesh",
    "colorbar",
    "colorbar_width",
    "annotate",
    "format_time",
    "png_bytes",
    "write_image",
]

# ---------------------------------------------------------------------------------------------------- colour maps
# 17 anchors of matplotlib's maps (viridis, inferno: van der Walt & Smith; coolwarm: Moreland's diverging map),
# interpolated linearly in RGB.
COLORMAPS = {
    "viridis": np.array([
        (0.2670, 0.0049, 0.3294), (0.2823, 0.0950, 0.4173), (0.2788, 0.1755, 0.4834), (0.2590, 0.2515, 0.5247),
        (0.2297, 0.3224, 0.5457), (0.1994, 0.3876, 0.5546), (0.1727, 0.4488, 0.5579), (0.1490, 0.5081, 0.5573),
        (0.1276, 0.5669, 0.5506), (0.1206, 0.6258, 0.5335), (0.1579, 0.6838, 0.5017), (0.2461, 0.7389, 0.4520),
        (0.3692, 0.7889, 0.3829), (0.5160, 0.8312, 0.2943), (0.6785, 0.8637, 0.1895), (0.8456, 0.8873, 0.0997),
        (0.9932, 0.9062, 0.1439)]),
    "coolwarm": np.array([
        (0.2298, 0.2987, 0.7537), (0.3042, 0.4069, 0.8453), (0.3837, 0.5102, 0.9178), (0.4677, 0.6056, 0.9685),
        (0.5543, 0.6901, 0.9955), (0.6408, 0.7608, 0.9978), (0.7240, 0.8149, 0.9757), (0.8006, 0.8504, 0.9300),
        (0.8674, 0.8644, 0.8626), (0.9256, 0.8255, 0.7711), (0.9595, 0.7670, 0.6741), (0.9697, 0.6905, 0.5751),
        (0.9567, 0.5980, 0.4773), (0.9214, 0.4914, 0.3834), (0.8654, 0.3711, 0.2958), (0.7906, 0.2314, 0.2162),
        (0.7057, 0.0156, 0.1502)]),
    "inferno": np.array([
        (0.0015, 0.0005, 0.0139), (0.0423, 0.0281, 0.1411), (0.1293, 0.0473, 0.2908), (0.2383, 0.0366, 0.3964),
        (0.3415, 0.0623, 0.4294), (0.4412, 0.0993, 0.4316), (0.5409, 0.1347, 0.4151), (0.6401, 0.1714, 0.3811),
        (0.7357, 0.2159, 0.3302), (0.8224, 0.2752, 0.2661), (0.8943, 0.3534, 0.1936), (0.9470, 0.4492, 0.1153),
        (0.9784, 0.5579, 0.0349), (0.9879, 0.6753, 0.0653), (0.9746, 0.7977, 0.2063), (0.9476, 0.9174, 0.4107),
        (0.9884, 0.9984, 0.6449)]),
    "grey": np.array([(0.0, 0.0, 0.0), (1.0, 1.0, 1.0)]),
}
COLORMAPS["gray"] = COLORMAPS["grey"]
_DIVERGING = {"coolwarm"}


def colormap(name, size=256):
    """(size, 3) RGB in [0, 1] of a named map (see COLORMAPS) or of an (n, 3) array of anchors."""
    if isinstance(name, str):
        if name not in COLORMAPS:
            raise ValueError(f"unknown colour map {name!r}; choose one of {', '.join(sorted(COLORMAPS))}")
        anchors = COLORMAPS[name]
    else:
        anchors = np.asarray(name, dtype=np.float64)
        if anchors.ndim != 2 or anchors.shape[1] != 3 or len(anchors) < 2:
            raise ValueError("a colour map array must have shape (n >= 2, 3)")
    s = np.linspace(0.0, 1.0, size)
    a = np.linspace(0.0, 1.0, len(anchors))
    return np.stack([np.interp(s, a, anchors[:, c]) for c in range(3)], axis=1)


# ---------------------------------------------------------------------------------------------------- camera
def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    if not n > 0.0:
        raise ValueError("zero-length direction")
    return v / n


class Camera:
    """Pinhole camera looking from `eye` to `target` [m]; `up` is a direction (need not be orthogonal to the
    view); `fov` is the vertical field of view [degrees]. Row 0 of an image is at the top."""

    def __init__(self, eye, target, up=(0.0, 0.0, 1.0), fov=40.0):
        self.eye = np.asarray(eye, dtype=np.float64).reshape(3)
        self.target = np.asarray(target, dtype=np.float64).reshape(3)
        self.up = _unit(up)
        self.fov = float(fov)
        if not 0.0 < self.fov < 180.0:
            raise ValueError(f"fov must lie in (0, 180) degrees, got {fov}")
        if not np.linalg.norm(self.target - self.eye) > 0.0:
            raise ValueError("eye and target coincide")

    def __repr__(self):
        return f"Camera(eye={self.eye.tolist()}, target={self.target.tolist()}, up={self.up.tolist()}, fov={self.fov})"

    @classmethod
    def look_at(cls, eye, target, up=(0.0, 0.0, 1.0), fov=40.0):
        """Camera at `eye` [m] looking at `target` [m]."""
        return cls(eye, target, up, fov)

    @staticmethod
    def _frame(up):
        z = _unit(up)
        ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = _unit(ref - np.dot(ref, z) * z)
        return e1, np.cross(z, e1), z

    @classmethod
    def orbit(cls, target, azimuth, elevation, distance, up=(0.0, 0.0, 1.0), fov=40.0):
        """Camera on a sphere around `target` [m]: `azimuth` [deg] about `up` from the x axis (projected)
        towards y, `elevation` [deg] above the plane normal to `up`, at `distance` [m]."""
        if not distance > 0.0:
            raise ValueError(f"orbit distance must be > 0 m, got {distance}")
        e1, e2, z = cls._frame(up)
        az, el = math.radians(azimuth), math.radians(elevation)
        direction = math.cos(el) * (math.cos(az) * e1 + math.sin(az) * e2) + math.sin(el) * z
        target = np.asarray(target, dtype=np.float64)
        return cls(target + distance * direction, target, up, fov)

    @classmethod
    def fit(cls, lo, hi, azimuth=30.0, elevation=20.0, up=(0.0, 0.0, 1.0), fov=40.0, margin=1.05, radius=None,
            aspect=1.0):
        """Orbit camera around the centre of the box [lo, hi] [m] at the distance where a sphere of `radius`
        [m] (default: the box's bounding sphere), times `margin`, just fills the smaller field of view of an
        image of width/height `aspect`."""
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        radius = max(0.5 * float(np.linalg.norm(hi - lo)) if radius is None else float(radius), 1e-12)
        half = math.radians(fov) / 2.0
        half = min(half, math.atan(math.tan(half) * aspect))
        distance = margin * radius / math.sin(half)
        return cls.orbit(0.5 * (lo + hi), azimuth, elevation, distance, up, fov)

    @property
    def distance(self):
        """Eye-target distance [m]."""
        return float(np.linalg.norm(self.target - self.eye))

    @property
    def angles(self):
        """(azimuth, elevation) [deg] of the eye around the target, in the frame of `orbit`."""
        e1, e2, z = self._frame(self.up)
        d = _unit(self.eye - self.target)
        el = math.degrees(math.asin(max(-1.0, min(1.0, float(np.dot(d, z))))))
        az = math.degrees(math.atan2(float(np.dot(d, e2)), float(np.dot(d, e1))))
        return az, el

    def orbited(self, azimuth=None, elevation=None, distance=None):
        """A copy moved on its orbit around the same target (None keeps a coordinate)."""
        az, el = self.angles
        return Camera.orbit(self.target, az if azimuth is None else azimuth, el if elevation is None else elevation,
                            self.distance if distance is None else distance, self.up, self.fov)

    def basis(self):
        """(forward, right, up) unit vectors of the image plane."""
        fwd = _unit(self.target - self.eye)
        up = self.up
        if abs(float(np.dot(fwd, up))) > 0.999999:
            up = np.array([0.0, 1.0, 0.0]) if abs(fwd[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        right = _unit(np.cross(fwd, up))
        return fwd, right, np.cross(right, fwd)

    def _plane(self, width, height):
        fwd, right, up = self.basis()
        ty = math.tan(math.radians(self.fov) / 2.0)
        return fwd, right * ty * (width / height), up * ty

    def rays(self, width, height):
        """(height, width, 3) unit ray directions, exactly as the ray caster builds them (float64)."""
        fwd, right, up = self._plane(width, height)
        u = 2.0 * (np.arange(width) + 0.5) / width - 1.0
        v = 1.0 - 2.0 * (np.arange(height) + 0.5) / height
        d = fwd[None, None, :] + u[None, :, None] * right[None, None, :] + v[:, None, None] * up[None, None, :]
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def kernel_args(self, width, height):
        """eye, forward, right * tan(fov/2) * aspect, up * tan(fov/2) as wp.vec3."""
        fwd, right, up = self._plane(width, height)
        return tuple(wp.vec3(*map(float, v)) for v in (self.eye, fwd, right, up))


# ---------------------------------------------------------------------------------------------------- transfer function
class TransferFunction:
    """1D transfer function: colour and opacity of a field value.

    Args:
        cmap: colour map name (viridis, coolwarm, inferno, grey) or (n, 3) RGB anchors.
        vmin, vmax: value range in the field's units (e.g. Pa); values outside are clamped to the ends.
        opacity: None (default: a ramp 0.05 -> 1 for sequential maps, 1 -> 0.05 -> 1 for diverging ones),
            a number, an array of `size` entries in [0, 1], or control points [(value, opacity), ...] with
            values in the field's units (piecewise linear, constant beyond the ends; re-tabulated when the
            range changes).
        extinction: absorption coefficient of opacity 1 [1/m]; None lets the renderer pick 8 / (longest edge
            of its grid box). A sample of opacity o absorbs 1 - exp(-extinction * o * length).
        size: number of table entries.
        label: name and unit shown on colour bars (e.g. "von_mises [Pa]").

    Edit with `set_range`, `set_opacity`, `set_colormap` or by assigning `opacity`; renderers re-read the table
    whenever its content changed.
    """

    def __init__(self, cmap="viridis", vmin=0.0, vmax=1.0, opacity=None, extinction=None, size=256, label=""):
        if int(size) < 2:
            raise ValueError("a transfer function needs at least 2 entries")
        self.size = int(size)
        self.label = label
        self.extinction = None if extinction is None else float(extinction)
        self._vmin, self._vmax = 0.0, 1.0
        self._points = None
        self.set_range(vmin, vmax)
        self.cmap = cmap
        self.colors = colormap(cmap, self.size)
        self._opacity = np.zeros(self.size)
        self.set_opacity(opacity)

    def __repr__(self):
        name = self.cmap if isinstance(self.cmap, str) else "custom"
        return f"TransferFunction({name!r}, vmin={self.vmin:.6g}, vmax={self.vmax:.6g}, extinction={self.extinction})"

    @property
    def vmin(self):
        return self._vmin

    @property
    def vmax(self):
        return self._vmax

    def set_range(self, vmin, vmax):
        """Value range [vmin, vmax] in the field's units; a degenerate range is widened to vmin + 1e-30."""
        vmin, vmax = float(vmin), float(vmax)
        if not (math.isfinite(vmin) and math.isfinite(vmax)):
            raise ValueError(f"transfer function range must be finite, got [{vmin}, {vmax}]")
        if vmax < vmin:
            raise ValueError(f"transfer function range must have vmin <= vmax, got [{vmin}, {vmax}]")
        if vmax == vmin:
            vmax = vmin + max(abs(vmin) * 1e-6, 1e-30)
        self._vmin, self._vmax = vmin, vmax
        if getattr(self, "_points", None) is not None:
            self.set_opacity(self._points)  # control points are in field units: re-tabulate
        return self

    def set_colormap(self, cmap):
        self.cmap = cmap
        self.colors = colormap(cmap, self.size)
        return self

    @property
    def opacity(self):
        """(size,) opacity table in [0, 1] (a copy; assign to change it)."""
        return self._opacity.copy()

    @opacity.setter
    def opacity(self, table):
        self.set_opacity(table)

    def set_opacity(self, opacity=None):
        """See the class docstring for the accepted forms."""
        u = np.linspace(0.0, 1.0, self.size)
        self._points = None
        if opacity is None:
            diverging = isinstance(self.cmap, str) and self.cmap in _DIVERGING
            table = 0.05 + 0.95 * (np.abs(2.0 * u - 1.0) if diverging else u)
        elif np.isscalar(opacity):
            table = np.full(self.size, float(opacity))
        else:
            arr = np.asarray(opacity, dtype=np.float64)
            if arr.ndim == 1 and len(arr) == self.size:
                table = arr.copy()
            elif arr.ndim == 2 and arr.shape[1] == 2 and len(arr) >= 1:
                order = np.argsort(arr[:, 0], kind="stable")
                values = self.vmin + u * (self.vmax - self.vmin)
                table = np.interp(values, arr[order, 0], arr[order, 1])
                self._points = arr
            else:
                raise ValueError(f"opacity must be None, a number, {self.size} entries or (value, opacity) points")
        if not np.all(np.isfinite(table)) or table.min() < 0.0 or table.max() > 1.0:
            raise ValueError("opacities must lie in [0, 1]")
        self._opacity = table
        return self

    def set_isosurface(self, level, width=None, opacity=1.0):
        """Opacity as a narrow tent around `level` (field units; `width` default (vmax - vmin) / 40): with a
        high extinction and shading the ray caster then draws the isosurface f = level."""
        w = (self.vmax - self.vmin) / 40.0 if width is None else float(width)
        if not w > 0.0:
            raise ValueError(f"isosurface band width must be > 0, got {width}")
        return self.set_opacity([(level - w, 0.0), (level, float(opacity)), (level + w, 0.0)])

    def table(self):
        """(size, 4) float32: r, g, b in [0, 1] and opacity."""
        return np.concatenate([self.colors, self._opacity[:, None]], axis=1).astype(np.float32)

    def rgba(self, values):
        """Colours and opacities of values (numpy, field units), as the kernels interpolate the table."""
        t = self.table().astype(np.float64)
        x = np.clip((np.asarray(values, dtype=np.float64) - self.vmin) / (self.vmax - self.vmin), 0.0, 1.0)
        x = x * (self.size - 1)
        i0 = np.minimum(x.astype(np.int64), self.size - 2)
        fr = (x - i0)[..., None]
        return t[i0] * (1.0 - fr) + t[i0 + 1] * fr

    def key(self):
        """A digest of everything the kernels read (table, range, extinction)."""
        h = hashlib.sha1(self.table().tobytes())
        h.update(struct.pack("<ddd", self.vmin, self.vmax, -1.0 if self.extinction is None else self.extinction))
        return h.hexdigest()


def _range_max(opacity):
    """r[i, j] = max(opacity[i..j]) for i <= j (and r[j, i] = r[i, j])."""
    T = len(opacity)
    r = np.zeros((T, T), dtype=np.float32)
    for i in range(T):
        r[i, i:] = np.maximum.accumulate(opacity[i:])
    return np.maximum(r, r.T)


# ---------------------------------------------------------------------------------------------------- kernels
_CACHE = {}


def _module_name(prefix, *config):
    return f"sph_warp_render_{prefix}_" + hashlib.sha1(repr(config).encode()).hexdigest()[:10]


def _splat_kernels(kind, dim, real, precision="f32"):
    key = ("splat", kind, dim, real.__name__, precision)
    if key not in _CACHE:
        _CACHE[key] = make_splat_kernels(kind, dim, real, forward_module(_module_name("splat", *key)),
                                         GRID_NODES[precision])
    return _CACHE[key]


def _grid_kernels(precision="f32"):
    key = ("grid", precision)
    if key not in _CACHE:
        _CACHE[key] = make_grid_kernels(forward_module(_module_name("grid", 1, precision)), GRID_NODES[precision])
    return _CACHE[key]


GRID_PRECISIONS = tuple(GRID_NODES)
"""Precisions of the grid's sums: "f32", "f16" (see VolumeRenderer)."""


def check_grid_precision(precision):
    """`precision` if it is one of GRID_PRECISIONS, else ValueError."""
    if precision not in GRID_PRECISIONS:
        raise ValueError(f"grid precision must be one of {', '.join(GRID_PRECISIONS)}, got {precision!r}")
    return precision

STYLES = ("surface", "volume")
"""Ray-cast styles: opaque body surfaces coloured by the field, or the field as a translucent volume."""

SHADING = ("none", "cell", "central")
"""Gradient shading modes of the ray caster: off, the gradient of the trilinear cell (free of memory
traffic; True means this), central differences (smoother, slower). See sph_warp.kernels.render."""


def shading_mode(shading):
    """The shading mode named by `shading`: True -> "cell", False/None -> "none", or one of SHADING."""
    if shading is None:
        return "none"
    if isinstance(shading, (bool, np.bool_, int, np.integer)) and shading in (0, 1):
        return "cell" if shading else "none"
    if not isinstance(shading, str) or shading not in SHADING:
        raise ValueError(f"shading must be a bool or one of {', '.join(SHADING)}, got {shading!r}")
    return shading


def _raycast_kernel(shading, skip_empty, precision="f32", surface=False):
    key = ("raycast", shading_mode(shading), bool(skip_empty), precision) + (("surface",) if surface else ())
    if key not in _CACHE:
        _CACHE[key] = make_raycast_kernel(key[1], key[2], forward_module(_module_name(*key)), GRID_NODES[precision],
                                          surface=bool(surface))
    return _CACHE[key]


def nice_length(length):
    """The 1, 2 or 5 times a power of ten nearest to `length` [m] (from below), e.g. a wall's checker square."""
    if not length > 0.0:
        raise ValueError(f"length must be > 0 m, got {length}")
    e = math.floor(math.log10(length))
    m = length / 10.0**e
    return (5.0 if m >= 5.0 else 2.0 if m >= 2.0 else 1.0) * 10.0**e


def wall_table(walls, centre=None):
    """Walls [(point [m], normal)] as the ray caster's table: point, unit normal and two unit tangents each;
    with `centre` [m] the point is moved to the foot of the perpendicular from it (where the checkerboard is
    anchored and from where it fades)."""
    rows = []
    for point, normal in walls or ():
        n = _unit(np.asarray(normal, dtype=np.float64).reshape(3))
        p = np.asarray(point, dtype=np.float64).reshape(3)
        if centre is not None:
            c = np.asarray(centre, dtype=np.float64).reshape(3)
            p = c - float(np.dot(c - p, n)) * n
        ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        t1 = _unit(ref - np.dot(ref, n) * n)
        rows += [p, n, t1, np.cross(n, t1)]
    return np.asarray(rows, dtype=np.float32).reshape(-1, 3)


def _decoding(lo, hi):
    """(f0, scale) of the grid encoding for float32 bounds lo, hi, as the device's `decoding` computes them."""
    lo, hi = np.float32(lo), np.float32(hi)
    if not lo <= hi:
        return 0.0, 1.0
    with np.errstate(over="ignore"):
        d = np.float32(hi - lo)
    if not np.isfinite(d):
        return 0.0, float(max(abs(lo), abs(hi)))
    return float(lo), float(d) if d > 0.0 else 1.0


def _scalar_type(arr):
    """Scalar type of a Warp array of scalars or vectors."""
    return getattr(arr.dtype, "_wp_scalar_type_", arr.dtype)


CHUNK = 256


# ---------------------------------------------------------------------------------------------------- mesh
class Mesh(NamedTuple):
    """A triangle mesh: vertices (m, 3) [m], triangles (t, 3) int32 (counter-clockwise seen from outside),
    unit outward vertex normals (m, 3)."""

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray

    def face_normals(self):
        """(t, 3) unit normals from the winding (zero for degenerate triangles)."""
        v = self.vertices.astype(np.float64)
        t = self.triangles
        n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        ln = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, ln, out=np.zeros_like(n), where=ln > 0.0)

    def area(self):
        """Surface area [m^2]."""
        v = self.vertices.astype(np.float64)
        t = self.triangles
        return 0.5 * float(np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1).sum())

    def volume(self):
        """Enclosed volume [m^3] by the divergence theorem (positive for a closed outward-wound mesh)."""
        v = self.vertices.astype(np.float64)
        t = self.triangles
        return float(np.einsum("ij,ij->i", v[t[:, 0]], np.cross(v[t[:, 1]], v[t[:, 2]])).sum() / 6.0)

    def save(self, path):
        save_mesh(path, self)

    def to_pyvista(self):
        """pyvista.PolyData with point array "Normals" (needs pyvista)."""
        import pyvista as pv

        faces = np.hstack([np.full((len(self.triangles), 1), 3, dtype=np.int64), self.triangles.astype(np.int64)])
        poly = pv.PolyData(self.vertices.astype(np.float64), faces.ravel())
        poly.point_data["Normals"] = self.normals.astype(np.float32)
        return poly


def save_mesh(path, mesh):
    """Write a Mesh: `.stl` (binary, no dependency) or `.vtp` (through pyvista)."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".stl":
        t = mesh.triangles
        rec = np.zeros(len(t), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
        rec["n"] = mesh.face_normals()
        rec["v"] = mesh.vertices[t]
        with open(path, "wb") as f:
            f.write(b"sph_warp isosurface".ljust(80, b" "))
            f.write(struct.pack("<I", len(t)))
            f.write(rec.tobytes())
    elif ext == ".vtp":
        try:
            mesh.to_pyvista().save(path)
        except ImportError:
            raise ImportError("writing .vtp needs pyvista (pip install pyvista); .stl needs nothing") from None
    else:
        raise ValueError(f"{path}: unknown mesh format {ext!r}; use .stl or .vtp")


# ---------------------------------------------------------------------------------------------------- renderer
class VolumeRenderer:
    """A regular grid of SPH sums over a box, and the renderers that read it, on one device.

    Args:
        lo, hi: corners of the box [m]. The grid has cubic voxels: `resolution` nodes along the longest edge
            (spacing dx [m] = longest edge / (resolution - 1)), as many as fit on the other edges; the box is
            grown to a whole number of voxels about its centre.
        resolution: nodes along the longest edge (>= 2).
        device: Warp device (default: Warp's default device).
        dim: 3, or 2 for plane runs (one layer of nodes at z = 0; slices only).
        precision: "f32" (default) or "f16", the grid's sums. f16 halves the memory (4 bytes a node) and with it
            the splat's and the ray caster's memory traffic; it stores the values relative to the range of the
            values splatted (not the colour range: an outlier costs everyone resolution), so a value carries an
            error of at most about 2 K 2^-11 of that range inside a body at a node that K particles reach, 4 K
            2^-11 at its edge (coverage S1 <= 2^-14 counts as empty; f32: 2 K 2^-24 of the largest value);
            measured, a few 2^-11 (at most 2.3e-3 of the range in the tests, K up to 78). It splats faster (on an
            H200 0.85 ms against 1.21 ms for 10^6 particles on 512^3); see BENCHMARKS.md for the ray cast and the
            images' differences. Keep f32 for numbers.

    The grid holds (S0, S1) = (sum V f W, sum V W) per node (see sph_warp.kernels.render; f16 stores
    sum V W (f - f0) / scale, f0 and scale from the values' bounds); memory 8 bytes per node in f32 (1 GiB at
    512^3), 4 in f16. (S1 is about 1 inside a body when V = m / rho; in f16 it must stay below 65504.)
    """

    def __init__(self, lo, hi, resolution=128, device=None, dim=3, precision="f32"):
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim}")
        self.precision = check_grid_precision(precision)
        self.dim = dim
        self.device = wp.get_device(device)
        self.resolution = int(resolution)
        if self.resolution < 2:
            raise ValueError(f"resolution must be >= 2 nodes, got {resolution}")
        self.sums = None
        self._version = 0
        self._vis_key = None
        self._tf_cache = {}
        self._scratch = {}
        self._side = None  # the side stream of the splat's memset (GPU)
        self._opaque = None  # an all-opaque range table (the surface style's visibility)
        # the value bounds of the grid's encoding (f = f0 + scale S0/S1, see sph_warp.kernels.render): (0, 1) for
        # f32, so that S0/S1 is the value; an f16 splat computes them on the device (float32 [lo, hi])
        self.encoding_bounds = wp.array([0.0, 1.0], dtype=wp.float32, device=self.device)
        self._bounds_reset = wp.array([FLT_MAX, -FLT_MAX], dtype=wp.float32, device=self.device)
        self.set_bounds(lo, hi)

    # ------------------------------------------------------------------ geometry
    @classmethod
    def around(cls, x, h=0.0, resolution=128, margin=0.1, device=None, dim=3, precision="f32"):
        """Renderer whose box holds the points x ((n, 3) [m], numpy or Warp: copied to the host once), grown by
        `margin` times the box size plus 2h [m] on every side."""
        lo, hi = box_around(x.numpy() if isinstance(x, wp.array) else x, h, margin, dim)
        return cls(lo, hi, resolution, device, dim, precision)

    def set_bounds(self, lo, hi):
        """Move the grid to the box [lo, hi] [m]; the arrays are reallocated only if the node counts change.
        The grid content becomes undefined: splat or load again."""
        lo = np.asarray(lo, dtype=np.float64).reshape(3).copy()
        hi = np.asarray(hi, dtype=np.float64).reshape(3).copy()
        if self.dim == 2:
            lo[2] = hi[2] = 0.0
        ext = hi - lo
        if np.any(ext[: self.dim] <= 0.0) or not np.all(np.isfinite(ext)):
            raise ValueError(f"empty or invalid box lo={lo.tolist()} hi={hi.tolist()}")
        dx = float(ext[: self.dim].max()) / (self.resolution - 1)
        n = [max(1, int(math.ceil(ext[a] / dx - 1e-9)) + 1) if a < self.dim else 1 for a in range(3)]
        center = 0.5 * (lo + hi)
        self.dx = dx
        self.lo = center - 0.5 * dx * (np.asarray(n) - 1)
        self.hi = self.lo + dx * (np.asarray(n) - 1)
        dims = tuple(n)
        mdims = tuple(max(1, -(-(d - 1) // BRICK)) for d in dims)
        if self.sums is None or dims != self.dims:
            shape = (dims[2], dims[1], dims[0])
            mshape = (mdims[2], mdims[1], mdims[0])
            with wp.ScopedDevice(self.device):
                self.sums = wp.zeros(shape, dtype=GRID_NODES[self.precision])
                self.macro_min = wp.zeros(mshape, dtype=wp.float32)
                self.macro_max = wp.zeros(mshape, dtype=wp.float32)
                self._tmp_min = wp.zeros(mshape, dtype=wp.float32)
                self._tmp_max = wp.zeros(mshape, dtype=wp.float32)
                self.visible = wp.zeros(mshape, dtype=wp.uint8)
            self.macro_min.fill_(BIG)
            self.macro_max.fill_(-BIG)
        self.dims = dims
        self.mdims = mdims
        self._version += 1

    @property
    def shape(self):
        """Array shape of the grid, (nz, ny, nx)."""
        return (self.dims[2], self.dims[1], self.dims[0])

    @property
    def center(self):
        """Centre of the grid box [m]."""
        return 0.5 * (self.lo + self.hi)

    def node_positions(self):
        """(nz, ny, nx, 3) node coordinates [m] (host)."""
        axes = [self.lo[a] + self.dx * np.arange(self.dims[a]) for a in range(3)]
        z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
        return np.stack([x, y, z], axis=-1)

    def _args(self):
        return wp.vec3i(*self.dims), wp.vec3i(*self.mdims)

    # ------------------------------------------------------------------ filling the grid
    def scratch_array(self, name, n, dtype):
        """A device array of n entries kept between calls under `name` (grown when too small)."""
        a = self._scratch.get(name)
        if a is None or a.shape[0] < n or a.dtype != dtype:
            a = wp.empty(n, dtype=dtype, device=self.device)
            self._scratch[name] = a
        return a[:n]

    def splat(self, x, values, volume, h, kernel="cubic_spline"):
        """Fill the grid with the SPH interpolation of particle `values` (any unit; int32 is converted) at
        positions x [m] (Warp vec3 array, f32 or f64), particle volumes `volume` = m/rho [m^3] (m^2 in 2D),
        smoothing length h [m] and the simulation's kernel. Everything stays on the device.

        Every node is written (no particle within 2h: zeros), so nothing of an earlier splat or loaded volume
        remains. On the CPU the sums are bitwise reproducible; on a GPU equal to float rounding (the atomics add
        in any order)."""
        if kernel not in KERNELS:
            raise ValueError(f"unknown smoothing kernel {kernel!r}; choose one of {', '.join(KERNELS)}")
        if not h > 0.0:
            raise ValueError(f"smoothing length must be > 0 m, got {h}")
        real = _scalar_type(x)
        k = _splat_kernels(kernel, self.dim, real, self.precision)
        n = x.shape[0]
        if values.shape[0] != n or volume.shape[0] != n:
            raise ValueError("x, values and volume need one entry per particle")
        if values.dtype == wp.int32:
            cast = self.scratch_array("values", n, real)
            wp.launch(k.cast_int, dim=n, inputs=[values], outputs=[cast], device=self.device)
            values = cast
        if values.dtype != real or volume.dtype != real:
            raise TypeError(f"values and volume must be {real.__name__} arrays like x")
        nbins = tuple(-(-d // BRICK) for d in self.dims)  # the particles' sort cells (BRICK^3 nodes)
        counts = self.scratch_array("bin_counts", math.prod(nbins), wp.int32)
        starts = self.scratch_array("bin_starts", math.prod(nbins), wp.int32)
        cleared = self._clear_grid()
        try:
            pg, pf = self._sort_and_range(k, x, values, volume, h, n, real, nbins, counts, starts)
            if self.precision == "f16":  # the encoding's bounds: those of the sorted particles' finite values
                wp.copy(self.encoding_bounds, self._bounds_reset)
                threads = min(n, 4096)
                wp.launch(k.value_bounds, dim=threads, inputs=[pf, starts, counts, threads],
                          outputs=[self.encoding_bounds], device=self.device)
        finally:  # the main stream joins the memset even if a launch raised (nothing may race it afterwards)
            if cleared is not None:
                wp.get_stream(self.device).wait_event(cleared)
        dims, _ = self._args()
        wp.launch(k.scatter, dim=n,
                  inputs=[pg, pf, starts, counts, dims, real(self.dx), real(h), self.encoding_bounds],
                  outputs=[self.sums], device=self.device)
        self._version += 1

    def _sort_and_range(self, k, x, values, volume, h, n, real, nbins, counts, starts):
        """Count-sort the particles by sort cell and fill the macro cells' value ranges (see splat); returns the
        sorted (grid coordinates, V) and values."""
        dims, mdims = self._args()
        lo = k.vec3(*map(float, self.lo))
        inv_dx = real(1.0 / self.dx)
        reach = real(SUPPORT_FACTOR * h / self.dx)  # support radius [nodes]
        bin_of = self.scratch_array("bin_of", n, wp.int32)
        rank = self.scratch_array("bin_rank", n, wp.int32)
        pg = self.scratch_array("sorted_pg", n, k.vec4)
        pf = self.scratch_array("sorted_pf", n, real)
        counts.zero_()
        wp.launch(k.bin_particles, dim=n, inputs=[x, lo, inv_dx, dims, reach, wp.vec3i(*nbins)],
                  outputs=[bin_of, rank, counts], device=self.device)
        wp.utils.array_scan(counts, starts, inclusive=False)
        wp.launch(k.place_particles, dim=n, inputs=[x, volume, values, bin_of, rank, starts, lo, inv_dx, dims, reach],
                  outputs=[pg, pf], device=self.device)
        # the value range of each macro cell, widened by r cells: a particle in macro cell m reaches the nodes
        # [m'B, m'B + B] that cell m' reads iff |m' - m| <= r (the relative margin covers the rounding of the
        # scatter's own float reach: when 2h/(B dx) is an integer a node a hair beyond it could get a tiny weight
        # in a cell the ray caster would skip). r <= 1: straight from the sorted particles; wider: then dilated.
        r = int(math.ceil(SUPPORT_FACTOR * h / (BRICK * self.dx) * (1.0 + 1.0e-5)))
        wp.launch(k.macro_ranges, dim=self.macro_min.size,
                  inputs=[starts, counts, pf, wp.vec3i(*nbins), mdims, r if r <= 1 else 0],
                  outputs=[self.macro_min, self.macro_max], device=self.device)
        if r > 1:
            self._dilate(r)
        return pg, pf

    def _clear_grid(self):
        """Zero the grid. On a GPU on a side stream, after everything queued so far (a render may still read the
        grid), so that the memset overlaps the sort; returns the event the scatter waits for (None on the CPU)."""
        if not self.device.is_cuda:
            self.sums.zero_()
            return None
        if self._side is None:
            self._side = wp.Stream(self.device)
        with wp.ScopedStream(self._side, sync_enter=True):  # the side stream waits for the main one first
            self.sums.zero_()
        return self._side.record_event()

    def _dilate(self, r):
        """Widen the macro cells' [min, max] by r cells (result in self.macro_min/max; the two buffer pairs
        swap roles instead of copying)."""
        g = _grid_kernels(self.precision)
        _, mdims = self._args()
        src = (self.macro_min, self.macro_max)
        dst = (self._tmp_min, self._tmp_max)
        if r <= 2:  # one launch of (2r + 1)^3 <= 125 cached reads a cell; wider: three separable passes
            wp.launch(g.dilate_box, dim=self.macro_min.size, inputs=[src[0], src[1], r, mdims],
                      outputs=[dst[0], dst[1]], device=self.device)
            src, dst = dst, src
        else:
            for axis in range(3):
                if self.mdims[axis] == 1:
                    continue
                wp.launch(g.dilate, dim=self.macro_min.shape, inputs=[src[0], src[1], axis, r, mdims],
                          outputs=[dst[0], dst[1]], device=self.device)
                src, dst = dst, src
        self.macro_min, self.macro_max = src
        self._tmp_min, self._tmp_max = dst

    def load_volume(self, values, coverage=None):
        """Fill the grid from host arrays of shape (nz, ny, nx): node values (field units) and coverage
        (default 1: everything is material; 0 marks empty nodes). For fields that do not come from
        particles (tests, imported data)."""
        values = np.asarray(values, dtype=np.float64)
        cov = np.ones_like(values) if coverage is None else np.asarray(coverage, dtype=np.float64)
        if values.shape != self.shape or cov.shape != self.shape:
            raise ValueError(f"volume arrays must have shape {self.shape} (nz, ny, nx)")
        f0, scale = 0.0, 1.0
        if self.precision == "f16":  # encode relative to the range of the values shown (see the class doc)
            shown = values[cov > 0.0].astype(np.float32)
            shown = shown[np.isfinite(shown)]  # (after the cast: a float64 beyond float32's range is not a bound)
            bounds = np.array([shown.min(), shown.max()] if shown.size else [FLT_MAX, -FLT_MAX], dtype=np.float32)
            f0, scale = _decoding(*bounds)
            self.encoding_bounds.assign(bounds)
        s = np.stack([(values - f0) / scale * cov, cov], axis=-1)
        self.sums.assign(wp.array(s.astype(np.float16 if self.precision == "f16" else np.float32),
                                  dtype=GRID_NODES[self.precision], device=self.device))
        g = _grid_kernels(self.precision)
        dims, _ = self._args()
        wp.launch(g.macro_from_nodes, dim=self.macro_min.shape, inputs=[self.sums, self.encoding_bounds, dims],
                  outputs=[self.macro_min, self.macro_max], device=self.device)
        self._version += 1

    # ------------------------------------------------------------------ reading the grid back
    def values(self, fill=0.0):
        """(nz, ny, nx) Shepard-normalised node values on the host (`fill` where no particle reaches)."""
        out = wp.empty(self.shape, dtype=float, device=self.device)
        wp.launch(_grid_kernels(self.precision).node_values, dim=self.shape,
                  inputs=[self.sums, self.encoding_bounds, float(fill)], outputs=[out],
                  device=self.device)
        return out.numpy()

    def coverage(self):
        """(nz, ny, nx) Shepard denominators sum V W on the host (about 1 inside the bodies)."""
        return self.sums.numpy()[..., 1].astype(np.float32)

    def value_range(self):
        """(min, max) of the values the grid can show (from the macro cells; (nan, nan) when empty)."""
        mn, mx = self.macro_min.numpy(), self.macro_max.numpy()
        ok = (mn <= mx) & (mn > -0.5 * BIG) & (mx < 0.5 * BIG)  # (cells near non-finite values hold +-BIG)
        if not ok.any():
            return (math.nan, math.nan)
        return float(mn[ok].min()), float(mx[ok].max())

    # ------------------------------------------------------------------ transfer functions on the device
    def _tf_device(self, tf):
        key = tf.key()
        hit = self._tf_cache.get(id(tf))
        if hit is None or hit[0] != key:
            table = wp.array(tf.table(), dtype=wp.vec4, device=self.device)
            rmax = wp.array(_range_max(tf.table()[:, 3]), dtype=wp.float32, device=self.device)
            hit = (key, table, rmax)
            if len(self._tf_cache) >= 8:  # transfer functions come and go in notebooks
                self._tf_cache.pop(next(iter(self._tf_cache)))
            self._tf_cache[id(tf)] = hit
        return hit[1], hit[2], key

    def default_extinction(self):
        """Extinction [1/m] used for transfer functions without one: 8 / (longest edge of the box)."""
        return 8.0 / float(np.max(self.hi - self.lo))

    def _extinction(self, tf):
        return self.default_extinction() if tf.extinction is None else tf.extinction

    def _visibility(self, tf, rmax, key):
        vkey = (self._version, key)
        if self._vis_key != vkey:
            wp.launch(_grid_kernels(self.precision).visibility, dim=self.macro_min.shape,
                      inputs=[self.macro_min, self.macro_max, float(tf.vmin), float(1.0 / (tf.vmax - tf.vmin)), rmax],
                      outputs=[self.visible], device=self.device)
            self._vis_key = vkey
        return self.visible

    # ------------------------------------------------------------------ rendering
    def render(self, camera, tf, width=512, height=512, shading=True, step=0.5, termination=0.99,
               background=(0.0, 0.0, 0.0), skip_empty=True, light=(0.3, 0.7, 0.3, 24.0), out=None,
               style="volume", walls=None, wall_cell=None):
        """Ray-cast the grid: returns a device array (height, width, 4) uint8 RGBA (`.numpy()` to fetch).

        Args:
            camera: a Camera. tf: a TransferFunction.
            shading: headlight Blinn-Phong from the gradient of the extinction density (a compiled variant):
                True or "cell" (the exact gradient of the trilinear cell: no extra memory reads), "central"
                (central differences over 32 nodes: smoother highlights, slower), False or "none".
            step: sample spacing along the rays, in voxels (the image is independent of it up to sampling:
                absorption is per unit length).
            termination: a ray stops once its opacity reaches this; the image changes by at most
                1 - termination per channel.
            background: RGB in [0, 1] behind the volume. skip_empty: empty-space skipping (exact).
            light: (ambient, diffuse, specular, shininess). out: an array to reuse.
            style: "volume" (the transfer function's colour and opacity through the bodies) or "surface" (the
                bodies' surfaces, opaque, coloured by the field where the Shepard sum is 1/2, i.e. at the
                bodies' edges; the transfer function's opacity is ignored and `tf.extinction`, default 8 per
                voxel, sets how sharp the surface is).
            walls: planes [(point [m], normal)] drawn as checkerboards of `wall_cell` [m] squares (default: a
                round length near 1/8 of the box's longest edge) that fade out about 1.2 box edges from the
                box, surface style only.
        """
        if style not in STYLES:
            raise ValueError(f"style must be one of {', '.join(STYLES)}, got {style!r}")
        surface = style == "surface"
        if self.dim != 3 or min(self.dims) < 2:
            raise ValueError("ray casting needs a 3D grid (at least 2 nodes on every axis); use slice() in 2D")
        if not step > 0.0:
            raise ValueError(f"step must be > 0 voxels, got {step}")
        width, height = int(width), int(height)
        table, rmax, key = self._tf_device(tf)
        if surface:  # every macro cell that holds material may show (the table's opacity is not used)
            if self._opaque is None:
                self._opaque = wp.array(np.ones((tf.size, tf.size), dtype=np.float32), device=self.device)
            rmax, key = self._opaque, ("opaque", tf.size)
        vis = self._visibility(tf, rmax, key) if skip_empty else self.visible
        kernel = _raycast_kernel(shading, skip_empty, self.precision, surface)
        longest = float(np.max(self.hi - self.lo))
        if surface and walls:
            wt = wall_table(walls, self.center)
            cell = wall_cell or nice_length(longest / 8.0)
        else:
            wt, cell = np.zeros((4, 3), dtype=np.float32), 1.0
        n_walls = len(wt) // 4 if surface and walls else 0
        wt = wp.array(wt, dtype=wp.vec3, device=self.device)
        extinction = float(tf.extinction if tf.extinction is not None else 8.0 / self.dx) if surface else \
            float(self._extinction(tf))
        eye, fwd, right, up = camera.kernel_args(width, height)
        if out is None:
            out = wp.empty((height, width, 4), dtype=wp.uint8, device=self.device)
        elif out.shape != (height, width, 4) or out.dtype != wp.uint8:
            raise ValueError(f"out must be a ({height}, {width}, 4) uint8 array")
        dims, mdims = self._args()
        tiles = ((width + 7) // 8) * ((height + 3) // 4)
        wp.launch(
            kernel,
            dim=tiles * 32,
            inputs=[self.sums, self.encoding_bounds, vis, dims, mdims, wp.vec3(*map(float, self.lo)),
                    float(1.0 / self.dx), table, float(tf.vmin), float(1.0 / (tf.vmax - tf.vmin)),
                    extinction, eye, fwd, right, up, width, height, float(step * self.dx),
                    float(termination), wp.vec3(*map(float, background)), wp.vec4(*map(float, light)),
                    wt, n_walls, float(cell), 1.2 * longest],
            outputs=[out],
            device=self.device,
        )
        return out

    def slice_device(self, axis, position=None, tf=None, width=None, height=None, background=(0.0, 0.0, 0.0),
                     sharp=False):
        """Axis-aligned slice as a device array (height, width, 4) uint8, without colour bar.

        axis 'x' | 'y' | 'z' (or 0, 1, 2): the image shows (y right, z up), (x right, z up) or (x right, y up).
        position: coordinate of the plane along `axis` [m] (default: the box centre). Default size: one pixel
        per node; other sizes keep the aspect ratio (letterboxed). The colour is blended with the background by
        the coverage min(S1, 1), or with `sharp` cut at the bodies' edge (S1 = 1/2, as the surface style)."""
        a = {"x": 0, "y": 1, "z": 2}.get(axis, axis)
        if a not in (0, 1, 2):
            raise ValueError(f"slice axis must be x, y or z, got {axis!r}")
        if tf is None:
            raise ValueError("slice needs a TransferFunction")
        ia, ib = {0: (1, 2), 1: (0, 2), 2: (0, 1)}[a]
        pos = float(self.center[a] if position is None else position)
        gp = (pos - self.lo[a]) / self.dx
        if gp < -0.5 or gp > self.dims[a] - 0.5:
            raise ValueError(f"slice position {pos} m lies outside the grid [{self.lo[a]}, {self.hi[a]}] m")
        na, nb = self.dims[ia], self.dims[ib]
        width = na if width is None else int(width)
        height = nb if height is None else int(height)
        s = max(na / width, nb / height)
        off_a = 0.5 * (na - width * s)
        off_b = 0.5 * (nb - height * s)
        g0 = np.zeros(3)
        ga = np.zeros(3)
        gb = np.zeros(3)
        g0[a] = gp
        g0[ia] = off_a + 0.5 * s - 0.5
        g0[ib] = off_b + (height - 0.5) * s - 0.5
        ga[ia] = s
        gb[ib] = -s
        table, _, _ = self._tf_device(tf)
        img = wp.empty((height, width, 4), dtype=wp.uint8, device=self.device)
        dims, _ = self._args()
        wp.launch(_grid_kernels(self.precision).slice_image, dim=(height, width),
                  inputs=[self.sums, self.encoding_bounds, dims, wp.vec3(*g0), wp.vec3(*ga), wp.vec3(*gb), table,
                          float(tf.vmin), float(1.0 / (tf.vmax - tf.vmin)), wp.vec3(*map(float, background)),
                          int(bool(sharp))],
                  outputs=[img], device=self.device)
        return img

    def slice(self, axis, position=None, tf=None, width=None, height=None, colorbar=True,
              background=(0.0, 0.0, 0.0), label=None):
        """Axis-aligned slice (see slice_device) on the host as (height, width', 3) uint8 RGB, with a colour
        bar on the right when `colorbar`."""
        img = self.slice_device(axis, position, tf, width, height, background).numpy()[..., :3]
        if colorbar:
            img = annotate(img, tf, label=tf.label if label is None else label, background=background)
        return img

    # ------------------------------------------------------------------ isosurfaces
    def isosurface(self, level, field="value", inside="above", clip_to_body=True):
        """Marching-cubes isosurface (wp.geometry.IsoSurfaceMarchingCubes) of the grid.

        field: 'value' (the Shepard-normalised field, `level` in its units) or 'coverage' (sum V W; 0.5 is
            the bodies' free surface). inside: 'above' or 'below' the level. clip_to_body: intersect a value
            level set with the bodies (coverage > 1/2) so it stays closed where it meets a free surface.

        Normals are -grad(phi)/|grad(phi)| of the inside function phi (central differences), so they point out
        of the region `inside` names; every triangle's winding is then made to agree with them. Returns a Mesh.
        """
        if self.dim != 3 or min(self.dims) < 2:
            raise ValueError("isosurfaces need a 3D grid")
        if field not in ("value", "coverage"):
            raise ValueError(f"field must be 'value' or 'coverage', got {field!r}")
        if inside not in ("above", "below"):
            raise ValueError(f"inside must be 'above' or 'below', got {inside!r}")
        g = _grid_kernels(self.precision)
        vmin, vmax = self.value_range()
        scale = max(abs(vmax - level), abs(level - vmin)) if math.isfinite(vmin) else 1.0
        scale = scale if scale > 0.0 else 1.0
        phi = wp.empty(self.shape, dtype=float, device=self.device)
        wp.launch(g.iso_field, dim=self.shape,
                  inputs=[self.sums, self.encoding_bounds, float(level), 1.0 if inside == "above" else -1.0,
                          float(1.0 / scale), int(field == "coverage"), int(clip_to_body)],
                  outputs=[phi], device=self.device)
        from warp.geometry import IsoSurfaceMarchingCubes

        verts_mc, idx = IsoSurfaceMarchingCubes.extract(phi, 0.0)
        nv = verts_mc.shape[0]
        if nv == 0 or idx.shape[0] == 0:
            return Mesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros((0, 3), np.float32))
        verts = wp.empty(nv, dtype=wp.vec3, device=self.device)
        normals = wp.empty(nv, dtype=wp.vec3, device=self.device)
        dims, _ = self._args()
        wp.launch(g.iso_vertices, dim=nv, inputs=[verts_mc, phi, dims, wp.vec3(*map(float, self.lo)), float(self.dx)],
                  outputs=[verts, normals], device=self.device)
        wp.launch(g.orient_triangles, dim=idx.shape[0] // 3, inputs=[verts, normals, idx], device=self.device)
        return Mesh(verts.numpy(), idx.numpy().reshape(-1, 3), normals.numpy())

    def save_mesh(self, path, level, **kwargs):
        """Extract the isosurface at `level` (keyword arguments as in isosurface) and write it (.stl/.vtp)."""
        mesh = self.isosurface(level, **kwargs)
        save_mesh(path, mesh)
        return mesh


def box_around(x, h=0.0, margin=0.1, dim=3):
    """(lo, hi) [m]: the bounding box of points x (n, 3) grown by margin * size + 2h on every side."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or len(x) == 0:
        raise ValueError("points must have shape (n > 0, 3)")
    lo, hi = x.min(axis=0), x.max(axis=0)
    grow = margin * float((hi - lo)[:dim].max()) + SUPPORT_FACTOR * h
    grow = grow if grow > 0.0 else 1e-6
    lo, hi = lo - grow, hi + grow
    if dim == 2:
        lo[2] = hi[2] = 0.0
    return lo, hi


# ---------------------------------------------------------------------------------------------------- annotations
def _cv2():
    try:
        import cv2
    except ImportError:
        return None
    return cv2


def _font_scale(height):
    return max(0.3, min(1.0, height / 640.0))


def _text_colour(background):
    lum = 0.299 * background[0] + 0.587 * background[1] + 0.114 * background[2]
    return (20, 20, 20) if lum > 0.5 else (235, 235, 235)


def _tick_labels(tf):
    vals = (tf.vmax, 0.5 * (tf.vmin + tf.vmax), tf.vmin)
    return [f"{v:.3g}" for v in vals]


def colorbar_width(height, label=""):
    """Width [pixels] (even) of the colour-bar panel that `colorbar` draws for an image `height` tall. It
    depends on the height and the label only (ticks get room for the widest '%.3g' number), so the frames
    of a movie keep one size while the range changes."""
    bar = max(8, height // 24)
    cv2 = _cv2()
    if cv2 is None:
        w = bar + 8
    else:
        scale = _font_scale(height)
        tw = cv2.getTextSize("-8.88e+88", cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0]
        lw = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0] if label else 0
        w = max(6 + bar + 4 + tw + 6, lw + 12)
    return w + (w % 2)


def colorbar(tf, height, label="", background=(0.0, 0.0, 0.0)):
    """(height, w, 3) uint8 RGB panel: the transfer function's colours from vmax (top) to vmin, tick labels
    and `label` when opencv is installed (a plain bar otherwise)."""
    w = colorbar_width(height, label)
    panel = np.empty((height, w, 3), np.uint8)
    panel[:] = np.round(np.clip(background, 0, 1) * 255).astype(np.uint8)
    bar = max(8, height // 24)
    cv2 = _cv2()
    scale = _font_scale(height)
    th = int(round(22 * scale)) if cv2 is not None else 0
    top = 4 + (th + 6 if (cv2 is not None and label) else 0) + th // 2
    bottom = height - 4 - th // 2
    if bottom - top < 2:
        top, bottom = 0, height
    x0 = 6 if cv2 is not None else 4
    rows = np.arange(top, bottom)
    frac = 1.0 - (rows - top) / max(bottom - top - 1, 1)
    colours = tf.rgba(tf.vmin + frac * (tf.vmax - tf.vmin))[:, :3]
    panel[top:bottom, x0:x0 + bar] = np.round(colours * 255).astype(np.uint8)[:, None, :]
    if cv2 is not None:
        fg = _text_colour(background)
        font = cv2.FONT_HERSHEY_SIMPLEX
        if label:
            cv2.putText(panel, label, (6, 4 + th), font, scale, fg, 1, cv2.LINE_AA)
        for text, y in zip(_tick_labels(tf), (top, (top + bottom) // 2, bottom - 1)):
            size = cv2.getTextSize(text, font, scale, 1)[0]
            cv2.putText(panel, text, (x0 + bar + 4, int(y + size[1] // 2)), font, scale, fg, 1, cv2.LINE_AA)
    return panel


def format_time(t):
    """'t = 12.35 us' with a unit that suits t [s]."""
    a = abs(t)
    for unit, f in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9)):
        if a >= f or unit == "ns":
            return f"t = {t / f:.4g} {unit}" if t != 0.0 else "t = 0 s"
    return f"t = {t:g} s"


def annotate(image, tf=None, time=None, label="", background=(0.0, 0.0, 0.0)):
    """RGB uint8 frame: `image` ((h, w, 3|4) uint8, alpha dropped) with the colour bar of `tf` appended on the
    right and the time stamp `time` [s] written top left (text needs opencv)."""
    img = np.ascontiguousarray(np.asarray(image)[..., :3], dtype=np.uint8)
    if time is not None:
        cv2 = _cv2()
        if cv2 is not None:
            scale = _font_scale(img.shape[0])
            cv2.putText(img, format_time(time), (6, 6 + int(round(20 * scale))), cv2.FONT_HERSHEY_SIMPLEX, scale,
                        _text_colour(background), 1, cv2.LINE_AA)
    if tf is not None:
        img = np.concatenate([img, colorbar(tf, img.shape[0], label, background)], axis=1)
    return img


def png_bytes(image, level=6):
    """PNG encoding of an (h, w), (h, w, 3) or (h, w, 4) uint8 image (zlib only; `level` 1 is fast enough for
    live views, ~5 ms for 512 x 384)."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim == 2:
        img = img[..., None]
    h, w, c = img.shape
    kind = {1: 0, 3: 2, 4: 6}.get(c)
    if kind is None:
        raise ValueError("PNG needs 1, 3 or 4 channels")
    raw = np.concatenate([np.zeros((h, 1), np.uint8), img.reshape(h, w * c)], axis=1).tobytes()

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, kind, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, level)) + chunk(b"IEND", b""))


def write_image(path, image):
    """Write an RGB(A) uint8 image: .png without dependencies, other formats through opencv."""
    path = os.fspath(path)
    if path.lower().endswith(".png"):
        with open(path, "wb") as f:
            f.write(png_bytes(image))
        return
    cv2 = _cv2()
    if cv2 is None:
        raise ImportError(f"{path}: formats other than .png need opencv-python-headless")
    img = np.asarray(image, dtype=np.uint8)
    conv = cv2.COLOR_RGBA2BGRA if img.shape[-1] == 4 else cv2.COLOR_RGB2BGR
    if not cv2.imwrite(path, cv2.cvtColor(img, conv)):
        raise OSError(f"{path}: opencv could not write the image")
