"""Device code of the volume renderer: particle -> grid splat, volume ray caster, slices, isosurface helpers.

The grid
--------
A regular grid of nodes (i, j, k) at `lo + dx (i, j, k)` [m] (cubic voxels, node spacing dx). Arrays are
indexed `[k, j, i]` (z slowest, x fastest), so consecutive threads along x touch consecutive addresses.
Each node stores the two SPH sums of Matsubara et al. eq (9) as a vec2:

    S0(y) = sum_j V_j f_j W(|y - x_j|, h)          (numerator)
    S1(y) = sum_j V_j W(|y - x_j|, h)              (Shepard denominator, the "coverage": ~1 inside a body,
                                                    0 farther than 2h from every particle)

with V_j = m_j / rho_j [m^3] and W the simulation's smoothing kernel (sph_warp.kernels.smoothing). The field
is never divided on the grid: every reader (ray caster, slices, isosurfaces) interpolates S0 and S1
trilinearly and takes the ratio f = S0 / S1 at the sample point. At a node this is exactly the
Shepard-normalised SPH interpolation; between nodes it is a convex combination of particle values (the
trilinear weights and the kernel weights are all >= 0), so an interpolated value never leaves the range of
the particle values that reach the cell. That property makes the empty-space skipping below exact (in float32;
in float16 up to the rounding of the sums, see Precision), and it removes the normalisation pass over the whole
grid.

Precision. The sums are float32 (8 bytes a node), or float16 (4 bytes: half the memset, half the bytes each
atomic moves and the ray caster reads). A float16 grid encodes the values relative to their bounds
[f0, f0 + scale] (the min/max of the finite particle values, `bounds` on the device): S0 = sum V W (f - f0) /
scale lies in [0, S1], so neither overflows nor loses the field to its offset, and a reader's value is
f0 + scale S0/S1 (`decoding`; a float32 grid holds the bounds (0, 1)). Each float16 atomic add rounds the sum
to 11 bits, and below 2^-14 (float16's subnormals) in absolute steps of 2^-25: at a node that K particles reach,
with coverage S1, a value errs by at most 2 (g S1 + K 2^-25) / ((1 - g) S1 - K 2^-25) of the range, g = K 2^-11
/ (1 - K 2^-11) (the worst case; random rounding gives a few 2^-11). So a float16 grid counts S1 <= 2^-14 as
empty (DEN_EPS_F16; float32: DEN_EPS), which keeps that bound below about 4 K 2^-11. Empty-space skipping, which
uses the particles' exact values, is exact up to that rounding.

The splat: a sorted scatter
---------------------------
An exact SPH sum at every node costs N (4 pi / 3) (2h / dx)^3 particle-node pairs whichever side loops; the choice
is about what each pair costs. We scatter: one thread per particle adds (V f W, V W) to every node inside its
support sphere (each x-row's node range comes from the sphere, so no candidate node is wasted; the innermost loop
runs along x, the contiguous axis), one 16-byte atomic add for each aligned group of G neighbouring nodes that
holds a node in range (G = 2 in float32, 4 in float16; the lanes out of range add zeros; node by node only where a
group would cross one of the row's ends, nx not a multiple of G). The particles are first sorted by sort
cell (BRICK^3 nodes, the macro cells' size; z slowest) with a counting sort (`bin_particles` counts and ranks
them, `place_particles` writes their grid coordinates, volume and value in cell order), so that the threads of a
warp are neighbours in space and their atomics land in the same cache lines; the sorted particles of each cell
also give the macro cells' value ranges without atomics (`macro_ranges`, below).

On a GPU the memset that clears the grid runs on a second stream while the particles are sorted (both are
memory traffic the other does not wait for); the scatter waits for both. Measured on an H200 at 512^3 (h = dx):
splitting memset and scatter into 2-16 slabs of z layers, each scatter waiting for its slab's memset only, was
slower (1.18-1.41 ms against 1.16); so was clearing only the macro cells in use (its index arithmetic costs more
than the writes it saves when the bodies fill ~40 % of the box).

A gather (a thread per node querying the neighbours) needs no atomics but evaluates every candidate particle at
every node: with the baseline's stencil (h = dx, 34 nodes per particle, 10^6 particles on 512^3) a tile-by-tile
gather measured 5 ms on an H200 against this scatter's 1.4 (before the memset moved to a side stream; 1.15 after),
the useful pairs being a few per cent of those evaluated; a scatter into shared-memory tiles, each written out
once, was no faster (5.7 ms; float atomics on shared memory are, as far as we know, compare-and-swap loops on this
GPU). On a GPU the float atomics add in any order (sums equal to rounding); on the CPU, where Warp runs a launch
serially, the sums are bitwise reproducible.

The voxel size relative to h decides the cost. An SPH field carries no detail finer than h, so dx ~ h/2
(4.2 * 4^3 = 270 nodes per particle) samples it fully; a finer grid costs (h/dx)^3 more for a smoother
picture of the same function (sph_warp.movie picks dx = h/2 by default). With the naive baseline's stencil
(support 2 voxels, h = dx) a particle touches ~34 nodes; the benchmark (sph_warp.render_bench) times that and
the simulation's h on the same grid.

Empty-space skipping
--------------------
Macro cells of BRICK^3 cells (BRICK = 4). `macro_ranges` records per macro cell the min/max of the values of the
particles that lie within r = ceil(2h / (BRICK dx)) macro cells of it (for r > 1 those in it, then `dilate_box` (r
= 2) or the separable `dilate` widens by r; a particle in macro cell m reaches a node of the range [m'B, m'B + B]
that cell m' reads only if |m' - m| <= r), so that each macro cell holds a conservative [min, max] of every value
that trilinear sampling inside it can return, and max < min marks a cell no particle reaches. `visibility` turns
this into a flag per macro cell for one transfer function (max opacity over the table entries in [min, max], from a
precomputed range-max table), and the ray caster steps over flagged-off cells with a 3D DDA. Because a skipped cell
would have contributed exactly zero opacity, skipping does not change the image (a float16 grid: up to the
rounding of its sums). Early ray termination stops a ray
once its opacity reaches `termination`: what it would still have added is at most 1 - termination in every channel.

This file imports nothing but Warp and the standard library.
"""

from types import SimpleNamespace

import warp as wp

from .smoothing import SUPPORT_FACTOR, make_smoothing

__all__ = ["BRICK", "DEN_EPS", "DEN_EPS_F16", "den_eps", "BIG", "FLT_MAX", "GRID_NODES", "make_splat_kernels",
           "make_grid_kernels", "make_raycast_kernel"]

BRICK = 4
"""Cells per macro-cell edge (empty-space skipping)."""

DEN_EPS = 1.0e-6
"""Coverage S1 below which a sample counts as empty (no particle within reach)."""

DEN_EPS_F16 = 2.0**-14
"""The same for a float16 grid: its smallest normal number. Below it float16 rounds in absolute steps of 2^-25,
so S0/S1 would carry errors of K 2^-25 / S1 (several per cent of the range at the edge of the support)."""


def den_eps(node):
    """Coverage threshold of a grid of `node` sums (DEN_EPS or DEN_EPS_F16)."""
    return DEN_EPS_F16 if node == wp.vec2h else DEN_EPS

BIG = 1.0e30
"""Initial value of the macro-cell minima (and minus that of the maxima)."""

FLT_MAX = 3.4028234663852886e38
"""The largest float32 (the initial minimum of the float16 grid's value bounds)."""


