"""Gradients of particle fields by the operators of Matsubara et al. (SPH1, SPH2, MPS, MLS) and the corrected SPH forms.

    from sph_warp.operators import gradient
    G = gradient(x, u, volume=dx**2, h=1.3 * dx, method="kgc", kernel="quartic", dim=2)
    strain_xx = G[:, 0, 0]

The device code is kernels/operators.py (its docstring gives each operator's formula and equation number);
this module builds the neighbour grid, uploads the arrays, launches and returns NumPy arrays. SI units: positions
[m], volumes [m^d] (m^2 in 2D), smoothing length h [m] (the support radius is 2h), the gradient in [field unit/m].
"""

import hashlib
import math

import numpy as np
import warp as wp

from .kernels.operators import METHODS, SOLVER_METHODS, make_gradient_kernel
from .kernels.smoothing import KERNELS, SUPPORT_FACTOR
from .neighbours import grid_for_points
from .kernels import forward_module
from .devices import resolve_device

__all__ = ["METHODS", "SOLVER_METHODS", "KERNELS", "gradient", "gradient_kernel", "mps_number_density"]

_CACHE = {}


def gradient_kernel(method, kernel="quartic", dim=2, precision="f64"):
    """The compiled Warp kernel of one operator (cached per process); see kernels/operators.py."""
    real = wp.float64 if precision == "f64" else wp.float32
    key = (method, kernel, int(dim), real.__name__)
    k = _CACHE.get(key)
    if k is None:
        name = "sph_warp_operators_" + hashlib.sha1(repr(key).encode()).hexdigest()[:12]
        k = make_gradient_kernel(method, kernel, int(dim), real, forward_module(name))
        _CACHE[key] = k
    return k


def mps_number_density(spacing, radius, dim=2, weight="inverse_power"):
    """n0 of Matsubara et al. eq (16): sum_j w(r_ij) over the neighbours (r < radius [m]) of a particle inside a square
    (cubic) lattice of spacing [m]. weight: "inverse_power" (eq (25), w = 1/r [1/m]) or "standard"
    (w = radius / r - 1 [-])."""
    m = int(math.ceil(radius / spacing)) + 1
    ax = np.arange(-m, m + 1, dtype=np.float64) * spacing
    grids = np.meshgrid(*([ax] * dim), indexing="ij")
    r = np.sqrt(sum(g * g for g in grids)).ravel()
    r = r[(r > 0.0) & (r < radius)]
    if weight == "inverse_power":
        return float(np.sum(1.0 / r))
    if weight == "standard":
        return float(np.sum(radius / r - 1.0))
    raise ValueError(f"unknown MPS weight {weight!r}; choose 'inverse_power' or 'standard'")


def _as_points(a, n_cols=3, name="x"):
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[1] > n_cols:
        raise ValueError(f"{name} must have shape (n, <= {n_cols}), got {a.shape}")
    out = np.zeros((a.shape[0], 3))
    out[:, : a.shape[1]] = a
    return out


def gradient(x, field, volume, h, method="kgc", kernel="quartic", dim=2, device=None, precision="f64", n0=None,
             return_counts=False):
    """Gradient of a particle field at every particle.

    Args:
        x: positions [m], shape (n, dim) or (n, 3) (z = 0 in 2D).
        field: values at the particles, shape (n,) (a scalar) or (n, k) with k <= 3 (a vector, e.g. displacement
            [m] or velocity [m/s]).
        volume: particle volumes [m^d] (m^2 in 2D), a number or shape (n,).
        h: smoothing length [m]; the support radius (Matsubara et al.'s h) is 2h.
        method: one of METHODS ("sph1", "sph2", "sph1_diff", "sph2_diff", "mps", "mps_std", "mls",
            "mls_centred", "kgc"); SOLVER_METHODS maps the solver's gradient_correction to these.
        kernel: smoothing kernel of kernels/smoothing.py ("quartic" = Matsubara et al. eq (24), "cubic_spline",
            "wendland_c2"); MPS ignores it (its weight is eq (25) or r_e/r - 1).
        dim: 2 or 3.
        device: Warp device ("cpu", "cuda:0").
        precision: "f64" or "f32" (the whole computation).
        n0: MPS reference number density (weight units); default mps_number_density on a lattice of spacing
            mean(volume)^(1/dim) with radius 2h.
        return_counts: also return the number of neighbours of every particle inside the support.

    Returns:
        gradient [field unit / m]: shape (n, dim) for a scalar field, (n, k, dim) for a vector field, with
        G[i, a, b] = d field_a / d x_b at particle i (float64 NumPy). With return_counts, (gradient, counts).
    """
    device = resolve_device(device)
    if method not in METHODS:
        raise ValueError(f"unknown gradient operator {method!r}; choose one of {', '.join(METHODS)}")
    if kernel not in KERNELS:
        raise ValueError(f"unknown smoothing kernel {kernel!r}; choose one of {', '.join(KERNELS)}")
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim}")
    if precision not in ("f32", "f64"):
        raise ValueError(f"precision must be 'f32' or 'f64', got {precision!r}")
    if not h > 0.0:
        raise ValueError(f"h must be > 0 m, got {h}")
    xp = _as_points(x, 3, "x")
    n = len(xp)
    scalar = np.ndim(field) == 1
    f = np.asarray(field, dtype=np.float64)
    k_cols = 1 if scalar else f.shape[1]
    fp = _as_points(f, 3, "field")
    if fp.shape[0] != n:
        raise ValueError(f"field has {fp.shape[0]} rows, x has {n}")
    vol = np.broadcast_to(np.asarray(volume, dtype=np.float64), (n,)).copy()
    if n0 is None:
        n0 = 1.0
        if method in ("mps", "mps_std"):
            spacing = float(np.mean(vol)) ** (1.0 / dim)
            n0 = mps_number_density(spacing, SUPPORT_FACTOR * h, dim,
                                    "inverse_power" if method == "mps" else "standard")
    real = wp.float64 if precision == "f64" else wp.float32
    npr = np.float64 if precision == "f64" else np.float32
    vec3 = wp.types.vector(3, dtype=real)
    mat33 = wp.types.matrix((3, 3), dtype=real)
    kern = gradient_kernel(method, kernel, dim, precision)
    with wp.ScopedDevice(device):
        grid, xa = grid_for_points(xp.astype(npr), SUPPORT_FACTOR * h, dim, device, real)
        ua = wp.array(fp.astype(npr), dtype=vec3)
        va = wp.array(vol.astype(npr), dtype=real)
        out = wp.zeros(n, dtype=mat33)
        counts = wp.zeros(n, dtype=wp.int32)
        wp.launch(kern, dim=n, inputs=[grid.id, xa, ua, va, real(h), real(n0)], outputs=[out, counts])
        g = out.numpy().astype(np.float64)[:, :k_cols, :dim]
        c = counts.numpy()
    if scalar:
        g = g[:, 0, :]
    return (g, c) if return_counts else g
