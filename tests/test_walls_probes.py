"""Rigid walls (inclined, moving, free impactors) and probes."""

import h5py
import numpy as np
import pytest

from sph_warp import parse_case
from sph_warp.simulation import Simulation

BLOCK = """
[simulation]
dimension = 2
end_time = 4.0e-5
output_interval = 1.0e-5
energy_interval = 2.0e-6
precision = "f64"

[artificial_viscosity]
alpha = 0.1
beta = 0.0

[materials.soft]
density = 1000.0
shear_modulus = 0.3e9
eos = { type = "linear", bulk_modulus = 0.6e9 }

[[bodies]]
name = "block"
material = "soft"
shape = { type = "rectangle", min = [0.0, 0.0], max = [10.0e-3, 5.0e-3] }
spacing = 0.25e-3
"""


def test_free_impactor_conserves_momentum_and_energy(device):
    """A rigid planar impactor of the block's mass hits it at 20 m/s: impactor + particles conserve momentum to
    round-off and energy to 1 %; the impactor hands most of its momentum to the block."""
    text = BLOCK + """
[[walls]]
point = [0.0, 5.2e-3]
normal = [0.0, -1.0]
velocity = [0.0, -20.0]
mass = 0.05
"""
    sim = Simulation(parse_case(text, "impactor.toml"), device=device)
    s = sim.solver
    s.initialize()
    d0 = s.diagnostics()
    assert d0["momentum"][1] == pytest.approx(-1.0, rel=1e-12)  # 0.05 kg/m x 20 m/s
    worst_p = worst_e = 0.0
    for k in range(1, 11):
        s.advance(k * 4.0e-6)
        d = s.diagnostics()
        worst_p = max(worst_p, abs(d["momentum"][1] - d0["momentum"][1]))
        worst_e = max(worst_e, abs(d["total"] - d0["total"]) / d0["total"])
    assert worst_p < 1e-12
    assert worst_e < 0.01
    assert d["wall_velocity"][0][1] > -8.0  # slowed from -20 m/s
    assert d["kinetic"] > 0.5 * d0["wall_kinetic"]


def test_prescribed_wall_motion_and_frictionless_incline(tmp_path, device):
    """A wall moving at prescribed velocity keeps it (p = p0 + v t); a frictionless wall inclined at 75 deg
    takes impulse along its normal only."""
    c, s15 = np.cos(np.radians(15.0)), np.sin(np.radians(15.0))
    text = BLOCK + f"""
[[walls]]   # a piston pressing on the block at a prescribed 20 m/s
point = [0.0, 5.05e-3]
normal = [0.0, -1.0]
velocity = [0.0, -20.0]

[[walls]]   # a frictionless floor inclined at 15 deg to the horizontal (75 deg to the block's motion)
point = [0.0, -0.2e-3]
normal = [{s15}, {c}]
"""
    sim = Simulation(parse_case(text, "walls.toml"), device=device)
    res = sim.run(str(tmp_path), quiet=True)
    with h5py.File(res.path) as f:
        mo = f["walls/motion"][:]
        t = mo[:, 0]
        np.testing.assert_allclose(mo[:, 2], 5.05e-3 - 20.0 * t, rtol=0, atol=1e-12)  # wall 0, p_y
        np.testing.assert_allclose(mo[:, 5], -20.0)  # wall 0, v_y
        imp = sim.solver.wall_impulse.numpy()[1]
    n = np.array([s15, c, 0.0])
    assert np.linalg.norm(imp) > 0.0
    assert np.linalg.norm(imp - np.dot(imp, n) * n) < 1e-12 * np.linalg.norm(imp)


def test_probes_match_frame_data(tmp_path, device):
    text = BLOCK + """
[[walls]]
point = [0.0, 5.2e-3]
normal = [0.0, -1.0]
velocity = [0.0, -20.0]
mass = 0.05

[[probes]]
name = "top"
region = { type = "rectangle", min = [2.0e-3, 3.5e-3], max = [8.0e-3, 5.0e-3] }

[[probes]]
name = "bottom_left"
region = { type = "circle", center = [1.0e-3, 1.0e-3], radius = 1.0e-3 }
material = "soft"
"""
    case = parse_case(text, "probes.toml")
    sim = Simulation(case, device=device)
    res = sim.run(str(tmp_path), quiet=True)
    with h5py.File(res.path) as f:
        x0 = f["frames/000000/x"][:]
        sel = {"top": (x0[:, 0] > 2.0e-3) & (x0[:, 0] < 8.0e-3) & (x0[:, 1] > 3.5e-3),
               "bottom_left": np.sum((x0[:, :2] - 1.0e-3) ** 2, axis=1) < 1.0e-6}
        for name, m in sel.items():
            rows = f[f"probes/{name}"][:]
            assert f[f"probes/{name}"].attrs["num_particles"] == m.sum() > 5
            assert rows.shape[0] == f["energy"].shape[0]
            for key in sorted(f["frames"]):
                fr = f["frames"][key]
                row = rows[np.argmin(np.abs(rows[:, 0] - fr.attrs["time"]))]
                p, vm = fr["pressure"][:][m], fr["von_mises"][:][m]
                np.testing.assert_allclose(row[1:], [p.mean(), p.min(), p.max(), vm.mean(), vm.max()], rtol=1e-10, atol=1e-6)
        assert f["probes/top"][:, 3].max() > 1.0e5  # the impactor pressed the top


@pytest.mark.parametrize("point,normal,expect", [
    ("[0.0, 6.0e-3]", "[0.0, -3.0]", [0.0, -1.0]),
    ("[-1.0e-3, -1.0e-3]", "[1.0e200, 1.0e200]", [0.5**0.5, 0.5**0.5]),
    ("[11.0e-3, 0.0]", "[-1.0e-200, 0.0]", [-1.0, 0.0]),
])
def test_wall_normal_is_normalised_whatever_its_scale(point, normal, expect):
    """A normal of any length, even one whose square would overflow or underflow, loads as the unit vector
    (it used to become the zero vector for components of 1e200)."""
    case = parse_case(BLOCK + f"\n[[walls]]\npoint = {point}\nnormal = {normal}\n")
    np.testing.assert_allclose(case.walls[0]["normal"], expect, rtol=1e-15)
