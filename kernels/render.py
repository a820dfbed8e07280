"""Device code of the volume renderer: particle -> grid splat, volume ray caster, slices, isosurface helpers.

The grid
--------
A regular grid of nodes (i, j, k) at `lo + dx (i, j, k)` [m] (cubic voxels, node spacing dx). Arrays are
indexed `[k, j, i]` (z slowest, x fastest), so consecutive threads along x touch consecutive addresses.
Each node stores the two SPH sums of seed 001 eq (9) as a vec2:

    S0(y) = sum_j V_j f_j W(|y - x_j|, h)          (numerator)
    S1(y) = sum_j V_j W(|y - x_j|, h)              (Shepard denominator, the "coverage": ~1 inside a body,
                                                    0 farther than 2h from every particle)

with V_j = m_j / rho_j [m^3] and W the simulation's smoothing kernel (sph_warp.kernels.smoothing). The field
is never divided on the grid: every reader (ray caster, slices, isosurfaces) interpolates S0 and S1
trilinearly and takes the ratio f = S0 / S1 at the sample point. At a node this is exactly the
Shepard-normalised SPH interpolation; between nodes it is a convex combination of particle values (the
trilinear weights and the kernel weights are all >= 0), so an interpolated value never leaves the range of
the particle values that reach the cell. That property makes the empty-space skipping below exact, and it
removes the normalisation pass over the whole grid.

The splat: scatter, not gather
------------------------------
An exact SPH sum at every node costs N (4 pi / 3) (2h / dx)^3 particle-node pairs whichever side loops; the
choice is about what each pair costs. We scatter: one thread per particle, taken in the cell order of a
`wp.HashGrid` over the particles (`hash_grid_point_id`), so that the threads of a warp are neighbours in
space and their atomic adds land in the same L2 lines. A thread visits only the nodes inside its support
sphere (each x-row's node range comes from the sphere, so no candidate is wasted; the innermost loop runs
along x, the contiguous axis) and adds (V f W, V W) with one vec2 atomic per node. A gather (a thread per
node querying the hash grid) needs no atomics but pays a 27-cell query per node and 27 / (4 pi / 3) = 6.4
candidates per useful pair: at the h/dx ~ 1-2 where the renderer is used most that is several times the scatter's work
(an estimate from the operation counts, not a measurement; the gather would make the GPU sums bitwise
deterministic, which the float atomics are not).

The voxel size relative to h decides the cost. An SPH field carries no detail finer than h, so dx ~ h/2
(4.2 * 4^3 = 270 nodes per particle) samples it fully; a finer grid costs (h/dx)^3 more for a smoother
picture of the same function (sph_warp.movie picks dx = h/2 by default). With the naive baseline's stencil
(support 2 voxels, h = dx) a particle touches ~34 nodes, so 10^6 particles make ~7e7 atomic adds; with
clearing the 512^3 grid (a 1 GiB memset, ~0.4 ms at H100 bandwidth) and the hash-grid sort that is the
~1 ms target. With the simulation's h on the same grid (h ~ 4.8 dx for 10^6 particles in the baseline's
ball) it is 3.7e9 pairs and the splat is bound by atomic throughput; the benchmark
(sph_warp.render_bench) times both.

Empty-space skipping
--------------------
Macro cells of BRICK^3 cells (BRICK = 4). `bin_values` records per macro cell the min/max of the values of
the particles that lie in it; `dilate` widens that by r = ceil(2h / (BRICK dx)) macro cells (a particle in
macro cell m reaches a node of the range [m'B, m'B + B] that cell m' reads only if |m' - m| <= r), so that
each macro cell holds a conservative [min, max] of every value that trilinear sampling inside it can return,
and max < min marks a cell no particle reaches. `visibility` turns this into a flag per macro cell for one
transfer function (max opacity over the table entries in [min, max], from a precomputed range-max table),
and the ray caster steps over flagged-off cells with a 3D DDA. Because a skipped cell would have contributed
exactly zero opacity, skipping does not change the image. Early ray termination stops a ray once its
opacity reaches `termination`: what it would still have added is at most 1 - termination in every channel.

This file imports nothing but Warp and the standard library.
"""

