"""Artificial stress (tensile instability) and delta-SPH density diffusion."""

import numpy as np
import pytest

from sph_warp import parse_case
from sph_warp.neighbours import neighbour_list
from sph_warp.simulation import Simulation
from sph_warp.studies.stability import tension_bar  # the same pulled bar the stability map uses


def min_pair_distance(x, R, device):
    nl = neighbour_list(x, R, dim=2, device=device)
    return min(float(np.min(np.linalg.norm(x[nl.of(i)] - x[i], axis=1))) for i in range(len(x)) if nl.counts[i])


def test_artificial_stress_removes_tensile_clumping(device):
    """A bar pulled to 10 % strain: plain SPH pairs particles up (the tensile instability, Swegle et al. 1995);
    with the Gray-Monaghan-Swift artificial stress the lattice stays regular."""
    out = {}
    for on in (False, True):
        if on:  # the case with the term says, when read, that it does not conserve energy in long runs
            with pytest.warns(UserWarning, match=r"bar\.toml: \[artificial_stress\] does not conserve"):
                case = parse_case(tension_bar(stress=on), "bar.toml")
        else:
            case = parse_case(tension_bar(stress=on), "bar.toml")
        sim = Simulation(case, device=device)
        sim.solver.initialize()
        sim.solver.advance(4.0e-4)
        assert sim.solver.trip() is None
        x = sim.state.x.numpy()
        strain = (x[:, 0].max() - x[:, 0].min()) / 39.0e-3 - 1.0
        assert strain == pytest.approx(0.10, abs=0.01)
        out[on] = min_pair_distance(x, 3.0e-3, device) / 1.0e-3
    assert out[False] < 0.4  # clumped: pairs at less than 0.4 dx
    assert out[True] > 0.75  # regular


def test_artificial_stress_keeps_energy_balance(device):
    """The artificial stress does work; that work enters the internal energy, so a free elastic collision
    still conserves total energy to 1 %."""
    from test_dynamics import collision_case

    text = collision_case(alpha=0.05, beta=0.0).replace("[artificial_viscosity]", "[artificial_stress]\n\n[artificial_viscosity]")
    with pytest.warns(UserWarning, match="collision.toml: .artificial_stress. does not conserve"):  # short: fine, but warned
        case = parse_case(text, "collision.toml")
    sim = Simulation(case, device=device)
    s = sim.solver
    s.initialize()
    e0 = s.diagnostics()["total"]
    worst = 0.0
    for k in range(1, 13):
        s.advance(k * 2.0e-6)
        assert s.trip() is None
        worst = max(worst, abs(s.diagnostics()["total"] - e0) / e0)
    assert worst < 0.01


def test_density_diffusion_is_the_laplacian(device):
    """delta-SPH term on a lattice at rest (every particle held). Its discrete form
    2 delta h c sum_j (rho_i - rho_j) x_ij.grad W / (r^2 + 0.01 h^2) m_j / rho_j expands to
    delta h c [ (rho0 / rho) lap(rho) - 2 rho0 |grad rho|^2 / rho^2 ] (Brookshaw Laplacian; the second term comes
    from the volumes m_j / rho_j). Checked for a linear and a quadratic density field, 3 %."""
    n, dx = 31, 1.0e-3
    text = f"""
[simulation]
dimension = 2
end_time = 1.0
time_step = 1.0e-7
precision = "f64"
density_ratio_range = [0.01, 100.0]

[density_diffusion]
delta = 0.1

[materials.water]
density = 1000.0
shear_modulus = 0.0
eos = {{ type = "tait", sound_speed = 100.0 }}

[[bodies]]
name = "square"
material = "water"
shape = {{ type = "rectangle", min = [0.0, 0.0], max = [{n * dx}, {n * dx}] }}
spacing = {dx}

[[constraints]]   # hold every particle: only the diffusion term changes the density
body = "square"
region = {{ type = "rectangle", min = [-1.0, -1.0], max = [1.0, 1.0] }}
"""
    h, rho0, delta = 1.3 * dx, 1000.0, 0.1
    for a, b in ((0.0, 2.0e4), (4.0e5, 0.0)):  # rho = 1000 + b x (linear) or 1000 + a |x - c|^2 (quadratic)
        sim = Simulation(parse_case(text, "dd.toml"), device=device)
        x = sim.state.x.numpy()
        c = np.array([n * dx / 2, n * dx / 2, 0.0])
        rel = x - c
        rho = rho0 + a * np.sum(rel**2, axis=1) + b * rel[:, 0]
        grad2 = (2.0 * a * rel[:, 0] + b) ** 2 + (2.0 * a * rel[:, 1]) ** 2
        lap = 4.0 * a
        sim.state.rho.assign(rho)
        sim.state.drho.assign(rho - rho0)  # the density equation's state variable
        s = sim.solver
        s.initialize()  # computes the sound speed; dt = 0, so nothing changes yet
        cs = sim.state.c.numpy().copy()
        s.advance(1.0e-7, max_steps=1)
        rate = (sim.state.rho.numpy() - rho) / 1.0e-7
        inner = np.max(np.abs(rel[:, :2]), axis=1) < (n / 2 - 3) * dx
        expected = delta * h * cs * (rho0 / rho * lap - 2.0 * rho0 * grad2 / rho**2)
        assert np.all(np.abs(expected[inner]) > 0.0)
        np.testing.assert_allclose(rate[inner], expected[inner], rtol=0.03)


def test_artificial_stress_pumps_energy_into_a_free_vibration(device):
    """Documents a defect of the Gray-Monaghan-Swift term (the reason a case that uses it warns): its force is not
    the gradient of a potential, so on a free elastic plate without viscosity it feeds the motion from the internal
    energy (single particles' specific internal energy goes negative) until the run blows up, within 1.6e4 steps
    (CPU f64: kinetic energy x13 at 1.2e4 steps, non-finite by 1.4e4). The same plate without it and without
    viscosity drifts slowly (+8 % over the 1.6e4 steps, growing about linearly) but does not blow up. With
    alpha = 0.05 the plain plate keeps its energy to 1e-3 over 1e5 steps and the term still blows it up after 5e4
    (the stability map's drift rows)."""
    import warnings

    from sph_warp.studies.stability import plate_mode, vibrating_plate

    steps = 16_000
    out = {}
    for on in (False, True):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            sim = Simulation(parse_case(vibrating_plate("f64", steps, stress=on, alpha=0.0), "plate.toml"), device=device)
        plate_mode(sim)  # the first longitudinal mode as initial velocity
        s = sim.solver
        s.initialize()
        e0 = s.diagnostics()["total"]
        end = sim.case.simulation["end_time"]
        worst, e_min = 0.0, 0.0
        for k in range(1, 9):
            s.advance(end * k / 8)
            total = s.diagnostics()["total"]
            if s.trip() is not None or not np.isfinite(total):
                worst = np.inf
                break
            worst = max(worst, abs(total - e0) / e0)
            e_min = min(e_min, float(sim.state.e.numpy().min()))
        out[on] = (worst, e_min)
    assert out[False][0] < 0.1  # no blow-up (a slow drift: +8 % measured)
    assert out[True][0] > 10.0  # blown up: the defect
    assert out[True][1] < -1.0  # fed from the internal energy [J/kg]; a strain energy cannot be negative
