"""Geometric primitives that bodies are filled from and that constraint regions select with (SI units, m).

3D: box, sphere, cylinder. 2D: rectangle, circle. Points are always (n, 3) arrays; 2D shapes live in the
z = 0 plane. A shape fills with a cubic (square) lattice of spacing dx whose points sit at half a spacing
from the shape's anchor, so a box of edge L = n dx holds exactly n particles per edge, each at dx/2 from the
faces, and a sphere's lattice is symmetric about its centre.

New shapes (voxel volumes, meshes) register in SHAPES and SHAPE_SCHEMA.
"""

import numpy as np

from .schema import REQUIRED, Bool, Choice, DictOf, Levels, Num, Table, Tagged, Text, TextList, Vec

__all__ = ["SHAPES", "SHAPE_SCHEMA", "REGION_SCHEMA", "make_shape", "lattice_points"]


class Shape:
    dim = 3

    def contains(self, pts):
        raise NotImplementedError

    def bounds(self):
        raise NotImplementedError

    def anchor(self, dx):
        lo, _ = self.bounds()
        return lo + 0.5 * dx

    def volume(self):
        raise NotImplementedError


def _pad(v):
    v = np.asarray(v, dtype=np.float64)
    return np.concatenate([v, np.zeros(3 - v.size)]) if v.size < 3 else v


class Box(Shape):
    def __init__(self, lo, hi, dim=3):
        self.lo, self.hi, self.dim = _pad(lo), _pad(hi), dim

    def contains(self, pts):
        d = self.dim
        return np.all((pts[:, :d] > self.lo[:d]) & (pts[:, :d] < self.hi[:d]), axis=1)

    def bounds(self):
        return self.lo.copy(), self.hi.copy()

    def volume(self):
        return float(np.prod((self.hi - self.lo)[: self.dim]))


class Sphere(Shape):
    def __init__(self, center, radius, dim=3):
        self.c, self.r, self.dim = _pad(center), float(radius), dim

    def contains(self, pts):
        d = self.dim
        return np.sum((pts[:, :d] - self.c[:d]) ** 2, axis=1) < self.r**2

    def bounds(self):
        lo, hi = self.c - self.r, self.c + self.r
        if self.dim == 2:
            lo[2] = hi[2] = 0.0
        return lo, hi

    def anchor(self, dx):
        return self.c + 0.5 * dx

    def volume(self):
        return np.pi * self.r**2 if self.dim == 2 else 4.0 / 3.0 * np.pi * self.r**3


class Cylinder(Shape):
    """Solid cylinder between the centres of its end faces `start` and `end`, of `radius`."""

    def __init__(self, start, end, radius):
        self.a, self.b, self.r = _pad(start), _pad(end), float(radius)
        self.axis = self.b - self.a
        self.length = float(np.linalg.norm(self.axis))
        self.u = self.axis / self.length

    def contains(self, pts):
        rel = pts - self.a
        s = rel @ self.u
        radial = rel - np.outer(s, self.u)
        return (s > 0.0) & (s < self.length) & (np.sum(radial**2, axis=1) < self.r**2)

    def bounds(self):
        # exact box of a cylinder: the end discs extend by r * sqrt(1 - u_k^2) along axis k
        ext = self.r * np.sqrt(np.clip(1.0 - self.u**2, 0.0, 1.0))
        lo = np.minimum(self.a, self.b) - ext
        hi = np.maximum(self.a, self.b) + ext
        return lo, hi

    def anchor(self, dx):
        return self.a + 0.5 * dx

    def volume(self):
        return np.pi * self.r**2 * self.length


def _box_check(out, key, ctx):
    lo, hi = out["min"], out["max"]
    for k in range(len(lo)):
        if not hi[k] > lo[k]:
            ctx.fail(f"{key}.max[{k}]", f"must be greater than min[{k}] = {lo[k]}, got {hi[k]}")


def _cyl_check(out, key, ctx):
    if np.allclose(out["start"], out["end"]):
        ctx.fail(f"{key}.end", "must differ from start (the cylinder has zero length)")