# ---------------------------------------------------------------------------------------------------- sampling
def _make_sampling(module, node=wp.vec2f):
    """Trilinear sampling of the (S0, S1) grid (`node` vec2f or vec2h per node, read as float32) and of scalar
    grids, in grid coordinates (node units)."""

    @wp.func(module=module)
    def axis_cell(g: float, n: int):
        """Lower node, upper node and fraction of grid coordinate g on an axis of n nodes (clamped). The lower
        node stops at n - 2, so a sample on the last face keeps a cell of two nodes (fraction 1) and with it
        the gradient component across that face."""
        i0 = wp.clamp(int(wp.floor(g)), 0, wp.max(n - 2, 0))
        i1 = wp.min(i0 + 1, n - 1)
        fr = wp.clamp(g - float(i0), 0.0, 1.0)
        return i0, i1, fr

    if node == wp.vec2f:
        @wp.func(module=module)
        def at(sums: wp.array3d(dtype=node), k: int, j: int, i: int):
            """(S0, S1) of node (i, j, k) in float32."""
            return sums[k, j, i]
    else:
        @wp.func(module=module)
        def at(sums: wp.array3d(dtype=node), k: int, j: int, i: int):
            """(S0, S1) of node (i, j, k) in float32."""
            return wp.vec2f(sums[k, j, i])

    @wp.func(module=module)
    def corners(sums: wp.array3d(dtype=node), i0: int, i1: int, j0: int, j1: int, k0: int, k1: int):
        """The 8 nodes of a cell, c_abc at (i_a, j_b, k_c)."""
        return (at(sums, k0, j0, i0), at(sums, k0, j0, i1), at(sums, k0, j1, i0), at(sums, k0, j1, i1),
                at(sums, k1, j0, i0), at(sums, k1, j0, i1), at(sums, k1, j1, i0), at(sums, k1, j1, i1))

    @wp.func(module=module)
    def sample(sums: wp.array3d(dtype=node), g: wp.vec3, dims: wp.vec3i):
        """(S0, S1) at grid coordinates g by trilinear interpolation."""
        i0, i1, fx = axis_cell(g[0], dims[0])
        j0, j1, fy = axis_cell(g[1], dims[1])
        k0, k1, fz = axis_cell(g[2], dims[2])
        c000, c100, c010, c110, c001, c101, c011, c111 = corners(sums, i0, i1, j0, j1, k0, k1)
        c00 = wp.lerp(c000, c100, fx)
        c10 = wp.lerp(c010, c110, fx)
        c01 = wp.lerp(c001, c101, fx)
        c11 = wp.lerp(c011, c111, fx)
        return wp.lerp(wp.lerp(c00, c10, fy), wp.lerp(c01, c11, fy), fz)

    @wp.func(module=module)
    def sample_grad(sums: wp.array3d(dtype=node), g: wp.vec3, dims: wp.vec3i):
        """(S0, S1) at g and its gradient per node spacing by central differences: the trilinear interpolation
        of the nodes' central differences, which equals the central difference of the trilinear field with a
        step of one node. Reads 32 nodes (the 8 corners and their 24 outer neighbours)."""
        i0, i1, fx = axis_cell(g[0], dims[0])
        j0, j1, fy = axis_cell(g[1], dims[1])
        k0, k1, fz = axis_cell(g[2], dims[2])
        im = wp.max(i0 - 1, 0)
        i2 = wp.min(i1 + 1, dims[0] - 1)
        jm = wp.max(j0 - 1, 0)
        j2 = wp.min(j1 + 1, dims[1] - 1)
        km = wp.max(k0 - 1, 0)
        k2 = wp.min(k1 + 1, dims[2] - 1)
        c000, c100, c010, c110, c001, c101, c011, c111 = corners(sums, i0, i1, j0, j1, k0, k1)
        value = wp.lerp(
            wp.lerp(wp.lerp(c000, c100, fx), wp.lerp(c010, c110, fx), fy),
            wp.lerp(wp.lerp(c001, c101, fx), wp.lerp(c011, c111, fx), fy),
            fz,
        )
        # x: central differences at the corners i0 (nodes im, i1) and i1 (nodes i0, i2)
        ax0 = 1.0 / float(wp.max(i1 - im, 1))
        ax1 = 1.0 / float(wp.max(i2 - i0, 1))
        gx00 = wp.lerp((c100 - at(sums, k0, j0, im)) * ax0, (at(sums, k0, j0, i2) - c000) * ax1, fx)
        gx10 = wp.lerp((c110 - at(sums, k0, j1, im)) * ax0, (at(sums, k0, j1, i2) - c010) * ax1, fx)
        gx01 = wp.lerp((c101 - at(sums, k1, j0, im)) * ax0, (at(sums, k1, j0, i2) - c001) * ax1, fx)
        gx11 = wp.lerp((c111 - at(sums, k1, j1, im)) * ax0, (at(sums, k1, j1, i2) - c011) * ax1, fx)
        gx = wp.lerp(wp.lerp(gx00, gx10, fy), wp.lerp(gx01, gx11, fy), fz)
        ay0 = 1.0 / float(wp.max(j1 - jm, 1))
        ay1 = 1.0 / float(wp.max(j2 - j0, 1))
        gy00 = wp.lerp((c010 - at(sums, k0, jm, i0)) * ay0, (at(sums, k0, j2, i0) - c000) * ay1, fy)
        gy10 = wp.lerp((c110 - at(sums, k0, jm, i1)) * ay0, (at(sums, k0, j2, i1) - c100) * ay1, fy)
        gy01 = wp.lerp((c011 - at(sums, k1, jm, i0)) * ay0, (at(sums, k1, j2, i0) - c001) * ay1, fy)
        gy11 = wp.lerp((c111 - at(sums, k1, jm, i1)) * ay0, (at(sums, k1, j2, i1) - c101) * ay1, fy)
        gy = wp.lerp(wp.lerp(gy00, gy10, fx), wp.lerp(gy01, gy11, fx), fz)
        az0 = 1.0 / float(wp.max(k1 - km, 1))
        az1 = 1.0 / float(wp.max(k2 - k0, 1))
        gz00 = wp.lerp((c001 - at(sums, km, j0, i0)) * az0, (at(sums, k2, j0, i0) - c000) * az1, fz)
        gz10 = wp.lerp((c101 - at(sums, km, j0, i1)) * az0, (at(sums, k2, j0, i1) - c100) * az1, fz)
        gz01 = wp.lerp((c011 - at(sums, km, j1, i0)) * az0, (at(sums, k2, j1, i0) - c010) * az1, fz)
        gz11 = wp.lerp((c111 - at(sums, km, j1, i1)) * az0, (at(sums, k2, j1, i1) - c110) * az1, fz)
        gz = wp.lerp(wp.lerp(gz00, gz10, fx), wp.lerp(gz01, gz11, fx), fy)
        return value, gx, gy, gz

    @wp.func(module=module)
    def sample_cell(sums: wp.array3d(dtype=node), g: wp.vec3, dims: wp.vec3i):
        """(S0, S1) at g and its exact gradient per node spacing, both of the trilinear interpolant of the
        cell's 8 corners: no node beyond those that `sample` reads (the gradient is continuous inside a cell and
        jumps across cell faces; it is exact for fields linear in x, y, z)."""
        i0, i1, fx = axis_cell(g[0], dims[0])
        j0, j1, fy = axis_cell(g[1], dims[1])
        k0, k1, fz = axis_cell(g[2], dims[2])
        c000, c100, c010, c110, c001, c101, c011, c111 = corners(sums, i0, i1, j0, j1, k0, k1)
        x00 = wp.lerp(c000, c100, fx)
        x10 = wp.lerp(c010, c110, fx)
        x01 = wp.lerp(c001, c101, fx)
        x11 = wp.lerp(c011, c111, fx)
        y0 = wp.lerp(x00, x10, fy)
        y1 = wp.lerp(x01, x11, fy)
        value = wp.lerp(y0, y1, fz)
        gz = y1 - y0
        gy = wp.lerp(x10 - x00, x11 - x01, fz)
        gx = wp.lerp(wp.lerp(c100 - c000, c110 - c010, fy), wp.lerp(c101 - c001, c111 - c011, fy), fz)
        return value, gx, gy, gz

    @wp.func(module=module)
    def sample_scalar(a: wp.array3d(dtype=float), g: wp.vec3, dims: wp.vec3i):
        i0, i1, fx = axis_cell(g[0], dims[0])
        j0, j1, fy = axis_cell(g[1], dims[1])
        k0, k1, fz = axis_cell(g[2], dims[2])
        c00 = wp.lerp(a[k0, j0, i0], a[k0, j0, i1], fx)
        c10 = wp.lerp(a[k0, j1, i0], a[k0, j1, i1], fx)
        c01 = wp.lerp(a[k1, j0, i0], a[k1, j0, i1], fx)
        c11 = wp.lerp(a[k1, j1, i0], a[k1, j1, i1], fx)
        return wp.lerp(wp.lerp(c00, c10, fy), wp.lerp(c01, c11, fy), fz)

    @wp.func(module=module)
    def classify(tf: wp.array(dtype=wp.vec4), v: float, vmin: float, inv_range: float):
        """Transfer function at value v: (r, g, b, opacity) by linear interpolation of the table, and
        d(opacity)/dv [1/unit of v] (zero outside [vmin, vmax], where the table is clamped). v, vmin and
        inv_range may be in the grid's encoding (the ray caster passes S0/S1 with a transformed range)."""
        T = tf.shape[0]
        u = (v - vmin) * inv_range
        x = wp.clamp(u, 0.0, 1.0) * float(T - 1)
        i0 = wp.min(int(x), T - 2)
        fr = x - float(i0)
        a = tf[i0]
        b = tf[i0 + 1]
        dop = float(0.0)
        if u > 0.0 and u < 1.0:
            dop = (b[3] - a[3]) * float(T - 1) * inv_range
        return wp.lerp(a, b, fr), dop

    @wp.func(module=module)
    def to_u8(c: float):
        return wp.uint8(int(wp.clamp(c, 0.0, 1.0) * 255.0 + 0.5))

    @wp.func(module=module)
    def edge_ramp(den: float):
        """The bodies' edge as a coverage in [0, 1]: 0 where the Shepard sum S1 is below 0.35, 1 above 0.65 (the
        S1 = 1/2 surface, half a spacing outside the outermost particles), linear between."""
        return wp.clamp((den - 0.35) / 0.3, 0.0, 1.0)

    @wp.func(module=module)
    def decoding(bounds: wp.array(dtype=wp.float32)):
        """(f0, scale) of the grid's value encoding (see "The grid"): a field value is f0 + scale S0/S1. From
        the bounds [lo, hi] of the values: (lo, hi - lo); (0, 1) when lo > hi (no value), scale 1 when hi = lo,
        (0, max(|lo|, |hi|)) when hi - lo overflows. A float32 grid holds the bounds (0, 1), so S0/S1 is the
        value itself. (sph_warp.render mirrors this on the host for loaded volumes.)"""
        lo = bounds[0]
        hi = bounds[1]
        f0 = float(0.0)
        scale = float(1.0)
        if lo <= hi:
            d = hi - lo
            if wp.isfinite(d):
                f0 = lo
                if d > 0.0:
                    scale = d
            else:  # a range wider than float32: values relative to 0, in [-1, 1]
                scale = wp.max(wp.abs(lo), wp.abs(hi))
        return f0, scale

    @wp.func(module=module)
    def encoded_range(bounds: wp.array(dtype=wp.float32), vmin: float, inv_range: float):
        """The transfer function's range (vmin, 1 / (vmax - vmin)) in the grid's encoding, so that `classify`
        takes S0/S1 directly: (f - vmin) / range = (S0/S1 - vmin') / range' with f = f0 + scale S0/S1 (its
        d(opacity)/dv then comes out per unit of S0/S1). A float32 grid (f0 = 0, scale = 1): unchanged."""
        if wp.static(node == wp.vec2h):
            f0, scale = decoding(bounds)
            return (vmin - f0) / scale, inv_range * scale
        return vmin, inv_range

    return SimpleNamespace(axis_cell=axis_cell, at=at, corners=corners, sample=sample, sample_grad=sample_grad,
                           sample_cell=sample_cell, sample_scalar=sample_scalar, classify=classify, to_u8=to_u8,
                           decoding=decoding, encoded_range=encoded_range, edge_ramp=edge_ramp)


