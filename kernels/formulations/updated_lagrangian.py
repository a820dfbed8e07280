"""Updated-Lagrangian SPH for elastic-plastic solids and fluids (Libersky & Petschek; the equations of Lu et al.,
Lu et al.): neighbours and kernel gradients from the current positions, a hypoelastic Jaumann stress rate.

Stages (after the shared integrate of kernels/core.py and the hash-grid build):

  strain_rate    velocity gradient eq (9), density (continuity, or summation eq (12)), strain rate (13),
                 spin (14), Jaumann stress rate with Hooke's law, EOS, J2 radial return, energy
  momentum       eq (23) with Monaghan's artificial viscosity eqs (19)-(22), time-step candidates

In a scene that also has total-Lagrangian bodies (`cfg.mixed`), these kernels skip their particles, as centres
and as neighbours: those bodies carry their own force stage (kernels/formulations/total_lagrangian.py).

This file imports nothing but Warp and the standard library.
"""

from types import SimpleNamespace

import warp as wp

from .. import materials as M
from ..core import CTRL, TRIP
from ..smoothing import SUPPORT_FACTOR
from ..tensor import make_inverse_or_identity

__all__ = ["make_updated_lagrangian_kernels", "REGISTER_CAP"]

REGISTER_CAP = 64  # registers a thread of the pair passes (see make_updated_lagrangian_kernels)