_BOX = Table(
    {"min": (Vec("lower corner", "m", length=3), REQUIRED), "max": (Vec("upper corner", "m", length=3), REQUIRED)},
    check=_box_check,
)
_RECT = Table(
    {"min": (Vec("lower corner", "m", length=2), REQUIRED), "max": (Vec("upper corner", "m", length=2), REQUIRED)},
    check=_box_check,
)
_SPHERE = Table({"center": (Vec("centre", "m", length=3), REQUIRED), "radius": (Num("radius", "m", gt=0.0), REQUIRED)})
_CIRCLE = Table({"center": (Vec("centre", "m", length=2), REQUIRED), "radius": (Num("radius", "m", gt=0.0), REQUIRED)})
_CYL = Table(
    {
        "start": (Vec("centre of one end face", "m", length=3), REQUIRED),
        "end": (Vec("centre of the other end face", "m", length=3), REQUIRED),
        "radius": (Num("radius", "m", gt=0.0), REQUIRED),
    },
    check=_cyl_check,
)

def _window_check(out, key, ctx):
    lo, hi = out
    if not hi > lo:
        ctx.fail(key, f"window [lo, hi) needs hi > lo, got [{lo}, {hi}]")


class _Window(Vec):
    def validate(self, value, key, ctx):
        out = super().validate(value, key, ctx)
        _window_check(out, key, ctx)
        return out


# a body made from a CT/MRI volume (sph_warp.imaging): one particle per labelled voxel, Lu et al. section 3.1
_VOXELS = Table(
    {
        "path": (Text("slice folder or glob (PNG/TIFF), .npy file, or DICOM folder; relative to the case file"), REQUIRED),
        "format": (Choice(("auto", "slices", "npy", "dicom"), "how to read path (auto: by extension)"), "auto"),
        "spacing": (Vec("voxel size (dx, dy, dz) of the images (slices without a volume.json sidecar, npy)", "m",
                        length=3, gt=0.0), None),
        "origin": (Vec("centre of voxel [0, 0, 0], (x, y, z)", "m", length=3), None),
        "rescale_slope": (Num("stored value to HU: slope (slices, npy)"), None),
        "rescale_intercept": (Num("stored value to HU: intercept (slices, npy)", "HU"), None),
        "series_uid": (Text("DICOM series to read when the folder holds several"), None),
        "levels": (Levels("3D Haar wavelet levels, each halving the resolution (Lu et al. eq 29); or [lx, ly, lz]"), 0),
        "labels": (DictOf(_Window("brightness window [lo, hi) of the tissue", "HU", length=2), doc="tissue windows",
                          min_items=1), REQUIRED),
        "materials": (DictOf(Text("material of the tissue"), doc="tissue -> material (default: the tissue's name)"), None),
        "fill_holes": (Bool("fill enclosed holes with the surrounding tissue"), False),
        "min_island_voxels": (Num("drop floating islands smaller than this", integer=True, ge=0), 0),
        "min_region_voxels": (Num("absorb tissue specks smaller than this into their surroundings", integer=True, ge=0), 0),
        "single_region": (TextList("tissues that form one connected region (e.g. the brain): all their components but the "
                                   "largest are absorbed into their surroundings, background included"), list),
        "connectivity": (Num("voxel connectivity of the clean-up", integer=True, choices=(6, 26)), 26),
        "slice": (Num("slice index of a 2D model (default: the middle one)", integer=True), None),
    }
)

_VARIANTS = {"box": _BOX, "sphere": _SPHERE, "cylinder": _CYL, "rectangle": _RECT, "circle": _CIRCLE}
_DIMS = {"box": (3,), "sphere": (3,), "cylinder": (3,), "rectangle": (2,), "circle": (2,)}

SHAPE_SCHEMA = Tagged(dict(_VARIANTS, voxels=_VOXELS), doc="geometry filled with particles", dims=_DIMS)
REGION_SCHEMA = Tagged(_VARIANTS, doc="region selecting particles", dims=_DIMS)


