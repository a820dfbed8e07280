"""Gradient operators of Matsubara et al. (kernels/operators.py, sph_warp/operators.py) and the smoke versions of the
derivative and speed/accuracy studies (sph_warp/studies)."""

import os

import numpy as np
import pytest

from sph_warp.errors import InputError
from sph_warp.operators import METHODS, SOLVER_METHODS, gradient, mps_number_density
from sph_warp.studies import fit_rate

KERNEL = "quartic"  # Matsubara et al. eq (24)
RATIO = 1.3  # h / dx; support 2h = 2.6 dx


def lattice(n, dim, jitter=0.0, seed=0):
    """Cell-centred n^dim lattice on the unit square/cube, perturbed by up to `jitter` spacings per axis.
    Returns (x, dx, distance to the nearest face)."""
    dx = 1.0 / n
    ax = (np.arange(n) + 0.5) * dx
    x = np.stack(np.meshgrid(*([ax] * dim), indexing="ij"), -1).reshape(-1, dim)
    if jitter > 0.0:
        x = x + np.random.default_rng(seed).uniform(-jitter, jitter, x.shape) * dx
    return x, dx, np.minimum(x, 1.0 - x).min(axis=1)


def linear_errors(method, dim, jitter, device, n=None, precision="f64", kernel=KERNEL):
    """max |grad u - A| / max |A| of u = A x + b over (interior, boundary) particles; boundary: within the
    support radius 2h of a face."""
    n = n or (16 if dim == 2 else 8)
    x, dx, dist = lattice(n, dim, jitter, seed=dim)
    rng = np.random.default_rng(42)
    A = rng.uniform(-1.0, 1.0, (dim, dim))
    b = rng.uniform(-1.0, 1.0, dim)
    h = RATIO * dx
    G = gradient(x, x @ A.T + b, dx**dim, h, method=method, kernel=kernel, dim=dim, device=device,
                 precision=precision)
    e = np.abs(G - A).max(axis=(1, 2)) / np.abs(A).max()
    boundary = dist < 2.0 * h
    assert boundary.sum() > 10 and (~boundary).sum() >= 4
    return e[~boundary].max(), e[boundary].max()


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("jitter", [0.0, 0.25])
def test_corrected_operators_exact_for_linear_fields(dim, jitter, device):
    """MLS, the least squares through u_i and the kernel-gradient correction reproduce the gradient of a linear
    field at interior and boundary particles, regular and random, to 1e-8 in fp64 (first-order consistency)."""
    for method in ("mls", "mls_centred", "kgc"):
        interior, boundary = linear_errors(method, dim, jitter, device)
        assert interior < 1e-8 and boundary < 1e-8, (method, interior, boundary)


def test_sph1_defect_at_the_boundary(device):
    """The defect Matsubara et al. documents (section 2, eq (11)): without the boundary integral, SPH is wrong where the
    support is cut. On a regular 2D lattice the difference form (the solver's "none") is off by the missing
    moment of the kernel, O(1) at the boundary (more than 30 % of |A|) but only the lattice moment error inside
    (< 1 %, not zero either); the literal eq (7) also carries u_i sum_j V_j grad W_ij ~ u/h at the boundary, so
    its error doubles when dx halves."""
    inner, edge = linear_errors("sph1_diff", 2, 0.0, device)
    assert edge > 0.3
    assert 1e-4 < inner < 1e-2
    e16 = linear_errors("sph1", 2, 0.0, device, n=16)[1]
    e32 = linear_errors("sph1", 2, 0.0, device, n=32)[1]
    assert e16 > 1.0
    assert e32 / e16 == pytest.approx(2.0, rel=0.15)
    # the corrected forms remove it: exact at the same particles (previous test), also in fp32 to round-off
    for method in ("kgc", "mls_centred", "mls"):
        assert max(linear_errors(method, 2, 0.25, device, precision="f32", kernel="cubic_spline")) < 1e-4