# ---------------------------------------------------------------------------------------------------- splat
# One 8-byte atomic add of an (S0, S1) pair when the kernels are built for sm_90 or later (PTX
# red.global.add.v2.f32, one L2 operation where Warp's vector atomic_add issues one per component; Warp builds
# cubin for the card's own arch when its NVRTC knows it, render_bench prints which); otherwise (PTX for an older
# arch, older GPUs, the CPU) Warp's atomic_add. The vector form needs 8-byte alignment: `sums` is a wp.zeros
# allocation of vec2f (an element offset of 8 bytes from a 256-byte-aligned base).
_ADD_PAIR = """
wp::vec2f* p = wp::address(sums, k, j, i);
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 900)
asm volatile("{ .reg .u64 g; cvta.to.global.u64 g, %0; red.global.add.v2.f32 [g], {%1, %2}; }"
             :: "l"(p), "f"(v.c[0]), "f"(v.c[1]) : "memory");
#else
wp::atomic_add(p, v);
#endif
"""


@wp.func_native(_ADD_PAIR)
def add_pair(sums: wp.array3d(dtype=wp.vec2f), k: int, j: int, i: int, v: wp.vec2f):  # noqa: D103 (native)
    ...


# Two neighbouring nodes (i, i + 1) in one 16-byte red.global.add.v4.f32 (sm_90+); node i must be 16-byte
# aligned (an even flat index: `sums` is a wp.zeros allocation, 256-byte aligned). A node whose weight is not > 0
# (outside the support, or a NaN/negative volume) gets zeros, as the single-node path skips it: a NaN value
# times a zero weight must not spread past its particle's support.
_ADD_TWO_PAIRS = """
wp::vec2f* p = wp::address(sums, k, j, i);
bool use0 = v.c[1] > 0.0f;
bool use1 = v.c[3] > 0.0f;
float a0 = use0 ? v.c[0] : 0.0f, b0 = use0 ? v.c[1] : 0.0f;
float a1 = use1 ? v.c[2] : 0.0f, b1 = use1 ? v.c[3] : 0.0f;
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 900)
asm volatile("{ .reg .u64 g; cvta.to.global.u64 g, %0; red.global.add.v4.f32 [g], {%1, %2, %3, %4}; }"
             :: "l"(p), "f"(a0), "f"(b0), "f"(a1), "f"(b1) : "memory");
#else
if (use0) wp::atomic_add(p, wp::vec2f(a0, b0));
if (use1) wp::atomic_add(p + 1, wp::vec2f(a1, b1));
#endif
"""


@wp.func_native(_ADD_TWO_PAIRS)
def add_two_pairs(sums: wp.array3d(dtype=wp.vec2f), k: int, j: int, i: int, v: wp.vec4f):  # noqa: D103 (native)
    ...


# The float16 grid (4 bytes a node, (S0, S1) as an f16x2 word): one node's pair in one red.global.add.noftz.f16x2,
# four neighbouring nodes (i .. i + 3, node i 16-byte aligned: a flat index divisible by 4) in one 16-byte
# red.global.add.noftz.v4.f16x2 (sm_90+). The float32 sums are rounded to nearest on the way (cvt.rn.f16x2.f32
# packs its first operand into the upper half: (S1, S0) puts S0 at the lower address). Elsewhere Warp's
# atomic_add of a vec2h. Lanes whose weight is not > 0 add zeros, as in _ADD_TWO_PAIRS.
_ADD_PAIR_H = """
wp::vec2h* p = wp::address(sums, k, j, i);
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 900)
asm volatile("{ .reg .u64 g; .reg .b32 h; cvta.to.global.u64 g, %0; cvt.rn.f16x2.f32 h, %2, %1;"
             " red.global.add.noftz.f16x2 [g], h; }"
             :: "l"(p), "f"(v.c[0]), "f"(v.c[1]) : "memory");
#else
wp::atomic_add(p, wp::vec2h(wp::half(v.c[0]), wp::half(v.c[1])));
#endif
"""


@wp.func_native(_ADD_PAIR_H)
def add_pair_h(sums: wp.array3d(dtype=wp.vec2h), k: int, j: int, i: int, v: wp.vec2f):  # noqa: D103 (native)
    ...


