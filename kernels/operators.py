"""Gradient operators of particle methods, after Matsubara et al. (Matsubara et al., derivative approximation of particle
methods): SPH1, SPH2, MPS, first-order MLS and the kernel-gradient (Randles-Libersky / Bonet-Lok) correction.

Every operator computes, for a vector field u sampled at the particles (displacements [m] or velocities [m/s]),
the gradient G_i[a, b] = d u_a / d x_b at every particle i (a 3x3 matrix; in 2D its z row and column are zero).
Neighbours come from a `wp.HashGrid` built on the positions (sph_warp/neighbours.py: grid_for_points); the
query returns candidates, so the distance is re-checked. The interaction radius is the kernel support R = 2h
(h: our smoothing length; Matsubara et al.'s h is the support radius R). V_j are particle volumes [m^d], d_ij = x_j - x_i,
grad_i W_ij = dW/dr(r_ij) (x_i - x_j) / r_ij (the solver's convention, kernels/core.py).

  sph1         Matsubara et al. eq (7): G_i = sum_j V_j u_j (x) grad_i W_ij. The paper writes "-sum V_j f_j grad w(x - x_j)"
               with the gradient taken with respect to x_j (the integration variable of eq (5)), which is
               -grad_i W_ij: both read the same. No difference u_j - u_i, so the missing boundary integral of
               eq (11) shows as an error ~ u_i / h where the support is cut.
  sph2         Matsubara et al. eq (10), the normalised (Shepard / corrective) form: eq (7) divided by the kernel sum
               S_i = sum_j V_j W_ij (self included) that normalises eq (9). (The extracted text of eq (10) is
               garbled; this is the reading "dividing Equations (6) and (7) by the sum total of kernel function".)
  sph1_diff    the difference form the solver uses (Lu et al. eq (9), gradient_correction = "none"):
               G_i = sum_j V_j (u_j - u_i) (x) grad_i W_ij; exact for constants everywhere.
  sph2_diff    sph1_diff divided by S_i (the solver's gradient_correction = "shepard").
  mps          Matsubara et al. eq (16): G_i = d / n0 sum_j (u_j - u_i) (x) d_ij / r_ij^2 w(r_ij), with the inverse-power
               weight of eq (25), w = r^-alpha (alpha = 1), cut at r_e = R; n0 is the particle number density
               sum_j w of an interior particle of the reference lattice (a run-time argument).
  mps_std      eq (16) with the usual MPS weight w = r_e / r - 1 (r < r_e = R).
  mls          first-order moving least squares (Matsubara et al. Fig. 4, ref [25]): at x_i fit u(x) ~ c0 + C (x - x_i)
               minimising sum_j V_j W_ij |u_j - c0 - C d_ij|^2 over the neighbours and i itself; G_i = C (the
               gradient of the local fit at its centre). Exact for linear fields.
  mls_centred  least squares through u_i (the solver's gradient_correction = "mls"):
               G_i = [sum_j V_j W_ij (u_j - u_i) (x) d_ij] [sum_j V_j W_ij d_ij (x) d_ij]^-1. Exact for linear fields.
  kgc          kernel-gradient corrected SPH (Randles & Libersky 1996; Bonet & Lok 1999; the solver's
               gradient_correction = "kernel_gradient"): G_i = [sum_j V_j (u_j - u_i) (x) grad_i W_ij] N_i^-1 with
               N_i = sum_j V_j d_ij (x) grad_i W_ij, i.e. grad_i W_ij replaced by the corrected N_i^-T grad_i W_ij.
               Exact for linear fields.

The correction matrices are inverted with the z row/column set to identity in 2D; a near-singular matrix (a
particle with too few neighbours) falls back to the uncorrected sum, as the solver does.

`make_gradient_kernel(method, kind, dim, real, module)` builds one kernel for one operator, smoothing kernel
(kernels/smoothing.py: "quartic" is Matsubara et al. eq (24), "cubic_spline", "wendland_c2"), dimension and scalar type.
This file imports nothing but Warp.
"""

import warp as wp

from .smoothing import SUPPORT_FACTOR, make_smoothing
from .tensor import make_inverse_or_identity

__all__ = ["METHODS", "SOLVER_METHODS", "make_gradient_kernel"]

METHODS = ("sph1", "sph2", "sph1_diff", "sph2_diff", "mps", "mps_std", "mls", "mls_centred", "kgc")
"""Operator names accepted by make_gradient_kernel."""

SOLVER_METHODS = {"none": "sph1_diff", "shepard": "sph2_diff", "kernel_gradient": "kgc", "mls": "mls_centred"}
"""simulation.gradient_correction -> the operator here that computes the same velocity gradient."""