class VoxelShape(Shape):
    """The set of labelled voxels of a voxel body (for overlap and region tests)."""

    def __init__(self, particles, dim):
        self.dim = dim
        self.spacing = np.asarray(particles.spacing, dtype=np.float64)
        pts = particles.points
        self.lo = pts.min(axis=0) - 0.5 * self.spacing
        self.hi = pts.max(axis=0) + 0.5 * self.spacing
        if dim == 2:
            self.lo[2] = self.hi[2] = 0.0
        idx = self._index(pts)
        self.occupied = np.zeros(idx.max(axis=0) + 1, dtype=bool)
        self.occupied[tuple(idx.T)] = True
        self._volume = len(pts) * particles.voxel_volume

    def _index(self, pts):
        sp = np.where(self.spacing > 0.0, self.spacing, 1.0)
        k = np.floor((pts - self.lo) / sp).astype(np.int64)
        if self.dim == 2:
            k[:, 2] = 0
        return k

    def contains(self, pts):
        k = self._index(np.asarray(pts, dtype=np.float64))
        inside = np.all((k >= 0) & (k < np.asarray(self.occupied.shape)), axis=1)
        out = np.zeros(len(k), dtype=bool)
        kk = k[inside]
        out[inside] = self.occupied[kk[:, 0], kk[:, 1], kk[:, 2]]
        return out

    def bounds(self):
        return self.lo.copy(), self.hi.copy()

    def volume(self):
        return self._volume


def make_shape(spec, dim):
    """Shape object from a validated shape table."""
    kind = spec["type"]
    if kind in ("box", "rectangle"):
        return Box(spec["min"], spec["max"], dim=dim)
    if kind in ("sphere", "circle"):
        return Sphere(spec["center"], spec["radius"], dim=dim)
    if kind == "cylinder":
        return Cylinder(spec["start"], spec["end"], spec["radius"])
    raise KeyError(kind)


SHAPES = tuple(_VARIANTS)


def lattice_points(shape, dx, dim):
    """Points of the cubic (square in 2D) lattice of spacing dx [m] that fall inside `shape`, shape (n, 3)."""
    lo, hi = shape.bounds()
    anchor = shape.anchor(dx)
    axes = []
    for k in range(3):
        if k >= dim:
            axes.append(np.zeros(1))
            continue
        k0 = int(np.floor((lo[k] - anchor[k]) / dx)) - 1
        k1 = int(np.ceil((hi[k] - anchor[k]) / dx)) + 1
        axes.append(anchor[k] + dx * np.arange(k0, k1 + 1))
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return grid[shape.contains(grid)]


GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


def shell_points(center, radius, dx, dim):
    """Concentric-shell packing of a disc (2D) or ball (3D) of `radius` [m] about `center`, spacing about dx [m].

    The body is cut into K = round(radius / dx) shells of thickness t = radius / K; shell k carries N_k particles
    on its mid radius (k + 1/2) t, evenly spaced at about t along it (2D: a ring; 3D: a Fibonacci sphere, each
    shell turned by the golden angle so that no radial lines form), and one particle sits at the centre. The outer
    particles lie on one circle or sphere half a thickness inside the surface, so that the surface is smooth, not a
    staircase of lattice facets. Returns (points (n, 3) [m], volumes (n,) [m^3] (m^2 in 2D)): each particle's share
    of its shell, which sum to the exact volume."""
    c = np.zeros(3)
    c[:dim] = np.asarray(center, dtype=np.float64)[:dim]
    K = max(1, int(round(radius / dx)))
    t = radius / K
    pts = [c.copy()]
    vols = [np.pi * (0.5 * t) ** 2 if dim == 2 else 4.0 / 3.0 * np.pi * (0.5 * t) ** 3]
    for k in range(K):
        r_in, r_out = (0.5 * t if k == 0 else k * t), (k + 1) * t  # shell 0 rings the centre particle
        rm = 0.5 * (r_in + r_out) if k > 0 else 0.75 * t
        if dim == 2:
            n = max(3, int(round(2.0 * np.pi * rm / t)))
            phi = (2.0 * np.pi * (np.arange(n) + 0.5) / n) + k * GOLDEN_ANGLE
            p = np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=1)
            v = np.pi * (r_out**2 - r_in**2) / n
        else:
            n = max(4, int(round(4.0 * np.pi * rm * rm / (t * t))))
            j = np.arange(n) + 0.5
            z = 1.0 - 2.0 * j / n
            rho = np.sqrt(np.maximum(0.0, 1.0 - z * z))
            phi = GOLDEN_ANGLE * np.arange(n) + k * GOLDEN_ANGLE
            p = np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
            v = 4.0 / 3.0 * np.pi * (r_out**3 - r_in**3) / n
        pts.append(c + rm * p)
        vols.append(np.full(n, v))
    pts = np.vstack([np.atleast_2d(q) for q in pts])
    vols = np.concatenate([np.atleast_1d(v) for v in vols])
    return pts, vols