_ADD_FOUR_PAIRS_H = """
wp::vec2h* p = wp::address(sums, k, j, i);
float a[4], b[4];
for (int l = 0; l < 4; ++l) {
    bool use = w.c[l] > 0.0f;
    a[l] = use ? s0.c[l] : 0.0f;
    b[l] = use ? w.c[l] : 0.0f;
}
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 900)
asm volatile("{ .reg .u64 g; .reg .b32 h0, h1, h2, h3; cvta.to.global.u64 g, %0;"
             " cvt.rn.f16x2.f32 h0, %5, %1; cvt.rn.f16x2.f32 h1, %6, %2;"
             " cvt.rn.f16x2.f32 h2, %7, %3; cvt.rn.f16x2.f32 h3, %8, %4;"
             " red.global.add.noftz.v4.f16x2 [g], {h0, h1, h2, h3}; }"
             :: "l"(p), "f"(a[0]), "f"(a[1]), "f"(a[2]), "f"(a[3]), "f"(b[0]), "f"(b[1]), "f"(b[2]), "f"(b[3])
             : "memory");
#else
for (int l = 0; l < 4; ++l)
    if (b[l] > 0.0f) wp::atomic_add(p + l, wp::vec2h(wp::half(a[l]), wp::half(b[l])));
#endif
"""


@wp.func_native(_ADD_FOUR_PAIRS_H)
def add_four_pairs_h(sums: wp.array3d(dtype=wp.vec2h), k: int, j: int, i: int, s0: wp.vec4f,  # noqa: D103 (native)
                     w: wp.vec4f):
    ...


GRID_NODES = {"f32": wp.vec2f, "f16": wp.vec2h}
"""Node type of the grid by precision: (S0, S1) in 8 bytes (float32) or 4 (float16, values encoded; see the
module doc)."""


