"""The part of an SPH step that every formulation shares: step control, the time step, leap-frog, walls,
the watchdog and the diagnostics (device code; the host side is sph_warp.solver).

One step runs, in this order:

  begin_step / reduce_time_step / finalize_step
                 min over particles of the stable time-step candidates the force stage wrote, and the choice of
                 dt on the device (CFL, force criterion, growth limit, output time); t advances
  integrate      leap-frog kick and drift, Lu et al. eqs (10)-(11) (Lu et al.); walls, clamps, gravity, watchdog
  force stages   of each formulation in the scene (kernels/formulations): stress and accelerations at the new
                 positions, and the time-step candidates

`make_core(cfg)` compiles the set for one scene (dimension, scalar type, switches; what a scene does not use is
left out of the generated code with `wp.static`) and returns it with the helpers the formulations build on
(tensor, smoothing and material functions, the watchdog's `report`), all in the scene's one Warp module.

Conventions: grad_i W_ij = dW/dr(r_ij) (x_i - x_j)/r_ij. Stresses are Cauchy stresses, tension positive,
sigma = s - p I with s deviatoric. In 2D (plane strain) positions and velocities carry z = 0; the stress
tensor stays 3x3 so that sigma_zz != 0 as plane strain requires.

This file imports nothing but Warp and the standard library.
"""

from types import SimpleNamespace

import warp as wp

from .materials import make_material_funcs
from . import materials as M
from .smoothing import make_smoothing
from .tensor import make_tensor_funcs
from . import forward_module

__all__ = ["CTRL", "ISTATE", "TRIP", "REQUEST", "MAX_TRIP_IDS", "make_core"]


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
    EXTERNAL_WORK = 12  # work done on the particles by prescribed motion (clamps, pistons, driven walls) [J]
    DAMPING_WORK = 13  # energy removed by the mass-proportional damping [J] (per metre in 2D)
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
    REQUEST = 7  # work the host must do before the next step (REQUEST codes, or-ed); the advance returns
    SIZE = 8


class REQUEST:
    """Requests a step raises for the host (ISTATE.REQUEST bits)."""

    REFERENCE_UPDATE = 1  # a total-Lagrangian pair stretched past the threshold: new reference configuration
    NEIGHBOUR_LIST = 2  # the Verlet list was full: that step built it at 2h alone; the host enlarges it


MAX_TRIP_IDS = 16


class TRIP:
    """Watchdog codes (ENERGY_GROWTH is raised by the host at the energy rows)."""

    OK = 0
    NONFINITE_STATE = 1  # NaN or Inf in position or velocity
    NONFINITE_STRESS = 2  # NaN or Inf in density, pressure or stress
    DENSITY_RATIO = 3  # rho/rho0 left [rho_ratio_min, rho_ratio_max]
    OUT_OF_DOMAIN = 4  # a particle left the domain box
    DT_COLLAPSE = 5  # the time step fell below DT_COLLAPSE times the first one
    ENERGY_GROWTH = 6  # total energy above its start plus the work done on the system, by more than the limit
    NEIGHBOUR_LIST = 7  # the Verlet list could not hold even the pairs within 2h (see kernels/neighbours.py)
    NAMES = {
        0: "ok",
        1: "non-finite position or velocity",
        2: "non-finite density, pressure or stress",
        3: "density ratio out of range",
        4: "particle left the domain",
        5: "time step collapsed",
        6: "energy grew without a cause",
        7: "neighbour list full",
    }


