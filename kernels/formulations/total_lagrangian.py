"""Total-Lagrangian SPH for solids (Vignjevic, Reveles & Campbell 2006; Ganzenmueller 2015): kernels, pairs and
corrected gradients in the reference configuration, stress from the deformation gradient.

Notation: X reference positions, u = x - X displacements, V reference volumes [m^3] (m^2 in 2D), for a pair of a
particle i and its reference neighbour j: d = X_j - X_i, R = |d|, g_ij = -W'(R) d / R = grad_{X_i} W(|X_i - X_j|).

  shape matrix    M_i = sum_j V_j d (x) g_ij (symmetric, ~ I inside a body); its inverse, or where M_i is
                  rank deficient (a shell one particle thick, a chain) its pseudo-inverse over the directions the
                  pairs span (eigenvalues below PINV_RTOL times the largest are dropped)
  deformation     H_i = [sum_j V_j (u_j - u_i) (x) g_ij] M_i^+ (displacement gradient, F = I + H: exact for linear
                  displacements, and small strains keep their digits in float32), Fdot likewise from v. Where one
                  direction n0 is missing (shells), F n0 is completed by the rotated unit normal (the normal of
                  the deformed tangent plane), so that a rotating shell stays unstressed; in 2D, F_zz = 1
  stress          hypoelastic: Hooke's rate in the frame of the polar rotation R of F (Green-Naghdi, as LAMMPS
                  smd/tlsph does): s_u += 2 G dt dev(R^T D R), J2 radial return, sigma = R s_u R^T, pressure from
                  the EOS at rho0 / J; neo-Hookean and St Venant-Kirchhoff from F (kernels/materials.py)
  momentum        f_i = V_i sum_j V_j (P_i M_i^+ + P_j M_j^+) g_ij with P = J sigma F^-T: the variation of the
                  discrete strain energy sum_i V_i Psi(F_i), so linear and angular momentum are conserved and the
                  work of the forces is the stress power
  hourglass       Ganzenmueller's (2015) penalty on the error of the linear prediction, eps_ij = dx - F_i d
                  (dx = x_j - x_i), written as an energy and differentiated exactly:
                      E_hg = 1/2 sum_i k_i V_i sum_j V_j W(R)/R^2 |eps_ij|^2     (k = alpha E, E Young's modulus)
                  F_i is linear in the positions, so E_hg is a quadratic form that vanishes for affine motion and is
                  invariant under rotation; its gradient (the force) includes the terms from F's dependence on the
                  neighbours, which the original pair force drops. Measured: the original form is not conservative
                  (docs/studies/total_lagrangian); this one conserves energy like the elastic forces. Per particle,
                  with b_i = sum_j V_j W/R^2 eps_ij, B_i = sum_j V_j W/R^2 eps_ij (x) d, s_i = M_i^+ sum_j V_j g_ij:
                      f_i / V_i = k_i (b_i - B_i s_i) + sum_j [k_j V_j W/R^2 (dx - F_j d) - k_j V_j B_j M_j^+ g_ij],
                  k = alpha E for elastic particles, alpha E H / (E + H) (at least alpha HG_PLASTIC_FLOOR E) once
                  a particle has yielded
  viscosity       Monaghan's pair term along the current pair direction with the reference kernel derivative
  pairs           the reference neighbours come from a cell list of X (cells of R_s / SWEEP, R_s the support
                  radius, sorted by cell; (2 SWEEP + 1)^dim cells around a particle's own are swept). `stored`:
                  the pairs are listed once from it (rows as wide as the longest, stored by column: 4 bytes a
                  pair and the rows' padding); `grid`: every pass sweeps the cells and keeps the particles of its
                  bond group within R_s (the ids, 4 bytes a particle, and 8 bytes a cell; more candidates per
                  pass). Both visit the same pairs in the same order, so their sums agree bit for bit.

This file imports nothing but Warp and the standard library.
"""

from types import SimpleNamespace

import warp as wp

from .. import materials as M
from ..core import CTRL, ISTATE, REQUEST, TRIP
from ..smoothing import SUPPORT_FACTOR
from ..tensor import make_finite_strain_funcs

__all__ = ["make_total_lagrangian_kernels", "PINV_RTOL", "HG_PLASTIC_FLOOR", "SWEEP"]

PINV_RTOL = 1.0e-3
"""Eigenvalues of the shape matrix below this fraction of the largest count as missing directions."""

HG_PLASTIC_FLOOR = 0.01
"""Least hourglass stiffness of a particle that has yielded, as a fraction of its Young's modulus."""

SWEEP = 2
"""Cells of the reference cell list per support radius (the default of cfg.tl_sweep): a particle's pairs lie in
the (2 SWEEP + 1)^dim cells around its own (2: cells of h, (5 x 1.3)^3 = 275 candidate volumes per particle in 3D instead of 475 with cells of
2h)."""