def make_splat_kernels(kind, dim, real, module, node=wp.vec2f):
    """Particle-side kernels for one smoothing kernel `kind`, dimension `dim` (2|3), particle scalar type
    `real` and grid node type `node` (GRID_NODES: the grid is float32 or float16 whatever `real` is).

    - particle_volume(m, rho) -> V = m / rho [m^3] (m^2 in 2D)
    - cast_int(src int32) -> real (material ids)
    - gather(idx, x, f, V) -> the particles idx (some bodies) of x, f, V
    - strided_sample(f, stride) -> out[i] = f[i stride] (float32)
    - bounding_box(x, n, chunk) -> out[0:3] = min, out[3:6] = max [m] (float32)
    - bin_particles(x, ...) -> sort cell (BRICK^3 nodes) of each particle, its rank in the cell, the counts
    - place_particles(...) -> (grid coordinates, V) and f of the particles in sort-cell order
    - macro_ranges(...) -> per macro cell the min/max of the values of the particles within r cells
    - value_bounds(pf, ...) -> min/max of the sorted particles' finite values (the float16 grid's encoding)
    - scatter(...) -> atomically add (V f W, V W) of every particle to the nodes within 2h (see module doc)
    """
    vec3 = wp.types.vector(3, dtype=real)
    vec4 = wp.types.vector(4, dtype=real)
    W, _ = make_smoothing(kind, dim, real, module)
    support = SUPPORT_FACTOR
    B = BRICK
    INV_B = 1.0 / B  # (multiplying by it, not dividing by real(B): Warp 1.19 types the constant B once per kernel)
    half = node == wp.vec2h
    G = 4 if half else 2  # nodes per 16-byte atomic add
    decoding = _make_sampling(module, node).decoding

    @wp.kernel(module=module)
    def particle_volume(m: wp.array(dtype=real), rho: wp.array(dtype=real), vol: wp.array(dtype=real)):
        i = wp.tid()
        vol[i] = m[i] / rho[i]

    @wp.kernel(module=module)
    def cast_int(src: wp.array(dtype=wp.int32), dst: wp.array(dtype=real)):
        i = wp.tid()
        dst[i] = real(src[i])

    @wp.kernel(module=module)
    def gather(idx: wp.array(dtype=wp.int32), x: wp.array(dtype=vec3), f: wp.array(dtype=real),
               vol: wp.array(dtype=real), xo: wp.array(dtype=vec3), fo: wp.array(dtype=real),
               vo: wp.array(dtype=real)):
        """Entry i of the outputs is particle idx[i]'s (the particles of the bodies a view draws)."""
        i = wp.tid()
        j = idx[i]
        xo[i] = x[j]
        fo[i] = f[j]
        vo[i] = vol[j]

    @wp.kernel(module=module)
    def strided_sample(f: wp.array(dtype=real), stride: int, out: wp.array(dtype=wp.float32)):
        """out[i] = f[i * stride]: a fixed subsample of the particle values (for robust colour ranges)."""
        i = wp.tid()
        out[i] = wp.float32(f[i * stride])

    @wp.kernel(module=module)
    def bounding_box(x: wp.array(dtype=vec3), n: int, chunk: int, out: wp.array(dtype=wp.float32)):
        b = wp.tid()
        lo = b * chunk
        hi = wp.min(lo + chunk, n)
        mn = wp.vec3(BIG, BIG, BIG)
        mx = wp.vec3(-BIG, -BIG, -BIG)
        for i in range(lo, hi):
            p = x[i]
            q = wp.vec3(wp.float32(p[0]), wp.float32(p[1]), wp.float32(p[2]))
            mn = wp.min(mn, q)
            mx = wp.max(mx, q)
        for a in range(3):
            wp.atomic_min(out, a, mn[a])
            wp.atomic_max(out, 3 + a, mx[a])

    @wp.func(module=module)
    def grid_coords(p: vec3, lo: vec3, inv_dx: real, dims: wp.vec3i, reach: real):
        """Grid coordinates of p, clamped to a band `reach` nodes wide around the grid (farther particles
        touch no node; the clamp keeps the integer conversions defined)."""
        g = (p - lo) * inv_dx
        for a in range(3):
            g[a] = wp.clamp(g[a], -reach - real(1.0), real(dims[a]) + reach)
        return g

    @wp.kernel(module=module)
    def bin_particles(
        x: wp.array(dtype=vec3),
        lo: vec3,
        inv_dx: real,
        dims: wp.vec3i,
        reach: real,
        nbins: wp.vec3i,
        # outputs
        bin_of: wp.array(dtype=wp.int32),
        rank: wp.array(dtype=wp.int32),
        counts: wp.array(dtype=wp.int32),
    ):
        """Count sort, first pass: the sort cell of each particle (-1: non-finite position, left out) and its
        rank among the cell's particles."""
        i = wp.tid()
        p = x[i]
        t = int(-1)
        if wp.isfinite(p):
            g = grid_coords(p, lo, inv_dx, dims, reach)
            fa = wp.clamp(int(wp.floor(g[0] * real(INV_B))), 0, nbins[0] - 1)
            fb = wp.clamp(int(wp.floor(g[1] * real(INV_B))), 0, nbins[1] - 1)
            fc = wp.clamp(int(wp.floor(g[2] * real(INV_B))), 0, nbins[2] - 1)
            t = (fc * nbins[1] + fb) * nbins[0] + fa
            rank[i] = wp.atomic_add(counts, t, 1)
        bin_of[i] = t

    @wp.kernel(module=module)
    def place_particles(
        x: wp.array(dtype=vec3),
        vol: wp.array(dtype=real),
        f: wp.array(dtype=real),
        bin_of: wp.array(dtype=wp.int32),
        rank: wp.array(dtype=wp.int32),
        starts: wp.array(dtype=wp.int32),
        lo: vec3,
        inv_dx: real,
        dims: wp.vec3i,
        reach: real,
        # outputs
        pg: wp.array(dtype=vec4),
        pf: wp.array(dtype=real),
    ):
        """Count sort, second pass: (grid coordinates, V) and f of each particle at its place in cell order."""
        i = wp.tid()
        t = bin_of[i]
        if t >= 0:
            s = starts[t] + rank[i]
            g = grid_coords(x[i], lo, inv_dx, dims, reach)
            pg[s] = vec4(g[0], g[1], g[2], vol[i])
            pf[s] = f[i]

    @wp.func(module=module)
    def bin_span(m: int, r: int, md: int, nb: int):
        """Sort cells b along one axis whose macro cell min(b, md - 1) lies within r of macro cell m."""
        hi = m + r
        if hi >= md - 1:
            hi = nb - 1
        return wp.max(m - r, 0), hi

    @wp.kernel(module=module)
    def macro_ranges(
        starts: wp.array(dtype=wp.int32),
        counts: wp.array(dtype=wp.int32),
        pf: wp.array(dtype=real),
        nbins: wp.vec3i,
        mdims: wp.vec3i,
        r: int,
        # outputs
        mn: wp.array3d(dtype=wp.float32),
        mx: wp.array3d(dtype=wp.float32),
    ):
        """Min/max of the values of the particles in the macro cells within r of each macro cell (a sort cell is
        a macro cell; the last macro cell of an axis also holds the sort cell past it), read from the sorted
        particles: no atomics. max < min: no particle there. A non-finite value spans (-BIG, BIG): its nodes
        must not be skipped."""
        m = wp.tid()
        a = m % mdims[0]
        b = (m / mdims[0]) % mdims[1]
        c = m / (mdims[0] * mdims[1])
        lo_v = float(BIG)
        hi_v = float(-BIG)
        a0, a1 = bin_span(a, r, mdims[0], nbins[0])
        b0, b1 = bin_span(b, r, mdims[1], nbins[1])
        c0, c1 = bin_span(c, r, mdims[2], nbins[2])
        for cc in range(c0, c1 + 1):
            for bb in range(b0, b1 + 1):
                row = (cc * nbins[1] + bb) * nbins[0]
                for q in range(starts[row + a0], starts[row + a1] + counts[row + a1]):
                    v = wp.float32(pf[q])
                    if wp.isfinite(v):
                        lo_v = wp.min(lo_v, v)
                        hi_v = wp.max(hi_v, v)
                    else:
                        lo_v = -BIG
                        hi_v = BIG
        mn[c, b, a] = lo_v
        mx[c, b, a] = hi_v

    @wp.kernel(module=module)
    def value_bounds(
        pf: wp.array(dtype=real),
        starts: wp.array(dtype=wp.int32),
        counts: wp.array(dtype=wp.int32),
        stride: int,
        # outputs
        out: wp.array(dtype=wp.float32),
    ):
        """out[0] = min, out[1] = max of the finite values of the sorted particles (those the scatter adds;
        float32; out preset to FLT_MAX, -FLT_MAX): each of the `stride` threads strides over them (coalesced),
        then one atomic pair."""
        t = wp.tid()
        last = starts.shape[0] - 1
        n = starts[last] + counts[last]
        lo_v = float(FLT_MAX)
        hi_v = float(-FLT_MAX)
        i = t
        while i < n:
            v = wp.float32(pf[i])
            if wp.isfinite(v):
                lo_v = wp.min(lo_v, v)
                hi_v = wp.max(hi_v, v)
            i += stride
        wp.atomic_min(out, 0, lo_v)
        wp.atomic_max(out, 1, hi_v)

    @wp.func(module=module)
    def add_group(sums: wp.array3d(dtype=node), k: int, j: int, i: int, s0: wp.vec4f, w: wp.vec4f):
        """G neighbouring nodes from node i (aligned) in one 16-byte atomic add (lanes past G unused)."""
        if wp.static(half):
            add_four_pairs_h(sums, k, j, i, s0, w)
        else:
            add_two_pairs(sums, k, j, i, wp.vec4f(s0[0], w[0], s0[1], w[1]))

    @wp.func(module=module)
    def add_node(sums: wp.array3d(dtype=node), k: int, j: int, i: int, v: wp.vec2f):
        if wp.static(half):
            add_pair_h(sums, k, j, i, v)
        else:
            add_pair(sums, k, j, i, v)

    @wp.kernel(module=module)
    def scatter(
        pg: wp.array(dtype=vec4),
        pf: wp.array(dtype=real),
        starts: wp.array(dtype=wp.int32),
        counts: wp.array(dtype=wp.int32),
        dims: wp.vec3i,
        dx: real,
        h: real,
        bounds: wp.array(dtype=wp.float32),
        # outputs
        sums: wp.array3d(dtype=node),
    ):
        """Add (V f W, V W) of sorted particle tid (cell order: a warp works on neighbours) to every node within
        its support sphere (each x-row's node range comes from the sphere), each aligned group of G nodes that
        holds one in range in one 16-byte atomic add; the sorted particles end at the last sort cell's
        end (particles with a non-finite position were left out). A float16 grid gets the encoded value
        (f - f0) / scale (`bounds`, see the module doc)."""
        c = wp.tid()
        last = starts.shape[0] - 1
        if c >= starts[last] + counts[last]:
            return
        gv = pg[c]
        R = real(support) * h
        R2 = R * R
        inv_dx = real(1.0) / dx
        rg = R * inv_dx
        kl = wp.max(int(wp.ceil(gv[2] - rg)), 0)
        kh = wp.min(int(wp.floor(gv[2] + rg)), dims[2] - 1)
        fp = pf[c]
        if wp.static(half):
            f0, scale = decoding(bounds)
            fp = (fp - real(f0)) / real(scale)
        for k in range(kl, kh + 1):
            dz = (real(k) - gv[2]) * dx
            rz2 = R2 - dz * dz
            if rz2 > real(0.0):
                ry = wp.sqrt(rz2) * inv_dx
                j0 = wp.max(int(wp.ceil(gv[1] - ry)), 0)
                j1 = wp.min(int(wp.floor(gv[1] + ry)), dims[1] - 1)
                for j in range(j0, j1 + 1):
                    dy = (real(j) - gv[1]) * dx
                    ryz2 = dz * dz + dy * dy
                    rx2 = R2 - ryz2
                    if rx2 > real(0.0):
                        rx = wp.sqrt(rx2) * inv_dx
                        i0 = wp.max(int(wp.ceil(gv[0] - rx)), 0)
                        i1 = wp.min(int(wp.floor(gv[0] + rx)), dims[0] - 1)
                        # flat index of node (0, j, k), (k ny + j) nx, modulo G, without forming it (no
                        # int32 overflow)
                        row = ((k % G) * (dims[1] % G) + j % G) * (dims[0] % G)
                        gs = i0 - (row + i0) % G  # the first node of i0's aligned group
                        while gs <= i1:  # one aligned group of G nodes a pass, its lanes outside [i0, i1] zero
                            s0 = wp.vec4f()
                            ws = wp.vec4f()
                            for l in range(G):
                                q = gs + l
                                if q >= i0 and q <= i1:
                                    ddx = (real(q) - gv[0]) * dx
                                    # Matsubara et al. eq (9): numerator V f W and Shepard denominator V W
                                    w = gv[3] * W(wp.sqrt(ryz2 + ddx * ddx), h)
                                    s0[l] = wp.float32(w * fp)
                                    ws[l] = wp.float32(w)
                            if gs >= 0 and gs + (G - 1) < dims[0]:
                                add_group(sums, k, j, gs, s0, ws)  # (lanes whose weight is not > 0 add zeros)
                            else:  # a group across the row's ends (nx not a multiple of G): node by node
                                for l in range(G):
                                    if ws[l] > 0.0:
                                        add_node(sums, k, j, gs + l, wp.vec2f(s0[l], ws[l]))
                            gs += G

    return SimpleNamespace(vec3=vec3, vec4=vec4, particle_volume=particle_volume, cast_int=cast_int, gather=gather,
                           strided_sample=strided_sample, bounding_box=bounding_box, bin_particles=bin_particles,
                           place_particles=place_particles, macro_ranges=macro_ranges, value_bounds=value_bounds,
                           scatter=scatter, module=module)


