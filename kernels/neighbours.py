"""Neighbour lists from a `wp.HashGrid`, and SPH interpolation of particle fields to arbitrary points.

The solver queries the hash grid on the fly inside its kernels; these kernels materialise neighbour lists
(compressed rows) for the derivative operators, the renderer and the tests. A query returns candidates:
the distance is always re-checked. This file imports nothing but Warp and the standard library.
"""

from types import SimpleNamespace

import warp as wp

from .smoothing import SUPPORT_FACTOR, make_smoothing

__all__ = ["make_neighbour_kernels", "make_interpolation_kernels"]


def make_neighbour_kernels(real, module):
    """Kernels `count_neighbours` and `fill_neighbours` (self excluded) within radius R [m]."""
    vec3 = wp.types.vector(3, dtype=real)

    @wp.kernel(module=module)
    def count_neighbours(grid: wp.uint64, x: wp.array(dtype=vec3), R: real, counts: wp.array(dtype=wp.int32)):
        i = wp.tid()
        xi = x[i]
        n = int(0)
        for j in wp.hash_grid_query(grid, xi, R):
            if j != i:
                d = xi - x[j]
                if wp.dot(d, d) < R * R:
                    n += 1
        counts[i] = n

    @wp.kernel(module=module)
    def fill_neighbours(
        grid: wp.uint64,
        x: wp.array(dtype=vec3),
        R: real,
        offsets: wp.array(dtype=wp.int32),
        # outputs
        nbr: wp.array(dtype=wp.int32),
    ):
        i = wp.tid()
        xi = x[i]
        k = offsets[i]
        for j in wp.hash_grid_query(grid, xi, R):
            if j != i:
                d = xi - x[j]
                if wp.dot(d, d) < R * R:
                    nbr[k] = j
                    k += 1

    return SimpleNamespace(
        count_neighbours=count_neighbours,
        fill_neighbours=fill_neighbours,
    )


def make_interpolation_kernels(kind, dim, real, module):
    """Kernel `interpolate`: f(y) = sum_j V_j f_j W(|y - x_j|, h), optionally divided by the Shepard sum
    sum_j V_j W (Matsubara et al. eq (9)); V_j = m_j / rho_j [m^d]."""
    vec3 = wp.types.vector(3, dtype=real)
    W, _ = make_smoothing(kind, dim, real, module)
    support = SUPPORT_FACTOR

    @wp.kernel(module=module)
    def interpolate(
        grid: wp.uint64,
        x: wp.array(dtype=vec3),
        vol: wp.array(dtype=real),
        f: wp.array(dtype=real),
        y: wp.array(dtype=vec3),
        h: real,
        shepard: int,
        # outputs
        out: wp.array(dtype=real),
        weight: wp.array(dtype=real),
    ):
        q = wp.tid()
        yq = y[q]
        R = real(support) * h
        acc = real(0.0)
        wsum = real(0.0)
        for j in wp.hash_grid_query(grid, yq, R):
            d = yq - x[j]
            r = wp.length(d)
            if r < R:
                wv = vol[j] * W(r, h)
                acc += wv * f[j]
                wsum += wv
        weight[q] = wsum
        if shepard != 0:
            if wsum > real(0.0):
                acc = acc / wsum
        out[q] = acc

    return SimpleNamespace(
        interpolate=interpolate,
    )