def quadratic(x):
    X, Y = x[:, 0], x[:, 1]
    u = np.stack([0.5 * X**2 + 0.3 * X * Y - 0.2 * Y**2, -0.4 * X**2 + 0.1 * X * Y + 0.6 * Y**2], 1)
    G = np.empty((len(x), 2, 2))
    G[:, 0, 0], G[:, 0, 1] = X + 0.3 * Y, 0.3 * X - 0.4 * Y
    G[:, 1, 0], G[:, 1, 1] = -0.8 * X + 0.1 * Y, 0.1 * X + 1.2 * Y
    return u, G


def quadratic_errors(method, jitter, device, sizes=(16, 32, 64)):
    """Per size: (dx, max error over boundary particles, RMS error over interior particles)."""
    out = []
    for n in sizes:
        x, dx, dist = lattice(n, 2, jitter, seed=n)
        u, Ge = quadratic(x)
        h = RATIO * dx
        e = np.abs(gradient(x, u, dx * dx, h, method=method, kernel=KERNEL, dim=2, device=device) - Ge).max(axis=(1, 2))
        b = dist < 2.0 * h
        out.append((dx, e[b].max(), np.sqrt(np.mean(e[~b] ** 2))))
    return np.array(out)


# Expected orders in dx of the gradient error of a quadratic field u (h / dx fixed, so the support shrinks with dx):
#   boundary, regular lattice:
#     kgc, mls, mls_centred  1: exact for linear fields, so the error is the quadratic term sum V (d^T Q d) grad W,
#                               which no longer cancels on the one-sided stencil: O(h).
#     sph1_diff, mps         0: the cut kernel's first moment is not the identity, an O(1) error in the linear part.
#     sph1                  -1: eq (7) adds u_i sum_j V_j grad W_ij, which is O(u / h) where the support is cut.
#   interior, random lattice (up to 0.2 dx offsets):
#     kgc, mls, mls_centred  1: the quadratic term no longer cancels on an asymmetric stencil: O(h).
#     sph1_diff, mps         0: the first moment misses the identity by O(jitter), independent of h.
#   interior, regular lattice: kgc, mls, mps exact (symmetric stencils cancel the even quadratic term and their
#     first moment is exact); sph1_diff keeps the lattice moment error, order 0.
EXPECTED = [
    ("kgc", 0.0, "boundary", 1.0), ("mls", 0.0, "boundary", 1.0), ("mls_centred", 0.0, "boundary", 1.0),
    ("sph1_diff", 0.0, "boundary", 0.0), ("mps", 0.0, "boundary", 0.0), ("sph1", 0.0, "boundary", -1.0),
    ("kgc", 0.2, "interior", 1.0), ("mls", 0.2, "interior", 1.0), ("mls_centred", 0.2, "interior", 1.0),
    ("sph1_diff", 0.2, "interior", 0.0), ("mps", 0.2, "interior", 0.0), ("sph1_diff", 0.0, "interior", 0.0),
]


def test_quadratic_field_convergence_orders(device):
    """Measured orders of the quadratic field's gradient error over dx = 1/16, 1/32, 1/64 match the expected ones
    (table above) within +-0.3; the symmetric interior stencils of kgc, mls and MPS are exact."""
    cache = {}
    for method, jitter, region, expected in EXPECTED:
        key = (method, jitter)
        if key not in cache:
            cache[key] = quadratic_errors(method, jitter, device)
        r = cache[key]
        order = fit_rate(r[:, 0], r[:, 1] if region == "boundary" else r[:, 2])
        assert order == pytest.approx(expected, abs=0.3), (method, jitter, region, order, r)
    for method in ("kgc", "mls", "mps"):
        assert cache[(method, 0.0)][:, 2].max() < 1e-10, method
    # first order at the boundary with a small constant: at dx = 1/64 the corrected error is 1.4 % of |grad u|,
    # the difference form's 89 %
    assert cache[("kgc", 0.0)][-1, 1] < 0.03
    assert cache[("sph1_diff", 0.0)][-1, 1] > 0.5


SOLVER_BLOCK = """
[simulation]
dimension = 2
end_time = 1.0
time_step = 1.0e-7
precision = "f64"
gradient_correction = "{correction}"
density_ratio_range = [0.01, 100.0]

[artificial_viscosity]
alpha = 0.0
beta = 0.0

[materials.m]
density = 1000.0
shear_modulus = 1.0e6
eos = {{ type = "linear", bulk_modulus = 1.0e9 }}

[[bodies]]
name = "b"
material = "m"
shape = {{ type = "rectangle", min = [0.0, 0.0], max = [8.0e-3, 6.0e-3] }}
spacing = 0.5e-3
"""


