"""Neighbour search against brute force, and SPH interpolation of linear fields on a lattice."""

import numpy as np
import pytest

from sph_warp.kernels.smoothing import KERNELS
from sph_warp.neighbours import interpolate, neighbour_list


def brute_force(x, R):
    d2 = np.sum((x[:, None, :] - x[None, :, :]) ** 2, axis=-1)
    np.fill_diagonal(d2, np.inf)
    return [set(np.nonzero(row < R * R)[0]) for row in d2]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_neighbour_lists_equal_brute_force(dim, precision, device):
    rng = np.random.default_rng(11 + dim)
    n = 1500
    x = np.zeros((n, 3))
    # a cloud straddling the origin, with a far cluster that the grid's periodic hash must not alias in
    x[:, :dim] = rng.uniform(-1.3, 0.7, (n, dim))
    x[: n // 10, :dim] += 40.0
    R = 0.13 if dim == 2 else 0.29  # about 20 neighbours per point
    nl = neighbour_list(x.astype(np.float32 if precision == "f32" else np.float64), R, dim=dim, device=device,
                        precision=precision)
    ref = brute_force(x, R)
    # float32 may flip pairs that sit within rounding of the radius; exclude only those
    tol = 1e-5 if precision == "f32" else 0.0
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    for i in range(n):
        got = set(nl.of(i).tolist())
        diff = got ^ ref[i]
        assert all(abs(d[i, j] - R) <= tol * R for j in diff), (i, sorted(diff))
        assert i not in got
    assert nl.counts.sum() > 10 * n  # the test exercises real neighbourhoods


def lattice(n, dx, dim):
    ax = (np.arange(n) - (n - 1) / 2) * dx
    g = np.stack(np.meshgrid(*[ax] * dim, indexing="ij"), axis=-1).reshape(-1, dim)
    x = np.zeros((len(g), 3))
    x[:, :dim] = g
    return x


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kind", KERNELS)
def test_interpolation_reproduces_linear_field(kind, dim, device):
    """Interior particles of a lattice, fp64: the Shepard-normalised SPH interpolant (Matsubara et al. eq 9)
    reproduces f = a + b.x to 1e-6 (the lattice is symmetric about every interior particle, so
    sum_j V_j (x_j - x_i) W_ij = 0). The plain interpolant (eq 6) equals f_i sum_j V_j W_ij: it carries the
    lattice's partition-of-unity error (1e-5 to 2e-2 at h/dx = 1.3, depending on the kernel) and no other."""
    dx = 1.0e-3
    h = 1.3 * dx
    n = 17 if dim == 3 else 31
    x = lattice(n, dx, dim)
    vol = np.full(len(x), dx**dim)
    a, b = 3.0, np.array([250.0, -120.0, 75.0])
    b[dim:] = 0.0
    f = a + x @ b
    inner = np.abs(x[:, :dim]).max(axis=1) < (n - 1) / 2 * dx - 2.0 * h
    y = x[inner]
    assert len(y) > 20
    exact = a + y @ b
    val, wsum = interpolate(x, vol, f, y, h, kind=kind, dim=dim, shepard=True, device=device)
    assert np.max(np.abs(val - exact)) < 1e-6 * np.max(np.abs(exact))
    raw, wsum = interpolate(x, vol, f, y, h, kind=kind, dim=dim, shepard=False, device=device)
    assert np.max(np.abs(raw - exact * wsum)) < 1e-10 * np.max(np.abs(exact))
    assert np.max(np.abs(wsum - 1.0)) < 2e-2