# ---------------------------------------------------------------------------------------------------- grid side
def make_grid_kernels(module, node=wp.vec2f):
    """Kernels on the grid of `node` (vec2f or vec2h) sums: macro cells, slices, node values, isosurface field
    and mesh fix-ups. Values come out in the field's units (decoded with the grid's bounds)."""
    f = _make_sampling(module, node)
    B = BRICK
    EPS = den_eps(node)

    @wp.kernel(module=module)
    def macro_from_nodes(
        sums: wp.array3d(dtype=node),
        bounds: wp.array(dtype=wp.float32),
        dims: wp.vec3i,
        # outputs
        mn: wp.array3d(dtype=wp.float32),
        mx: wp.array3d(dtype=wp.float32),
    ):
        """Exact min/max of the node values (S1 > EPS, the grid's den_eps) that each macro cell's samples read."""
        c, b, a = wp.tid()
        f0, scale = f.decoding(bounds)
        lo_v = float(BIG)
        hi_v = float(-BIG)
        for kk in range(c * B, wp.min(c * B + B, dims[2] - 1) + 1):
            for jj in range(b * B, wp.min(b * B + B, dims[1] - 1) + 1):
                for ii in range(a * B, wp.min(a * B + B, dims[0] - 1) + 1):
                    s = f.at(sums, kk, jj, ii)
                    if s[1] > EPS:
                        v = f0 + scale * (s[0] / s[1])
                        lo_v = wp.min(lo_v, v)
                        hi_v = wp.max(hi_v, v)
        mn[c, b, a] = lo_v
        mx[c, b, a] = hi_v

    @wp.kernel(module=module)
    def dilate_box(
        src_mn: wp.array3d(dtype=wp.float32),
        src_mx: wp.array3d(dtype=wp.float32),
        r: int,
        mdims: wp.vec3i,
        # outputs
        dst_mn: wp.array3d(dtype=wp.float32),
        dst_mx: wp.array3d(dtype=wp.float32),
    ):
        """Min/max over the (2r + 1)^3 macro cells around, in one 1D launch (for small r; the separable filter
        below takes wider ones in three passes)."""
        m = wp.tid()
        a = m % mdims[0]
        b = (m / mdims[0]) % mdims[1]
        c = m / (mdims[0] * mdims[1])
        lo_v = float(BIG)
        hi_v = float(-BIG)
        for cc in range(wp.max(c - r, 0), wp.min(c + r, mdims[2] - 1) + 1):
            for bb in range(wp.max(b - r, 0), wp.min(b + r, mdims[1] - 1) + 1):
                for aa in range(wp.max(a - r, 0), wp.min(a + r, mdims[0] - 1) + 1):
                    lo_v = wp.min(lo_v, src_mn[cc, bb, aa])
                    hi_v = wp.max(hi_v, src_mx[cc, bb, aa])
        dst_mn[c, b, a] = lo_v
        dst_mx[c, b, a] = hi_v

    @wp.kernel(module=module)
    def dilate(
        src_mn: wp.array3d(dtype=wp.float32),
        src_mx: wp.array3d(dtype=wp.float32),
        axis: int,
        r: int,
        mdims: wp.vec3i,
        # outputs
        dst_mn: wp.array3d(dtype=wp.float32),
        dst_mx: wp.array3d(dtype=wp.float32),
    ):
        """One axis of a separable min/max filter over 2r + 1 macro cells (three launches make the box)."""
        c, b, a = wp.tid()
        lo_v = src_mn[c, b, a]
        hi_v = src_mx[c, b, a]
        for d in range(-r, r + 1):
            aa = a
            bb = b
            cc = c
            if axis == 0:
                aa = a + d
            elif axis == 1:
                bb = b + d
            else:
                cc = c + d
            if aa >= 0 and bb >= 0 and cc >= 0 and aa < mdims[0] and bb < mdims[1] and cc < mdims[2]:
                lo_v = wp.min(lo_v, src_mn[cc, bb, aa])
                hi_v = wp.max(hi_v, src_mx[cc, bb, aa])
        dst_mn[c, b, a] = lo_v
        dst_mx[c, b, a] = hi_v

    @wp.kernel(module=module)
    def visibility(
        mn: wp.array3d(dtype=wp.float32),
        mx: wp.array3d(dtype=wp.float32),
        vmin: float,
        inv_range: float,
        range_max: wp.array2d(dtype=wp.float32),
        # outputs
        vis: wp.array3d(dtype=wp.uint8),
    ):
        """vis = 1 where some value in the macro cell's [min, max] has non-zero opacity. range_max[i, j] is
        the largest table opacity over entries i..j; the entries that a lookup in [min, max] interpolates
        run from floor(x(min)) to ceil(x(max))."""
        c, b, a = wp.tid()
        lo_v = mn[c, b, a]
        hi_v = mx[c, b, a]
        out = wp.uint8(0)
        if lo_v <= hi_v:
            T = range_max.shape[0]
            xl = wp.clamp((lo_v - vmin) * inv_range, 0.0, 1.0) * float(T - 1)
            xh = wp.clamp((hi_v - vmin) * inv_range, 0.0, 1.0) * float(T - 1)
            il = wp.clamp(int(wp.floor(xl)), 0, T - 1)
            ih = wp.clamp(int(wp.ceil(xh)), 0, T - 1)
            if range_max[il, ih] > 0.0:
                out = wp.uint8(1)
        vis[c, b, a] = out

    @wp.kernel(module=module)
    def slice_image(
        sums: wp.array3d(dtype=node),
        bounds: wp.array(dtype=wp.float32),
        dims: wp.vec3i,
        g0: wp.vec3,
        ga: wp.vec3,
        gb: wp.vec3,
        tf: wp.array(dtype=wp.vec4),
        vmin: float,
        inv_range: float,
        background: wp.vec3,
        sharp: int,
        # outputs
        img: wp.array3d(dtype=wp.uint8),
    ):
        """Pixel (row py, column px) shows the field at grid coordinates g0 + px ga + py gb, its colour
        blended with the background by the coverage min(S1, 1), or with `sharp` by the surface style's ramp
        of S1 from 0.35 to 0.65 (a crisp edge at the bodies' half-Shepard-sum surface)."""
        py, px = wp.tid()
        g = g0 + float(px) * ga + float(py) * gb
        rgb = background
        inside = True
        for a in range(3):
            if g[a] < -0.5 or g[a] > float(dims[a]) - 0.5:
                inside = False
        if inside:
            vmin_e, inv_e = f.encoded_range(bounds, vmin, inv_range)
            s = f.sample(sums, g, dims)
            if s[1] > EPS:
                c, dop = f.classify(tf, s[0] / s[1], vmin_e, inv_e)
                cov = wp.min(s[1], 1.0)
                if sharp != 0:
                    cov = f.edge_ramp(s[1])
                rgb = cov * wp.vec3(c[0], c[1], c[2]) + (1.0 - cov) * background
        img[py, px, 0] = f.to_u8(rgb[0])
        img[py, px, 1] = f.to_u8(rgb[1])
        img[py, px, 2] = f.to_u8(rgb[2])
        img[py, px, 3] = wp.uint8(255)

    @wp.kernel(module=module)
    def node_values(sums: wp.array3d(dtype=node), bounds: wp.array(dtype=wp.float32), fill: float,
                    out: wp.array3d(dtype=float)):
        """Shepard-normalised value f0 + scale S0/S1 at every node (`fill` where S1 <= EPS)."""
        k, j, i = wp.tid()
        f0, scale = f.decoding(bounds)
        s = f.at(sums, k, j, i)
        v = fill
        if s[1] > EPS:
            v = f0 + scale * (s[0] / s[1])
        out[k, j, i] = v

    @wp.kernel(module=module)
    def iso_field(
        sums: wp.array3d(dtype=node),
        bounds: wp.array(dtype=wp.float32),
        level: float,
        sign: float,
        inv_scale: float,
        coverage_field: int,
        clip: int,
        # outputs
        phi: wp.array3d(dtype=float),
    ):
        """phi > 0 inside the isosurface. Value field: sign (f - level) / scale, and, with `clip`, also inside
        the bodies (min with S1 - 1/2), so that a level set that reaches a free surface closes along it.
        Coverage field: sign (S1 - level). Nodes that no particle reaches are outside."""
        k, j, i = wp.tid()
        s = f.at(sums, k, j, i)
        if coverage_field != 0:
            v = sign * (s[1] - level)
        else:
            f0, scale = f.decoding(bounds)
            v = float(-1.0)
            if s[1] > EPS:
                v = sign * (f0 + scale * (s[0] / s[1]) - level) * inv_scale
            if clip != 0:
                v = wp.min(v, s[1] - 0.5)
        phi[k, j, i] = v

    @wp.kernel(module=module)
    def iso_vertices(
        vmc: wp.array(dtype=wp.vec3),
        phi: wp.array3d(dtype=float),
        dims: wp.vec3i,
        lo: wp.vec3,
        dx: float,
        # outputs
        verts: wp.array(dtype=wp.vec3),
        normals: wp.array(dtype=wp.vec3),
    ):
        """World positions [m] of marching-cubes vertices (given in array-index order z, y, x) and outward
        unit normals -grad(phi)/|grad(phi)| by central differences of the trilinear phi."""
        t = wp.tid()
        q = vmc[t]
        g = wp.vec3(q[2], q[1], q[0])
        verts[t] = lo + dx * g
        ex = wp.vec3(1.0, 0.0, 0.0)
        ey = wp.vec3(0.0, 1.0, 0.0)
        ez = wp.vec3(0.0, 0.0, 1.0)
        gr = wp.vec3(
            f.sample_scalar(phi, g + ex, dims) - f.sample_scalar(phi, g - ex, dims),
            f.sample_scalar(phi, g + ey, dims) - f.sample_scalar(phi, g - ey, dims),
            f.sample_scalar(phi, g + ez, dims) - f.sample_scalar(phi, g - ez, dims),
        )
        ln = wp.length(gr)
        n = wp.vec3(0.0)
        if ln > 0.0:
            n = -gr / ln
        normals[t] = n

    @wp.kernel(module=module)
    def orient_triangles(verts: wp.array(dtype=wp.vec3), normals: wp.array(dtype=wp.vec3),
                         idx: wp.array(dtype=wp.int32)):
        """Make each triangle's winding (counter-clockwise seen from outside) agree with its vertex normals."""
        t = wp.tid()
        a = idx[3 * t]
        b = idx[3 * t + 1]
        c = idx[3 * t + 2]
        fn = wp.cross(verts[b] - verts[a], verts[c] - verts[a])
        if wp.dot(fn, normals[a] + normals[b] + normals[c]) < 0.0:
            idx[3 * t + 1] = c
            idx[3 * t + 2] = b

    return SimpleNamespace(macro_from_nodes=macro_from_nodes, dilate=dilate, dilate_box=dilate_box,
                           visibility=visibility, slice_image=slice_image, node_values=node_values, iso_field=iso_field,
                           iso_vertices=iso_vertices, orient_triangles=orient_triangles, module=module)


