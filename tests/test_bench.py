"""`sph-warp bench` as a smoke test (no timing asserted), and the profiler's steps being ordinary steps."""

import json

import numpy as np

from sph_warp.bench import bench_case_text
from sph_warp.case import parse_case
from sph_warp.cli import main
from sph_warp.profile import LaunchLog, stage_times, traffic_floor
from sph_warp.simulation import Simulation


def test_bench_command_runs_and_reports_every_column(tmp_path, capsys):
    """`sph-warp bench --device cpu --sizes 12` for both solid forms, the updated one with both pair sources:
    every row has its step time, neighbours, stage times (each kernel, and the grid build where the scene builds
    a grid), traffic floor, bandwidth, device bytes and frame-copy slowdown, and the table comes last."""
    out = tmp_path / "bench.json"
    assert main(["bench", "--device", "cpu", "--sizes", "12", "--steps", "3", "--formulation", "both",
                 "--neighbours", "grid,list", "--frame-every", "3", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert [(r["formulation"], r["neighbours"]) for r in rows] == [
        ("updated_lagrangian", "grid"), ("updated_lagrangian", "list"), ("total_lagrangian", "grid")]
    assert rows[1]["list_pairs_per_particle"] >= rows[0]["neighbours_per_particle"]  # the skin's pairs too
    for r in rows:
        assert r["N"] == 12**3 and r["ms_per_step"] > 0.0
        assert 40.0 < r["neighbours_per_particle"] < 80.0  # h = 1.3 dx on a lattice: 56 inside, fewer at faces
        assert r["floor_bytes_per_particle_step"] > 100.0 and r["copy_bandwidth_GBs"] > 0.0
        assert r["device_bytes_per_particle"] > r["floor_bytes_per_particle_step"] / 10.0
        assert np.isfinite(r["frame_slowdown"])
    assert "updated_lagrangian.momentum" in rows[0]["stages_ms"] and "grid build" in rows[0]["stages_ms"]
    # the list's scene builds no hash grid, and its steps without a list build launch only the check
    assert "verlet.verlet_check" in rows[1]["stages_ms"] and "grid build" not in rows[1]["stages_ms"]
    assert "verlet.verlet_fill" not in rows[1]["stages_ms"] and rows[1]["list_builds"] == 0
    assert "total_lagrangian.deformation" in rows[2]["stages_ms"]
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("total_lagrangian N=1728:")


def test_the_profile_of_a_list_build_times_each_of_its_kernels():
    """A list built in every step (bench rebuild_every = 1): the stage times hold every kernel of the build, the
    prefix sum's tiled launch included, and each took time."""
    from sph_warp.bench import bench_solid

    r = bench_solid(8, device="cpu", steps=2, warm=1, rebuild_every=1, profile=True, count_neighbours=False)
    assert r["list_builds"] == 2
    for k in ("cells_zero", "cells_count", "scan_tiles", "cells_scatter", "cells_order", "verlet_fill", "verlet_done"):
        assert r["stages_ms"].get(f"verlet.{k}", 0.0) > 0.0, k


def test_profiled_steps_are_ordinary_steps():
    """The stage timer's host-driven steps (a synchronisation around every launch) advance the state exactly as
    the solver's own stepping does (bitwise on the CPU, fp64), and the launch log sees every kernel of a step."""
    def sim():
        s = Simulation(parse_case(bench_case_text(6, "f64"), "<bench>"), device="cpu")
        x = s.state.x.numpy()
        v = np.zeros_like(x)
        v[:, 0] = 10.0 * np.sin(x[:, 1] / 6.0e-3 * np.pi)
        s.state.v.assign(v)
        s.solver.initialize()
        return s

    a, b = sim(), sim()
    a.solver.advance(1.0, max_steps=4)
    stages = stage_times(b.solver, steps=4)
    assert b.solver.step == a.solver.step == 4
    assert np.array_equal(a.state.x.numpy(), b.state.x.numpy())
    assert np.array_equal(a.state.s.numpy(), b.state.s.numpy())
    assert {"core.integrate", "updated_lagrangian.strain_rate", "updated_lagrangian.momentum"} <= set(stages)
    with LaunchLog("cpu") as log:
        b.solver.advance(1.0, max_steps=1)
    assert {"core.reduce_time_step", "core.integrate"} <= {r[0] for r in log.records}
    assert traffic_floor(b.solver) > 0


def test_bench_forces_the_rebuild_rate_it_is_asked_for():
    """`--rebuild-every K` builds the neighbour list every K steps of the timed loop, so a row measures the cost of
    a rebuild rate that the bench's slow flow would never reach by itself (it rebuilds none)."""
    from sph_warp.bench import bench_solid

    rows = [bench_solid(8, device="cpu", steps=6, warm=1, count_neighbours=False, rebuild_every=k) for k in (0, 3, 1)]
    assert [r["list_builds"] for r in rows] == [0, 2, 6]


def test_bench_applies_every_prefetch_it_is_asked_for(tmp_path):
    """`--prefetch 0,1,2` gives one row a value on the list and the stored total-Lagrangian pairs, the default (1)
    among them, and one row only on the grid, where the knob does nothing (the bench once ran its 0 rows with the
    default instead)."""
    out = tmp_path / "bench.json"
    assert main(["bench", "--device", "cpu", "--sizes", "6", "--steps", "2", "--no-profile", "--formulation",
                 "both", "--neighbours", "grid,list", "--prefetch", "0,1,2", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    got = [(r["formulation"], r["neighbours"], r.get("tl_pairs"), r["prefetch_pairs"]) for r in rows]
    assert got == [("updated_lagrangian", "grid", None, 0),
                   ("updated_lagrangian", "list", None, 0), ("updated_lagrangian", "list", None, 1),
                   ("updated_lagrangian", "list", None, 2),
                   ("total_lagrangian", "grid", "stored", 0), ("total_lagrangian", "grid", "stored", 1),
                   ("total_lagrangian", "grid", "stored", 2)], got
