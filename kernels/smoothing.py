"""SPH smoothing kernels W(r, h) and their radial derivatives dW/dr, in 1, 2 and 3 dimensions.

Every kernel here has compact support of radius 2h (h: smoothing length [m]); `r` is the distance [m]
between two points; W has units of 1/m^d and dW/dr of 1/m^(d+1).

- cubic_spline: the cubic B-spline of Monaghan & Lattanzio, the FEM-or-SPH paper eq (7) (the same function as
  Taddei et al. eq (6), written there with a different constant split):
      W = a_d / h^d * { 2/3 - q^2 + q^3/2      0 <= q < 1
                      { (2 - q)^3 / 6          1 <= q < 2,      q = r/h,
  a_1 = 1, a_2 = 15/(7 pi), a_3 = 3/(2 pi).
- wendland_c2: Wendland's C2 kernel with support 2h, (1 - q/2)^4 (2q + 1) in 2D/3D
  (a_2 = 7/(4 pi), a_3 = 21/(16 pi)) and (1 - q/2)^3 (1.5 q + 1) in 1D (a_1 = 5/8).
- quartic: the biquadratic (quartic) B-spline of Matsubara et al. eq (24), w = 1 - 6 s^2 + 8 s^3 - 3 s^4 with
  s = r/(2h) (the paper's h is the support radius, ours is 2h). Matsubara et al. gives the 2D constant 5/pi; the
  1D and 3D constants follow from the same normalisation: a_1 = 5/4, a_2 = 5/pi, a_3 = 105/(16 pi),
  each divided by (2h)^d.

`make_smoothing(kind, dim, real, module)` returns the pair of `@wp.func` (W, dWdr) specialised at compile
time for one kernel kind, dimension and scalar type. This file imports nothing but Warp.
"""

import math

import warp as wp

__all__ = ["KERNELS", "SUPPORT_FACTOR", "kernel_constant", "make_smoothing", "make_kernel_evaluator"]

KERNELS = ("cubic_spline", "wendland_c2", "quartic")

SUPPORT_FACTOR = 2.0
"""Support radius over smoothing length, R = 2h, for every kernel of this module."""


def kernel_constant(kind: str, dim: int) -> float:
    """Normalisation constant a_d of the kernel (see the module docstring)."""
    table = {
        "cubic_spline": {1: 1.0, 2: 15.0 / (7.0 * math.pi), 3: 3.0 / (2.0 * math.pi)},
        "wendland_c2": {1: 5.0 / 8.0, 2: 7.0 / (4.0 * math.pi), 3: 21.0 / (16.0 * math.pi)},
        # Matsubara et al. eq (24); 1D and 3D constants from the same normalisation
        "quartic": {1: 5.0 / 4.0, 2: 5.0 / math.pi, 3: 105.0 / (16.0 * math.pi)},
    }
    if kind not in table:
        raise ValueError(f"unknown smoothing kernel {kind!r}; choose one of {', '.join(KERNELS)}")
    if dim not in (1, 2, 3):
        raise ValueError(f"dimension must be 1, 2 or 3, got {dim}")
    return table[kind][dim]


