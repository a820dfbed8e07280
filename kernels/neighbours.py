"""Neighbour lists from a `wp.HashGrid`, and SPH interpolation of particle fields to arbitrary points.

The solver queries the hash grid on the fly inside its kernels; these kernels materialise neighbour lists
(compressed rows) for the derivative operators, the renderer and the tests. A query returns candidates:
the distance is always re-checked. This file imports nothing but Warp and the standard library.
"""

from types import SimpleNamespace

import warp as wp

from .smoothing import SUPPORT_FACTOR, make_smoothing

__all__ = ["make_neighbour_kernels", "make_verlet_kernels", "make_interpolation_kernels"]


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


def make_verlet_kernels(cfg, core):
    """Kernels of the Verlet neighbour list of the updated-Lagrangian sums, with a skin, rebuilt on the device only
    in a step where some particle has moved by more than half the skin since the last build (Verlet 1967, as
    molecular-dynamics codes keep their pair lists), so that the two pair passes loop over stored pairs instead of
    the grid's candidates. Only the pairs the sums take are stored: updated-Lagrangian particles (`cfg.mixed`) of
    one bond group (`cfg.contact`).

    The rows have a fixed width w (pairs a particle, set by the host) and are stored by column: the k-th pair of
    particle i is nbr[k, i] (an array of shape (w, n)), counts[i] of them (the ELLPACK layout of sparse matrices on
    GPUs). The threads of a warp, which hold particles stored side by side, then read one cache line of indices per
    pair, and a build is one pass over the grid: no count pass and no prefix sum before the fill. Warp computes a
    2D array's byte offsets in 64 bits, so the rows may hold more than 2^31 pairs in all (a 5e7-particle model
    holds about 4.5e9); a 1D array's int32 index would not reach them.

    One step launches, all gated on the step's cond[0] and on a flag:
      verlet_check   flag[0] = 1 if some |x_i - x_b_i|^2 > half_skin2 [m^2] (x_b: positions at the last build)
      verlet_fill    gate flag[0]: the pairs of i within R_list = (1 + skin) 2h [m] in the grid's query order,
                     x_b = x; a particle with more than w sets flag[2] = 1 (the list is full)
      verlet_done    gate flag[0]: a build that fitted clears flag[0] and counts itself in flag[1]
    and, gated on flag[2], the same fill at the support radius R = 2h alone: a list exact for this step only,
    which fits unless the pairs within 2h outgrew the width (the watchdog then stops the run,
    TRIP.NEIGHBOUR_LIST); verlet_done with gate 2 raises REQUEST.NEIGHBOUR_LIST (the host widens the list) and
    leaves flag[0] set, so the next step rebuilds. `verlet_count` counts the pairs of each particle, for the
    host's sizing only.
    """
    from .core import ISTATE, REQUEST, TRIP

    module, real, report = core.module, core.real, core.report
    vec3 = wp.types.vector(3, dtype=real)
    mixed = bool(cfg.mixed)
    separate = bool(cfg.contact)

    @wp.func(module=module)
    def listed(x: wp.array(dtype=vec3), xi: vec3, R: real, is_total: wp.array(dtype=wp.int32),
               group: wp.array(dtype=wp.int32), i: int, j: int) -> bool:
        """The pair (i, j) enters the updated-Lagrangian sums (the passes test it again) and lies within R [m]."""
        ok = j != i
        if wp.static(mixed):
            ok = ok and is_total[j] == 0
        if wp.static(separate):
            ok = ok and group[j] == group[i]
        if ok:
            d = xi - x[j]
            ok = wp.dot(d, d) < R * R
        return ok

    @wp.func(module=module)
    def centre(is_total: wp.array(dtype=wp.int32), i: int) -> bool:
        if wp.static(mixed):
            return is_total[i] == 0
        return True

    @wp.kernel(module=module)
    def verlet_check(x: wp.array(dtype=vec3), x_b: wp.array(dtype=vec3), half_skin2: real,
                     is_total: wp.array(dtype=wp.int32), cond: wp.array(dtype=wp.int32),
                     flag: wp.array(dtype=wp.int32)):
        i = wp.tid()
        if cond[0] == 0 or flag[0] != 0:
            return
        if not centre(is_total, i):
            return
        d = x[i] - x_b[i]
        if wp.dot(d, d) > half_skin2:
            flag[0] = 1

    @wp.kernel(module=module)
    def verlet_force(istate: wp.array(dtype=wp.int32), every: int, cond: wp.array(dtype=wp.int32),
                     flag: wp.array(dtype=wp.int32)):
        """A build every `every` steps whatever the motion (`sph-warp bench --rebuild-every`: the cost of a
        rebuild rate, measured)."""
        if cond[0] != 0 and istate[ISTATE.STEP] % every == 0:
            flag[0] = 1

    @wp.kernel(module=module)
    def verlet_count(grid: wp.uint64, x: wp.array(dtype=vec3), R: real, is_total: wp.array(dtype=wp.int32),
                     group: wp.array(dtype=wp.int32), counts: wp.array(dtype=wp.int32)):
        t = wp.tid()
        i = wp.hash_grid_point_id(grid, t)
        n = int(0)
        if centre(is_total, i):
            xi = x[i]
            for j in wp.hash_grid_query(grid, xi, R):
                if listed(x, xi, R, is_total, group, i, j):
                    n += 1
        counts[i] = n

    @wp.kernel(module=module)
    def verlet_fill(grid: wp.uint64, x: wp.array(dtype=vec3), R: real, is_total: wp.array(dtype=wp.int32),
                    group: wp.array(dtype=wp.int32), width: int, gate: int, cond: wp.array(dtype=wp.int32),
                    flag: wp.array(dtype=wp.int32), nbr: wp.array2d(dtype=wp.int32), counts: wp.array(dtype=wp.int32),
                    x_b: wp.array(dtype=vec3), istate: wp.array(dtype=wp.int32), trip_ids: wp.array(dtype=wp.int32)):
        t = wp.tid()
        if cond[0] == 0 or flag[gate] == 0:
            return
        i = wp.hash_grid_point_id(grid, t)
        xi = x[i]
        k = int(0)
        if centre(is_total, i):
            for j in wp.hash_grid_query(grid, xi, R):
                if listed(x, xi, R, is_total, group, i, j):
                    if k < width:
                        nbr[k, i] = j
                    k += 1
        if k > width:
            if gate == 0:
                flag[2] = 1  # full: this step lists the pairs within the support radius alone
            else:
                report(istate, trip_ids, TRIP.NEIGHBOUR_LIST, i)
            k = width  # (the passes read no further than the row holds)
        counts[i] = k
        x_b[i] = xi

    @wp.kernel(module=module)
    def verlet_done(gate: int, cond: wp.array(dtype=wp.int32), flag: wp.array(dtype=wp.int32),
                    istate: wp.array(dtype=wp.int32)):
        if cond[0] == 0 or flag[gate] == 0:
            return
        if gate == 0:
            if flag[2] == 0:
                flag[0] = 0
                flag[1] = flag[1] + 1
        else:
            flag[2] = 0
            istate[ISTATE.REQUEST] = istate[ISTATE.REQUEST] | REQUEST.NEIGHBOUR_LIST

    return SimpleNamespace(
        verlet_force=verlet_force,
        verlet_check=verlet_check,
        verlet_count=verlet_count,
        verlet_fill=verlet_fill,
        verlet_done=verlet_done,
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