def make_updated_lagrangian_kernels(cfg, core):
    """The updated-Lagrangian force stages for one scene, in the scene's module (`core` = kernels.core.make_core).

    `cfg` attributes read here: density ('continuity'|'summation'), plasticity, viscosity, artificial_stress,
    density_diffusion (bools), sph_form ('mass' | 'volume'), gradient_correction ('none' | 'shepard' |
    'kernel_gradient' | 'mls'), split_stress, mixed (particles of other kinds present: skip them), contact (skip
    pairs of different bond groups), av_switch (the Balsara factor on the artificial viscosity), neighbour_list
    (the pair loops read the rows of a Verlet list, nbr_cnt[i] pairs of particle i at nbr[k, i], instead of
    querying the grid).
    """
    module = core.module
    real = core.real
    dim = core.dim
    vec3, vec6, mat33 = core.vec3, core.vec6, core.mat33
    t, mf, W, dWdr, report = core.t, core.mf, core.W, core.dWdr, core.report
    balsara, monaghan = core.balsara, core.monaghan
    particle_at = core.particle_at

    summation = cfg.density == "summation"
    plasticity = bool(cfg.plasticity)
    failure = bool(getattr(cfg, "failure", False))
    viscosity = bool(cfg.viscosity)
    art_stress = bool(cfg.artificial_stress)
    dens_diff = bool(cfg.density_diffusion)
    correction = cfg.gradient_correction
    corr_shepard = correction == "shepard"
    corr_kgc = correction == "kernel_gradient"
    corr_mls = correction == "mls"
    corrected = correction != "none"
    volume_form = cfg.sph_form == "volume"
    split_stress = bool(cfg.split_stress)
    mixed = bool(cfg.mixed)
    separate = bool(cfg.contact)  # bodies of other bond groups meet by contact, not in these sums
    separate_heat = bool(cfg.separate_heat)
    gravity = bool(cfg.gravity)
    av_switch = bool(cfg.av_switch)
    use_list = bool(cfg.neighbour_list)  # the pairs from the Verlet list (kernels/neighbours.py), not the grid
    # the momentum pass reads what it needs of a neighbour (x, v, sigma/rho^2, m, rho, c, the Balsara factor) from
    # 16 values that pack_gather writes just before it instead of from seven arrays of vectors and scalars:
    # 2 (the default), one column a value (every load a scalar one, coalesced across a warp whose threads read
    # consecutive neighbours; 5-6 % faster steps on an H100); 1, one record a particle (one cache line a neighbour,
    # but each load spread over 16 lines: 1.6x slower); 0, the arrays (BENCHMARKS.md, "Packed neighbour values")
    packed = int(cfg.packed_gather)
    if packed not in (0, 1, 2):
        raise ValueError(f"packed_gather must be 0, 1 or 2, not {packed}")
    rec16 = wp.types.vector(16, dtype=real)
    # the list's pair loops load the next pair's index (1, the default), or its index and position (2), before the
    # current pair is computed, so that the streamed index load of iteration k + 1 need not wait for the end of
    # iteration k; 0 loads each index at the top of its own iteration. H200, 1e6: 1 makes the step 14 % shorter, 2
    # only 3 % (most likely its three more live registers under the cap; not checked with Nsight; BENCHMARKS.md,
    # "Prefetched pairs")
    prefetch = int(cfg.prefetch_pairs) if use_list else 0
    if prefetch not in (0, 1, 2):
        raise ValueError(f"prefetch_pairs must be 0, 1 or 2, not {prefetch}")

    @wp.func(module=module)
    def rv(q: rec16, cols: wp.array2d(dtype=real), j: int, k: int) -> real:
        """Value k of neighbour j's record: from the loaded record q, or from column k."""
        if wp.static(packed == 2):
            return cols[k, j]
        return q[k]

    @wp.func(module=module)
    def position(x: wp.array(dtype=vec3), cols: wp.array2d(dtype=real), j: int) -> vec3:
        """Particle j's position [m], from its columns where the pass reads them (the same bits as x[j])."""
        if wp.static(packed == 2):
            return vec3(cols[0, j], cols[1, j], cols[2, j])
        return x[j]

    @wp.func(module=module)
    def next_pair(nbr: wp.array2d(dtype=wp.int32), x: wp.array(dtype=vec3), cols: wp.array2d(dtype=real), i: int,
                  k: int, cnt: int, j_in: int, xj_in: vec3):
        """The index and (prefetch 2) position [m] of pair k of particle i's row, where k < cnt; else j_in,
        xj_in."""
        j = j_in
        xj = xj_in
        if k < cnt:
            j = nbr[k, i]
            if wp.static(prefetch == 2):
                xj = position(x, cols, j)
        return j, xj

    @wp.func(module=module)
    def row_start(nbr: wp.array2d(dtype=wp.int32), x: wp.array(dtype=vec3), cols: wp.array2d(dtype=real), i: int,
                  cnt: int):
        """Before particle i's row of cnt pairs: the first pair's index and position [m] where they are
        prefetched."""
        jn = int(0)
        xn = vec3()
        if wp.static(prefetch != 0):
            jn, xn = next_pair(nbr, x, cols, i, 0, cnt, jn, xn)
        return jn, xn

    @wp.func(module=module)
    def row_step(nbr: wp.array2d(dtype=wp.int32), x: wp.array(dtype=vec3), cols: wp.array2d(dtype=real), i: int,
                 k: int, cnt: int, jn: int, xn: vec3):
        """Pair k of particle i's row: its index, its position [m] where prefetched (2), and the next pair's (jn,
        xn carried from the step before)."""
        j = jn
        xj = xn
        jn_next = jn
        xn_next = xn
        if wp.static(prefetch != 0):
            jn_next, xn_next = next_pair(nbr, x, cols, i, k + 1, cnt, jn, xn)
        else:
            j = nbr[k, i]
        return j, xj, jn_next, xn_next
    support = SUPPORT_FACTOR

    # register cap of the two pair passes on CUDA: 64 (three 256-thread blocks an SM instead of two) made the step
    # 4-20 % faster on an H100 (BENCHMARKS.md), twice that in fp64, whose values take two registers each (64 made
    # the fp64 step 2.2x slower than 128, most likely by spilling); the corrected and artificial-stress passes,
    # which hold more per particle, keep the compiler's choice. cfg.max_registers > 0 overrides it
    cap = REGISTER_CAP * (2 if real == wp.float64 else 1)
    max_registers = int(cfg.max_registers) or (None if (corrected or art_stress) else cap)

    inverse_or_identity = make_inverse_or_identity(dim, real, module, 1.0e-6)

    @wp.func(module=module)
    def updated(is_total: wp.array(dtype=wp.int32), j: int) -> bool:
        """Particle j belongs to an updated-Lagrangian body (always, unless the scene mixes formulations)."""
        if wp.static(mixed):
            return is_total[j] == 0
        return True

    @wp.func(module=module)
    def sph_pair(is_total: wp.array(dtype=wp.int32), group: wp.array(dtype=wp.int32), gi: int, j: int) -> bool:
        """Particle j enters i's sums: an updated-Lagrangian particle of i's bond group (bodies of other groups meet
        by contact only)."""
        ok = updated(is_total, j)
        if wp.static(separate):
            ok = ok and group[j] == gi
        return ok

    # ------------------------------------------------------------------ constitutive update of one particle
    @wp.func(module=module)
    def constitutive_update(
        L: mat33,
        dt: real,
        rho_old: real,
        rho_new: real,
        delta_new: real,
        mat: wp.array2d(dtype=real),
        k: int,
        s_old: vec6,
        p_old: real,
        e_old: real,
        ep_old: real,
        wp_old: real,
        dmg_old: real,
    ):
        """Stress, pressure, internal energy and plastic strain after a step dt [s] with velocity gradient L [1/s];
        densities [kg/m^3] before and after, and delta_new = rho_new / rho0 - 1; wp_old the specific plastic work
        [J/kg] (the Johnson-Cook flow stress softens with the heat it makes); dmg_old the Johnson-Cook damage [-]
        (a failed particle, damage >= 1, keeps no deviatoric stress and no tension).

        Returns (s [Pa], p [Pa], e [J/kg], eps_p [-], plastic work increment [J/kg], sound speed [m/s], damage)."""
        Gmod = mat[k, M.SHEAR]
        # Lu et al. eqs (13), (14): strain rate and spin
        D = real(0.5) * (L + wp.transpose(L))
        Om = real(0.5) * (L - wp.transpose(L))
        trD = wp.trace(D)
        so = t.sym_to_mat(s_old)
        # Jaumann rate of the deviatoric stress with Hooke's law: ds/dt = 2G D' + Om s - s Om
        Ddev = D - wp.identity(3, dtype=real) * (trD / real(3.0))
        s_dot = real(2.0) * Gmod * Ddev + Om * so - so * Om
        s_new = t.mat_to_sym(so + dt * s_dot)
        rho_mid = real(0.5) * (rho_old + rho_new)
        ep_new = ep_old
        dwp = real(0.0)
        dmg = dmg_old
        if wp.static(plasticity):
            # J2 radial return, Lu et al. section 2.1.3 in 3D incremental form
            sy, Hh = mf.flow_stress(mat, k, ep_old, wp_old, t.mat_to_sym(D))
            s_new, dep, wvol = mf.radial_return(s_new, Gmod, sy, Hh)
            ep_new = ep_old + dep
            dwp = wvol / rho_mid
            if wp.static(failure):
                if dmg_old < real(1.0):
                    dmg = dmg_old + mf.damage_increment(mat, k, dep, p_old, t.von_mises(s_new), wp_old, t.mat_to_sym(D))
        if wp.static(failure):
            if dmg >= real(1.0):
                s_new = vec6()  # also without plasticity: a particle torn by spall = "fail" regrows no shear stress
        # internal energy de/dt = sigma : D / rho with sigma at mid-step; p = A + B e solved in closed form
        p_floor = mat[k, M.P_MIN]
        if wp.static(failure):
            if dmg >= real(1.0):
                p_floor = wp.max(p_floor, real(0.0))  # a failed particle holds no tension
        p_new, e_new, cb2 = mf.pressure_and_energy(mat, k, dt, rho_mid, rho_new, delta_new, s_old, s_new, p_old, e_old,
                                                   t.mat_to_sym(D), trD, p_floor)
        if wp.static(failure):
            if dmg < real(1.0) and mat[k, M.SPALL] > real(0.5) and p_new <= mat[k, M.P_MIN]:
                # spall = "fail": the pressure reached the cutoff, the material has torn (tensile failure, the
                # spall model 3 of LS-DYNA's Johnson-Cook material): from here the particle is debris as above
                dmg = real(1.0)
                s_new = vec6()
                # the step's energy with the stress it returns: no shear, no tension
                p_new, e_new, cb2 = mf.pressure_and_energy(mat, k, dt, rho_mid, rho_new, delta_new, s_old, s_new,
                                                           p_old, e_old, t.mat_to_sym(D), trD,
                                                           wp.max(p_floor, real(0.0)))
        c_new = wp.sqrt(wp.max(cb2, real(0.0)) + real(4.0) * Gmod / (real(3.0) * rho_new))
        return s_new, p_new, e_new, ep_new, dwp, c_new, dmg

    @wp.kernel(module=module)
    def material_point(
        L_path: wp.array(dtype=mat33),
        dt: real,
        mat: wp.array2d(dtype=real),
        k: int,
        rho_start: real,
        # outputs, one row per step
        s_out: wp.array(dtype=vec6),
        p_out: wp.array(dtype=real),
        rho_out: wp.array(dtype=real),
        ep_out: wp.array(dtype=real),
        wp_out: wp.array(dtype=real),
        dmg_out: wp.array(dtype=real),
    ):
        """Drive one material point through prescribed velocity gradients L_path[n] [1/s], each for dt [s],
        with exactly the update the solver applies per particle (density by continuity)."""
        rho = rho_start
        rho0 = mat[k, M.RHO0]
        drho = rho_start - rho0
        s = vec6()
        p = real(0.0)
        e = real(0.0)
        ep = real(0.0)
        w = real(0.0)
        dmg = real(0.0)
        for n in range(L_path.shape[0]):
            L = L_path[n]
            drho = drho - rho * dt * wp.trace(L)
            rho_new = rho0 + drho
            s, p, e, ep, dw, c, dmg = constitutive_update(L, dt, rho, rho_new, drho / rho0, mat, k, s, p, e, ep, w, dmg)
            rho = rho_new
            w = w + dw
            s_out[n] = s
            p_out[n] = p
            rho_out[n] = rho
            ep_out[n] = ep
            wp_out[n] = w
            dmg_out[n] = dmg

    @wp.func(module=module)
    def finish_particle(
        i: int,
        L: mat33,
        dt: real,
        rho_old: real,
        rho_new: real,
        drho_new: real,
        mat_id: wp.array(dtype=wp.int32),
        mat: wp.array2d(dtype=real),
        rho_min_ratio: real,
        rho_max_ratio: real,
        as_eps: real,
        rho: wp.array(dtype=real),
        drho: wp.array(dtype=real),
        s: wp.array(dtype=vec6),
        p: wp.array(dtype=real),
        e: wp.array(dtype=real),
        eps_p: wp.array(dtype=real),
        w_p: wp.array(dtype=real),
        damage: wp.array(dtype=real),
        c: wp.array(dtype=real),
        R_as: wp.array(dtype=vec6),
        h: real,
        f_av: wp.array(dtype=real),
        istate: wp.array(dtype=wp.int32),
        trip_ids: wp.array(dtype=wp.int32),
    ):
        """Constitutive update of particle i for velocity gradient L [1/s] over dt [s], artificial stress tensor,
        watchdog checks (shared by the fused and the split strain-rate stage)."""
        k = mat_id[i]
        rho0 = mat[k, M.RHO0]
        if wp.static(failure):
            if damage[i] >= real(1.0) and drho_new < real(0.0):
                # a failed particle is a fragment: in tension the void opens between particles, the fragment
                # itself keeps its reference density (its volume m / rho must not grow into its neighbours' sums)
                drho_new = real(0.0)
                rho_new = rho0
        s_new, p_new, e_new, ep_new, dwp, c_new, dmg = constitutive_update(
            L, dt, rho_old, rho_new, drho_new / rho0, mat, k, s[i], p[i], e[i], eps_p[i], w_p[i], damage[i]
        )
        rho[i] = rho_new
        drho[i] = drho_new
        s[i] = s_new
        p[i] = p_new
        e[i] = e_new
        c[i] = c_new
        if wp.static(av_switch):
            f_av[i] = balsara(L, c_new, h)  # the Balsara factor with c after this update
        if wp.static(plasticity):
            eps_p[i] = ep_new
            w_p[i] = w_p[i] + dwp
        if wp.static(failure):
            damage[i] = dmg
        if wp.static(art_stress):
            # Gray, Monaghan & Swift (2001): in the principal frame R_a = -eps sigma_a / rho^2 where sigma_a > 0
            sig = t.sym_to_mat(s_new) - wp.identity(3, dtype=real) * p_new
            Q, lam = wp.eig3(sig)
            rdiag = vec3()
            for a in range(3):
                if lam[a] > real(0.0):
                    rdiag[a] = -as_eps * lam[a] / (rho_new * rho_new)
            R_as[i] = t.mat_to_sym(Q * wp.diag(rdiag) * wp.transpose(Q))
        # watchdog
        ratio = real(1.0) + drho_new / rho0
        if not (wp.isfinite(p_new) and wp.isfinite(t.sym_ddot(s_new, s_new)) and wp.isfinite(e_new)):
            report(istate, trip_ids, TRIP.NONFINITE_STRESS, i)
        elif not (ratio >= rho_min_ratio and ratio <= rho_max_ratio):
            report(istate, trip_ids, TRIP.DENSITY_RATIO, i)


    # ------------------------------------------------------------------ strain rate and stress update
    @wp.func(module=module)
    def strain_pair(
        i: int,
        j: int,
        xj_pre: vec3,
        gi: int,
        xi: vec3,
        vi: vec3,
        rpi: real,
        mat_i: int,
        rho0_self: real,
        h: real,
        R2: real,
        x: wp.array(dtype=vec3),
        v: wp.array(dtype=vec3),
        m: wp.array(dtype=real),
        rho_prev: wp.array(dtype=real),
        mat_id: wp.array(dtype=wp.int32),
        mat: wp.array2d(dtype=real),
        is_total: wp.array(dtype=wp.int32),
        group: wp.array(dtype=wp.int32),
        gvec: vec3,
        cols: wp.array2d(dtype=real),
        G_in: mat33,
        N_in: mat33,
        shep_in: real,
        rsum_in: real,
        diff_in: real,
    ):
        """Particle j's share of particle i's strain-rate sums (velocity gradient, its correction moments, the
        summation density, the delta-SPH diffusion), if j is an SPH neighbour of i within the support radius
        (R2 = (2h)^2 [m^2]); xj_pre is j's position [m] where the loop prefetched it (prefetch 2). Returns the
        sums (G, N, shep, rsum, diff) with it added."""
        G = G_in
        N = N_in
        shep = shep_in
        rsum = rsum_in
        diff = diff_in
        if j != i and sph_pair(is_total, group, gi, j):
            xj = xj_pre
            if wp.static(prefetch != 2):
                xj = position(x, cols, j)
            d = xi - xj
            r2 = wp.dot(d, d)
            if r2 < R2 and r2 > real(0.0):
                r = wp.sqrt(r2)
                dw_r = dWdr(r, h) / r
                gw = d * dw_r
                vj = vec3()
                mj = real(0.0)
                if wp.static(packed == 2):
                    vj = vec3(cols[3, j], cols[4, j], cols[5, j])
                    mj = cols[12, j]
                else:
                    vj = v[j]
                    mj = m[j]
                if wp.static(corrected):
                    Vj = mj / rho_prev[j]
                    if wp.static(corr_mls):
                        # first-order moving least squares: L = [sum V W dv (x) x_ji] [sum V W x_ji (x) x_ji]^-1
                        wv = Vj * W(r, h) / (h * h)  # scaled by 1/h^2 so that N is O(1) (the ratio is unchanged)
                        G += wv * wp.outer(vj - vi, -d)
                        N += wv * wp.outer(-d, -d)
                    else:
                        G += Vj * wp.outer(vj - vi, gw)
                        if wp.static(corr_kgc):
                            N += Vj * wp.outer(-d, gw)  # sum_j V_j (x_j - x_i) (x) grad_i W_ij
                    shep += Vj * W(r, h)
                elif wp.static(volume_form):
                    # volume-weighted velocity gradient: sum_j V_j (v_j - v_i) (x) grad_i W_ij (V at the step's
                    # start; rho itself is being updated in this pass)
                    G += mj / rho_prev[j] * wp.outer(vj - vi, gw)
                else:
                    G += mj * wp.outer(vj - vi, gw)
                if wp.static(summation):
                    rsum += mj * W(r, h)
                if wp.static(dens_diff):
                    # delta-SPH (Molteni & Colagrossi 2009): psi_ij . grad_i W_ij V_j with
                    # psi_ij = 2 (rho_j - rho_i) (x_j - x_i) / (r^2 + 0.01 h^2); between particles of one
                    # material only (densities of different materials are not comparable). Under gravity the
                    # hydrostatic part of rho_j - rho_i is not diffused (Fourtakas et al. 2019, eq. 12,
                    # linearised: rho_j^H - rho_i^H = rho0^2 g . (x_j - x_i) / K), else the term would
                    # flatten the hydrostatic density and lower the pressure at depth
                    if mat_id[j] == mat_i:
                        rpj = rho_prev[j]
                        dr = rpj - rpi
                        if wp.static(gravity):
                            dr = dr - rho0_self * rho0_self * wp.dot(gvec, -d) / mat[mat_i, M.K_REF]
                        diff += real(-2.0) * dr * r2 * dw_r / (r2 + real(0.01) * h * h) * mj / rpj
        return G, N, shep, rsum, diff

    @wp.func(module=module)
    def packed_stress(i: int, rho: wp.array(dtype=real), s: wp.array(dtype=vec6), p: wp.array(dtype=real),
                      f_av: wp.array(dtype=real)):
        """Particle i's rho [kg/m^3], sigma / rho^2 (symmetric, [m^5/(kg s^2)]) and Balsara factor, as the packed
        gathers hold them, with the arithmetic of the unpacked momentum pass (the same bits)."""
        ri = rho[i]
        S = t.mat_to_sym((t.sym_to_mat(s[i]) - wp.identity(3, dtype=real) * p[i]) / (ri * ri))
        fa = real(0.0)
        if wp.static(av_switch):
            fa = f_av[i]
        return ri, S, fa

    @wp.func(module=module)
    def pack_stress(i: int, rho: wp.array(dtype=real), s: wp.array(dtype=vec6), p: wp.array(dtype=real),
                    c: wp.array(dtype=real), f_av: wp.array(dtype=real), cols: wp.array2d(dtype=real)):
        """Columns 6-11 and 13-15 of particle i (packed_gather = 2): sigma / rho^2, rho, c [m/s] and the Balsara
        factor (`packed_stress`), from the state's arrays, which the momentum pass reads of its neighbours."""
        ri, S, fa = packed_stress(i, rho, s, p, f_av)
        for k in range(6):
            cols[6 + k, i] = S[k]
        cols[13, i] = ri
        cols[14, i] = c[i]
        cols[15, i] = fa

    @wp.kernel(module=module, cuda_max_registers=max_registers)
    def strain_rate(
        grid: wp.uint64,
        order: wp.array(dtype=wp.int32),
        nbr_cnt: wp.array(dtype=wp.int32),
        nbr: wp.array2d(dtype=wp.int32),
        x: wp.array(dtype=vec3),
        v: wp.array(dtype=vec3),
        m: wp.array(dtype=real),
        mat_id: wp.array(dtype=wp.int32),
        mat: wp.array2d(dtype=real),
        h: real,
        ctrl: wp.array(dtype=wp.float64),
        rho_min_ratio: real,
        rho_max_ratio: real,
        rho_prev: wp.array(dtype=real),
        is_total: wp.array(dtype=wp.int32),
        group: wp.array(dtype=wp.int32),
        dd_delta: real,
        gvec: vec3,
        as_eps: real,
        # state updated in place
        rho: wp.array(dtype=real),
        drho: wp.array(dtype=real),
        s: wp.array(dtype=vec6),
        p: wp.array(dtype=real),
        e: wp.array(dtype=real),
        eps_p: wp.array(dtype=real),
        w_p: wp.array(dtype=real),
        damage: wp.array(dtype=real),
        # outputs
        c: wp.array(dtype=real),
        R_as: wp.array(dtype=vec6),
        corr_m: wp.array(dtype=mat33),
        corr_s: wp.array(dtype=real),
        L_out: wp.array(dtype=mat33),
        rho_old_out: wp.array(dtype=real),
        f_av: wp.array(dtype=real),
        istate: wp.array(dtype=wp.int32),
        trip_ids: wp.array(dtype=wp.int32),
        cond: wp.array(dtype=wp.int32),
        cols: wp.array2d(dtype=real),
    ):
        if cond[0] == 0:
            return
        i = particle_at(grid, order, wp.tid())
        if not updated(is_total, i):
            return
        gi = int(0)
        if wp.static(separate):
            gi = group[i]
        dt = real(ctrl[CTRL.DT])
        xi = x[i]
        vi = v[i]
        R = real(support) * h
        R2 = R * R
        # Lu et al. eq (9): (dv/dx)_i = 1/rho_i sum_j m_j (v_j - v_i) (x) grad_i W_ij
        G = mat33()
        rsum = m[i] * W(real(0.0), h)
        diff = real(0.0)
        rpi = real(0.0)
        mat_i = int(0)
        rho0_self = real(0.0)
        N = mat33()  # kernel-gradient (Randles-Libersky) or MLS moment matrix
        shep = real(0.0)
        if wp.static(dens_diff or corrected or volume_form):
            rpi = rho_prev[i]
        if wp.static(dens_diff):
            mat_i = mat_id[i]
            rho0_self = mat[mat_i, M.RHO0]
        if wp.static(corrected):
            shep = m[i] / rpi * W(real(0.0), h)  # Shepard sum, self included
        if wp.static(use_list):
            cnt = nbr_cnt[i]
            jn, xn = row_start(nbr, x, cols, i, cnt)
            for kk in range(cnt):
                j, xj, jn, xn = row_step(nbr, x, cols, i, kk, cnt, jn, xn)
                G, N, shep, rsum, diff = strain_pair(i, j, xj, gi, xi, vi, rpi, mat_i, rho0_self, h, R2, x, v, m,
                                                     rho_prev, mat_id, mat, is_total, group, gvec, cols, G, N, shep,
                                                     rsum, diff)
        else:
            for j in wp.hash_grid_query(grid, xi, R):
                G, N, shep, rsum, diff = strain_pair(i, j, vec3(), gi, xi, vi, rpi, mat_i, rho0_self, h, R2, x, v, m,
                                                     rho_prev, mat_id, mat, is_total, group, gvec, cols, G, N, shep,
                                                     rsum, diff)
        rho_old = rho[i]
        drho_old = drho[i]
        rho0_i = mat[mat_id[i], M.RHO0]
        if wp.static(corrected):
            # corrected velocity gradient (issue 3): exact for linear velocity fields at every particle
            if wp.static(corr_shepard):
                L = G / shep
                corr_s[i] = shep
            else:
                Ninv = inverse_or_identity(N)
                L = G * Ninv
                if wp.static(corr_kgc):
                    corr_m[i] = Ninv
        elif wp.static(volume_form):
            L = G
        elif wp.static(summation):
            L = G / rsum
        else:
            L = G / rho_old  # Lu et al. eq (9)
        if wp.static(summation):
            rho_new = rsum  # Lu et al. eq (12)
            drho_new = rsum - rho0_i
        else:
            # continuity, drho/dt = -rho div v, integrated on rho - rho0 so that fp32 keeps small compressions
            drho_new = drho_old - rho_old * dt * wp.trace(L)
            if wp.static(dens_diff):
                drho_new += dt * dd_delta * h * c[i] * diff
            rho_new = rho0_i + drho_new
        if wp.static(split_stress):
            # the constitutive update runs in its own per-particle pass (fewer registers in this gather loop)
            L_out[i] = L
            rho_old_out[i] = rho_old
            rho[i] = rho_new
            drho[i] = drho_new
        else:
            finish_particle(i, L, dt, rho_old, rho_new, drho_new, mat_id, mat, rho_min_ratio, rho_max_ratio, as_eps,
                            rho, drho, s, p, e, eps_p, w_p, damage, c, R_as, h, f_av, istate, trip_ids)
            if wp.static(packed == 2):
                # the momentum pass's columns of particle i, written by the thread that has just updated its
                # stress (no pass of their own); this pass reads only columns 0-5 and 12 of its neighbours
                pack_stress(i, rho, s, p, c, f_av, cols)

    @wp.kernel(module=module)
    def stress_update(
        L_out: wp.array(dtype=mat33),
        rho_old_out: wp.array(dtype=real),
        mat_id: wp.array(dtype=wp.int32),
        mat: wp.array2d(dtype=real),
        ctrl: wp.array(dtype=wp.float64),
        rho_min_ratio: real,
        rho_max_ratio: real,
        as_eps: real,
        h: real,
        is_total: wp.array(dtype=wp.int32),
        cond: wp.array(dtype=wp.int32),
        # state updated in place
        rho: wp.array(dtype=real),
        drho: wp.array(dtype=real),
        s: wp.array(dtype=vec6),
        p: wp.array(dtype=real),
        e: wp.array(dtype=real),
        eps_p: wp.array(dtype=real),
        w_p: wp.array(dtype=real),
        damage: wp.array(dtype=real),
        # outputs
        c: wp.array(dtype=real),
        R_as: wp.array(dtype=vec6),
        f_av: wp.array(dtype=real),
        istate: wp.array(dtype=wp.int32),
        trip_ids: wp.array(dtype=wp.int32),
    ):
        """Split mode: the constitutive update after the strain-rate gather."""
        if cond[0] == 0:
            return
        i = wp.tid()
        if not updated(is_total, i):
            return
        finish_particle(i, L_out[i], real(ctrl[CTRL.DT]), rho_old_out[i], rho[i], drho[i], mat_id, mat,
                        rho_min_ratio, rho_max_ratio, as_eps, rho, drho, s, p, e, eps_p, w_p, damage, c, R_as, h, f_av,
                        istate, trip_ids)

    # ------------------------------------------------------------------ momentum
    @wp.func(module=module)
    def momentum_pair(
        i: int,
        j: int,
        xj_pre: vec3,
        gi: int,
        xi: vec3,
        vi: vec3,
        ri: real,
        ci: real,
        Si: mat33,
        Ri: mat33,
        inv_wdp: real,
        Ci: mat33,
        si_inv: real,
        fi: real,
        h: real,
        R2: real,
        alpha: real,
        beta: real,
        eps: real,
        as_n: real,
        x: wp.array(dtype=vec3),
        v: wp.array(dtype=vec3),
        m: wp.array(dtype=real),
        rho: wp.array(dtype=real),
        s: wp.array(dtype=vec6),
        p: wp.array(dtype=real),
        c: wp.array(dtype=real),
        R_as: wp.array(dtype=vec6),
        corr_m: wp.array(dtype=mat33),
        corr_s: wp.array(dtype=real),
        v_pred: wp.array(dtype=vec3),
        is_total: wp.array(dtype=wp.int32),
        group: wp.array(dtype=wp.int32),
        f_av: wp.array(dtype=real),
        rec: wp.array(dtype=rec16),
        cols: wp.array2d(dtype=real),
        acc_in: vec3,
        heat_in: real,
        work_in: real,
        mu_max_in: real,
    ):
        """Particle j's share of particle i's acceleration [m/s^2] (stress divergence, artificial viscosity and
        stress), viscous heating and artificial-stress work [W/kg] and largest approach rate mu [m/s], if j is an
        SPH neighbour of i within the support radius (R2 = (2h)^2 [m^2]); Si = sigma_i / rho_i^2; xj_pre is j's
        position [m] where the loop prefetched it (prefetch 2). Returns the sums (acc, heat, work, mu_max) with it
        added."""
        acc = acc_in
        heat = heat_in
        work = work_in
        mu_max = mu_max_in
        if j != i and sph_pair(is_total, group, gi, j):
            q = rec16()
            if wp.static(packed == 1):
                q = rec[j]
            if wp.static(prefetch == 2):
                d = xi - xj_pre
            elif wp.static(packed != 0):
                d = xi - vec3(rv(q, cols, j, 0), rv(q, cols, j, 1), rv(q, cols, j, 2))
            else:
                d = xi - x[j]
            r2 = wp.dot(d, d)
            if r2 < R2 and r2 > real(0.0):
                r = wp.sqrt(r2)
                gw = d * (dWdr(r, h) / r)
                # corrected gradients symmetrised over the pair so that momentum stays conserved
                if wp.static(corr_kgc):
                    gw = real(0.5) * ((Ci + corr_m[j]) * gw)
                if wp.static(corr_shepard):
                    gw = real(0.5) * (si_inv + real(1.0) / corr_s[j]) * gw
                rj = real(0.0)
                mj = real(0.0)
                Sj = mat33()
                if wp.static(packed != 0):
                    mj = rv(q, cols, j, 12)
                    rj = rv(q, cols, j, 13)
                    Sj = t.sym_to_mat(vec6(rv(q, cols, j, 6), rv(q, cols, j, 7), rv(q, cols, j, 8), rv(q, cols, j, 9),
                                           rv(q, cols, j, 10), rv(q, cols, j, 11)))
                else:
                    rj = rho[j]
                    mj = m[j]
                    Sj = (t.sym_to_mat(s[j]) - wp.identity(3, dtype=real) * p[j]) / (rj * rj)
                if wp.static(volume_form):
                    # a_i = sum_j m_j (sigma_i + sigma_j)/(rho_i rho_j) . grad_i W_ij: the pair force
                    # V_i V_j (sigma_i + sigma_j) grad W vanishes in sum for a uniform stress whatever the
                    # densities (Si, Sj hold sigma/rho^2); paired with the volume-weighted velocity gradient it
                    # conserves momentum and energy like eq (23) with eq (9)
                    acc += mj * ((Si * (ri / rj) + Sj * (rj / ri)) * gw)
                else:
                    # Lu et al. eq (23): a_i = sum_j m_j (sigma_i/rho_i^2 + sigma_j/rho_j^2 - Pi_ij I) . grad_i W_ij
                    acc += mj * ((Si + Sj) * gw)
                if wp.static(viscosity):
                    vij = vec3()
                    if wp.static(packed != 0):
                        vij = vi - vec3(rv(q, cols, j, 3), rv(q, cols, j, 4), rv(q, cols, j, 5))
                    else:
                        vij = vi - v[j]
                    vr = wp.dot(vij, d)
                    if vr < real(0.0):
                        # Lu et al. eqs (19)-(22), Monaghan's form (Pi_ij >= 0 on approach)
                        fj = real(0.0)
                        cj = real(0.0)
                        if wp.static(packed != 0):
                            cj = rv(q, cols, j, 14)
                            if wp.static(av_switch):
                                fj = rv(q, cols, j, 15)
                        else:
                            cj = c[j]
                            if wp.static(av_switch):
                                fj = f_av[j]
                        Pi, mu = monaghan(vr, r2, h, eps, alpha, beta, ci, cj, ri, rj, fi, fj)
                        acc -= mj * Pi * gw
                        heat += real(0.5) * mj * Pi * wp.dot(vij, gw)
                        mu_max = wp.max(mu_max, -mu)
                if wp.static(art_stress):
                    # artificial stress term (R_i + R_j) f_ij^n . grad_i W_ij, f_ij = W(r_ij) / W(dp)
                    fn = wp.pow(W(r, h) * inv_wdp, as_n)
                    F = fn * ((Ri + t.sym_to_mat(R_as[j])) * gw)
                    acc += mj * F
                    # its work, so that kinetic + internal energy stays conserved; with the velocities
                    # predicted at this step's time (v^n), since F acts over the kick centred on t^n
                    work -= real(0.5) * mj * wp.dot(v_pred[i] - v_pred[j], F)
        return acc, heat, work, mu_max

    @wp.kernel(module=module)
    def pack_kinematics(
        x: wp.array(dtype=vec3),
        v: wp.array(dtype=vec3),
        m: wp.array(dtype=real),
        cond: wp.array(dtype=wp.int32),
        cols: wp.array2d(dtype=real),
    ):
        """Columns 0-5 and 12 of the records in columns (packed_gather = 2): x [m], v [m/s] and m [kg], which
        the strain-rate pass reads of its neighbours too; written before it."""
        if cond[0] == 0:
            return
        i = wp.tid()
        xi = x[i]
        vi = v[i]
        for k in range(3):
            cols[k, i] = xi[k]
            cols[3 + k, i] = vi[k]
        cols[12, i] = m[i]

    @wp.kernel(module=module)
    def pack_gather(
        x: wp.array(dtype=vec3),
        v: wp.array(dtype=vec3),
        m: wp.array(dtype=real),
        rho: wp.array(dtype=real),
        s: wp.array(dtype=vec6),
        p: wp.array(dtype=real),
        c: wp.array(dtype=real),
        f_av: wp.array(dtype=real),
        cond: wp.array(dtype=wp.int32),
        rec: wp.array(dtype=rec16),
        cols: wp.array2d(dtype=real),
    ):
        """What the momentum pass reads of a neighbour, in one record (packed_gather = 1): x [m], v [m/s],
        sigma / rho^2 (symmetric, [m^5/(kg s^2)]), m [kg], rho [kg/m^3], c [m/s], the Balsara factor; with the
        arithmetic of the unpacked pass, so that the two give the same bits. In columns (2) the strain-rate pass
        writes the stress columns itself (`pack_stress`); this pass writes them only after the split constitutive
        update (`stress_update`, split_stress)."""
        if cond[0] == 0:
            return
        i = wp.tid()
        if wp.static(packed == 2):
            # x, v and m are in their columns already (pack_kinematics)
            pack_stress(i, rho, s, p, c, f_av, cols)
        else:
            ri, S, fa = packed_stress(i, rho, s, p, f_av)
            xi = x[i]
            vi = v[i]
            rec[i] = rec16(xi[0], xi[1], xi[2], vi[0], vi[1], vi[2], S[0], S[1], S[2], S[3], S[4], S[5], m[i], ri, c[i],
                           fa)

    @wp.kernel(module=module, cuda_max_registers=max_registers)
    def momentum(
        grid: wp.uint64,
        order: wp.array(dtype=wp.int32),
        nbr_cnt: wp.array(dtype=wp.int32),
        nbr: wp.array2d(dtype=wp.int32),
        x: wp.array(dtype=vec3),
        v: wp.array(dtype=vec3),
        m: wp.array(dtype=real),
        rho: wp.array(dtype=real),
        s: wp.array(dtype=vec6),
        p: wp.array(dtype=real),
        c: wp.array(dtype=real),
        h: real,
        alpha: real,
        beta: real,
        eps: real,
        cfl: real,
        cfl_force: real,
        R_as: wp.array(dtype=vec6),
        as_dp: real,
        as_n: real,
        corr_m: wp.array(dtype=mat33),
        corr_s: wp.array(dtype=real),
        v_pred: wp.array(dtype=vec3),
        is_total: wp.array(dtype=wp.int32),
        group: wp.array(dtype=wp.int32),
        f_av: wp.array(dtype=real),
        rec: wp.array(dtype=rec16),
        cols: wp.array2d(dtype=real),
        # outputs
        a: wp.array(dtype=vec3),
        dedt_visc: wp.array(dtype=real),
        dedt_e: wp.array(dtype=real),
        dt_cand: wp.array(dtype=real),
        cond: wp.array(dtype=wp.int32),
    ):
        if cond[0] == 0:
            return
        i = particle_at(grid, order, wp.tid())
        if not updated(is_total, i):
            return
        gi = int(0)
        if wp.static(separate):
            gi = group[i]
        xi = x[i]
        vi = v[i]
        ri = rho[i]
        ci = c[i]
        R = real(support) * h
        R2 = R * R
        Si = (t.sym_to_mat(s[i]) - wp.identity(3, dtype=real) * p[i]) / (ri * ri)
        acc = vec3()
        heat = real(0.0)
        work = real(0.0)
        mu_max = real(0.0)
        Ri = mat33()
        inv_wdp = real(0.0)
        Ci = mat33()
        si_inv = real(0.0)
        fi = real(0.0)
        if wp.static(art_stress):
            Ri = t.sym_to_mat(R_as[i])
            inv_wdp = real(1.0) / W(as_dp, h)
        if wp.static(corr_kgc):
            Ci = corr_m[i]
        if wp.static(corr_shepard):
            si_inv = real(1.0) / corr_s[i]
        if wp.static(av_switch):
            fi = f_av[i]
        if wp.static(use_list):
            cnt = nbr_cnt[i]
            jn, xn = row_start(nbr, x, cols, i, cnt)
            for kk in range(cnt):
                j, xj, jn, xn = row_step(nbr, x, cols, i, kk, cnt, jn, xn)
                acc, heat, work, mu_max = momentum_pair(i, j, xj, gi, xi, vi, ri, ci, Si, Ri, inv_wdp, Ci, si_inv, fi,
                                                        h, R2, alpha, beta, eps, as_n, x, v, m, rho, s, p, c, R_as,
                                                        corr_m, corr_s, v_pred, is_total, group, f_av, rec, cols, acc,
                                                        heat, work, mu_max)
        else:
            for j in wp.hash_grid_query(grid, xi, R):
                acc, heat, work, mu_max = momentum_pair(i, j, vec3(), gi, xi, vi, ri, ci, Si, Ri, inv_wdp, Ci, si_inv,
                                                        fi, h, R2, alpha, beta, eps, as_n, x, v, m, rho, s, p, c, R_as,
                                                        corr_m, corr_s, v_pred, is_total, group, f_av, rec, cols, acc,
                                                        heat, work, mu_max)
        a[i] = acc
        dedt_visc[i] = heat
        if wp.static(art_stress):
            dedt_e[i] = heat + work
        elif wp.static(separate_heat):
            dedt_e[i] = heat
        # stable step: CFL on (c + |v| + max mu_ij) over h, and the force criterion
        dt_c = cfl * h / (ci + wp.length(vi) + mu_max)
        amag = wp.length(acc)
        if amag > real(0.0):
            dt_c = wp.min(dt_c, cfl_force * wp.sqrt(h / amag))
        dt_cand[i] = dt_c

    return SimpleNamespace(
        strain_rate=strain_rate,
        stress_update=stress_update,
        material_point=material_point,
        constitutive_update=constitutive_update,
        momentum=momentum,
        pack_gather=pack_gather,
        pack_kinematics=pack_kinematics,
        rec16=rec16,
    )