def make_smoothing(kind: str, dim: int, real, module):
    """Build (W, dWdr) for `kind` in `dim` dimensions with scalar type `real` inside Warp module `module`."""
    a_d = kernel_constant(kind, dim)

    @wp.func(module=module)
    def inv_h_pow(h: real) -> real:
        # 1 / h^d, d fixed at compile time
        if wp.static(dim == 1):
            return real(1.0) / h
        elif wp.static(dim == 2):
            return real(1.0) / (h * h)
        else:
            return real(1.0) / (h * h * h)

    if kind == "cubic_spline":
        # the FEM-or-SPH paper eq (7)
        @wp.func(module=module)
        def W(r: real, h: real) -> real:
            q = r / h
            s = real(a_d) * inv_h_pow(h)
            if q < real(1.0):
                return s * (real(2.0) / real(3.0) - q * q + real(0.5) * q * q * q)
            elif q < real(2.0):
                t = real(2.0) - q
                return s * t * t * t / real(6.0)
            return real(0.0)

        @wp.func(module=module)
        def dWdr(r: real, h: real) -> real:
            q = r / h
            s = real(a_d) * inv_h_pow(h) / h
            if q < real(1.0):
                return s * (real(-2.0) * q + real(1.5) * q * q)
            elif q < real(2.0):
                t = real(2.0) - q
                return s * real(-0.5) * t * t
            return real(0.0)

    elif kind == "wendland_c2":
        if dim == 1:

            @wp.func(module=module)
            def W(r: real, h: real) -> real:
                q = r / h
                if q < real(2.0):
                    t = real(1.0) - real(0.5) * q
                    return real(a_d) * inv_h_pow(h) * t * t * t * (real(1.5) * q + real(1.0))
                return real(0.0)

            @wp.func(module=module)
            def dWdr(r: real, h: real) -> real:
                # d/dq [(1 - q/2)^3 (1.5 q + 1)] = -3 q (1 - q/2)^2
                q = r / h
                if q < real(2.0):
                    t = real(1.0) - real(0.5) * q
                    return real(a_d) * inv_h_pow(h) / h * real(-3.0) * q * t * t
                return real(0.0)

        else:

            @wp.func(module=module)
            def W(r: real, h: real) -> real:
                q = r / h
                if q < real(2.0):
                    t = real(1.0) - real(0.5) * q
                    t2 = t * t
                    return real(a_d) * inv_h_pow(h) * t2 * t2 * (real(2.0) * q + real(1.0))
                return real(0.0)

            @wp.func(module=module)
            def dWdr(r: real, h: real) -> real:
                # d/dq [(1 - q/2)^4 (2q + 1)] = -5 q (1 - q/2)^3
                q = r / h
                if q < real(2.0):
                    t = real(1.0) - real(0.5) * q
                    return real(a_d) * inv_h_pow(h) / h * real(-5.0) * q * t * t * t
                return real(0.0)

    elif kind == "quartic":
        # Matsubara et al. eq (24) with support radius 2h: s = r / (2h), normalised by (2h)^d
        scale = a_d / 2.0**dim

        @wp.func(module=module)
        def W(r: real, h: real) -> real:
            s = real(0.5) * r / h
            if s < real(1.0):
                s2 = s * s
                return real(scale) * inv_h_pow(h) * (real(1.0) - real(6.0) * s2 + real(8.0) * s2 * s - real(3.0) * s2 * s2)
            return real(0.0)

        @wp.func(module=module)
        def dWdr(r: real, h: real) -> real:
            # d/ds (1 - 6 s^2 + 8 s^3 - 3 s^4) = -12 s (1 - s)^2 ; ds/dr = 1/(2h)
            s = real(0.5) * r / h
            if s < real(1.0):
                t = real(1.0) - s
                return real(scale) * inv_h_pow(h) * real(0.5) / h * real(-12.0) * s * t * t
            return real(0.0)

    else:
        raise ValueError(f"unknown smoothing kernel {kind!r}; choose one of {', '.join(KERNELS)}")

    return W, dWdr


def make_kernel_evaluator(kind: str, dim: int, real, module):
    """Kernel `evaluate(r, h, W_out, dWdr_out)` tabulating W and dW/dr at distances r [m] (tests, plots)."""
    W, dWdr = make_smoothing(kind, dim, real, module)

    @wp.kernel(module=module)
    def evaluate(r: wp.array(dtype=real), h: real, w_out: wp.array(dtype=real), dw_out: wp.array(dtype=real)):
        i = wp.tid()
        w_out[i] = W(r[i], h)
        dw_out[i] = dWdr(r[i], h)

    return evaluate