def make_gradient_kernel(method, kind, dim, real, module):
    """Kernel `gradient(grid, x, u, vol, h, n0, grad, count)`.

    Inputs: grid id (a HashGrid built on x with cell >= 2h), x positions [m] (vec3), u the field (vec3, any unit),
    vol volumes [m^d], h smoothing length [m], n0 the MPS reference number density (weight units; unused by the
    other operators). Outputs: grad [u unit / m] (mat33, grad[i][a, b] = d u_a / d x_b), count: neighbours of i
    inside the support (self excluded)."""
    if method not in METHODS:
        raise ValueError(f"unknown gradient operator {method!r}; choose one of {', '.join(METHODS)}")
    if dim not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {dim}")
    vec3 = wp.types.vector(3, dtype=real)
    vec4 = wp.types.vector(4, dtype=real)
    mat33 = wp.types.matrix((3, 3), dtype=real)
    mat44 = wp.types.matrix((4, 4), dtype=real)
    W, dWdr = make_smoothing(kind, dim, real, module)
    support = SUPPORT_FACTOR
    d_over = float(dim)  # the factor d of Matsubara et al. eq (16)

    raw = method in ("sph1", "sph2")  # Matsubara et al. eqs (7), (10): u_j, not u_j - u_i
    shepard = method in ("sph2", "sph2_diff")
    kernel_sum = method in ("sph1", "sph2", "sph1_diff", "sph2_diff")
    mps = method in ("mps", "mps_std")
    inverse_power = method == "mps"
    full_mls = method == "mls"
    matrix_corrected = method in ("kgc", "mls_centred")
    kgc = method == "kgc"

    inverse_or_identity = make_inverse_or_identity(dim, real, module, 1.0e-10)

    @wp.kernel(module=module)
    def gradient(
        grid: wp.uint64,
        x: wp.array(dtype=vec3),
        u: wp.array(dtype=vec3),
        vol: wp.array(dtype=real),
        h: real,
        n0: real,
        # outputs
        grad: wp.array(dtype=mat33),
        count: wp.array(dtype=wp.int32),
    ):
        i = wp.tid()
        xi = x[i]
        ui = u[i]
        R = real(support) * h
        R2 = R * R
        inv_h = real(1.0) / h
        G = mat33()
        if wp.static(matrix_corrected):
            N = mat33()
        if wp.static(shepard):
            S = vol[i] * W(real(0.0), h)  # kernel sum, self included (Matsubara et al. eq (9) denominator)
        if wp.static(full_mls):
            # first-order MLS: moment matrix of p = (1, d/h) and right-hand side, self included (d = 0)
            wi = vol[i] * W(real(0.0), h)
            M = mat44()
            M[0, 0] = wi
            B = wp.outer(vec4(real(1.0), real(0.0), real(0.0), real(0.0)), ui) * wi
        nb = int(0)
        for j in wp.hash_grid_query(grid, xi, R):
            if j != i:
                dij = x[j] - xi  # x_j - x_i
                r2 = wp.dot(dij, dij)
                if r2 < R2 and r2 > real(0.0):
                    nb += 1
                    r = wp.sqrt(r2)
                    Vj = vol[j]
                    if wp.static(kernel_sum or kgc):
                        gw = dij * (-dWdr(r, h) / r)  # grad_i W_ij = dW/dr (x_i - x_j) / r
                    if wp.static(kernel_sum):
                        if wp.static(raw):
                            G += Vj * wp.outer(u[j], gw)  # Matsubara et al. eq (7)
                        else:
                            G += Vj * wp.outer(u[j] - ui, gw)  # Lu et al. eq (9)
                        if wp.static(shepard):
                            S += Vj * W(r, h)  # Matsubara et al. eq (10): normalised by the kernel sum
                    if wp.static(kgc):
                        G += Vj * wp.outer(u[j] - ui, gw)
                        N += Vj * wp.outer(dij, gw)  # sum_j V_j (x_j - x_i) (x) grad_i W_ij
                    if wp.static(mps):
                        if wp.static(inverse_power):
                            w = real(1.0) / r  # Matsubara et al. eq (25), alpha = 1
                        else:
                            w = R / r - real(1.0)  # the usual MPS weight
                        G += (w / r2) * wp.outer(u[j] - ui, dij)  # Matsubara et al. eq (16)
                    if wp.static(method == "mls_centred"):
                        wv = Vj * W(r, h) * inv_h * inv_h  # 1/h^2 keeps N O(1); the product G N^-1 is unchanged
                        G += wv * wp.outer(u[j] - ui, dij)
                        N += wv * wp.outer(dij, dij)
                    if wp.static(full_mls):
                        wv = Vj * W(r, h)
                        s = dij * inv_h
                        p = vec4(real(1.0), s[0], s[1], s[2])
                        M += wv * wp.outer(p, p)
                        B += wv * wp.outer(p, u[j])
        count[i] = nb
        if wp.static(kernel_sum):
            if wp.static(shepard):
                G = G / S
            grad[i] = G
        if wp.static(mps):
            grad[i] = G * (real(d_over) / n0)
        if wp.static(matrix_corrected):
            grad[i] = G * inverse_or_identity(N)
        if wp.static(full_mls):
            if wp.static(dim == 2):
                M[3, 3] = M[0, 0]
            C = wp.inverse(M) * B  # rows: c0, then the gradient times h along x, y, z
            Gm = mat33()
            for a in range(3):
                for b in range(wp.static(dim)):
                    Gm[a, b] = C[b + 1, a] * inv_h
            grad[i] = Gm

    return gradient