@pytest.mark.parametrize("correction", ["none", "shepard", "kernel_gradient", "mls"])
def test_operators_match_the_solver(correction, device):
    """SOLVER_METHODS[correction] computes the solver's velocity gradient: one step of the solver from zero stress
    with a non-linear velocity field on perturbed particles gives the strain rate D (deviator from s = 2 G dt
    dev D, trace from rho = rho0 (1 - dt tr D)); the operator on the drifted positions gives the same D at every
    particle, boundary included, to 1e-9 (fp64)."""
    from sph_warp import parse_case
    from sph_warp.simulation import Simulation

    sim = Simulation(parse_case(SOLVER_BLOCK.format(correction=correction), "block.toml"), device=device)
    x = sim.state.x.numpy().copy()  # a copy: on the CPU .numpy() is a view that the step would move
    x[:, :2] += np.random.default_rng(8).uniform(-0.25, 0.25, (len(x), 2)) * 0.5e-3
    sim.state.x.assign(x)
    k = 2.0 * np.pi / 8.0e-3
    v = np.zeros_like(x)
    v[:, 0] = np.sin(k * x[:, 0]) * np.cos(0.7 * k * x[:, 1])
    v[:, 1] = np.cos(1.3 * k * x[:, 0]) + 0.5 * np.sin(k * x[:, 1])
    sim.state.v.assign(v)
    dt = 1.0e-7
    sim.solver.initialize()
    sim.solver.advance(dt, max_steps=1)
    x1 = x + dt * v  # the drift happens before the strain rate (a = 0 at t = 0: no stress, no viscosity)
    rho = sim.state.rho.numpy()
    sv = sim.state.s.numpy() / (2.0 * 1.0e6 * dt)
    D = np.zeros((len(x), 2, 2))
    tr = (1.0 - rho / 1000.0) / dt
    D[:, 0, 0], D[:, 1, 1], D[:, 0, 1] = sv[:, 0] + tr / 3.0, sv[:, 1] + tr / 3.0, sv[:, 3]
    D[:, 1, 0] = D[:, 0, 1]
    G = gradient(x1[:, :2], v[:, :2], 0.25e-6, sim.model.h, method=SOLVER_METHODS[correction], kernel="cubic_spline",
                 dim=2, device=device)
    Dop = 0.5 * (G + np.transpose(G, (0, 2, 1)))
    scale = np.abs(D).max()
    assert scale > 100.0  # 1/s: a real strain rate
    assert np.abs(Dop - D).max() / scale < 1e-9


def test_operator_arguments_and_mps_density(device):
    """Unknown operators fail early; the MPS n0 is the lattice sum that makes eq (16) exact in the interior."""
    with pytest.raises(ValueError, match="unknown gradient operator"):
        gradient(np.zeros((4, 2)), np.zeros(4), 1.0, 1.0, method="sph3")
    assert set(SOLVER_METHODS.values()) <= set(METHODS)
    # square lattice, r < 2.6 dx: 4 at dx, 4 at sqrt2 dx, 4 at 2 dx, 8 at sqrt5 dx
    n0 = mps_number_density(1.0, 2.6, 2, "inverse_power")
    assert n0 == pytest.approx(4.0 + 4.0 / np.sqrt(2.0) + 4.0 / 2.0 + 8.0 / np.sqrt(5.0), rel=1e-12)
    x, dx, dist = lattice(12, 2)
    f = 3.0 * x[:, 0] - 2.0 * x[:, 1]  # a scalar field
    g, counts = gradient(x, f, dx * dx, RATIO * dx, method="mps", dim=2, device=device, return_counts=True)
    inner = dist > 2.0 * RATIO * dx
    assert counts[inner].min() == counts[inner].max() == 20
    np.testing.assert_allclose(g[inner], np.tile([3.0, -2.0], (inner.sum(), 1)), atol=1e-12)


