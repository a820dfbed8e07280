"""Updated-Lagrangian SPH for elastic-plastic solids and fluids (Libersky & Petschek; equations of seed 000).

One step of the solver runs these stages, in this order (see sph_warp.solver for the host side):

  reduce_time_step   min over particles of the stable time step candidates written by `momentum`
  finalize_step      pick dt on the device (CFL, force criterion, growth limit, output time), advance t
  integrate          leap-frog kick and drift, seed 000 eqs (10)-(11); walls, clamps, gravity, watchdog
  (hash grid build)
  strain_rate        velocity gradient eq (9), density (continuity, or summation eq (12)), strain rate (13),
                     spin (14), Jaumann stress rate with Hooke's law, EOS, J2 radial return, energy
  momentum           eq (23) with Monaghan's artificial viscosity eqs (19)-(22), time-step candidates

`make_solid_kernels(cfg)` compiles the set for one scene: `cfg` fixes the dimension, the scalar type and the
physics switches, and everything a scene does not use is left out of the generated code (`wp.static`).

Conventions: grad_i W_ij = dW/dr(r_ij) (x_i - x_j)/r_ij. Stresses are Cauchy stresses, tension positive,
sigma = s - p I with s deviatoric. In 2D (plane strain) positions and velocities carry z = 0; the stress
tensor stays 3x3 so that sigma_zz != 0 as plane strain requires.

This file imports nothing but Warp and the standard library.
"""

from types import SimpleNamespace

import warp as wp

from . import materials as M
from .materials import make_material_funcs
from .smoothing import SUPPORT_FACTOR, make_smoothing
from .tensor import make_inverse_or_identity, make_tensor_funcs
from . import forward_module

__all__ = ["CTRL", "ISTATE", "TRIP", "MAX_TRIP_IDS", "make_solid_kernels"]


class CTRL:
    """Slots of the float64 step-control array (all times in s)."""

    T = 0  # current time (end of the last step)
    DT = 1  # dt^{n+1/2}: the last step size
    DT_PREV = 2  # dt^{n-1/2}: the step before it
    T_TARGET = 3  # time the current advance must reach exactly
    DT_CAND = 4  # min over particles of the stable step (reset every step)
    DT_MAX = 5  # user cap on dt
    DT_FIXED = 6  # fixed step if > 0
    GROWTH = 7  # max ratio dt^{n+1/2}/dt^{n-1/2}
    DT_FIRST = 8  # first step size of the run (watchdog reference)
    DT_COLLAPSE = 9  # watchdog: trip when dt < DT_COLLAPSE * DT_FIRST
    FRICTION_WORK = 10  # energy dissipated by wall friction [J] (per metre in 2D)
    DT_NATURAL = 11  # the last step size before clamping to the target time (growth limit and watchdog use it)
    SIZE = 16


class ISTATE:
    """Slots of the int32 step-control array."""

    STEP = 0  # steps taken since the start of the run
    CALL_STEPS = 1  # steps taken in the current advance
    MAX_CALL_STEPS = 2  # advance returns to the host after this many steps
    TRIP = 3  # watchdog code, 0 when healthy (see TRIP)
    TRIP_ID = 4  # particle that tripped the watchdog
    TRIP_STEP = 5  # step at which it tripped
    TRIP_COUNT = 6  # number of (particle, check) failures seen; the first MAX_TRIP_IDS ids are kept
    SIZE = 8


MAX_TRIP_IDS = 16


class TRIP:
    """Watchdog codes."""

    OK = 0
    NONFINITE_STATE = 1  # NaN or Inf in position or velocity
    NONFINITE_STRESS = 2  # NaN or Inf in density, pressure or stress
    DENSITY_RATIO = 3  # rho/rho0 left [rho_ratio_min, rho_ratio_max]
    OUT_OF_DOMAIN = 4  # a particle left the domain box
    DT_COLLAPSE = 5  # the time step fell below DT_COLLAPSE times the first one
    NAMES = {
        0: "ok",
        1: "non-finite position or velocity",
        2: "non-finite density, pressure or stress",
        3: "density ratio out of range",
        4: "particle left the domain",
        5: "time step collapsed",
    }