# ---------------------------------------------------------------------------------------------------- ray caster
def make_raycast_kernel(shading, skip_empty, module, node=wp.vec2f, surface=False):
    """The volume ray caster, with gradient shading and empty-space skipping compiled in or out, and a surface
    style (`surface`) compiled in or out.

    One thread per pixel, threads grouped in 8 x 4 pixel tiles so a warp's rays stay close in the volume.
    Pinhole camera: the ray of pixel (px, py) (row 0 at the top) has direction
    normalize(fwd + u right + v up), u = 2 (px + 1/2)/width - 1, v = 1 - 2 (py + 1/2)/height, where `right` and
    `up` come scaled by tan(fov/2) (times the aspect ratio for `right`). Samples sit at
    t_k = t_in + (k + 1/2) step [m] from where the ray enters the grid box. At each sample:

        f = S0/S1 (trilinear),  (r, g, b, o) = tf(f),  kappa = extinction * o * min(S1, 1)   [1/m]
        alpha = 1 - exp(-kappa * step)        (absorption over the step: the image does not depend on it)
        C += (1 - A) alpha rgb,   A += (1 - A) alpha          (front to back)

    until A >= termination; since every sample's colour lies in [0, 1], what the ray would still have added
    is at most 1 - termination per channel. The pixel is C + (1 - A) background, alpha A (uint8,
    premultiplied when the background is black).

    `shading`: "none", "cell" or "central". Shading is a headlight Blinn-Phong,
    min(rgb (ka + kd |n.l|) + ks |n.l|^p, 1), with n along the gradient of the extinction density
    o(f) min(S1, 1) (so body surfaces and transfer-function edges are lit), evaluated only at samples with a
    non-zero extinction. "cell" takes the gradients of S0 and S1 from the same 8 nodes the sample reads (the
    exact gradient of the trilinear interpolant, `sample_cell`): shading then costs arithmetic only, no
    memory traffic. "central" takes them from central differences (`sample_grad`, 24 more nodes per shaded
    sample): smoother highlights across cell faces, about 4x the memory reads where the volume shows.

    `surface`: the bodies drawn as opaque surfaces coloured by the field (the transfer function's opacity is
    ignored). The extinction becomes `extinction` * ramp(S1), ramp rising from 0 at S1 = 0.35 to 1 at 0.65, so
    with an extinction of several per voxel a ray stops within about a voxel of the S1 = 1/2 level set, where
    the Shepard sum has fallen to half its interior value: half a particle spacing outside the outermost
    particles, the body's edge. The colour is the field there, lit by a key light from the upper left of the
    view (`ldir`) and a weaker headlight, the normal being -grad S1 (outward). Walls (`n_walls` planes given
    as point, unit normal and two unit tangents in `walls`, 4 entries each) are drawn as opaque
    grey checkerboards of `wall_cell` [m] squares seen from the particles' side, fading into the background
    over `wall_reach` [m] from the wall's point: a ray ends at the first wall it meets, and the wall's colour
    replaces the background there.
    """
    if shading not in ("none", "cell", "central"):
        raise ValueError(f"shading must be 'none', 'cell' or 'central', got {shading!r}")
    f = _make_sampling(module, node)
    B = BRICK
    EPS = den_eps(node)
    lit = shading != "none"
    central = shading == "central"

    @wp.func(module=module)
    def dda_axis(m: int, o: float, dg: float, Bf: float):
        """One axis of the macro-cell DDA: step direction, ray parameter of the first cell-boundary crossing and
        the parameter between crossings, for a ray at grid coordinate o + dg t in macro cell m of Bf nodes
        (0, BIG, BIG when the ray runs parallel to that axis's cell faces)."""
        s = int(0)
        t_next = float(BIG)
        t_step = float(BIG)
        if dg > 1.0e-20:
            s = 1
            t_next = (float(m + 1) * Bf - o) / dg
            t_step = Bf / dg
        elif dg < -1.0e-20:
            s = -1
            t_next = (float(m) * Bf - o) / dg
            t_step = -Bf / dg
        return s, t_next, t_step

    @wp.func(module=module)
    def composite(
        sums: wp.array3d(dtype=node),
        dims: wp.vec3i,
        g: wp.vec3,
        d: wp.vec3,
        tf: wp.array(dtype=wp.vec4),
        vmin: float,
        inv_range: float,
        extinction: float,
        step: float,
        light: wp.vec4,
        ldir: wp.vec3,
        col: wp.vec3,
        A: float,
    ):
        s = wp.vec2f()
        gx = wp.vec2f()
        gy = wp.vec2f()
        gz = wp.vec2f()
        if wp.static(lit and not central):
            s, gx, gy, gz = f.sample_cell(sums, g, dims)
        else:
            s = f.sample(sums, g, dims)
        den = s[1]
        if wp.static(surface):
            ramp = f.edge_ramp(den)
            if ramp > 0.0:
                c, dop = f.classify(tf, s[0] / den, vmin, inv_range)
                alpha = 1.0 - wp.exp(-extinction * ramp * step)
                rgb = wp.vec3(c[0], c[1], c[2])
                if wp.static(lit):
                    if wp.static(central):
                        s2, gx, gy, gz = f.sample_grad(sums, g, dims)
                    gden = wp.vec3(gx[1], gy[1], gz[1])
                    gl = wp.length(gden)
                    if gl > 1.0e-6:
                        nrm = -gden / gl  # outward: the Shepard sum falls across the surface
                        key = wp.max(wp.dot(nrm, ldir), 0.0)
                        head = wp.abs(wp.dot(nrm, d))
                        hv = wp.normalize(ldir - d)
                        spec = light[2] * wp.pow(wp.max(wp.dot(nrm, hv), 0.0), light[3])
                        rgb = rgb * (light[0] + light[1] * (0.75 * key + 0.35 * head)) + wp.vec3(spec)
                        rgb = wp.min(rgb, wp.vec3(1.0))
                wgt = (1.0 - A) * alpha
                col = col + wgt * rgb
                A = A + wgt
        elif den > EPS:
            v = s[0] / den
            c, dop = f.classify(tf, v, vmin, inv_range)
            cov = wp.min(den, 1.0)
            kap = extinction * c[3] * cov
            if kap > 0.0:
                alpha = 1.0 - wp.exp(-kap * step)
                rgb = wp.vec3(c[0], c[1], c[2])
                if wp.static(lit):
                    if wp.static(central):
                        # the 24 outer nodes only for samples that show: most samples of a ray are empty or
                        # transparent; sample_grad's value equals `s` (same interpolation order)
                        s2, gx, gy, gz = f.sample_grad(sums, g, dims)
                    gnum = wp.vec3(gx[0], gy[0], gz[0])
                    gden = wp.vec3(gx[1], gy[1], gz[1])
                    gv = (gnum - v * gden) / den
                    ge = (dop * cov) * gv
                    if den < 1.0:
                        ge = ge + c[3] * gden
                    gl = wp.length(ge)
                    if gl > 1.0e-6:
                        ndl = wp.abs(wp.dot(ge, d)) / gl
                        rgb = rgb * (light[0] + light[1] * ndl) + wp.vec3(light[2] * wp.pow(ndl, light[3]))
                        rgb = wp.min(rgb, wp.vec3(1.0))  # keeps every sample's colour <= 1 (termination bound)
                wgt = (1.0 - A) * alpha
                col = col + wgt * rgb
                A = A + wgt
        return col, A

    # At most 128 registers a thread (two 256-thread blocks an SM) for the variants that fit in them: the float16
    # grid's cell-shaded variant otherwise takes 136 and runs one block an SM (measured 1.45-1.49x slower than the
    # float32 one on an H200; docs/gpu_runs/2026-12-16_s7/registers.txt).
    # The central-difference variants (~190 registers) keep what the compiler picks.
    @wp.kernel(module=module, cuda_max_registers=None if central else 128)
    def raycast(
        sums: wp.array3d(dtype=node),
        bounds: wp.array(dtype=wp.float32),
        vis: wp.array3d(dtype=wp.uint8),
        dims: wp.vec3i,
        mdims: wp.vec3i,
        lo: wp.vec3,
        inv_dx: float,
        tf: wp.array(dtype=wp.vec4),
        vmin: float,
        inv_range: float,
        extinction: float,
        eye: wp.vec3,
        fwd: wp.vec3,
        right: wp.vec3,
        up: wp.vec3,
        width: int,
        height: int,
        step: float,
        termination: float,
        background: wp.vec3,
        light: wp.vec4,
        walls: wp.array(dtype=wp.vec3),
        n_walls: int,
        wall_cell: float,
        wall_reach: float,
        # outputs
        img: wp.array3d(dtype=wp.uint8),
    ):
        tid = wp.tid()
        lane = tid % 32
        tile = tid // 32
        tiles_x = (width + 7) // 8
        px = (tile % tiles_x) * 8 + lane % 8
        py = (tile // tiles_x) * 4 + lane // 8
        if px >= width or py >= height:
            return
        vmin_e, inv_e = f.encoded_range(bounds, vmin, inv_range)  # (classify then takes S0/S1 directly)
        su = 2.0 * (float(px) + 0.5) / float(width) - 1.0
        sv = 1.0 - 2.0 * (float(py) + 0.5) / float(height)
        d = wp.normalize(fwd + su * right + sv * up)
        # grid coordinates along the ray: o + dg t, t in metres from the eye
        o = (eye - lo) * inv_dx
        dg = d * inv_dx
        t_in = float(0.0)
        t_out = float(BIG)
        for a in range(3):
            n_hi = float(dims[a] - 1)
            if wp.abs(dg[a]) > 1.0e-20:
                ta = (0.0 - o[a]) / dg[a]
                tb = (n_hi - o[a]) / dg[a]
                t_in = wp.max(t_in, wp.min(ta, tb))
                t_out = wp.min(t_out, wp.max(ta, tb))
            elif o[a] < 0.0 or o[a] > n_hi:
                t_out = -1.0
        ldir = d
        bg = background
        if wp.static(surface):
            # key light from the upper left of the view, fixed to the camera
            ldir = wp.normalize(-wp.normalize(fwd) + 0.7 * wp.normalize(up) - 0.45 * wp.normalize(right))
            t_wall = float(BIG)
            w_hit = int(-1)
            for w in range(n_walls):
                nw = walls[4 * w + 1]
                dn = wp.dot(d, nw)
                if dn < -1.0e-6:  # the ray meets the wall's particle side
                    tw = wp.dot(walls[4 * w] - eye, nw) / dn
                    if tw > 0.0 and tw < t_wall:
                        t_wall = tw
                        w_hit = w
            if w_hit >= 0:
                t_out = wp.min(t_out, t_wall)  # (t in metres: the grid coordinate is o + dg t)
                q = eye + t_wall * d - walls[4 * w_hit]
                ca = int(wp.floor(wp.dot(q, walls[4 * w_hit + 2]) / wall_cell))
                cb = int(wp.floor(wp.dot(q, walls[4 * w_hit + 3]) / wall_cell))
                shade = float(0.62)
                if (ca + cb) % 2 != 0:
                    shade = 0.5
                lw = 0.45 + 0.55 * wp.abs(wp.dot(walls[4 * w_hit + 1], ldir))
                fade = wp.exp(-wp.dot(q, q) / (wall_reach * wall_reach))
                bg = background + fade * (wp.vec3(shade * lw, shade * lw, shade * lw * 1.04) - background)
        col = wp.vec3(0.0)
        A = float(0.0)
        if t_out > t_in:
            if wp.static(skip_empty):
                # 3D DDA over macro cells (Amanatides & Woo); samples keep their places t_k on the ray
                Bf = float(B)
                q = o + dg * t_in
                ma = wp.clamp(int(wp.floor(q[0] / Bf)), 0, mdims[0] - 1)
                mb = wp.clamp(int(wp.floor(q[1] / Bf)), 0, mdims[1] - 1)
                mc = wp.clamp(int(wp.floor(q[2] / Bf)), 0, mdims[2] - 1)
                sa, ta_next, ta_step = dda_axis(ma, o[0], dg[0], Bf)
                sb, tb_next, tb_step = dda_axis(mb, o[1], dg[1], Bf)
                sc, tc_next, tc_step = dda_axis(mc, o[2], dg[2], Bf)
                k = int(0)
                going = int(1)
                while going != 0:
                    t_next = wp.min(ta_next, wp.min(tb_next, tc_next))
                    t_end = wp.min(t_next, t_out)
                    if vis[mc, mb, ma] != wp.uint8(0):
                        ts = t_in + (float(k) + 0.5) * step
                        while ts < t_end and A < termination:
                            col, A = composite(sums, dims, o + dg * ts, d, tf, vmin_e, inv_e, extinction, step,
                                               light, ldir, col, A)
                            k += 1
                            ts = t_in + (float(k) + 0.5) * step
                    else:
                        k = wp.max(k, int(wp.ceil((t_end - t_in) / step - 0.5)))
                    if A >= termination or t_next >= t_out:
                        going = 0
                    elif ta_next <= tb_next and ta_next <= tc_next:
                        ma += sa
                        ta_next += ta_step
                        if ma < 0 or ma >= mdims[0]:
                            going = 0
                    elif tb_next <= tc_next:
                        mb += sb
                        tb_next += tb_step
                        if mb < 0 or mb >= mdims[1]:
                            going = 0
                    else:
                        mc += sc
                        tc_next += tc_step
                        if mc < 0 or mc >= mdims[2]:
                            going = 0
            else:
                k = int(0)
                ts = t_in + 0.5 * step
                while ts < t_out and A < termination:
                    col, A = composite(sums, dims, o + dg * ts, d, tf, vmin_e, inv_e, extinction, step, light,
                                       ldir, col, A)
                    k += 1
                    ts = t_in + (float(k) + 0.5) * step
        rgb = col + (1.0 - A) * bg
        img[py, px, 0] = f.to_u8(rgb[0])
        img[py, px, 1] = f.to_u8(rgb[1])
        img[py, px, 2] = f.to_u8(rgb[2])
        img[py, px, 3] = f.to_u8(A)

    return raycast