def test_study_derivatives_smoke(tmp_path, device):
    """The coarse derivatives study: S_E of the corrected operators converges (about N^-1/2, first order in dx),
    SPH1 diverges, the corrected operators are exact for linear fields and several times more accurate at the
    boundary than the difference form; every table and plot is written."""
    from sph_warp.studies import derivatives

    out = tmp_path / "der"
    res = derivatives.run(str(out), smoke=True, device=device, quiet=True)
    rate = {r["method"]: r["rate_SE_vs_N"] for r in res["timoshenko_rates"]}
    for m in ("mls", "kgc", "mls_centred"):
        assert 0.35 < rate[m] < 0.75, (m, rate[m])
    assert rate["sph1"] < -0.3 and rate["sph2"] < -0.3
    for r in res["linear"]:
        if r["method"] in ("mls", "mls_centred", "kgc"):
            assert r["boundary_max"] < 1e-8 and r["interior_max"] < 1e-8, r
        if r["method"] == "sph1_diff":
            assert r["boundary_max"] > 0.3
    conv = {(r["arrangement"], r["method"]): r for r in res["convergence_rates"]}
    for arrangement in ("regular", "random"):
        assert conv[(arrangement, "kgc")]["order_boundary"] > 0.8
        assert conv[(arrangement, "sph1_diff")]["rms_boundary_finest"] > 2.0 * conv[(arrangement, "kgc")]["rms_boundary_finest"]
    names = set(os.listdir(out))
    assert {"derivatives.md", "timoshenko_SE.csv", "timoshenko_rates.csv", "sincos_errors.csv", "sincos_lines.csv",
            "linear_consistency.csv", "sincos_convergence.csv"} <= names
    if res["plots"]:
        assert {"timoshenko_SE.png", "sincos_lines_regular.png", "boundary_convergence.png"} <= names
    assert "S_E" in (out / "derivatives.md").read_text()


def test_study_tradeoff_smoke(tmp_path, device):
    """The coarse speed/accuracy study: at 4 particles across the bar the kernel-gradient correction and the
    total-Lagrangian form get the period within 1 % while plain SPH is more than 5 % off (its free surfaces are too
    soft); the impact reference is a finite flattening; the correction cost and the tables are written."""
    from sph_warp.studies import tradeoff

    out = tmp_path / "tr"
    res = tradeoff.run(str(out), device=device, smoke=True, quiet=True)
    bar = {r["correction"]: r for r in res["rows"] if r["case"] == "bar"}
    assert bar["kernel_gradient"]["status"] == bar["none"]["status"] == "ok"
    assert bar["kernel_gradient"]["error"] < 0.01
    assert bar["total_lagrangian"]["status"] == "ok" and bar["total_lagrangian"]["error"] < 0.01
    assert bar["none"]["error"] > 0.05
    assert 0.05 < res["impact_reference"] < 0.2
    imp = [r for r in res["rows"] if r["case"] == "impact"]
    assert all(r["status"] == "ok" and 0.0 < r["value"] < 0.3 and r["rebound"] > 0.0 for r in imp)
    cost = {r["correction"]: r["relative_to_none"] for r in res["cost"]}
    assert cost["none"] == 1.0 and 0.5 < cost["kernel_gradient"] < 5.0 and 0.2 < cost["total_lagrangian"] < 5.0
    names = set(os.listdir(out))
    assert {"runs.csv", "pareto.csv", "reference.csv", "correction_cost.csv", "tradeoff.md"} <= names
    assert "Recommended settings" in (out / "tradeoff.md").read_text()


def test_study_command_dispatch(capsys):
    """`sph-warp study list` names the studies; an unknown name is bad input (exit code 2 in the CLI)."""
    import argparse

    from sph_warp.study_cli import add_study_command, cmd_study

    p = argparse.ArgumentParser()
    add_study_command(p.add_subparsers(dest="command"))
    assert cmd_study(p.parse_args(["study", "list"])) == 0
    listed = capsys.readouterr().out
    assert "derivatives" in listed and "tradeoff" in listed
    args = p.parse_args(["study", "derivatives", "--out", "x", "--smoke"])
    assert args.study_args == ["--out", "x", "--smoke"]
    with pytest.raises(InputError, match="unknown study"):
        cmd_study(p.parse_args(["study", "nope"]))
