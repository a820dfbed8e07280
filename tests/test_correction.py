"""Gradient corrections inside the solver: exact velocity gradients of linear fields at every particle."""

import numpy as np
import pytest

from sph_warp import parse_case
from sph_warp.simulation import Simulation

G_SHEAR = 1.0e6


def block(dim, correction, kernel="cubic_spline"):
    shape = ('{ type = "rectangle", min = [0.0, 0.0], max = [8.0e-3, 6.0e-3] }' if dim == 2 else
             '{ type = "box", min = [0.0, 0.0, 0.0], max = [6.0e-3, 6.0e-3, 6.0e-3] }')
    return f"""
[simulation]
dimension = {dim}
end_time = 1.0
time_step = 1.0e-7
precision = "f64"
kernel = "{kernel}"
gradient_correction = "{correction}"
density_ratio_range = [0.01, 100.0]

[artificial_viscosity]
alpha = 0.0
beta = 0.0

[materials.m]
density = 1000.0
shear_modulus = {G_SHEAR}
eos = {{ type = "linear", bulk_modulus = 1.0e9 }}

[[bodies]]
name = "b"
material = "m"
shape = {shape}
spacing = 0.5e-3
"""


def strain_rate_after_one_step(dim, correction, jitter, device, kernel="cubic_spline"):
    """Impose v = A x + b, take one step of dt from zero stress; return (D measured from s and rho, D exact,
    boundary mask). With s0 = 0: s1 = 2 G dt dev(D) and rho1 = rho0 (1 - dt tr D)."""
    sim = Simulation(parse_case(block(dim, correction, kernel), "block.toml"), device=device)
    rng = np.random.default_rng(5)
    x = sim.state.x.numpy()
    dx = 0.5e-3
    x[:, :dim] += rng.uniform(-jitter, jitter, (len(x), dim)) * dx
    sim.state.x.assign(x)
    A = np.zeros((3, 3))
    A[:dim, :dim] = rng.uniform(-100.0, 100.0, (dim, dim))
    b = np.zeros(3)
    b[:dim] = rng.uniform(-1.0, 1.0, dim)
    sim.state.v.assign(x @ A.T + b)
    s = sim.solver
    s.initialize()
    dt = 1.0e-7
    s.advance(dt, max_steps=1)
    # after the drift x1 = x0 + dt v the same velocities are linear in x1 with gradient A (I + dt A)^-1
    grad = A @ np.linalg.inv(np.eye(3) + dt * A)
    D = 0.5 * (grad + grad.T)
    if dim == 2:
        D[2, 2] = 0.0
    rho = sim.state.rho.numpy()
    trD = (1.0 - rho / 1000.0) / dt
    sv = sim.state.s.numpy() / (2.0 * G_SHEAR * dt)
    Dm = np.zeros((len(x), 3, 3))
    for a, (i, j) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (2, 0))):
        Dm[:, i, j] = sv[:, a]
        Dm[:, j, i] = sv[:, a]
    Dm += (trD / 3.0)[:, None, None] * np.eye(3)
    lo, hi = x[:, :dim].min(axis=0), x[:, :dim].max(axis=0)
    boundary = np.any((x[:, :dim] - lo < 2.7 * 0.65e-3) | (hi - x[:, :dim] < 2.7 * 0.65e-3), axis=1)
    return Dm, D, boundary


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("correction", ["kernel_gradient", "mls"])
@pytest.mark.parametrize("jitter", [0.0, 0.25])
def test_corrected_gradient_exact_for_linear_fields(dim, correction, jitter, device):
    """Regular and randomly perturbed particles, interior and boundary, fp64: the kernel-gradient and MLS
    corrections reproduce the strain rate of a linear velocity field to 1e-8 at every particle."""
    Dm, D, boundary = strain_rate_after_one_step(dim, correction, jitter, device)
    err = np.max(np.abs(Dm - D), axis=(1, 2)) / np.max(np.abs(D))
    assert boundary.sum() > 10 and (~boundary).sum() > 3
    assert err.max() < 1e-8, (err[boundary].max(), err[~boundary].max())


def test_plain_and_shepard_gradients_fail_at_the_boundary(device):
    """The defect Matsubara et al. documents: SPH1 (eq 9 here) and the Shepard form (SPH2) are exact in the interior of a
    regular lattice but wrong by O(1) at the boundary, where the kernel support is cut."""
    for correction in ("none", "shepard"):
        Dm, D, boundary = strain_rate_after_one_step(2, correction, 0.0, device)
        err = np.max(np.abs(Dm - D), axis=(1, 2)) / np.max(np.abs(D))
        deep = ~boundary
        assert err[boundary].max() > 0.1
        if correction == "shepard":
            # normalisation by the Shepard sum fixes the interior partition-of-unity error only
            assert err[deep].max() < 0.05
        else:
            assert err[deep].max() < 0.05
