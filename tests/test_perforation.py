"""Plate perforation (cases/plate_*_2d.toml, coarse: 0.5 mm, plane strain): a 4340 steel cylinder against a clamped
2024 aluminium plate, Mie-Grueneisen + Johnson-Cook strength and failure in both, contact between the bodies."""

import numpy as np
import pytest

from sph_warp.case import parse_case
from sph_warp.simulation import Simulation
from sph_warp.studies.perforation import _case_text, recht_ipson, shot


def _case(name):
    import os

    return os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "cases", name)


def test_plate_perforates_at_3_km_s_and_stops_a_slow_projectile(device):
    """At 3 km/s the projectile goes through, losing speed but keeping most of it (the plate's areal mass is a
    fifth of the projectile's per width); material fails along the hole; the energy balance closes. At 100 m/s,
    far below the ballistic limit, the clamped plate stops it (its normal speed reaches zero) with no failure."""
    fast = shot(_case("plate_normal_2d.toml"), 3000.0, spacing=0.5e-3, device=device, precision="f64")
    assert fast["outcome"] == "perforated"
    assert 0.6 * 3000.0 < fast["v_residual"] < 0.95 * 3000.0
    assert abs(fast["v_residual_tangential"]) < 0.01 * fast["v_residual"]  # symmetric shot
    assert fast["failed_plate"] > 20 and fast["hole_mm"] > 6.0  # wider than the projectile
    assert abs(fast["energy_error"]) < 0.01
    slow = shot(_case("plate_normal_2d.toml"), 100.0, spacing=0.5e-3, device=device, precision="f64")
    assert slow["outcome"] == "stopped" and slow["failed_plate"] == 0


def test_perforation_conserves_momentum_without_clamps(device):
    """With the rim free, nothing external acts: contact, failure and debris keep the total momentum of projectile
    and plate to round-off (f64) through the perforation."""
    text, _, _ = _case_text(_case("plate_normal_2d.toml"), 0.5e-3)
    text = text[: text.index("[[constraints]]")]
    sim = Simulation(parse_case(text, "<free plate>"), device=device, precision="f64")
    s = sim.solver
    s.initialize()
    p0 = s.diagnostics()["momentum"][:2]
    s.advance(4.0e-6)
    assert s.trip() is None
    d = s.diagnostics()
    p1 = d["momentum"][:2]
    assert int((sim.state.damage.numpy() >= 1.0).sum()) > 20
    assert np.all(np.abs(p1 - p0) < 1.0e-10 * abs(p0[1])), (p0, p1)


def test_oblique_and_layered_targets(device):
    """At 30 degrees the projectile keeps a tangential velocity along its original direction; a plate with a
    bonded steel backing slows it more than the aluminium face alone would."""
    ob = shot(_case("plate_oblique_2d.toml"), 3000.0, spacing=0.5e-3, device=device)
    assert ob["outcome"] == "perforated" and abs(ob["angle_deg"] - 30.0) < 0.01
    assert ob["v_residual_tangential"] > 0.2 * ob["v_residual"]
    normal = shot(_case("plate_normal_2d.toml"), 3000.0, spacing=0.5e-3, device=device)
    layered = shot(_case("plate_composite_2d.toml"), 3000.0, spacing=0.5e-3, device=device)
    assert layered["outcome"] == "perforated"
    assert layered["v_residual"] < normal["v_residual"] - 100.0


def test_recht_ipson_fit_recovers_its_law():
    """The fit returns a of v_r = a sqrt(v0^2 - v_bl^2) exactly on data made from the law."""
    v0 = np.array([400.0, 800.0, 1500.0, 3000.0])
    a, dev = recht_ipson(v0, 0.8 * np.sqrt(v0 ** 2 - 300.0 ** 2), 300.0)
    assert abs(a - 0.8) < 1e-12 and dev < 1e-12


def test_study_needs_a_projectile(tmp_path):
    """A case without a body named projectile, or whose centre the study cannot rewrite (`center=[...]` without
    the spaces), is an input error naming the file and the key, and `sph-warp study perforation` exits 2 with it."""
    from sph_warp.cli import main
    from sph_warp.errors import InputError

    text = open(_case("plate_normal_2d.toml")).read()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('name = "projectile"', 'name = "bullet"'))
    with pytest.raises(InputError, match="projectile") as e:
        shot(str(bad), 3000.0)
    assert e.value.key == "bodies" and str(bad) in str(e.value)
    i = text.index("center = [", text.index('name = "projectile"'))
    tight = tmp_path / "tight.toml"
    tight.write_text(text[:i] + "center=[" + text[i + len("center = ["):])
    with pytest.raises(InputError) as e:
        shot(str(tight), 3000.0)
    assert e.value.key.endswith(".shape.center")
    assert main(["study", "perforation", "--out", str(tmp_path / "o"), "--case", str(bad), "--velocities", "3000",
                 "--device", "cpu"]) == 2
