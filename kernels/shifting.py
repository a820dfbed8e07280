"""Particle shifting of weakly compressible fluids: the direction in which each fluid particle is moved off its
streamline to keep the particles evenly spread.

Fickian shifting (Lind et al. 2012, J. Comput. Phys. 231): a particle moves down the gradient of the particle
concentration, delta r_i = -D grad C_i, with

    grad C_i = sum_j V_j (1 + R (W_ij / W(dx))^4) grad_i W_ij

(the factor in brackets is their anti-clumping term, after Monaghan 2000, with R = 0.2 by default), and the
diffusion coefficient of Skillen et al. 2013 (Comput. Methods Appl. Mech. Engrg. 265), D = A h |v_i| dt, which
the integration applies (kernels/core.py, `integrate`). At a free surface, where the support is cut and grad C
points into the fluid, the component along the surface normal is removed (Lind et al. 2012): a particle whose
divergence of position, div r_i = -sum_j V_j (x_i - x_j) . grad_i W_ij (d inside the fluid in d dimensions, less
where the support is cut), is below a threshold moves only along the surface, whose outward normal is
n = -sum_j V_j grad_i W_ij / |...|.

The neighbours are those of the scene's updated-Lagrangian sums: particles of the same bond group (fixed boundary
particles included, so that a fluid particle is also shifted away from a wall it crowds), within 2h.

This file imports nothing but Warp and the standard library.
"""

from types import SimpleNamespace

import warp as wp

from .smoothing import SUPPORT_FACTOR

__all__ = ["make_shifting_kernels"]


def make_shifting_kernels(cfg, core):
    """The shifting stage of one scene, in the scene's module (`core` = kernels.core.make_core). `cfg` attributes
    read here: mixed (skip total-Lagrangian and rigid particles as neighbours), contact (skip particles of other
    bond groups), neighbour_list (the pairs from the Verlet list's rows instead of the grid)."""
    module = core.module
    real = core.real
    vec3 = core.vec3
    W, dWdr = core.W, core.dWdr
    particle_at = core.particle_at
    mixed = bool(cfg.mixed)
    separate = bool(cfg.contact)
    use_list = bool(cfg.neighbour_list)
    support = SUPPORT_FACTOR

    @wp.func(module=module)
    def shift_pair(i: int, j: int, gi: int, xi: vec3, h: real, R2: real, w_dx: real, r_ac: real,
                   x: wp.array(dtype=vec3), m: wp.array(dtype=real), rho: wp.array(dtype=real),
                   is_total: wp.array(dtype=wp.int32), group: wp.array(dtype=wp.int32),
                   gc_in: vec3, gs_in: vec3, div_in: real):
        """Particle j's share of particle i's concentration gradient with the anti-clumping term (gc [1/m]), of
        the plain kernel-gradient sum (gs [1/m]) and of the divergence of position (div [-])."""
        gc = gc_in
        gs = gs_in
        div = div_in
        ok = j != i
        if wp.static(mixed):
            ok = ok and is_total[j] == 0
        if wp.static(separate):
            ok = ok and group[j] == gi
        if ok:
            d = xi - x[j]
            r2 = wp.dot(d, d)
            if r2 < R2 and r2 > real(0.0):
                r = wp.sqrt(r2)
                dw_r = dWdr(r, h) / r
                gw = d * dw_r
                Vj = m[j] / rho[j]
                q = W(r, h) / w_dx
                q2 = q * q
                gc += Vj * (real(1.0) + r_ac * q2 * q2) * gw
                gs += Vj * gw
                div -= Vj * r2 * dw_r
        return gc, gs, div

    @wp.kernel(module=module)
    def shift_gradient(
        grid: wp.uint64,
        order: wp.array(dtype=wp.int32),
        nbr_cnt: wp.array(dtype=wp.int32),
        nbr: wp.array2d(dtype=wp.int32),
        x: wp.array(dtype=vec3),
        m: wp.array(dtype=real),
        rho: wp.array(dtype=real),
        is_total: wp.array(dtype=wp.int32),
        group: wp.array(dtype=wp.int32),
        fluid: wp.array(dtype=wp.int32),
        h: real,
        dx: real,
        r_ac: real,
        div_surface: real,
        cond: wp.array(dtype=wp.int32),
        shift: wp.array(dtype=vec3),
    ):
        """shift[i] = grad C_i [1/m] of a fluid particle (fluid[i] = 1), its normal part removed at a free surface;
        the integration moves the particle by -A h |v_i| dt shift[i]. Other particles keep shift = 0."""
        if cond[0] == 0:
            return
        i = particle_at(grid, order, wp.tid())
        if fluid[i] == 0:
            return
        gi = int(0)
        if wp.static(separate):
            gi = group[i]
        xi = x[i]
        R = real(support) * h
        R2 = R * R
        w_dx = W(dx, h)
        gc = vec3()
        gs = vec3()
        div = real(0.0)
        if wp.static(use_list):
            for kk in range(nbr_cnt[i]):
                gc, gs, div = shift_pair(i, nbr[kk, i], gi, xi, h, R2, w_dx, r_ac, x, m, rho, is_total, group,
                                         gc, gs, div)
        else:
            for j in wp.hash_grid_query(grid, xi, R):
                gc, gs, div = shift_pair(i, j, gi, xi, h, R2, w_dx, r_ac, x, m, rho, is_total, group, gc, gs, div)
        if div < div_surface:
            ln = wp.length(gs)
            if ln > real(0.0):
                nrm = -gs / ln
                gc = gc - wp.dot(gc, nrm) * nrm
        shift[i] = gc

    return SimpleNamespace(shift_gradient=shift_gradient)