from types import SimpleNamespace

import warp as wp

from .smoothing import SUPPORT_FACTOR, make_smoothing

__all__ = ["BRICK", "DEN_EPS", "BIG", "make_splat_kernels", "make_grid_kernels", "make_raycast_kernel"]

BRICK = 4
"""Cells per macro-cell edge (empty-space skipping)."""

DEN_EPS = 1.0e-6
"""Coverage S1 below which a sample counts as empty (no particle within reach)."""

BIG = 1.0e30
"""Initial value of the macro-cell minima (and minus that of the maxima)."""


# ---------------------------------------------------------------------------------------------------- sampling
def _make_sampling(module):
    """Trilinear sampling of the (S0, S1) grid and of scalar grids, in grid coordinates (node units)."""

    @wp.func(module=module)
    def axis_cell(g: float, n: int):
        """Lower node, upper node and fraction of grid coordinate g on an axis of n nodes (clamped). The lower
        node stops at n - 2, so a sample on the last face keeps a cell of two nodes (fraction 1) and with it
        the gradient component across that face."""
        i0 = wp.clamp(int(wp.floor(g)), 0, wp.max(n - 2, 0))
        i1 = wp.min(i0 + 1, n - 1)
        fr = wp.clamp(g - float(i0), 0.0, 1.0)
        return i0, i1, fr

    @wp.func(module=module)
    def corners(sums: wp.array3d(dtype=wp.vec2f), i0: int, i1: int, j0: int, j1: int, k0: int, k1: int):
        """The 8 nodes of a cell, c_abc at (i_a, j_b, k_c)."""
        return (sums[k0, j0, i0], sums[k0, j0, i1], sums[k0, j1, i0], sums[k0, j1, i1],
                sums[k1, j0, i0], sums[k1, j0, i1], sums[k1, j1, i0], sums[k1, j1, i1])

    @wp.func(module=module)
    def sample(sums: wp.array3d(dtype=wp.vec2f), g: wp.vec3, dims: wp.vec3i):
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
    def sample_grad(sums: wp.array3d(dtype=wp.vec2f), g: wp.vec3, dims: wp.vec3i):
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
        gx00 = wp.lerp((c100 - sums[k0, j0, im]) * ax0, (sums[k0, j0, i2] - c000) * ax1, fx)
        gx10 = wp.lerp((c110 - sums[k0, j1, im]) * ax0, (sums[k0, j1, i2] - c010) * ax1, fx)
        gx01 = wp.lerp((c101 - sums[k1, j0, im]) * ax0, (sums[k1, j0, i2] - c001) * ax1, fx)
        gx11 = wp.lerp((c111 - sums[k1, j1, im]) * ax0, (sums[k1, j1, i2] - c011) * ax1, fx)
        gx = wp.lerp(wp.lerp(gx00, gx10, fy), wp.lerp(gx01, gx11, fy), fz)
        ay0 = 1.0 / float(wp.max(j1 - jm, 1))
        ay1 = 1.0 / float(wp.max(j2 - j0, 1))
        gy00 = wp.lerp((c010 - sums[k0, jm, i0]) * ay0, (sums[k0, j2, i0] - c000) * ay1, fy)
        gy10 = wp.lerp((c110 - sums[k0, jm, i1]) * ay0, (sums[k0, j2, i1] - c100) * ay1, fy)
        gy01 = wp.lerp((c011 - sums[k1, jm, i0]) * ay0, (sums[k1, j2, i0] - c001) * ay1, fy)
        gy11 = wp.lerp((c111 - sums[k1, jm, i1]) * ay0, (sums[k1, j2, i1] - c101) * ay1, fy)
        gy = wp.lerp(wp.lerp(gy00, gy10, fx), wp.lerp(gy01, gy11, fx), fz)
        az0 = 1.0 / float(wp.max(k1 - km, 1))
        az1 = 1.0 / float(wp.max(k2 - k0, 1))
        gz00 = wp.lerp((c001 - sums[km, j0, i0]) * az0, (sums[k2, j0, i0] - c000) * az1, fz)
        gz10 = wp.lerp((c101 - sums[km, j0, i1]) * az0, (sums[k2, j0, i1] - c100) * az1, fz)
        gz01 = wp.lerp((c011 - sums[km, j1, i0]) * az0, (sums[k2, j1, i0] - c010) * az1, fz)
        gz11 = wp.lerp((c111 - sums[km, j1, i1]) * az0, (sums[k2, j1, i1] - c110) * az1, fz)
        gz = wp.lerp(wp.lerp(gz00, gz10, fx), wp.lerp(gz01, gz11, fx), fy)
        return value, gx, gy, gz

    @wp.func(module=module)
    def sample_cell(sums: wp.array3d(dtype=wp.vec2f), g: wp.vec3, dims: wp.vec3i):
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
        d(opacity)/dv [1/value unit] (zero outside [vmin, vmax], where the table is clamped)."""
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

    return SimpleNamespace(axis_cell=axis_cell, corners=corners, sample=sample, sample_grad=sample_grad,
                           sample_cell=sample_cell, sample_scalar=sample_scalar, classify=classify, to_u8=to_u8)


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


def make_splat_kernels(kind, dim, real, module):
    """Particle-side kernels for one smoothing kernel `kind`, dimension `dim` (2|3) and particle scalar type
    `real` (the volume grid is float32 whatever `real` is).

    - particle_volume(m, rho) -> V = m / rho [m^3] (m^2 in 2D)
    - cast_int(src int32) -> real (material ids)
    - strided_sample(f, stride) -> out[i] = f[i stride] (float32)
    - bounding_box(x, n, chunk) -> out[0:3] = min, out[3:6] = max [m] (float32)
    - bin_values(x, f, ...) -> per macro cell min/max of the values of the particles in it
    - scatter(grid, x, V, f, ...) -> atomically add (V f W, V W) to every node within 2h (see module doc)
    """
    vec3 = wp.types.vector(3, dtype=real)
    W, _ = make_smoothing(kind, dim, real, module)
    support = SUPPORT_FACTOR
    B = BRICK

    @wp.kernel(module=module)
    def particle_volume(m: wp.array(dtype=real), rho: wp.array(dtype=real), vol: wp.array(dtype=real)):
        i = wp.tid()
        vol[i] = m[i] / rho[i]

    @wp.kernel(module=module)
    def cast_int(src: wp.array(dtype=wp.int32), dst: wp.array(dtype=real)):
        i = wp.tid()
        dst[i] = real(src[i])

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
    def bin_values(
        x: wp.array(dtype=vec3),
        f: wp.array(dtype=real),
        lo: vec3,
        inv_dx: real,
        dims: wp.vec3i,
        mdims: wp.vec3i,
        # outputs
        mn: wp.array3d(dtype=wp.float32),
        mx: wp.array3d(dtype=wp.float32),
    ):
        i = wp.tid()
        p = x[i]
        if not wp.isfinite(p):
            return
        g = grid_coords(p, lo, inv_dx, dims, real(0.0))
        a = wp.clamp(int(wp.floor(g[0] / real(B))), 0, mdims[0] - 1)
        b = wp.clamp(int(wp.floor(g[1] / real(B))), 0, mdims[1] - 1)
        c = wp.clamp(int(wp.floor(g[2] / real(B))), 0, mdims[2] - 1)
        v = wp.float32(f[i])
        if wp.isfinite(v):
            wp.atomic_min(mn, c, b, a, v)
            wp.atomic_max(mx, c, b, a, v)
        else:  # the particle still writes (non-finite) nodes: its cell must not be skipped as empty
            wp.atomic_min(mn, c, b, a, -BIG)
            wp.atomic_max(mx, c, b, a, BIG)

    @wp.kernel(module=module)
    def scatter(
        grid: wp.uint64,
        x: wp.array(dtype=vec3),
        vol: wp.array(dtype=real),
        f: wp.array(dtype=real),
        lo: vec3,
        dx: real,
        dims: wp.vec3i,
        h: real,
        # outputs
        sums: wp.array3d(dtype=wp.vec2f),
    ):
        p = wp.hash_grid_point_id(grid, wp.tid())  # cell order: a warp works on neighbouring particles
        if p < 0:
            return
        xp = x[p]
        if not wp.isfinite(xp):
            return
        R = real(support) * h
        R2 = R * R
        inv_dx = real(1.0) / dx
        rg = R * inv_dx
        g = grid_coords(xp, lo, inv_dx, dims, rg)
        vp = vol[p]
        fp = f[p]
        k0 = wp.max(int(wp.ceil(g[2] - rg)), 0)
        k1 = wp.min(int(wp.floor(g[2] + rg)), dims[2] - 1)
        for k in range(k0, k1 + 1):
            dz = (real(k) - g[2]) * dx
            rz2 = R2 - dz * dz
            if rz2 > real(0.0):
                ry = wp.sqrt(rz2) * inv_dx
                j0 = wp.max(int(wp.ceil(g[1] - ry)), 0)
                j1 = wp.min(int(wp.floor(g[1] + ry)), dims[1] - 1)
                for j in range(j0, j1 + 1):
                    dy = (real(j) - g[1]) * dx
                    ryz2 = dz * dz + dy * dy
                    rx2 = R2 - ryz2
                    if rx2 > real(0.0):
                        rx = wp.sqrt(rx2) * inv_dx
                        i0 = wp.max(int(wp.ceil(g[0] - rx)), 0)
                        i1 = wp.min(int(wp.floor(g[0] + rx)), dims[0] - 1)
                        for i in range(i0, i1 + 1):
                            ddx = (real(i) - g[0]) * dx
                            # seed 001 eq (9): numerator V f W and Shepard denominator V W
                            w = vp * W(wp.sqrt(ryz2 + ddx * ddx), h)
                            if w > real(0.0):
                                add_pair(sums, k, j, i, wp.vec2f(wp.float32(w * fp), wp.float32(w)))

    return SimpleNamespace(vec3=vec3, particle_volume=particle_volume, cast_int=cast_int, strided_sample=strided_sample,
                           bounding_box=bounding_box, bin_values=bin_values, scatter=scatter, module=module)


# ---------------------------------------------------------------------------------------------------- grid side
def make_grid_kernels(module):
    """Kernels on the float32 grid: macro cells, slices, node values, isosurface field and mesh fix-ups."""
    f = _make_sampling(module)
    B = BRICK

    @wp.kernel(module=module)
    def macro_from_nodes(
        sums: wp.array3d(dtype=wp.vec2f),
        dims: wp.vec3i,
        # outputs
        mn: wp.array3d(dtype=wp.float32),
        mx: wp.array3d(dtype=wp.float32),
    ):
        """Exact min/max of the node values (S1 > DEN_EPS) that each macro cell's samples read."""
        c, b, a = wp.tid()
        lo_v = float(BIG)
        hi_v = float(-BIG)
        for kk in range(c * B, wp.min(c * B + B, dims[2] - 1) + 1):
            for jj in range(b * B, wp.min(b * B + B, dims[1] - 1) + 1):
                for ii in range(a * B, wp.min(a * B + B, dims[0] - 1) + 1):
                    s = sums[kk, jj, ii]
                    if s[1] > DEN_EPS:
                        v = s[0] / s[1]
                        lo_v = wp.min(lo_v, v)
                        hi_v = wp.max(hi_v, v)
        mn[c, b, a] = lo_v
        mx[c, b, a] = hi_v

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
        sums: wp.array3d(dtype=wp.vec2f),
        dims: wp.vec3i,
        g0: wp.vec3,
        ga: wp.vec3,
        gb: wp.vec3,
        tf: wp.array(dtype=wp.vec4),
        vmin: float,
        inv_range: float,
        background: wp.vec3,
        # outputs
        img: wp.array3d(dtype=wp.uint8),
    ):
        """Pixel (row py, column px) shows the field at grid coordinates g0 + px ga + py gb, its colour
        blended with the background by the coverage min(S1, 1)."""
        py, px = wp.tid()
        g = g0 + float(px) * ga + float(py) * gb
        rgb = background
        inside = True
        for a in range(3):
            if g[a] < -0.5 or g[a] > float(dims[a]) - 0.5:
                inside = False
        if inside:
            s = f.sample(sums, g, dims)
            if s[1] > DEN_EPS:
                c, dop = f.classify(tf, s[0] / s[1], vmin, inv_range)
                cov = wp.min(s[1], 1.0)
                rgb = cov * wp.vec3(c[0], c[1], c[2]) + (1.0 - cov) * background
        img[py, px, 0] = f.to_u8(rgb[0])
        img[py, px, 1] = f.to_u8(rgb[1])
        img[py, px, 2] = f.to_u8(rgb[2])
        img[py, px, 3] = wp.uint8(255)

    @wp.kernel(module=module)
    def node_values(sums: wp.array3d(dtype=wp.vec2f), fill: float, out: wp.array3d(dtype=float)):
        """Shepard-normalised value S0/S1 at every node (`fill` where S1 <= DEN_EPS)."""
        k, j, i = wp.tid()
        s = sums[k, j, i]
        v = fill
        if s[1] > DEN_EPS:
            v = s[0] / s[1]
        out[k, j, i] = v

    @wp.kernel(module=module)
    def iso_field(
        sums: wp.array3d(dtype=wp.vec2f),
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
        s = sums[k, j, i]
        if coverage_field != 0:
            v = sign * (s[1] - level)
        else:
            v = float(-1.0)
            if s[1] > DEN_EPS:
                v = sign * (s[0] / s[1] - level) * inv_scale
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

    return SimpleNamespace(macro_from_nodes=macro_from_nodes, dilate=dilate,
                           visibility=visibility, slice_image=slice_image, node_values=node_values, iso_field=iso_field,
                           iso_vertices=iso_vertices, orient_triangles=orient_triangles, module=module)


# ---------------------------------------------------------------------------------------------------- ray caster
def make_raycast_kernel(shading, skip_empty, module):
    """The volume ray caster, with gradient shading and empty-space skipping compiled in or out.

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
    """
    if shading not in ("none", "cell", "central"):
        raise ValueError(f"shading must be 'none', 'cell' or 'central', got {shading!r}")
    f = _make_sampling(module)
    B = BRICK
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
        sums: wp.array3d(dtype=wp.vec2f),
        dims: wp.vec3i,
        g: wp.vec3,
        d: wp.vec3,
        tf: wp.array(dtype=wp.vec4),
        vmin: float,
        inv_range: float,
        extinction: float,
        step: float,
        light: wp.vec4,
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
        if den > DEN_EPS:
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

    @wp.kernel(module=module)
    def raycast(
        sums: wp.array3d(dtype=wp.vec2f),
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
                            col, A = composite(sums, dims, o + dg * ts, d, tf, vmin, inv_range, extinction, step,
                                               light, col, A)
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
                    col, A = composite(sums, dims, o + dg * ts, d, tf, vmin, inv_range, extinction, step, light,
                                       col, A)
                    k += 1
                    ts = t_in + (float(k) + 0.5) * step
        rgb = col + (1.0 - A) * background
        img[py, px, 0] = f.to_u8(rgb[0])
        img[py, px, 1] = f.to_u8(rgb[1])
        img[py, px, 2] = f.to_u8(rgb[2])
        img[py, px, 3] = f.to_u8(A)

    return raycast