def make_solid_kernels(cfg):
    """Compile-time specialised kernels for one scene.

    `cfg` attributes: module (name), dim (2|3), real (wp.float32|wp.float64), kernel (name), density
    ('continuity'|'summation'), eos_kinds (tuple of EOS codes), plasticity, viscosity, gravity, walls,
    friction, constraints, artificial_stress, density_diffusion (bools), sph_form ('mass' | 'volume'),
    gradient_correction ('none' | 'shepard' | 'kernel_gradient' | 'mls').
    """
    module = forward_module(cfg.module)
    real = cfg.real
    dim = cfg.dim
    vec3 = wp.types.vector(3, dtype=real)
    t = make_tensor_funcs(real, module)
    vec6, mat33 = t.vec6, t.mat33
    W, dWdr = make_smoothing(cfg.kernel, dim, real, module)
    mf = make_material_funcs(cfg, t, module)

    @wp.func(module=module)
    def report(istate: wp.array(dtype=wp.int32), trip_ids: wp.array(dtype=wp.int32), code: int, i: int):
        """Watchdog: keep the first failure's code and step, and the ids of the first failing particles."""
        if wp.atomic_cas(istate, ISTATE.TRIP, 0, code) == 0:
            istate[ISTATE.TRIP_ID] = i
            istate[ISTATE.TRIP_STEP] = istate[ISTATE.STEP]
        slot = wp.atomic_add(istate, ISTATE.TRIP_COUNT, 1)
        if slot < MAX_TRIP_IDS:
            trip_ids[slot] = i

    summation = cfg.density == "summation"
    plasticity = bool(cfg.plasticity)
    viscosity = bool(cfg.viscosity)
    gravity = bool(cfg.gravity)
    walls = bool(cfg.walls)
    friction = bool(cfg.friction)
    constraints = bool(cfg.constraints)
    art_stress = bool(getattr(cfg, "artificial_stress", False))
    dens_diff = bool(getattr(cfg, "density_diffusion", False))
    correction = getattr(cfg, "gradient_correction", "none")
    corr_shepard = correction == "shepard"
    corr_kgc = correction == "kernel_gradient"
    corr_mls = correction == "mls"
    corrected = correction != "none"
    volume_form = getattr(cfg, "sph_form", "mass") == "volume"
    energy_rates = viscosity or art_stress
    split_stress = bool(getattr(cfg, "split_stress", False))
    support = SUPPORT_FACTOR

    inverse_or_identity = make_inverse_or_identity(dim, real, module, 1.0e-6)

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
    ):
        """Stress, pressure, internal energy and plastic strain after a step dt [s] with velocity gradient L [1/s];
        densities [kg/m^3] before and after, and delta_new = rho_new / rho0 - 1.

        Returns (s [Pa], p [Pa], e [J/kg], eps_p [-], plastic work increment [J/kg], sound speed [m/s])."""
        Gmod = mat[k, M.SHEAR]
        # seed 000 eqs (13), (14): strain rate and spin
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
        if wp.static(plasticity):
            # J2 radial return, seed 000 section 2.1.3 in 3D incremental form
            s_new, dep, wvol = mf.radial_return(s_new, ep_old, Gmod, mat[k, M.YIELD], mat[k, M.HARDENING])
            ep_new = ep_old + dep
            dwp = wvol / rho_mid
        # internal energy de/dt = sigma : D / rho with sigma at mid-step; p = A + B e solved in closed form
        A, B, cb2 = mf.eos_terms(mat, k, rho_new, delta_new)
        kk = dt / (real(2.0) * rho_mid)
        Dsym = t.mat_to_sym(D)
        e_new = (e_old + kk * (t.sym_ddot(s_old + s_new, Dsym) - (p_old + A) * trD)) / (real(1.0) + kk * B * trD)
        p_new = wp.max(A + B * e_new, mat[k, M.P_MIN])
        c_new = wp.sqrt(wp.max(cb2, real(0.0)) + real(4.0) * Gmod / (real(3.0) * rho_new))
        return s_new, p_new, e_new, ep_new, dwp, c_new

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
        for n in range(L_path.shape[0]):
            L = L_path[n]
            drho = drho - rho * dt * wp.trace(L)
            rho_new = rho0 + drho
            s, p, e, ep, dw, c = constitutive_update(L, dt, rho, rho_new, drho / rho0, mat, k, s, p, e, ep)
            rho = rho_new
            w = w + dw
            s_out[n] = s
            p_out[n] = p
            rho_out[n] = rho
            ep_out[n] = ep
            wp_out[n] = w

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
        c: wp.array(dtype=real),
        R_as: wp.array(dtype=vec6),
        istate: wp.array(dtype=wp.int32),
        trip_ids: wp.array(dtype=wp.int32),
    ):
        """Constitutive update of particle i for velocity gradient L [1/s] over dt [s], artificial stress tensor,
        watchdog checks (shared by the fused and the split strain-rate stage)."""
        k = mat_id[i]
        rho0 = mat[k, M.RHO0]
        s_new, p_new, e_new, ep_new, dwp, c_new = constitutive_update(
            L, dt, rho_old, rho_new, drho_new / rho0, mat, k, s[i], p[i], e[i], eps_p[i]
        )
        rho[i] = rho_new
        drho[i] = drho_new
        s[i] = s_new
        p[i] = p_new
        e[i] = e_new
        c[i] = c_new
        if wp.static(plasticity):
            eps_p[i] = ep_new
            w_p[i] = w_p[i] + dwp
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
    @wp.kernel(module=module)
    def strain_rate(
        grid: wp.uint64,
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
        dd_delta: real,
        as_eps: real,
        # state updated in place
        rho: wp.array(dtype=real),
        drho: wp.array(dtype=real),
        s: wp.array(dtype=vec6),
        p: wp.array(dtype=real),
        e: wp.array(dtype=real),
        eps_p: wp.array(dtype=real),
        w_p: wp.array(dtype=real),
        # outputs
        c: wp.array(dtype=real),
        R_as: wp.array(dtype=vec6),
        corr_m: wp.array(dtype=mat33),
        corr_s: wp.array(dtype=real),
        L_out: wp.array(dtype=mat33),
        rho_old_out: wp.array(dtype=real),
        istate: wp.array(dtype=wp.int32),
        trip_ids: wp.array(dtype=wp.int32),
        cond: wp.array(dtype=wp.int32),
    ):
        if cond[0] == 0:
            return
        i = wp.hash_grid_point_id(grid, wp.tid())
        dt = real(ctrl[CTRL.DT])
        xi = x[i]
        vi = v[i]
        R = real(support) * h
        R2 = R * R
        # seed 000 eq (9): (dv/dx)_i = 1/rho_i sum_j m_j (v_j - v_i) (x) grad_i W_ij
        G = mat33()
        rsum = m[i] * W(real(0.0), h)
        diff = real(0.0)
        if wp.static(dens_diff or corrected or volume_form):
            rpi = rho_prev[i]
        if wp.static(dens_diff):
            mat_i = mat_id[i]
        if wp.static(corrected):
            N = mat33()  # kernel-gradient (Randles-Libersky) or MLS moment matrix
            shep = m[i] / rpi * W(real(0.0), h)  # Shepard sum, self included
        for j in wp.hash_grid_query(grid, xi, R):
            if j != i:
                d = xi - x[j]
                r2 = wp.dot(d, d)
                if r2 < R2 and r2 > real(0.0):
                    r = wp.sqrt(r2)
                    dw_r = dWdr(r, h) / r
                    gw = d * dw_r
                    if wp.static(corrected):
                        Vj = m[j] / rho_prev[j]
                        if wp.static(corr_mls):
                            # first-order moving least squares: L = [sum V W dv (x) x_ji] [sum V W x_ji (x) x_ji]^-1
                            wv = Vj * W(r, h) / (h * h)  # scaled by 1/h^2 so that N is O(1) (the ratio is unchanged)
                            G += wv * wp.outer(v[j] - vi, -d)
                            N += wv * wp.outer(-d, -d)
                        else:
                            G += Vj * wp.outer(v[j] - vi, gw)
                            if wp.static(corr_kgc):
                                N += Vj * wp.outer(-d, gw)  # sum_j V_j (x_j - x_i) (x) grad_i W_ij
                        shep += Vj * W(r, h)
                    elif wp.static(volume_form):
                        # volume-weighted velocity gradient: sum_j V_j (v_j - v_i) (x) grad_i W_ij (V at the step's
                        # start; rho itself is being updated in this pass)
                        G += m[j] / rho_prev[j] * wp.outer(v[j] - vi, gw)
                    else:
                        G += m[j] * wp.outer(v[j] - vi, gw)
                    if wp.static(summation):
                        rsum += m[j] * W(r, h)
                    if wp.static(dens_diff):
                        # delta-SPH (Molteni & Colagrossi 2009): psi_ij . grad_i W_ij V_j with
                        # psi_ij = 2 (rho_j - rho_i) (x_j - x_i) / (r^2 + 0.01 h^2); between particles of one
                        # material only (densities of different materials are not comparable)
                        if mat_id[j] == mat_i:
                            rpj = rho_prev[j]
                            diff += real(-2.0) * (rpj - rpi) * r2 * dw_r / (r2 + real(0.01) * h * h) * m[j] / rpj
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
            L = G / rho_old  # seed 000 eq (9)
        if wp.static(summation):
            rho_new = rsum  # seed 000 eq (12)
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
                            rho, drho, s, p, e, eps_p, w_p, c, R_as, istate, trip_ids)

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
        cond: wp.array(dtype=wp.int32),
        # state updated in place
        rho: wp.array(dtype=real),
        drho: wp.array(dtype=real),
        s: wp.array(dtype=vec6),
        p: wp.array(dtype=real),
        e: wp.array(dtype=real),
        eps_p: wp.array(dtype=real),
        w_p: wp.array(dtype=real),
        # outputs
        c: wp.array(dtype=real),
        R_as: wp.array(dtype=vec6),
        istate: wp.array(dtype=wp.int32),
        trip_ids: wp.array(dtype=wp.int32),
    ):
        """Split mode: the constitutive update after the strain-rate gather."""
        if cond[0] == 0:
            return
        i = wp.tid()
        finish_particle(i, L_out[i], real(ctrl[CTRL.DT]), rho_old_out[i], rho[i], drho[i], mat_id, mat,
                        rho_min_ratio, rho_max_ratio, as_eps, rho, drho, s, p, e, eps_p, w_p, c, R_as, istate, trip_ids)

    # ------------------------------------------------------------------ momentum
    @wp.kernel(module=module)
    def momentum(
        grid: wp.uint64,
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
        # outputs
        a: wp.array(dtype=vec3),
        dedt_visc: wp.array(dtype=real),
        dedt_e: wp.array(dtype=real),
        dt_cand: wp.array(dtype=real),
        cond: wp.array(dtype=wp.int32),
    ):
        if cond[0] == 0:
            return
        i = wp.hash_grid_point_id(grid, wp.tid())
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
        if wp.static(art_stress):
            Ri = t.sym_to_mat(R_as[i])
            inv_wdp = real(1.0) / W(as_dp, h)
        if wp.static(corr_kgc):
            Ci = corr_m[i]
        if wp.static(corr_shepard):
            si_inv = real(1.0) / corr_s[i]
        for j in wp.hash_grid_query(grid, xi, R):
            if j != i:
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
                        # seed 000 eq (23): a_i = sum_j m_j (sigma_i/rho_i^2 + sigma_j/rho_j^2 - Pi_ij I) . grad_i W_ij
                        acc += mj * ((Si + Sj) * gw)
                    if wp.static(viscosity):
                        vij = vi - v[j]
                        vr = wp.dot(vij, d)
                        if vr < real(0.0):
                            # seed 000 eqs (19)-(22), Monaghan's form (Pi_ij >= 0 on approach)
                            mu = h * vr / (r2 + eps * h * h)
                            cij = real(0.5) * (ci + c[j])
                            rij = real(0.5) * (ri + rj)
                            Pi = (-alpha * cij * mu + beta * mu * mu) / rij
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
        a[i] = acc
        dedt_visc[i] = heat
        if wp.static(art_stress):
            dedt_e[i] = heat + work
        # stable step: CFL on (c + |v| + max mu_ij) over h, and the force criterion
        dt_c = cfl * h / (ci + wp.length(vi) + mu_max)
        amag = wp.length(acc)
        if amag > real(0.0):
            dt_c = wp.min(dt_c, cfl_force * wp.sqrt(h / amag))
        dt_cand[i] = dt_c

    # ------------------------------------------------------------------ time step on the device
    @wp.kernel(module=module)
    def begin_step(cond: wp.array(dtype=wp.int32)):
        # cond[1]: "keep stepping" from the previous step; cond[0]: "this step runs" for every kernel below
        cond[0] = cond[1]

    @wp.kernel(module=module)
    def reduce_time_step(dt_cand: wp.array(dtype=real), n: int, chunk: int, ctrl: wp.array(dtype=wp.float64),
                         cond: wp.array(dtype=wp.int32)):
        if cond[0] == 0:
            return
        b = wp.tid()
        lo = b * chunk
        hi = wp.min(lo + chunk, n)
        best = wp.float64(1.0e300)
        for i in range(lo, hi):
            best = wp.min(best, wp.float64(dt_cand[i]))
        wp.atomic_min(ctrl, CTRL.DT_CAND, best)

    @wp.kernel(module=module)
    def finalize_step(ctrl: wp.array(dtype=wp.float64), istate: wp.array(dtype=wp.int32), cond: wp.array(dtype=wp.int32)):
        if cond[0] == 0:
            return
        dt = ctrl[CTRL.DT_CAND]
        ctrl[CTRL.DT_CAND] = wp.float64(1.0e300)
        if ctrl[CTRL.DT_FIXED] > wp.float64(0.0):
            dt = ctrl[CTRL.DT_FIXED]
        dt = wp.min(dt, ctrl[CTRL.DT_MAX])
        # growth limit against the last unclamped step, so a short step that lands on an output time does not
        # hold back the steps after it
        natural = ctrl[CTRL.DT_NATURAL]
        if natural > wp.float64(0.0):
            dt = wp.min(dt, ctrl[CTRL.GROWTH] * natural)
        else:
            ctrl[CTRL.DT_FIRST] = dt
        ctrl[CTRL.DT_NATURAL] = dt
        if dt < ctrl[CTRL.DT_COLLAPSE] * ctrl[CTRL.DT_FIRST]:
            if istate[ISTATE.TRIP] == 0:
                istate[ISTATE.TRIP] = TRIP.DT_COLLAPSE
                istate[ISTATE.TRIP_ID] = -1
                istate[ISTATE.TRIP_STEP] = istate[ISTATE.STEP]
        last = ctrl[CTRL.DT]
        tnow = ctrl[CTRL.T]
        remaining = ctrl[CTRL.T_TARGET] - tnow
        go = 1
        if dt >= remaining:
            dt = remaining
            go = 0
        elif dt > wp.float64(0.5) * remaining:
            dt = wp.float64(0.5) * remaining  # avoid a sliver step before the target time
        ctrl[CTRL.DT_PREV] = last
        ctrl[CTRL.DT] = dt
        ctrl[CTRL.T] = tnow + dt
        istate[ISTATE.STEP] = istate[ISTATE.STEP] + 1
        n = istate[ISTATE.CALL_STEPS] + 1
        istate[ISTATE.CALL_STEPS] = n
        if n >= istate[ISTATE.MAX_CALL_STEPS]:
            go = 0
        if istate[ISTATE.TRIP] != 0:
            go = 0
        cond[1] = go

    # ------------------------------------------------------------------ leap-frog integration
    @wp.kernel(module=module)
    def integrate(
        m: wp.array(dtype=real),
        mat_id: wp.array(dtype=wp.int32),
        mat: wp.array2d(dtype=real),
        cons_id: wp.array(dtype=wp.int32),
        cons_v: wp.array(dtype=vec3),
        wall_p: wp.array(dtype=vec3),
        wall_n: wp.array(dtype=vec3),
        wall_v: wp.array(dtype=vec3),
        wall_mu: wp.array(dtype=real),
        wall_k: wp.array(dtype=real),
        n_walls: int,
        wall_r0: real,
        h: real,
        g: vec3,
        a: wp.array(dtype=vec3),
        dedt_visc: wp.array(dtype=real),
        dedt_e: wp.array(dtype=real),
        ctrl: wp.array(dtype=wp.float64),
        lo: vec3,
        hi: vec3,
        # state updated in place
        x: wp.array(dtype=vec3),
        v: wp.array(dtype=vec3),
        e: wp.array(dtype=real),
        w_v: wp.array(dtype=real),
        # outputs
        wall_impulse: wp.array(dtype=wp.vec3d),
        istate: wp.array(dtype=wp.int32),
        trip_ids: wp.array(dtype=wp.int32),
        v_pred: wp.array(dtype=vec3),
        cond: wp.array(dtype=wp.int32),
    ):
        if cond[0] == 0:
            return
        i = wp.tid()
        dt = real(ctrl[CTRL.DT])
        kick = real(0.5) * (dt + real(ctrl[CTRL.DT_PREV]))  # seed 000 eq (10)
        xi = x[i]
        vi = v[i]
        acc = a[i]
        if wp.static(gravity):
            acc = acc + g
        if wp.static(walls):
            # rigid planar walls: a penalty spring along the wall normal (frictionless unless mu > 0);
            # stiffness per unit mass (c_ref / h)^2 * wall_k, so the contact period spans ~2 pi h / c_ref
            cref = mat[mat_id[i], M.C_REF]
            kap0 = cref * cref / (h * h)
            for w in range(n_walls):
                kap = wall_k[w] * kap0
                nw = wall_n[w]
                pen = wall_r0 - wp.dot(xi - wall_p[w], nw)
                if pen > real(0.0):
                    an = kap * pen
                    aw = an * nw
                    if wp.static(friction):
                        mu_f = wall_mu[w]
                        if mu_f > real(0.0) and kick > real(0.0):
                            vrel = vi - wall_v[w]  # slip relative to a moving wall
                            vt = vrel - wp.dot(vrel, nw) * nw
                            vtm = wp.length(vt)
                            if vtm > real(0.0):
                                af = wp.min(mu_f * an, vtm / kick)
                                aw = aw - af * vt / vtm
                                wp.atomic_add(ctrl, CTRL.FRICTION_WORK, wp.float64(m[i] * af * vtm * kick))
                    acc = acc + aw
                    imp = -(m[i] * kick) * aw  # impulse on the wall
                    wp.atomic_add(wall_impulse, w, wp.vec3d(wp.float64(imp[0]), wp.float64(imp[1]), wp.float64(imp[2])))
        v_new = vi + kick * acc
        if wp.static(constraints):
            ci = cons_id[i]
            if ci >= 0:
                v_new = cons_v[ci]
        x_new = xi + dt * v_new  # seed 000 eq (11)
        x[i] = x_new
        v[i] = v_new
        if wp.static(art_stress):
            v_pred[i] = v_new + real(0.5) * dt * acc  # v^{n+1} to second order, for the next step's work terms
        if wp.static(energy_rates):
            # viscous heating (and the artificial stress's work) into the internal energy
            e[i] = e[i] + kick * dedt_e[i]
            w_v[i] = w_v[i] + kick * dedt_visc[i]
        # watchdog
        if not (wp.isfinite(x_new) and wp.isfinite(v_new)):
            report(istate, trip_ids, TRIP.NONFINITE_STATE, i)
        else:
            out = False
            for k in range(wp.static(dim)):
                if x_new[k] < lo[k] or x_new[k] > hi[k]:
                    out = True
            if out:
                report(istate, trip_ids, TRIP.OUT_OF_DOMAIN, i)

    # ------------------------------------------------------------------ probes (output times only)
    @wp.kernel(module=module)
    def probe_reduce(
        ids: wp.array(dtype=wp.int32),
        p: wp.array(dtype=real),
        von_mises: wp.array(dtype=real),
        chunk: int,
        base: int,
        out: wp.array(dtype=wp.float64),
    ):
        """Over the particles `ids` of one probe: out[base + 0..4] += sum p, min p, max p [Pa], sum and max of the
        von Mises stress [Pa] (out must start at 0, +huge, -huge, 0, -huge)."""
        b = wp.tid()
        lo = b * chunk
        hi = wp.min(lo + chunk, ids.shape[0])
        sp = wp.float64(0.0)
        mn = wp.float64(1.0e300)
        mx = wp.float64(-1.0e300)
        sv = wp.float64(0.0)
        vx = wp.float64(-1.0e300)
        for k in range(lo, hi):
            i = ids[k]
            pi = wp.float64(p[i])
            vi = wp.float64(von_mises[i])
            sp += pi
            mn = wp.min(mn, pi)
            mx = wp.max(mx, pi)
            sv += vi
            vx = wp.max(vx, vi)
        wp.atomic_add(out, base + 0, sp)
        wp.atomic_min(out, base + 1, mn)
        wp.atomic_max(out, base + 2, mx)
        wp.atomic_add(out, base + 3, sv)
        wp.atomic_max(out, base + 4, vx)

    # ------------------------------------------------------------------ moving walls (rigid planar impactors)
    @wp.kernel(module=module)
    def move_walls(
        ctrl: wp.array(dtype=wp.float64),
        wall_mass: wp.array(dtype=wp.float64),
        wall_impulse: wp.array(dtype=wp.vec3d),
        cond: wp.array(dtype=wp.int32),
        # state updated in place
        impulse_prev: wp.array(dtype=wp.vec3d),
        wall_p: wp.array(dtype=vec3),
        wall_v: wp.array(dtype=vec3),
    ):
        """A wall of mass M [kg] (kg/m in 2D) takes the contact impulse of the step, dv = dI / M (leap-frog like the
        particles); a wall of mass 0 keeps its prescribed velocity. Every wall then translates by dt v."""
        if cond[0] == 0:
            return
        w = wp.tid()
        dI = wall_impulse[w] - impulse_prev[w]
        impulse_prev[w] = wall_impulse[w]
        vw = wall_v[w]
        M = wall_mass[w]
        if M > wp.float64(0.0):
            vw = vw + vec3(real(dI[0] / M), real(dI[1] / M), real(dI[2] / M))
            wall_v[w] = vw
        wall_p[w] = wall_p[w] + real(ctrl[CTRL.DT]) * vw

    # ------------------------------------------------------------------ bounding box (grid maintenance)
    @wp.kernel(module=module)
    def bounding_box(x: wp.array(dtype=vec3), n: int, chunk: int, box: wp.array(dtype=wp.float64)):
        """box[0:3] = min, box[3:6] = max of the positions [m] (box must start at +/- huge)."""
        b = wp.tid()
        lo = b * chunk
        hi = wp.min(lo + chunk, n)
        mn = wp.vec3d(wp.float64(1.0e300), wp.float64(1.0e300), wp.float64(1.0e300))
        mx = -mn
        for i in range(lo, hi):
            p = x[i]
            for k in range(3):
                mn[k] = wp.min(mn[k], wp.float64(p[k]))
                mx[k] = wp.max(mx[k], wp.float64(p[k]))
        for k in range(3):
            wp.atomic_min(box, k, mn[k])
            wp.atomic_max(box, 3 + k, mx[k])

    # ------------------------------------------------------------------ diagnostics (output times only)
    @wp.kernel(module=module)
    def diagnostics(
        x: wp.array(dtype=vec3),
        v: wp.array(dtype=vec3),
        a: wp.array(dtype=vec3),
        m: wp.array(dtype=real),
        mat_id: wp.array(dtype=wp.int32),
        mat: wp.array2d(dtype=real),
        s: wp.array(dtype=vec6),
        e: wp.array(dtype=real),
        w_p: wp.array(dtype=real),
        w_v: wp.array(dtype=real),
        ctrl: wp.array(dtype=wp.float64),
        g: vec3,
        wall_p: wp.array(dtype=vec3),
        wall_n: wp.array(dtype=vec3),
        n_walls: int,
        wall_r0: real,
        wall_k: wp.array(dtype=real),
        h: real,
        n: int,
        chunk: int,
        # outputs
        v_sync: wp.array(dtype=vec3),
        von_mises: wp.array(dtype=real),
        totals: wp.array(dtype=wp.float64),
    ):
        """Synchronised velocity v^n [m/s] and von Mises stress [Pa] per particle; sums over particles of the
        energies [J] (per metre of thickness in 2D) and momentum [kg m/s] into `totals`:
        kinetic, internal (strain + EOS), plastic work, viscous dissipation, wall contact, gravity potential,
        p_x, p_y, p_z."""
        b = wp.tid()
        lo = b * chunk
        hi = wp.min(lo + chunk, n)
        half_dt = real(0.5) * real(ctrl[CTRL.DT])
        ke = wp.float64(0.0)
        ie = wp.float64(0.0)
        pw = wp.float64(0.0)
        vw = wp.float64(0.0)
        ce = wp.float64(0.0)
        ge = wp.float64(0.0)
        mom = wp.vec3d()
        for i in range(lo, hi):
            # leap-frog: v^n = v^{n-1/2} + dt^{n-1/2}/2 a^n
            vs = v[i] + half_dt * a[i]
            v_sync[i] = vs
            von_mises[i] = t.von_mises(s[i])
            mi = m[i]
            ke += wp.float64(real(0.5) * mi * wp.dot(vs, vs))
            ie += wp.float64(mi * (e[i] - w_p[i] - w_v[i]))
            pw += wp.float64(mi * w_p[i])
            vw += wp.float64(mi * w_v[i])
            mom += wp.vec3d(wp.float64(mi * vs[0]), wp.float64(mi * vs[1]), wp.float64(mi * vs[2]))
            if wp.static(walls):
                cref = mat[mat_id[i], M.C_REF]
                for w in range(n_walls):
                    kap = wall_k[w] * cref * cref / (h * h)
                    pen = wall_r0 - wp.dot(x[i] - wall_p[w], wall_n[w])
                    if pen > real(0.0):
                        ce += wp.float64(real(0.5) * mi * kap * pen * pen)
            if wp.static(gravity):
                ge += wp.float64(-mi * wp.dot(g, x[i]))
        wp.atomic_add(totals, 0, ke)
        wp.atomic_add(totals, 1, ie)
        wp.atomic_add(totals, 2, pw)
        wp.atomic_add(totals, 3, vw)
        wp.atomic_add(totals, 4, ce)
        wp.atomic_add(totals, 5, ge)
        wp.atomic_add(totals, 6, mom[0])
        wp.atomic_add(totals, 7, mom[1])
        wp.atomic_add(totals, 8, mom[2])

    return SimpleNamespace(
        vec3=vec3,
        vec6=vec6,
        strain_rate=strain_rate,
        stress_update=stress_update,
        material_point=material_point,
        constitutive_update=constitutive_update,
        momentum=momentum,
        begin_step=begin_step,
        reduce_time_step=reduce_time_step,
        finalize_step=finalize_step,
        integrate=integrate,
        diagnostics=diagnostics,
        bounding_box=bounding_box,
        move_walls=move_walls,
        probe_reduce=probe_reduce,
        module=module,
    )
