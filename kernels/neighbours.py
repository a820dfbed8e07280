"""Neighbour lists from a `wp.HashGrid`, the solver's Verlet list (with a cell list of its own), and SPH
interpolation of particle fields to arbitrary points.

The solver queries the hash grid on the fly inside its kernels, or reads the Verlet list's rows; the first
kernels here materialise neighbour lists (compressed rows) for the derivative operators, the renderer and the
tests. A query returns candidates:
the distance is always re-checked. This file imports nothing but Warp and the standard library.
"""

from types import SimpleNamespace

import warp as wp

from .smoothing import SUPPORT_FACTOR, make_smoothing

__all__ = ["make_neighbour_kernels", "make_verlet_kernels", "make_interpolation_kernels", "SCAN_TILE"]

SCAN_TILE = 1024  # values a block of the cell list's prefix sum takes (kernels `scan_tiles`, `scan_add`)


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

    A build first bins the particles in cells of its own (cells_zero, cells_count, scan_tiles, scan_add,
    cells_scatter, cells_order): the cells, hashing and order of the solver's `wp.HashGrid` (ids ascending within
    a cell, as its stable radix sort leaves them), made by kernels alone, so that a scene whose pairs all come
    from the list builds no hash grid, and a step without a build launches none of it (the host puts a build in
    a conditional node of the step's graph, sph_warp/neighbours.py). The pair passes take their particles in the
    order of these cells at the last build (core `particle_at`).

    One step launches, all gated on the step's cond[0] and on a flag:
      verlet_check   moved: whether some particle of a bond group has moved by more than half the skin since
                     the last build (|x_i - xc_t|^2 > half_skin2 [m^2]; i = ids[t], xc: the positions of the last
                     build in the cells' order), and whether one has relative to the group's reference particle
      verlet_decide  flag[0] = 1 if in some group both have (a body flying as a whole rebuilds for its
                     deformation only)
      (the cells)    gate flag[0]: the particles binned at x (ids, xc)
      verlet_ref     gate flag[0]: the reference particles' positions at the build
      verlet_fill    gate flag[0]: the pairs of i within R_list = (1 + skin) 2h [m] in the grid's query order; a
                     particle with more than w sets flag[2] = 1 (the list is full)
      verlet_done    gate flag[0]: a build that fitted clears flag[0] and counts itself in flag[1]
    and, gated on flag[2], the same fill at the support radius R = 2h alone: a list exact for this step only,
    which fits unless the pairs within 2h outgrew the width (the watchdog then stops the run,
    TRIP.NEIGHBOUR_LIST); verlet_done with gate 2 raises REQUEST.NEIGHBOUR_LIST (the host widens the list) and
    leaves flag[0] set, so the next step rebuilds. verlet_fill with count_only counts the pairs of each
    particle, for the host's sizing only.
    """
    from .core import ISTATE, REQUEST, TRIP

    module, real, report = core.module, core.real, core.report
    vec3 = wp.types.vector(3, dtype=real)
    mixed = bool(cfg.mixed)
    separate = bool(cfg.contact)
    nest = int(cfg.list_cells)  # cells of a build per grid cell along an axis (1: the grid's own)
    nest_z = nest if cfg.dim == 3 else 1
    unit = 2.0**-23 if real == wp.float32 else 2.0**-52  # the relative rounding unit of a coordinate

    @wp.func(module=module)
    def listed(is_total: wp.array(dtype=wp.int32), group: wp.array(dtype=wp.int32), i: int, j: int) -> bool:
        """The pair (i, j), within the list's radius, enters the updated-Lagrangian sums (the passes test it
        again): j an updated-Lagrangian particle of i's bond group."""
        ok = True
        if wp.static(mixed):
            ok = is_total[j] == 0
        if wp.static(separate):
            ok = ok and group[j] == group[i]
        return ok

    @wp.func(module=module)
    def sweep(xc: wp.array(dtype=vec3), xi: vec3, R: real, is_total: wp.array(dtype=wp.int32),
              group: wp.array(dtype=wp.int32), i: int, t: int, ids: wp.array(dtype=wp.int32), b: int, e: int,
              width: int, nbr: wp.array2d(dtype=wp.int32), k0: int) -> int:
        """Particle i's (slot t's) pairs among the slots b..e-1 into its row (the first `width`), after the k0
        found so far; returns the count. The candidates' positions are read in slot order (xc, written with the
        cells), and a candidate's id only for a pair within R: no indirect load a candidate."""
        k = k0
        for s in range(b, e):
            d = xi - xc[s]
            if wp.dot(d, d) < R * R and s != t:
                j = ids[s]
                if listed(is_total, group, i, j):
                    if k < width:
                        nbr[k, i] = j
                    k += 1
        return k

    @wp.func(module=module)
    def centre(is_total: wp.array(dtype=wp.int32), i: int) -> bool:
        if wp.static(mixed):
            return is_total[i] == 0
        return True

    @wp.kernel(module=module)
    def verlet_check(x: wp.array(dtype=vec3), ids: wp.array(dtype=wp.int32), xc: wp.array(dtype=vec3),
                     ref: wp.array(dtype=wp.int32), ref_b: wp.array(dtype=vec3), group: wp.array(dtype=wp.int32),
                     half_skin2: real, is_total: wp.array(dtype=wp.int32), cond: wp.array(dtype=wp.int32),
                     flag: wp.array(dtype=wp.int32), moved: wp.array(dtype=wp.int32)):
        """The motion since the last build, two ways for each bond group g (`verlet_decide` doc): moved[2g] = 1 if
        a particle of g moved more than half the skin, moved[2g + 1] = 1 if one moved more than half the skin
        relative to the group's reference particle ref[g] (ref_b: its position at the build)."""
        t = wp.tid()
        if cond[0] == 0 or flag[0] != 0:
            return
        i = ids[t]
        if not centre(is_total, i):
            return
        g = int(0)
        if wp.static(separate):
            g = group[i]
        d = x[i] - xc[t]
        if wp.dot(d, d) > half_skin2:
            moved[2 * g] = 1
        r = ref[g]
        e = d - (x[r] - ref_b[g])
        if wp.dot(e, e) > half_skin2:
            moved[2 * g + 1] = 1

    @wp.kernel(module=module)
    def verlet_decide(groups: int, cond: wp.array(dtype=wp.int32), flag: wp.array(dtype=wp.int32),
                      moved: wp.array(dtype=wp.int32)):
        """flag[0] = 1 (a build in this step) if in some bond group both of verlet_check's measures passed half the
        skin; moved cleared. A pair of one group (the only pairs the list holds) is missing from the list only if
        its two particles' displacements d_i, d_j since the build differ by more than the skin, |d_i - d_j| >
        skin 2h; and |d_i - d_j| <= |d_i - u| + |d_j - u| for any one vector u. So the list holds every pair within
        2h while, for either u = 0 or u = the group's reference particle's displacement, no particle of the
        group has moved more than skin h from u (Verlet 1967's criterion is u = 0 alone). A body that flies or
        turns as a whole then rebuilds for its deformation, not for its flight."""
        if cond[0] == 0:
            return
        for g in range(groups):
            if moved[2 * g] != 0 and moved[2 * g + 1] != 0:
                flag[0] = 1
            moved[2 * g] = 0
            moved[2 * g + 1] = 0

    @wp.kernel(module=module)
    def verlet_force(istate: wp.array(dtype=wp.int32), every: int, cond: wp.array(dtype=wp.int32),
                     flag: wp.array(dtype=wp.int32)):
        """A build every `every` steps whatever the motion (`sph-warp bench --rebuild-every`: the cost of a
        rebuild rate, measured)."""
        if cond[0] != 0 and istate[ISTATE.STEP] % every == 0:
            flag[0] = 1

    # ---- the list's own cell list (`make_verlet_kernels` doc): Warp's HashGrid cells and order, built by kernels
    @wp.func(module=module)
    def cell_coord(v: real) -> int:
        """floor(v) as an int (a coordinate in cells); 0 for a value past +-2e9 cells or NaN (a blown-up run,
        which the watchdog stops)."""
        f = wp.floor(v)
        if f >= real(-2.0e9) and f <= real(2.0e9):
            return int(f)
        return 0

    @wp.func(module=module)
    def wrap(c: int, d: int) -> int:
        r = c % d
        if r < 0:
            r += d
        return r

    @wp.func(module=module)
    def cell_index(dims: wp.vec3i, cx: int, cy: int, cz: int) -> int:
        """The cell of coordinates (cx, cy, cz) on the periodic grid of dims cells: HashGrid's hashing, or, with
        cells nested in the grid's (`list_cells` = m > 1), the grid cell's index times m^d plus the cell's place
        within it, so that ids ordered by these cells are the grid's order refined within each grid cell."""
        wx = wrap(cx, dims[0])
        wy = wrap(cy, dims[1])
        wz = wrap(cz, dims[2])
        if wp.static(nest == 1):
            return wz * (dims[0] * dims[1]) + wy * dims[0] + wx
        px = dims[0] // nest
        py = dims[1] // nest
        inner = (wy % nest) * nest + wx % nest
        outer = (wy // nest) * px + wx // nest
        if wp.static(nest_z != 1):
            inner += (wz % nest) * (nest * nest)
            outer += (wz // nest) * (px * py)
        return outer * wp.static(nest * nest * nest_z) + inner

    @wp.func(module=module)
    def slab_gap(v: real, c: int, size: real, margin: real) -> real:
        """The distance [m] from v to the slab of cells c ([c, c + 1) x size), less a margin (at least 0)."""
        lo = real(c) * size
        return wp.max(wp.max(lo - v, v - lo - size) - margin, real(0.0))

    @wp.func(module=module)
    def point_cell(xi: vec3, inv: real, dims: wp.vec3i) -> int:
        return cell_index(dims, cell_coord(xi[0] * inv), cell_coord(xi[1] * inv), cell_coord(xi[2] * inv))

    @wp.func(module=module)
    def last_cell(s: int, e: int, d: int) -> int:
        """The last cell a query sweeps along an axis of d cells: no more than d of them (each cell once)."""
        if e - s >= d:
            return s + d - 1
        return e

    @wp.func(module=module)
    def gated(cond: wp.array(dtype=wp.int32), flag: wp.array(dtype=wp.int32), gate: int) -> bool:
        return cond[0] == 0 or flag[gate] == 0

    @wp.kernel(module=module)
    def verlet_ref(x: wp.array(dtype=vec3), ref: wp.array(dtype=wp.int32), gate: int,
                   cond: wp.array(dtype=wp.int32), flag: wp.array(dtype=wp.int32), ref_b: wp.array(dtype=vec3)):
        """ref_b[g] = the position of group g's reference particle at this build."""
        g = wp.tid()
        if gated(cond, flag, gate):
            return
        ref_b[g] = x[ref[g]]

    @wp.kernel(module=module)
    def cells_zero(start: wp.array(dtype=wp.int32), gate: int, cond: wp.array(dtype=wp.int32),
                   flag: wp.array(dtype=wp.int32)):
        c = wp.tid()
        if gated(cond, flag, gate):
            return
        start[c] = 0

    @wp.kernel(module=module)
    def cells_count(x: wp.array(dtype=vec3), inv: real, dims: wp.vec3i, gate: int, cond: wp.array(dtype=wp.int32),
                    flag: wp.array(dtype=wp.int32), start: wp.array(dtype=wp.int32)):
        i = wp.tid()
        if gated(cond, flag, gate):
            return
        wp.atomic_add(start, point_cell(x[i], inv, dims), 1)

    @wp.kernel(module=module)
    def scan_tiles(a: wp.array(dtype=wp.int32), gate: int, cond: wp.array(dtype=wp.int32),
                   flag: wp.array(dtype=wp.int32), sums: wp.array(dtype=wp.int32)):
        """Inclusive prefix sums of a within tiles of SCAN_TILE values, in place; sums[b] = tile b's total."""
        b = wp.tid()
        if gated(cond, flag, gate):
            return
        t = wp.tile_load(a, shape=SCAN_TILE, offset=b * SCAN_TILE)
        s = wp.tile_scan_inclusive(t)
        wp.tile_store(a, s, offset=b * SCAN_TILE)
        sums[b] = s[SCAN_TILE - 1]

    @wp.kernel(module=module)
    def scan_add(a: wp.array(dtype=wp.int32), gate: int, cond: wp.array(dtype=wp.int32),
                 flag: wp.array(dtype=wp.int32), sums: wp.array(dtype=wp.int32)):
        """a[i] += the totals of the tiles before i's (sums scanned inclusive): a's prefix sums over all tiles."""
        i = wp.tid()
        if gated(cond, flag, gate):
            return
        b = i // SCAN_TILE
        if b > 0:
            a[i] = a[i] + sums[b - 1]

    @wp.kernel(module=module)
    def cells_scatter(x: wp.array(dtype=vec3), inv: real, dims: wp.vec3i, gate: int,
                      cond: wp.array(dtype=wp.int32), flag: wp.array(dtype=wp.int32), start: wp.array(dtype=wp.int32),
                      binned: wp.array(dtype=wp.int32)):
        """start[c] holds the end of cell c's range (the scan); each particle takes a slot below it, so that
        start[c] ends as the range's first slot (binned: the ids by cell, in the atomics' order within a cell)."""
        i = wp.tid()
        if gated(cond, flag, gate):
            return
        binned[wp.atomic_sub(start, point_cell(x[i], inv, dims), 1) - 1] = i

    @wp.kernel(module=module)
    def cells_order(x: wp.array(dtype=vec3), inv: real, dims: wp.vec3i, gate: int,
                    cond: wp.array(dtype=wp.int32), flag: wp.array(dtype=wp.int32), start: wp.array(dtype=wp.int32),
                    binned: wp.array(dtype=wp.int32), ids: wp.array(dtype=wp.int32), xc: wp.array(dtype=vec3)):
        """ids: each cell's ids in ascending order, as a stable sort by cell leaves them (the order of the atomics
        does not reach the list). Particle i's slot is its cell's first plus the number of smaller ids binned in
        its cell: a thread a particle, a cell of k particles costs k loads a thread, with no thread sorting a
        whole cell. xc: the positions in the same order (the fill's candidates, and the positions of the last
        build that verlet_check measures the motion from)."""
        i = wp.tid()
        if gated(cond, flag, gate):
            return
        xi = x[i]
        c = point_cell(xi, inv, dims)
        b = start[c]
        r = int(0)
        for s in range(b, start[c + 1]):
            if binned[s] < i:
                r += 1
        ids[b + r] = i
        xc[b + r] = xi

    @wp.kernel(module=module)
    def verlet_fill(R: real, inv: real, dims: wp.vec3i, start: wp.array(dtype=wp.int32),
                    ids: wp.array(dtype=wp.int32), xc: wp.array(dtype=vec3), is_total: wp.array(dtype=wp.int32),
                    group: wp.array(dtype=wp.int32), width: int, gate: int, cond: wp.array(dtype=wp.int32),
                    flag: wp.array(dtype=wp.int32), count_only: int, nbr: wp.array2d(dtype=wp.int32),
                    counts: wp.array(dtype=wp.int32), istate: wp.array(dtype=wp.int32),
                    trip_ids: wp.array(dtype=wp.int32)):
        """The rows of the pairs within R [m] (at most width a particle); with count_only, counts[i] = all of
        particle i's pairs and nothing else written (the host's sizing: width 0)."""
        t = wp.tid()
        if gated(cond, flag, gate):
            return
        i = ids[t]
        xi = xc[t]
        k = int(0)
        if centre(is_total, i):
            xs = cell_coord((xi[0] - R) * inv)
            ys = cell_coord((xi[1] - R) * inv)
            zs = cell_coord((xi[2] - R) * inv)
            xe = last_cell(xs, cell_coord((xi[0] + R) * inv), dims[0])
            ye = last_cell(ys, cell_coord((xi[1] + R) * inv), dims[1])
            ze = last_cell(zs, cell_coord((xi[2] + R) * inv), dims[2])
            # the sweep keeps the cells that reach the ball of radius R: a row of cells (cy, cz) only if its
            # slab pair lies within R, and in it the cells over the ball's chord. An axis swept whole (as many
            # cells as the grid has: its hashing wraps) is kept whole. The margin (a thousandth of a cell and
            # 64 rounding units of the coordinates) keeps every cell a pair could be binned in, so the list
            # holds the pairs of the full sweep in the full sweep's order
            size = real(1.0) / inv
            margin = real(1.0e-3) * size + real(wp.static(64.0 * unit)) * (wp.abs(xi[0]) + wp.abs(xi[1]) + wp.abs(xi[2]))
            whole_x = xe - xs + 1 == dims[0]
            whole_y = ye - ys + 1 == dims[1]
            whole_z = ze - zs + 1 == dims[2]
            for cz in range(zs, ze + 1):
                gz = real(0.0)
                if not whole_z:
                    gz = slab_gap(xi[2], cz, size, margin)
                for cy in range(ys, ye + 1):
                    gy = real(0.0)
                    if not whole_y:
                        gy = slab_gap(xi[1], cy, size, margin)
                    r2 = R * R - gy * gy - gz * gz
                    a = xs
                    b = xe
                    if r2 >= real(0.0) and not whole_x:
                        w = wp.sqrt(r2) + margin
                        a = wp.max(xs, cell_coord((xi[0] - w) * inv))
                        b = wp.min(xe, cell_coord((xi[0] + w) * inv))
                    # (a > b: no cell of the row reaches the ball, or a coordinate past cell_coord's range, 2e9 cells,
                    # where it reads 0: a blown-up run, which the watchdog stops; nothing is read then)
                    if r2 >= real(0.0) and a <= b:
                        if wp.static(nest == 1):
                            # a row's cells a..b follow each other in the hashing, so their ids are one range
                            # (two where the row wraps past the grid's edge): the same candidates in the same
                            # order as cell by cell, without a cell's lookups
                            row = cell_index(dims, 0, cy, cz)
                            wa = wrap(a, dims[0])
                            wb = wa + b - a
                            k = sweep(xc, xi, R, is_total, group, i, t, ids, start[row + wa],
                                      start[row + wp.min(wb, dims[0] - 1) + 1], width, nbr, k)
                            if wb >= dims[0]:
                                k = sweep(xc, xi, R, is_total, group, i, t, ids, start[row],
                                          start[row + wb - dims[0] + 1], width, nbr, k)
                        else:
                            for cx in range(a, b + 1):
                                c = cell_index(dims, cx, cy, cz)
                                k = sweep(xc, xi, R, is_total, group, i, t, ids, start[c], start[c + 1], width,
                                          nbr, k)
        if count_only != 0:
            counts[i] = k
            return
        if k > width:
            if gate == 0:
                flag[2] = 1  # full: this step lists the pairs within the support radius alone
            else:
                report(istate, trip_ids, TRIP.NEIGHBOUR_LIST, i)
            k = width  # (the passes read no further than the row holds)
        counts[i] = k

    @wp.kernel(module=module)
    def verlet_done(gate: int, cond: wp.array(dtype=wp.int32), flag: wp.array(dtype=wp.int32),
                    istate: wp.array(dtype=wp.int32)):
        if gated(cond, flag, gate):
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
        verlet_decide=verlet_decide,
        verlet_ref=verlet_ref,
        verlet_fill=verlet_fill,
        verlet_done=verlet_done,
        cells_zero=cells_zero,
        cells_count=cells_count,
        scan_tiles=scan_tiles,
        scan_add=scan_add,
        cells_scatter=cells_scatter,
        cells_order=cells_order,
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