def make_core(cfg):
    """Compile-time specialised step-control, integration, wall and diagnostics kernels for one scene, and the
    device helpers the formulations share.

    `cfg` (a sph_warp.pipeline.Pipeline) attributes read here: module (name), dim (2|3), real
    (wp.float32|wp.float64), kernel (name), eos_kinds, plasticity, elasticity_kinds, gravity, walls, friction,
    constraints, energy_rates, needs_v_pred, has_total (a total-Lagrangian body: displacements integrated),
    hourglass_energy, shifting (particle shifting of fluid particles in the drift, kernels/shifting.py),
    neighbour_list (the pair passes take their particles in the Verlet list's cell order, `particle_at`).
    """
    module = forward_module(cfg.module)
    real = cfg.real
    dim = cfg.dim
    vec3 = wp.types.vector(3, dtype=real)
    use_list = bool(cfg.neighbour_list)
    t = make_tensor_funcs(real, module)
    vec6, mat33 = t.vec6, t.mat33
    W, dWdr = make_smoothing(cfg.kernel, dim, real, module)
    mf = make_material_funcs(cfg, t, module)

    @wp.func(module=module)
    def balsara(L: mat33, c: real, h: real) -> real:
        """Balsara (1995, J. Comput. Phys. 121, eq 4.1) factor of the artificial viscosity for velocity gradient
        L [1/s], sound speed c [m/s] and smoothing length h [m]: f = |div v| / (|div v| + |curl v| + 1e-4 c / h),
        1 in pure compression, about 0 in shear flow (whose artificial viscosity would otherwise act as a physical
        viscosity of about alpha c h / 10 [m^2/s])."""
        div = wp.abs(wp.trace(L))
        curl = wp.length(vec3(L[2, 1] - L[1, 2], L[0, 2] - L[2, 0], L[1, 0] - L[0, 1]))
        den = div + curl + real(1.0e-4) * c / h
        f = real(1.0)
        if den > real(0.0):
            f = div / den
        return f

    av_switch = bool(cfg.av_switch)

    @wp.func(module=module)
    def monaghan(vr: real, r2: real, h: real, eps: real, alpha: real, beta: real, ci: real, cj: real, ri: real,
                 rj: real, fi: real, fj: real):
        """Monaghan's artificial viscosity of an approaching pair, Lu et al. eqs (19)-(22): vr = v_ij . x_ij < 0
        [m^2/s], r2 = |x_ij|^2 [m^2], sound speeds c [m/s], densities rho [kg/m^3]; with the Balsara (1995) factor
        (f_i + f_j) / 2 of the pair where the scene has the switch. Returns (Pi_ij [m^5/(kg s^2)], mu_ij [m/s])."""
        mu = h * vr / (r2 + eps * h * h)
        cij = real(0.5) * (ci + cj)
        rij = real(0.5) * (ri + rj)
        Pi = (-alpha * cij * mu + beta * mu * mu) / rij
        if wp.static(av_switch):
            Pi = Pi * (real(0.5) * (fi + fj))
        return Pi, mu

    @wp.func(module=module)
    def report(istate: wp.array(dtype=wp.int32), trip_ids: wp.array(dtype=wp.int32), code: int, i: int):
        """Watchdog: keep the first failure's code and step, and the ids of the first failing particles."""
        if wp.atomic_cas(istate, ISTATE.TRIP, 0, code) == 0:
            istate[ISTATE.TRIP_ID] = i
            istate[ISTATE.TRIP_STEP] = istate[ISTATE.STEP]
        slot = wp.atomic_add(istate, ISTATE.TRIP_COUNT, 1)
        if slot < MAX_TRIP_IDS:
            trip_ids[slot] = i

    @wp.func(module=module)
    def particle_at(grid: wp.uint64, order: wp.array(dtype=wp.int32), t: int) -> int:
        """The particle of thread t of a pair pass: the hash grid's t-th in cell order, or, where the Verlet list
        serves the pairs (the grid is then not built), the t-th in the order of the list's cells at its last
        build (`order`)."""
        if wp.static(use_list):
            return order[t]
        return wp.hash_grid_point_id(grid, t)

    gravity = bool(cfg.gravity)
    walls = bool(cfg.walls)
    friction = bool(cfg.friction)
    constraints = bool(cfg.constraints)
    damping = bool(cfg.damping)
    energy_rates = bool(cfg.energy_rates)
    v_pred_on = bool(cfg.needs_v_pred)
    has_total = bool(cfg.has_total)
    hourglass_energy = bool(cfg.hourglass_energy)
    shifting = bool(cfg.shifting)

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
        best = wp.float64(1.0e300)
        for i in range(b, n, (n + chunk - 1) // chunk):  # strided: a warp's threads read neighbouring entries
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
        if istate[ISTATE.TRIP] != 0 or istate[ISTATE.REQUEST] != 0:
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
        damp: real,
        damp_until: wp.float64,
        a: wp.array(dtype=vec3),
        dedt_visc: wp.array(dtype=real),
        dedt_e: wp.array(dtype=real),
        ctrl: wp.array(dtype=wp.float64),
        lo: vec3,
        hi: vec3,
        shift: wp.array(dtype=vec3),
        shift_ah: real,
        # state updated in place
        x: wp.array(dtype=vec3),
        v: wp.array(dtype=vec3),
        e: wp.array(dtype=real),
        w_v: wp.array(dtype=real),
        u: wp.array(dtype=wp.vec3d),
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
        kick = real(0.5) * (dt + real(ctrl[CTRL.DT_PREV]))  # Lu et al. eq (10)
        xi = x[i]
        vi = v[i]
        acc = a[i]
        if wp.static(gravity):
            acc = acc + g
        if wp.static(damping):
            # mass-proportional damping (dynamic relaxation) of the free particles while the step ends before
            # damp_until [s] (ctrl's T is already the step's end here): a -= zeta v over the kick, its work
            # m zeta v_i . v_mid kick booked as dissipated; a clamp's particle keeps its prescribed velocity
            damped = ctrl[CTRL.T] < damp_until
            if wp.static(constraints):
                if cons_id[i] >= 0:
                    damped = False
            if damped:
                ad = -damp * vi
                acc = acc + ad
                vm = vi + real(0.5) * kick * acc
                wp.atomic_add(ctrl, CTRL.DAMPING_WORK, wp.float64(-m[i] * wp.dot(ad, vm) * kick))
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
                # the clamp's impulse m (v_c - v_free) times the mean velocity over the kick: its work on the body
                vc = cons_v[ci]
                wc = m[i] * wp.dot(vc - v_new, real(0.5) * (vc + vi))
                if wc != real(0.0):
                    wp.atomic_add(ctrl, CTRL.EXTERNAL_WORK, wp.float64(wc))
                v_new = vc
        x_new = xi + dt * v_new  # Lu et al. eq (11)
        if wp.static(shifting):
            # particle shifting (kernels/shifting.py): delta r = -D grad C with D = A h |v| dt (Skillen et al. 2013),
            # shift_ah = A h [m]; shift [1/m] is zero for all but fluid particles
            x_new = x_new - shift_ah * wp.length(v_new) * dt * shift[i]
        x[i] = x_new
        v[i] = v_new
        if wp.static(has_total):
            # total-Lagrangian bodies: the displacement from the reference configuration, integrated on its own and
            # in float64 whatever the precision, so that small strains keep their digits in a float32 run (x_j - x_i
            # of far-from-origin positions would not, nor a float32 u that carries the body's travel)
            u[i] = u[i] + wp.vec3d(dt * v_new)
        if wp.static(v_pred_on):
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
        particles); a wall of mass 0 keeps its prescribed velocity, and the work it does on the particles,
        -dI . v [J], is booked as external work. Every wall then translates by dt v."""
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
        else:
            wp.atomic_add(ctrl, CTRL.EXTERNAL_WORK,
                          -(dI[0] * wp.float64(vw[0]) + dI[1] * wp.float64(vw[1]) + dI[2] * wp.float64(vw[2])))
        wall_p[w] = wall_p[w] + real(ctrl[CTRL.DT]) * vw

    # ------------------------------------------------------------------ bounding box (grid maintenance)
    @wp.kernel(module=module)
    def bounding_box(x: wp.array(dtype=vec3), n: int, chunk: int, box: wp.array(dtype=wp.float64)):
        """box[0:3] = min, box[3:6] = max of the positions [m] (box must start at +/- huge)."""
        b = wp.tid()
        mn = wp.vec3d(wp.float64(1.0e300), wp.float64(1.0e300), wp.float64(1.0e300))
        mx = -mn
        for i in range(b, n, (n + chunk - 1) // chunk):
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
        e_hg: wp.array(dtype=real),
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
        p_x, p_y, p_z, hourglass-control energy (total-Lagrangian bodies)."""
        b = wp.tid()
        half_dt = real(0.5) * real(ctrl[CTRL.DT])
        ke = wp.float64(0.0)
        ie = wp.float64(0.0)
        pw = wp.float64(0.0)
        vw = wp.float64(0.0)
        ce = wp.float64(0.0)
        ge = wp.float64(0.0)
        he = wp.float64(0.0)
        mom = wp.vec3d()
        for i in range(b, n, (n + chunk - 1) // chunk):  # strided: a warp's threads read neighbouring entries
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
            if wp.static(hourglass_energy):
                he += wp.float64(mi * e_hg[i])
        wp.atomic_add(totals, 0, ke)
        wp.atomic_add(totals, 1, ie)
        wp.atomic_add(totals, 2, pw)
        wp.atomic_add(totals, 3, vw)
        wp.atomic_add(totals, 4, ce)
        wp.atomic_add(totals, 5, ge)
        wp.atomic_add(totals, 6, mom[0])
        wp.atomic_add(totals, 7, mom[1])
        wp.atomic_add(totals, 8, mom[2])
        if wp.static(hourglass_energy):
            wp.atomic_add(totals, 9, he)

    return SimpleNamespace(
        module=module,
        real=real,
        dim=dim,
        vec3=vec3,
        vec6=vec6,
        mat33=mat33,
        t=t,
        W=W,
        dWdr=dWdr,
        mf=mf,
        balsara=balsara,
        monaghan=monaghan,
        report=report,
        particle_at=particle_at,
        begin_step=begin_step,
        reduce_time_step=reduce_time_step,
        finalize_step=finalize_step,
        integrate=integrate,
        diagnostics=diagnostics,
        bounding_box=bounding_box,
        move_walls=move_walls,
        probe_reduce=probe_reduce,
    )
