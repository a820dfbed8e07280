"""Head impact (issue 5): a coarse head_simple run on the CPU shows coup compression and contrecoup tension."""

import os

import pytest

from sph_warp.studies.head import case_text, probe_summary, run_case, write_report


def test_coarse_head_simple_coup_and_contrecoup(tmp_path, device):
    """8 mm particles (Haar level 2 of the 2 mm phantom, about 4 000 particles), frontal impact at 30 m/s:
    positive pressure in the frontal brain and negative in the occipital brain within the first millisecond."""
    row = run_case("simple", str(tmp_path / "simple"), device, levels=2, end_time=0.8e-3, quiet=True)
    assert 2000 < row["particles"] < 8000
    assert row["coup_peak"] > 1.0e5            # compression at the impact side [Pa]
    assert row["contrecoup_min"] < -2.0e4      # tension at the opposite side [Pa]
    assert row["contrecoup_min_time"] < 0.8e-3
    # the pressure wave reaches the back after the front (brain sound speed 1450 m/s, 12 cm apart)
    assert row["coup_time"] > 0.0 and row["contrecoup_min_time"] > 5.0e-5
    # a 4.5 kg head stopping from 30 m/s in about a millisecond: a wall force of order 100 kN
    assert 2.0e4 < row["peak_force"] < 1.0e6
    md = write_report([row], str(tmp_path))
    assert "| simple |" in md
    assert os.path.exists(tmp_path / "head_study.md") and os.path.exists(tmp_path / "head_study.csv")
    again = probe_summary(str(tmp_path / "simple" / "head_simple.h5"))
    assert again["coup_peak"] == pytest.approx(row["coup_peak"])


def test_head_cases_validate():
    from sph_warp import parse_case

    for name in ("simple", "precise", "nahum"):
        path, text = case_text(name, levels=2)
        case = parse_case(text, path)
        assert {"brain", "bone"} <= set(case.materials)
        assert [p["name"] for p in case.probes] == ["coup", "contrecoup"]


def test_stopped_case_is_reported_up_to_its_last_good_state(tmp_path, device, monkeypatch):
    """A case the watchdog stops still gives a row: the probes up to the last good state, and the reason with the
    tripped particle's origin. Here the domain ends 0.5 mm ahead of the forehead (8 mm model moving at 30 m/s)."""
    from sph_warp.studies import head

    def tight(name, levels=None, phantom=None):
        path, text = case_text(name, levels, phantom)
        return path, text.replace("[simulation]\n", "[simulation]\ndomain = { min = [-0.2, -0.2, -0.3], "
                                                    "max = [0.2, 0.0845, 0.2] }\n", 1)

    monkeypatch.setattr(head, "case_text", tight)
    row = head.run_case("simple", str(tmp_path / "simple"), device, levels=2, end_time=0.2e-3, quiet=True)
    assert row["stopped"].startswith("at t = ") and "left the domain" in row["stopped"]
    # 0.5 mm at 30 m/s: the trip comes after about 17 us, long before the 0.2 ms end
    t_stop = float(row["stopped"].split()[3]) * 1e-3
    assert 1.0e-5 < t_stop < 3.0e-5
    # the front particle that left started at the forehead (y = 84 mm) and moves at the impact speed
    assert "m/s) started at [" in row["stopped"]
    x0 = [float(v) for v in row["stopped"].split("started at [")[1].split("]")[0].split(",")]
    assert x0[1] == pytest.approx(84.0, abs=0.1)
    assert "; 0 particles faster than 60 m/s" in row["stopped"]  # twice the impact speed
    assert 0 < row["steps"] < 1000
    md = head.write_report([row], str(tmp_path))
    assert "the watchdog stopped the run at t = " in md


@pytest.mark.parametrize("name", ["simple", "precise"])
def test_full_resolution_head_has_no_brain_outside_the_skull(name):
    """At 2 mm (levels = 0) the phantom's noise puts scalp voxels into the brain window; with
    single_region = ["brain"] none is left outside the inner table of the skull (the phantom's ellipsoid of
    semi-axes 75, 95, 85 mm less the 5.5 mm scalp and 5 mm of bone), where they jetted off the wall."""
    import numpy as np

    from sph_warp import parse_case

    path, text = case_text(name, levels=0)
    case = parse_case(text, path)
    body = case.bodies[0]
    brain = np.asarray(body["material_ids"]) == list(case.materials).index("brain")
    x = body["points"][brain]
    semi = np.array([0.075, 0.095, 0.085]) - 0.0105
    above_neck = x[:, 2] > 0.0  # below, the brain continues into the foramen region
    r2 = np.sum((x[above_neck] / semi) ** 2, axis=1)
    assert brain.sum() > 150_000 and np.count_nonzero(r2 > 1.0) == 0
    unfixed = parse_case(text.replace(', single_region = ["brain"]', ""), path).bodies[0]
    x0 = unfixed["points"][np.asarray(unfixed["material_ids"]) == list(case.materials).index("brain")]
    assert np.count_nonzero(np.sum((x0[x0[:, 2] > 0.0] / semi) ** 2, axis=1) > 1.0) > 100  # the specks it removes