def make_total_lagrangian_kernels(cfg, core):
    """The total-Lagrangian stages for one scene, in the scene's module (`core` = kernels.core.make_core).

    `cfg` attributes read here: elasticity_kinds (codes of kernels.materials), plasticity, viscosity, hourglass,
    reference_update, mixed, tl_pairs ("stored" | "grid"), tl_sweep (cells per support radius, SWEEP).
    """
    module = core.module
    real = core.real
    dim = core.dim
    vec3, vec6, mat33 = core.vec3, core.vec6, core.mat33
    t, mf, W, dWdr, report = core.t, core.mf, core.W, core.dWdr, core.report
    balsara, monaghan = core.balsara, core.monaghan
    fs = make_finite_strain_funcs(dim, real, module)

    kinds = tuple(sorted(cfg.elasticity_kinds))
    single = len(kinds) == 1
    has_hypo = M.HYPOELASTIC in kinds
    has_nh = M.NEO_HOOKEAN in kinds
    has_svk = M.ST_VENANT_KIRCHHOFF in kinds
    plasticity = bool(cfg.plasticity) and has_hypo
    viscosity = bool(cfg.viscosity)
    av_switch = bool(cfg.av_switch)  # the Balsara factor on the viscosity
    max_registers = int(cfg.max_registers) or None  # of the two pair passes (CUDA; None: the compiler's choice)
    hourglass = bool(cfg.hourglass)
    ref_update = bool(cfg.reference_update)
    mixed = bool(cfg.mixed)
    support = SUPPORT_FACTOR
    rtol = PINV_RTOL
    hg_floor = HG_PLASTIC_FLOOR
    grid = cfg.tl_pairs == "grid"
    sweep = int(getattr(cfg, "tl_sweep", SWEEP))
    width = 2 * sweep + 1
    n_sweep = width**dim  # cells swept around a particle's own

    @wp.func(module=module)
    def total(is_total: wp.array(dtype=wp.int32), j: int) -> bool:
        """Particle j belongs to a total-Lagrangian body (always, unless the scene mixes formulations)."""
        if wp.static(mixed):
            return is_total[j] == 1
        return True

    # ------------------------------------------------------------------ the reference cell list and the pairs
    @wp.func(module=module)
    def home_cell(Xi: vec3, lo: vec3, inv_cell: real, dims: wp.vec3i) -> wp.vec3i:
        """Cell coordinates of the reference position Xi [m] in the cell list of corner lo, cell 1 / inv_cell,
        dims cells a side (clamped: a particle on the box's upper face can round to one past the last cell)."""
        q = (Xi - lo) * inv_cell
        return wp.vec3i(wp.clamp(int(wp.floor(q[0])), 0, dims[0] - 1), wp.clamp(int(wp.floor(q[1])), 0, dims[1] - 1),
                        wp.clamp(int(wp.floor(q[2])), 0, dims[2] - 1))

    @wp.func(module=module)
    def swept_cell(hc: wp.vec3i, a: int, dims: wp.vec3i) -> int:
        """Index of the a-th of the n_sweep cells around the cell hc, -1 outside the list."""
        cx = hc[0] + a % width - sweep
        cy = hc[1] + (a / width) % width - sweep
        cz = hc[2]
        if wp.static(dim == 3):
            cz = hc[2] + a / (width * width) - sweep
        if cx < 0 or cy < 0 or cz < 0 or cx >= dims[0] or cy >= dims[1] or cz >= dims[2]:
            return -1
        return cx + dims[0] * (cy + dims[1] * cz)

    @wp.func(module=module)
    def accept(i: int, j: int, Xi: vec3, X: wp.array(dtype=vec3), group: wp.array(dtype=wp.int32),
               r2max: real) -> bool:
        """j (from the cell list, so total-Lagrangian) is a reference neighbour of i: another particle of i's bond
        group (its body and the bodies bonded to it) nearer than the support radius."""
        if j == i or group[j] != group[i]:
            return False
        d = X[j] - Xi
        r2 = wp.dot(d, d)
        return r2 < r2max and r2 > real(0.0)

    @wp.kernel(module=module)
    def cell_keys(X: wp.array(dtype=vec3), is_total: wp.array(dtype=wp.int32), lo: vec3, inv_cell: real,
                  dims: wp.vec3i,
                  # outputs
                  keys: wp.array(dtype=wp.int32), ids: wp.array(dtype=wp.int32)):
        """Each particle's cell (dims[0] dims[1] dims[2], past the last cell, for the others), for the sort."""
        i = wp.tid()
        key = dims[0] * dims[1] * dims[2]
        if total(is_total, i):
            hc = home_cell(X[i], lo, inv_cell, dims)
            key = hc[0] + dims[0] * (hc[1] + dims[1] * hc[2])
        keys[i] = key
        ids[i] = i

    @wp.kernel(module=module)
    def cell_bounds(keys: wp.array(dtype=wp.int32), n_cells: int,
                    # outputs
                    cell_start: wp.array(dtype=wp.int32), cell_end: wp.array(dtype=wp.int32)):
        """First and one-past-last position of each cell in the sorted keys (zero for empty cells)."""
        k = wp.tid()
        key = keys[k]
        if key >= n_cells:
            return
        if k == 0 or keys[k - 1] != key:
            cell_start[key] = k
        if k == keys.shape[0] - 1 or keys[k + 1] != key:
            cell_end[key] = k + 1

    @wp.kernel(module=module)
    def count_pairs(X: wp.array(dtype=vec3), group: wp.array(dtype=wp.int32), is_total: wp.array(dtype=wp.int32),
                    radius: real, lo: vec3, inv_cell: real, dims: wp.vec3i, cell_start: wp.array(dtype=wp.int32),
                    cell_end: wp.array(dtype=wp.int32), ids: wp.array(dtype=wp.int32),
                    # outputs
                    counts: wp.array(dtype=wp.int32)):
        """Reference neighbours of each total-Lagrangian particle within `radius` [m], in its own bond group (its
        body and the bodies bonded to it)."""
        i = wp.tid()
        c = int(0)
        if total(is_total, i):
            Xi = X[i]
            r2max = radius * radius
            hc = home_cell(Xi, lo, inv_cell, dims)
            for a in range(n_sweep):
                cell = swept_cell(hc, a, dims)
                if cell >= 0:
                    for k in range(cell_start[cell], cell_end[cell]):
                        if accept(i, ids[k], Xi, X, group, r2max):
                            c += 1
        counts[i] = c

    @wp.kernel(module=module)
    def fill_pairs(X: wp.array(dtype=vec3), group: wp.array(dtype=wp.int32), is_total: wp.array(dtype=wp.int32),
                   radius: real, lo: vec3, inv_cell: real, dims: wp.vec3i, cell_start: wp.array(dtype=wp.int32),
                   cell_end: wp.array(dtype=wp.int32), ids: wp.array(dtype=wp.int32),
                   # outputs
                   pairs: wp.array2d(dtype=wp.int32)):
        """The pairs of count_pairs in the order the passes of the `grid` source visit them, in rows of a fixed
        width stored by column: the k-th pair of particle i at pairs[k, i] (an array of shape (width, n)), so that
        the threads of a warp, consecutive particles, read their k-th pairs from one cache line; Warp computes the
        2D offsets in 64 bits, so the rows may hold more than 2^31 pairs in all."""
        i = wp.tid()
        if not total(is_total, i):
            return
        Xi = X[i]
        r2max = radius * radius
        hc = home_cell(Xi, lo, inv_cell, dims)
        n = int(0)
        for a in range(n_sweep):
            cell = swept_cell(hc, a, dims)
            if cell >= 0:
                for k in range(cell_start[cell], cell_end[cell]):
                    j = ids[k]
                    if accept(i, j, Xi, X, group, r2max):
                        pairs[n, i] = j
                        n += 1

    # how a pass visits the pairs of particle i: for a in range(sweeps): c = cell(a); for k in range(first, last):
    # j = pair_at(k) (and, from the grid, skip j unless accept): one sweep of i's row, k from 0 to counts[i] and
    # j = pairs[k, i] (`stored`), or the n_sweep cells with pairs[0] = the particle ids sorted by cell (`grid`)
    sweeps = n_sweep if grid else 1
    # stored pairs: the deformation and momentum passes load the next pair's index (1, the default; the step 16 %
    # shorter on an H200 at 1e6), or its index and reference position (2; 4 %, the three more live registers most
    # likely lowering the occupancy: not checked), before computing the current pair (pipeline.prefetch_pairs;
    # BENCHMARKS.md, "Prefetched pairs")
    prefetch = 0 if grid else int(cfg.prefetch_pairs)
    if prefetch not in (0, 1, 2):
        raise ValueError(f"prefetch_pairs must be 0, 1 or 2, not {prefetch}")

    @wp.func(module=module)
    def pass_home(Xi: vec3, lo: vec3, inv_cell: real, dims: wp.vec3i) -> wp.vec3i:
        if wp.static(grid):
            return home_cell(Xi, lo, inv_cell, dims)
        return wp.vec3i()

    @wp.func(module=module)
    def pass_cell(hc: wp.vec3i, a: int, dims: wp.vec3i) -> int:
        if wp.static(grid):
            return swept_cell(hc, a, dims)
        return 0

    @wp.func(module=module)
    def first_pair(i: int, cell: int, counts: wp.array(dtype=wp.int32), cell_start: wp.array(dtype=wp.int32)) -> int:
        if wp.static(grid):
            if cell < 0:
                return 0
            return cell_start[cell]
        return 0

    @wp.func(module=module)
    def end_pair(i: int, cell: int, counts: wp.array(dtype=wp.int32), cell_end: wp.array(dtype=wp.int32)) -> int:
        if wp.static(grid):
            if cell < 0:
                return 0
            return cell_end[cell]
        return counts[i]

    @wp.func(module=module)
    def pair_at(pairs: wp.array2d(dtype=wp.int32), k: int, i: int) -> int:
        """The particle at position k of i's pass: the k-th id of the cells' sorted ids (`grid`, pairs of shape
        (1, n)), or the k-th pair of i's row by column (`stored`, shape (width, n))."""
        if wp.static(grid):
            return pairs[0, k]
        return pairs[k, i]

    @wp.func(module=module)
    def next_at(pairs: wp.array2d(dtype=wp.int32), X: wp.array(dtype=vec3), k: int, end: int, i: int, j_in: int,
                Xj_in: vec3):
        """The particle at position k of i's pass and (prefetch 2) its reference position [m], where k < end; else
        j_in, Xj_in."""
        j = j_in
        Xj = Xj_in
        if k < end:
            j = pair_at(pairs, k, i)
            if wp.static(prefetch == 2):
                Xj = X[j]
        return j, Xj

    @wp.func(module=module)
    def row_start(i: int, cell: int, counts: wp.array(dtype=wp.int32), cell_start: wp.array(dtype=wp.int32),
                  cell_end: wp.array(dtype=wp.int32), pairs: wp.array2d(dtype=wp.int32), X: wp.array(dtype=vec3)):
        """The range k0..k1 of i's pass over `cell` (the whole row for stored pairs), and the first particle and its
        reference position where they are prefetched."""
        k0 = first_pair(i, cell, counts, cell_start)
        k1 = end_pair(i, cell, counts, cell_end)
        jn = int(0)
        Xn = vec3()
        if wp.static(prefetch != 0):
            jn, Xn = next_at(pairs, X, k0, k1, i, jn, Xn)
        return k0, k1, jn, Xn

    @wp.func(module=module)
    def row_step(pairs: wp.array2d(dtype=wp.int32), X: wp.array(dtype=vec3), k: int, k1: int, i: int, jn: int,
                 Xn: vec3):
        """Position k of i's pass: the particle, its reference position [m] (from the grid: loaded by the pass
        once the particle is accepted), and the next particle and position where they are prefetched (jn, Xn
        carried from the step before)."""
        j = jn
        Xj = Xn
        jn_next = jn
        Xn_next = Xn
        if wp.static(prefetch != 0):
            jn_next, Xn_next = next_at(pairs, X, k + 1, k1, i, jn, Xn)
        else:
            j = pair_at(pairs, k, i)
        if wp.static(prefetch != 2 and not grid):
            Xj = X[j]
        return j, Xj, jn_next, Xn_next

    @wp.func(module=module)
    def reference_gradient(d: vec3, h: real) -> vec3:
        """g_ij = grad_{X_i} W(|X_i - X_j|) for d = X_j - X_i [1/m^(dim+1)]."""
        R = wp.length(d)
        return d * (-dWdr(R, h) / R)

    # ------------------------------------------------------------------ shape matrix and its (pseudo-)inverse
    @wp.kernel(module=module)
    def shape_matrix(X: wp.array(dtype=vec3), vol: wp.array(dtype=real), counts: wp.array(dtype=wp.int32),
                     pairs: wp.array2d(dtype=wp.int32), group: wp.array(dtype=wp.int32), lo: vec3, inv_cell: real,
                     dims: wp.vec3i, cell_start: wp.array(dtype=wp.int32), cell_end: wp.array(dtype=wp.int32),
                     radius: real, h: real,
                     # outputs
                     Minv: wp.array(dtype=mat33), null_dir: wp.array(dtype=vec3), rank: wp.array(dtype=wp.int32)):
        """M_i^+ and the single missing direction of M_i (zero when it has none, or more than one)."""
        i = wp.tid()
        Mi = mat33()
        Xi = X[i]
        r2max = radius * radius  # as count_pairs squares it: the grid keeps the pairs the list holds
        hc = pass_home(Xi, lo, inv_cell, dims)
        for sw in range(sweeps):
            cell = pass_cell(hc, sw, dims)
            for k in range(first_pair(i, cell, counts, cell_start), end_pair(i, cell, counts, cell_end)):
                j = pair_at(pairs, k, i)
                if wp.static(grid):
                    if not accept(i, j, Xi, X, group, r2max):
                        continue
                d = X[j] - Xi
                Mi += vol[j] * wp.outer(d, reference_gradient(d, h))
        Mi = real(0.5) * (Mi + wp.transpose(Mi))  # symmetric by construction; remove the rounding
        if wp.static(dim == 2):
            Mi[2, 2] = real(0.5) * (Mi[0, 0] + Mi[1, 1])  # a stand-in for the plane-strain direction, dropped below
        Q, lam = wp.eig3(Mi)
        lmax = wp.max(wp.max(lam[0], lam[1]), lam[2])
        inv = mat33()
        n0 = vec3()
        missing = int(0)
        kept = int(0)
        for a in range(3):
            q = vec3(Q[0, a], Q[1, a], Q[2, a])
            if wp.static(dim == 2):
                if wp.abs(q[2]) > real(0.5):
                    continue
            if lam[a] > real(rtol) * lmax:
                inv += wp.outer(q, q) / lam[a]
                kept += 1
            else:
                missing += 1
                n0 = q
        if missing == 0:
            # full rank: the exact inverse (the eigen-decomposition is iterative; the patch test wants round-off)
            if wp.static(dim == 2):
                Mi[2, 2] = real(1.0)
                inv = wp.inverse(Mi)
                inv[2, 2] = real(0.0)
                inv[0, 2] = real(0.0)
                inv[1, 2] = real(0.0)
                inv[2, 0] = real(0.0)
                inv[2, 1] = real(0.0)
            else:
                inv = wp.inverse(Mi)
        if missing != 1:
            n0 = vec3()
        Minv[i] = inv
        null_dir[i] = n0
        rank[i] = kept

    @wp.func(module=module)
    def complete(F: mat33, n0: vec3) -> mat33:
        """F with its column along the missing direction n0 (where F n0 = n0 on entry) replaced by the unit normal
        of the deformed tangent plane (2D: of the deformed tangent line), oriented like n0."""
        if wp.static(dim == 2):
            a0 = vec3(n0[1], -n0[0], real(0.0))
            a = F * a0
            la = wp.length(a)
            nn = n0
            if la > real(0.0):
                nn = vec3(-a[1], a[0], real(0.0)) / la
            return F + wp.outer(nn - n0, n0)
        else:
            tt = vec3(real(1.0), real(0.0), real(0.0))
            if wp.abs(n0[0]) > real(0.9):
                tt = vec3(real(0.0), real(1.0), real(0.0))
            a0 = wp.normalize(wp.cross(tt, n0))
            b0 = wp.cross(n0, a0)
            c = wp.cross(F * a0, F * b0)
            lc = wp.length(c)
            nn = n0
            if lc > real(0.0):
                nn = c / lc
            return F + wp.outer(nn - n0, n0)

    # ------------------------------------------------------------------ deformation and stress
    @wp.kernel(module=module, cuda_max_registers=max_registers)
    def deformation(
        X: wp.array(dtype=vec3),
        u: wp.array(dtype=wp.vec3d),
        v: wp.array(dtype=vec3),
        vol: wp.array(dtype=real),
        counts: wp.array(dtype=wp.int32),
        pairs: wp.array2d(dtype=wp.int32),
        group: wp.array(dtype=wp.int32),
        lo: vec3,
        inv_cell: real,
        dims: wp.vec3i,
        cell_start: wp.array(dtype=wp.int32),
        cell_end: wp.array(dtype=wp.int32),
        radius: real,
        Minv: wp.array(dtype=mat33),
        null_dir: wp.array(dtype=vec3),
        H0: wp.array(dtype=mat33),
        is_total: wp.array(dtype=wp.int32),
        mat_id: wp.array(dtype=wp.int32),
        mat: wp.array2d(dtype=real),
        h: real,
        ctrl: wp.array(dtype=wp.float64),
        rho_min_ratio: real,
        rho_max_ratio: real,
        cond: wp.array(dtype=wp.int32),
        # state updated in place
        rho: wp.array(dtype=real),
        drho: wp.array(dtype=real),
        s: wp.array(dtype=vec6),
        p: wp.array(dtype=real),
        e: wp.array(dtype=real),
        eps_p: wp.array(dtype=real),
        w_p: wp.array(dtype=real),
        s_u: wp.array(dtype=vec6),
        hg_alpha: real,
        hg_kappa: wp.array(dtype=real),
        e_hg: wp.array(dtype=real),
        # outputs
        c: wp.array(dtype=real),
        H: wp.array(dtype=mat33),
        Q: wp.array(dtype=mat33),
        hg_C: wp.array(dtype=mat33),
        hg_q: wp.array(dtype=vec3),
        f_av: wp.array(dtype=real),
        istate: wp.array(dtype=wp.int32),
        trip_ids: wp.array(dtype=wp.int32),
    ):
        """F = I + H and its rate from the pair list, then the stress of particle i at the end of the step, and the
        per-particle parts of the hourglass force."""
        if cond[0] == 0:
            return
        i = wp.tid()
        if not total(is_total, i):
            return
        dt = real(ctrl[CTRL.DT])
        Xi = X[i]
        r2max = radius * radius  # as count_pairs squares it: the grid keeps the pairs the list holds
        ui = u[i]
        vi = v[i]
        Gu = mat33()
        Gv = mat33()
        Au = mat33()  # hourglass sums: sum w du (x) d, sum w d (x) d, sum w du, sum w d, sum V g (w = V_j W / R^2)
        Sd = mat33()
        au = vec3()
        ad = vec3()
        sg = vec3()
        hc = pass_home(Xi, lo, inv_cell, dims)
        for sw in range(sweeps):
            cell = pass_cell(hc, sw, dims)
            k0, k1, jn, Xn = row_start(i, cell, counts, cell_start, cell_end, pairs, X)
            for k in range(k0, k1):
                j, Xj, jn, Xn = row_step(pairs, X, k, k1, i, jn, Xn)
                if wp.static(grid):
                    if not accept(i, j, Xi, X, group, r2max):
                        continue
                    Xj = X[j]
                d = Xj - Xi
                R = wp.length(d)
                g = d * (-dWdr(R, h) / R * vol[j])
                du = vec3(u[j] - ui)  # in float64, then rounded: the difference keeps its digits
                Gu += wp.outer(du, g)
                Gv += wp.outer(v[j] - vi, g)
                if wp.static(hourglass):
                    wgt = vol[j] * W(R, h) / (R * R)
                    Au += wgt * wp.outer(du, d)
                    Sd += wgt * wp.outer(d, d)
                    au += wgt * du
                    ad += wgt * d
                    sg += g
        Mi = Minv[i]
        Hr = Gu * Mi
        Fd = Gv * Mi
        I3 = wp.identity(3, dtype=real)
        n0 = null_dir[i]
        if wp.length_sq(n0) > real(0.0):
            # a missing direction: complete F at the step's end and start, and take the rate from both
            Fn = complete(I3 + Hr, n0)
            if dt > real(0.0):
                Fo = complete(I3 + Hr - dt * Fd, n0)
                Fd = (Fn - Fo) / dt
            Hr = Fn - I3
        H[i] = Hr
        k = mat_id[i]
        if wp.static(hourglass):
            # the springs' stiffness k = alpha E, or alpha times the tangent modulus E H / (E + H) once the particle
            # has yielded (at least HG_PLASTIC_FLOOR E): plastic flow is not affine on the particle scale, and
            # springs of the elastic stiffness would hold it back (the copper Taylor bar's foot 30 % too narrow)
            Ek = mat[k, M.YOUNG]
            kap = hg_alpha * Ek
            if wp.static(plasticity):
                if eps_p[i] > real(0.0):
                    Hk = mat[k, M.HARDENING]
                    kap = hg_alpha * wp.max(Ek * Hk / (Ek + Hk), real(hg_floor) * Ek)
                k_old = hg_kappa[i]
                if kap < k_old:
                    # softer springs hold less energy at the same error: the difference becomes heat
                    e[i] = e[i] + e_hg[i] * (real(1.0) - kap / k_old)
                    e_hg[i] = e_hg[i] * (kap / k_old)
            hg_kappa[i] = kap
            # eps_ij = du - H_i d summed with the weights, B_i and b_i, without forming eps_ij pair by pair
            Bh = Au - Hr * Sd
            bh = au - Hr * ad
            hg_q[i] = kap * (bh - Bh * (Mi * sg))
            Ch = (kap * vol[i]) * (Bh * Mi)
        # the deformation from the material's original configuration: F = (I + Hr)(I + H0)
        Ht = Hr
        Fdt = Fd
        if wp.static(ref_update):
            h0 = H0[i]
            Ht = h0 + Hr * (I3 + h0)
            Fdt = Fd * (I3 + h0)
        Jm1 = fs.det_minus_one(Ht)
        J = real(1.0) + Jm1
        F = I3 + Ht
        # rate of deformation at mid-step, D = sym(Fdot F_mid^-1)
        Lm = Fdt * wp.inverse(F - real(0.5) * dt * Fdt)
        D = real(0.5) * (Lm + wp.transpose(Lm))
        trD = wp.trace(D)
        rho0 = mat[k, M.RHO0]
        Gmod = mat[k, M.SHEAR]
        delta_new = -Jm1 / J  # rho / rho0 - 1
        rho_old = rho[i]
        rho_new = rho0 / J
        rho_mid = real(0.5) * (rho_old + rho_new)
        s_old = s[i]
        p_old = p[i]
        code = int(mat[k, M.ELASTICITY])
        s_new = vec6()
        p_new = real(0.0)
        e_new = e[i]
        c2 = real(0.0)
        eos_pressure = True
        if wp.static(has_hypo):
            if wp.static(single) or code == M.HYPOELASTIC:
                # Hooke's rate in the unrotated frame of the polar decomposition F = R U (of F relative to the
                # current reference: a new reference takes the stress over in the current frame); the rate is
                # unrotated with R at mid-step (second order), the stress rotated back with R at the step's end
                Rh = fs.polar_rotation(I3 + Hr - real(0.5) * dt * Fd)
                Du = wp.transpose(Rh) * D * Rh
                Rm = fs.polar_rotation(I3 + Hr)
                su = s_u[i] + t.mat_to_sym(real(2.0) * Gmod * dt * fs.dev(Du))
                if wp.static(plasticity):
                    sy, Hh = mf.flow_stress(mat, k, eps_p[i], w_p[i], t.mat_to_sym(D))
                    su, dep, wvol = mf.radial_return(su, Gmod, sy, Hh)
                    eps_p[i] = eps_p[i] + dep
                    w_p[i] = w_p[i] + wvol / rho_mid
                s_u[i] = su
                s_new = t.mat_to_sym(Rm * t.sym_to_mat(su) * wp.transpose(Rm))
                c2 = real(4.0) * Gmod / (real(3.0) * rho_new)
        if wp.static(has_nh):
            if wp.static(single) or code == M.NEO_HOOKEAN:
                s_new = mf.neo_hookean_deviator(Ht, J, Gmod)
                # incremental shear modulus G tr(b) / (3 J^(5/3)) for the wave speed
                trb = real(3.0) + real(2.0) * wp.trace(Ht) + wp.ddot(Ht, Ht)
                c2 = real(4.0) * Gmod * trb * wp.pow(J, real(-5.0) / real(3.0)) / (real(9.0) * rho_new)
        if wp.static(has_svk):
            if wp.static(single) or code == M.ST_VENANT_KIRCHHOFF:
                sig = mf.st_venant_kirchhoff_cauchy(Ht, J, Gmod, mat[k, M.K_REF])
                s_new = t.mat_to_sym(fs.dev(sig))
                p_new = -wp.trace(sig) / real(3.0)
                e_new = e[i] + dt / (real(2.0) * rho_mid) * (t.sym_ddot(s_old + s_new, t.mat_to_sym(D))
                                                             - (p_old + p_new) * trD)
                # longitudinal wave speed with the stiffening of C = F^T F (Gershgorin bound of its largest eigenvalue)
                C = wp.transpose(F) * F
                cmax = real(1.0)
                for a in range(3):
                    cmax = wp.max(cmax, wp.abs(C[a, 0]) + wp.abs(C[a, 1]) + wp.abs(C[a, 2]))
                c2 = (mat[k, M.K_REF] + real(4.0) / real(3.0) * Gmod) * cmax * cmax / rho0
                eos_pressure = False
        if eos_pressure:
            p_new, e_new, cb2 = mf.pressure_and_energy(mat, k, dt, rho_mid, rho_new, delta_new, s_old, s_new, p_old,
                                                       e[i], t.mat_to_sym(D), trD, mat[k, M.P_MIN])
            c2 = c2 + wp.max(cb2, real(0.0))
        rho[i] = rho_new
        drho[i] = rho0 * delta_new
        s[i] = s_new
        p[i] = p_new
        e[i] = e_new
        c[i] = wp.sqrt(c2)
        if wp.static(av_switch):
            f_av[i] = balsara(Lm, wp.sqrt(c2), h)  # the Balsara factor, L = Fdot F_mid^-1
        # first Piola-Kirchhoff stress of the current reference (F relative to it), times M^+ for the momentum sum
        Fr = I3 + Hr
        sigma = t.sym_to_mat(s_new) - I3 * p_new
        Qi = ((real(1.0) + fs.det_minus_one(Hr)) * sigma * wp.transpose(wp.inverse(Fr))) * Mi
        Q[i] = Qi
        if wp.static(hourglass):
            # what the momentum sum reads of i as a neighbour, V_i Q_i - C_i in one matrix (one matrix of loads a
            # pair instead of Q_i and C_i apart)
            hg_C[i] = vol[i] * Qi - Ch
        # watchdog
        ratio = real(1.0) + delta_new
        if not (wp.isfinite(p_new) and wp.isfinite(t.sym_ddot(s_new, s_new)) and wp.isfinite(e_new)):
            report(istate, trip_ids, TRIP.NONFINITE_STRESS, i)
        elif not (ratio >= rho_min_ratio and ratio <= rho_max_ratio):
            report(istate, trip_ids, TRIP.DENSITY_RATIO, i)

    # ------------------------------------------------------------------ momentum
    @wp.kernel(module=module, cuda_max_registers=max_registers)
    def momentum(
        X: wp.array(dtype=vec3),
        u: wp.array(dtype=wp.vec3d),
        v: wp.array(dtype=vec3),
        m: wp.array(dtype=real),
        vol: wp.array(dtype=real),
        counts: wp.array(dtype=wp.int32),
        pairs: wp.array2d(dtype=wp.int32),
        group: wp.array(dtype=wp.int32),
        lo: vec3,
        inv_cell: real,
        dims: wp.vec3i,
        cell_start: wp.array(dtype=wp.int32),
        cell_end: wp.array(dtype=wp.int32),
        radius: real,
        H: wp.array(dtype=mat33),
        Q: wp.array(dtype=mat33),
        hg_C: wp.array(dtype=mat33),
        hg_q: wp.array(dtype=vec3),
        hg_kappa: wp.array(dtype=real),
        is_total: wp.array(dtype=wp.int32),
        mat_id: wp.array(dtype=wp.int32),
        mat: wp.array2d(dtype=real),
        rho: wp.array(dtype=real),
        c: wp.array(dtype=real),
        f_av: wp.array(dtype=real),
        h: real,
        alpha: real,
        beta: real,
        eps: real,
        hg_alpha: real,
        stretch_max: real,
        cfl: real,
        cfl_force: real,
        cond: wp.array(dtype=wp.int32),
        # outputs
        a: wp.array(dtype=vec3),
        dedt_visc: wp.array(dtype=real),
        dt_cand: wp.array(dtype=real),
        e_hg: wp.array(dtype=real),
        istate: wp.array(dtype=wp.int32),
    ):
        """Acceleration of particle i [m/s^2], the viscous heating rate [W/kg], its stable step [s] and the
        hourglass energy it holds [J/kg]."""
        if cond[0] == 0:
            return
        i = wp.tid()
        if not total(is_total, i):
            return
        Xi = X[i]
        r2max = radius * radius  # as count_pairs squares it: the grid keeps the pairs the list holds
        ui = u[i]
        vi = v[i]
        Qi = Q[i]
        I3 = wp.identity(3, dtype=real)
        Hi = H[i]
        ki = mat_id[i]
        ri = rho[i]
        ci = c[i]
        f = vec3()  # force over the reference volume V_i [N/m^3]
        acc_v = vec3()  # acceleration of the viscosity [m/s^2]
        heat = real(0.0)
        ehg = real(0.0)
        whg = real(0.0)
        mu_max = real(0.0)
        stretched = int(0)
        hc = pass_home(Xi, lo, inv_cell, dims)
        for sw in range(sweeps):
            cell = pass_cell(hc, sw, dims)
            k0, k1, jn, Xn = row_start(i, cell, counts, cell_start, cell_end, pairs, X)
            for k in range(k0, k1):
                j, Xj, jn, Xn = row_step(pairs, X, k, k1, i, jn, Xn)
                if wp.static(grid):
                    if not accept(i, j, Xi, X, group, r2max):
                        continue
                    Xj = X[j]
                d = Xj - Xi
                R = wp.length(d)
                dwdr = dWdr(R, h)
                Vj = vol[j]
                g = d * (-dwdr / R)
                du = vec3(u[j] - ui)  # in float64, then rounded: the difference keeps its digits
                dx = d + du
                r = wp.length(dx)
                if wp.static(hourglass):
                    # V_j (Q_i + Q_j) g with the pair terms of -grad E_hg: j's error on the pair (dx - F_j d) and
                    # j's B_j M_j^+ g; hg_C[j] holds V_j Q_j - C_j (the deformation pass)
                    f += Vj * (Qi * g) + hg_C[j] * g
                    wgt = Vj * W(R, h) / (R * R)
                    kj = hg_kappa[j]
                    f += (kj * wgt) * (du - H[j] * d)
                    ei = du - Hi * d
                    ehg += wgt * wp.dot(ei, ei)
                    whg += wgt
                else:
                    f += Vj * ((Qi + Q[j]) * g)
                if wp.static(viscosity):
                    vij = vi - v[j]
                    vr = -wp.dot(vij, dx)  # < 0 on approach
                    if vr < real(0.0):
                        # Monaghan's term, Lu et al. eqs (19)-(22), along the current pair with the reference |W'|
                        fi = real(0.0)
                        fj = real(0.0)
                        if wp.static(av_switch):
                            fi = f_av[i]
                            fj = f_av[j]
                        Pi, mu = monaghan(vr, r * r, h, eps, alpha, beta, ci, c[j], ri, rho[j], fi, fj)
                        gw = dx * (-dwdr / r)  # grad_i W with the reference magnitude, current direction
                        mj = m[j]
                        acc_v -= mj * Pi * gw
                        heat += real(0.5) * mj * Pi * wp.dot(vij, gw)
                        mu_max = wp.max(mu_max, -mu)
                if wp.static(ref_update):
                    if r > (real(1.0) + stretch_max) * R:
                        stretched = 1
        Vi_m = vol[i] / m[i]
        if wp.static(hourglass):
            f += hg_q[i]
            e_hg[i] = real(0.5) * hg_kappa[i] * Vi_m * ehg
        acc = f * Vi_m + acc_v
        a[i] = acc
        dedt_visc[i] = heat
        if wp.static(ref_update):
            if stretched != 0:
                istate[ISTATE.REQUEST] = istate[ISTATE.REQUEST] | REQUEST.REFERENCE_UPDATE  # keep the list's bit
        # stable step: CFL on the wave speed over h, shortened where the material is compressed (J < 1)
        Jr = wp.min(mat[ki, M.RHO0] / ri, real(1.0))
        he = h
        if wp.static(dim == 2):
            he = h * wp.sqrt(Jr)
        else:
            he = h * wp.pow(Jr, real(1.0) / real(3.0))
        ce = ci
        if wp.static(hourglass):
            # the hourglass springs stiffen the fastest modes: c_e^2 = c^2 + 0.8 k h^2 sum_j V_j W/R^2 / rho (k the
            # springs' stiffness). A bound of max(c^2, 0.65 ...) suffices for free bodies but not next to clamps: a
            # clamped 2D strip with alpha = 3 gains 0.6 % of its energy in 5 periods at CFL 0.3 with it, 6e-5 with
            # this sum (docs/studies/total_lagrangian)
            ce = wp.sqrt(ci * ci + real(0.8) * hg_kappa[i] * whg * h * h / ri)
        dt_c = cfl * he / (ce + wp.length(vi) + mu_max)
        amag = wp.length(acc)
        if amag > real(0.0):
            dt_c = wp.min(dt_c, cfl_force * wp.sqrt(h / amag))
        dt_cand[i] = dt_c

    # ------------------------------------------------------------------ a new reference configuration
    @wp.kernel(module=module)
    def new_reference(is_total: wp.array(dtype=wp.int32), s: wp.array(dtype=vec6), H: wp.array(dtype=mat33),
                      # state updated in place
                      X: wp.array(dtype=vec3), u: wp.array(dtype=wp.vec3d), vol: wp.array(dtype=real),
                      H0: wp.array(dtype=mat33), s_u: wp.array(dtype=vec6), e: wp.array(dtype=real),
                      e_hg: wp.array(dtype=real)):
        """The current configuration becomes the reference: X += u, u = 0, V *= J of the relative F, H0 takes the
        deformation so far, and the unrotated stress becomes the current Cauchy stress (R = I from here on). The
        hourglass springs relax with the reference: their energy becomes heat (internal energy)."""
        i = wp.tid()
        if not total(is_total, i):
            return
        if wp.static(hourglass):
            e[i] = e[i] + e_hg[i]
            e_hg[i] = real(0.0)
        Hr = H[i]
        X[i] = X[i] + vec3(u[i])
        u[i] = wp.vec3d()
        vol[i] = vol[i] * (real(1.0) + fs.det_minus_one(Hr))
        h0 = H0[i]
        H0[i] = h0 + Hr * (wp.identity(3, dtype=real) + h0)
        if wp.static(has_hypo):
            s_u[i] = s[i]

    return SimpleNamespace(
        cell_keys=cell_keys,
        cell_bounds=cell_bounds,
        count_pairs=count_pairs,
        fill_pairs=fill_pairs,
        shape_matrix=shape_matrix,
        deformation=deformation,
        momentum=momentum,
        new_reference=new_reference,
    )
