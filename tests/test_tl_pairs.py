"""The total-Lagrangian reference neighbours: the cell list finds exactly the pairs of a brute-force search, and
the two pair sources (`total_lagrangian.pairs = "stored" | "grid"`) give the same run bit for bit, the grid with
four bytes a particle in place of the pair list."""

import dataclasses

import numpy as np
import pytest

from sph_warp.case import parse_case
from sph_warp.kernels.smoothing import SUPPORT_FACTOR
from sph_warp.profile import device_bytes
from sph_warp.simulation import Simulation
from sph_warp.solver import Solver, SolverSettings

CASE = """
[simulation]
dimension = {dim}
end_time = 1.0
precision = "{precision}"
[artificial_viscosity]
alpha = 1.0
beta = 2.0
[total_lagrangian]
pairs = "{pairs}"
reference_update_stretch = 0.02
[materials.steel]
density = 7850.0
youngs_modulus = 210.0e9
poisson_ratio = 0.3
yield_stress = 400.0e6
hardening_modulus = 1.0e9
[materials.rubber]
density = 1100.0
shear_modulus = 1.0e6
eos = {{ type = "linear", bulk_modulus = 50.0e6 }}
elasticity = "neo_hookean"
[materials.water]
density = 1000.0
shear_modulus = 0.0
eos = {{ type = "tait", sound_speed = 100.0, gamma = 7.0 }}
[[bodies]]
name = "ball"
material = "steel"
formulation = "total_lagrangian"
shape = {ball}
spacing = 0.5e-3
velocity = {v}
[[bodies]]
name = "pad"
material = "rubber"
formulation = "total_lagrangian"
shape = {pad}
spacing = 0.5e-3
[[bodies]]
name = "skin"
material = "steel"
formulation = "total_lagrangian"
shape = {skin}
spacing = 0.5e-3
bonded_to = ["pad"]
[[bodies]]
name = "pool"
material = "water"
shape = {pool}
spacing = 0.5e-3
"""

SHAPES = {
    2: dict(ball='{ type = "circle", center = [0.0, 1.6e-3], radius = 1.2e-3 }',
            pad='{ type = "rectangle", min = [-3.0e-3, -1.5e-3], max = [3.0e-3, 0.0] }',
            skin='{ type = "rectangle", min = [-3.0e-3, -2.0e-3], max = [3.0e-3, -1.5e-3] }',
            pool='{ type = "rectangle", min = [4.0e-3, -2.0e-3], max = [6.0e-3, 0.0] }',
            v="[0.0, -400.0]"),
    3: dict(ball='{ type = "sphere", center = [0.0, 0.0, 1.6e-3], radius = 1.0e-3 }',
            pad='{ type = "box", min = [-2.0e-3, -2.0e-3, -1.0e-3], max = [2.0e-3, 2.0e-3, 0.0] }',
            skin='{ type = "box", min = [-2.0e-3, -2.0e-3, -1.5e-3], max = [2.0e-3, 2.0e-3, -1.0e-3] }',
            pool='{ type = "box", min = [3.0e-3, -1.0e-3, -1.5e-3], max = [4.5e-3, 1.0e-3, 0.0] }',
            v="[0.0, 0.0, -400.0]"),
}


def _sim(dim, pairs, precision, device, sweep=2, prefetch=None):
    """The scene; `sweep` cells of the reference cell list per support radius (the pipeline's tl_sweep), `prefetch`
    the pipeline's prefetch_pairs (None: the default)."""
    text = CASE.format(dim=dim, pairs=pairs, precision=precision, **SHAPES[dim])
    sim = Simulation(parse_case(text, f"<tl pairs {pairs}>"), device=device)
    if sweep != 2 or prefetch is not None:
        pf = sim.pipeline.prefetch_pairs if prefetch is None else prefetch
        sim.pipeline = dataclasses.replace(sim.pipeline, tl_sweep=sweep, prefetch_pairs=pf)
        sim.solver = Solver(sim.model, sim.state, sim.pipeline, SolverSettings(sim.case))
    return sim


@pytest.mark.parametrize("dim,sweep", [(2, 2), (3, 2), (3, 1)])
def test_cell_list_pairs_are_the_brute_force_pairs(device, dim, sweep):
    """Every pair within the support radius of the reference configuration, between total-Lagrangian particles of
    one bond group (the pad and its bonded skin are one group, the ball another, the water none), and no other."""
    _assert_brute_force_pairs(_sim(dim, "stored", "f64", device, sweep))


@pytest.mark.parametrize("n_x,precision", [(66, "f64"), (53, "f32")])
def test_cell_list_keeps_the_pairs_on_the_box_faces(device, n_x, precision):
    """A strip whose length over the cell size falls just below a whole number: its particles on the upper face
    round to one past the last cell (a reviewer found 34 pairs missing, 24 of them one-sided, before home cells
    were clamped)."""
    text = f"""
[simulation]
dimension = 2
end_time = 1.0
precision = "{precision}"
[materials.steel]
density = 7850.0
youngs_modulus = 210.0e9
poisson_ratio = 0.3
[[bodies]]
name = "strip"
material = "steel"
formulation = "total_lagrangian"
shape = {{ type = "rectangle", min = [0.0, 0.0], max = [{n_x * 0.5e-3!r}, 2.0e-3] }}
spacing = 0.5e-3
"""
    _assert_brute_force_pairs(Simulation(parse_case(text, "<strip>"), device=device))


def _assert_brute_force_pairs(sim):
    tl = sim.solver.total
    m = sim.model
    X = tl.X.numpy()
    group = m.group.numpy()
    is_total = m.is_total.numpy().astype(bool) if m.is_total.shape[0] == m.n else np.ones(m.n, bool)
    radius = SUPPORT_FACTOR * m.h
    counts = tl.pair_counts()
    rows_by_column = tl.pairs.numpy()  # the k-th pair of i at [k, i]
    assert tl.width == counts.max() and tl.pairs.shape == (max(tl.width, 1), max(m.n, 1))
    for i in range(m.n):
        got = rows_by_column[: counts[i], i]
        assert len(np.unique(got)) == len(got)
        if not is_total[i]:
            assert len(got) == 0
            continue
        r2 = np.sum((X - X[i]) ** 2, axis=1)
        want = np.flatnonzero((r2 < radius * radius) & (r2 > 0.0) & is_total & (group == group[i]))
        assert np.array_equal(np.sort(got), want), i
    assert tl.n_pairs == counts.sum()
    pairs = np.concatenate([rows_by_column[: counts[i], i] for i in range(m.n)])
    rows = np.repeat(np.arange(m.n), counts)
    assert np.array_equal(np.sort(rows * m.n + pairs), np.sort(pairs * m.n + rows))  # j in i's row iff i in j's


@pytest.mark.parametrize("dim,precision,sweep", [(2, "f64", 2), (3, "f32", 2), (3, "f32", 1)])
def test_grid_pairs_give_the_stored_pairs_run(device, dim, precision, sweep):
    """A steel ball (hypoelastic, J2) into a neo-Hookean pad bonded to a steel skin, beside an updated-Lagrangian
    pool, with viscosity, hourglass control and reference updates: the run that sweeps the reference cells in every
    pass equals the stored-pair run bit for bit, reference updates included, and holds four bytes a particle
    where the other holds four a pair."""
    runs = {}
    for pairs in ("stored", "grid"):
        sim = _sim(dim, pairs, precision, device, sweep)
        s = sim.solver
        s.initialize()
        s.advance(1.0, max_steps=300)
        assert s.trip() is None and s.step == 300
        runs[pairs] = sim
    a, b = runs["stored"], runs["grid"]
    assert a.solver.total.reference_updates > 0
    assert a.solver.total.reference_updates == b.solver.total.reference_updates
    assert a.solver.step == b.solver.step and a.solver.time == b.solver.time
    for name in ("x", "v", "rho", "p", "s", "e", "eps_p"):
        assert np.array_equal(getattr(a.state, name).numpy(), getattr(b.state, name).numpy()), name
    assert np.array_equal(a.solver.total.u.numpy(), b.solver.total.u.numpy())
    assert np.array_equal(a.solver.total.pair_counts(), b.solver.total.pair_counts())
    saved = device_bytes(a)[0] - device_bytes(b)[0]
    entries = a.model.n * a.solver.total.width
    # the rows (padding included) go; the ids sorted by cell and the cell ranges (about one cell per particle) come
    assert 4 * entries - 12 * a.model.n < saved <= 4 * entries, (saved, entries)


@pytest.mark.parametrize("dim,precision,prefetch", [(2, "f64", 1), (3, "f32", 2)])
def test_prefetched_stored_pairs_give_the_same_bits(device, dim, precision, prefetch):
    """pipeline.prefetch_pairs: the deformation and momentum passes load the next stored pair's index (1), or its
    index and reference position (2), before computing the current pair. Only the loads move: the run of the
    scene above (reference updates included) is the run without prefetch bit for bit on the CPU, to round-off on
    CUDA."""
    runs = {}
    for pf in (0, prefetch):
        sim = _sim(dim, "stored", precision, device, prefetch=pf)
        assert sim.pipeline.prefetch_pairs == pf
        s = sim.solver
        s.initialize()
        s.advance(1.0, max_steps=300)
        assert s.trip() is None and s.step == 300
        runs[pf] = sim
    a, b = runs[0], runs[prefetch]
    assert a.solver.total.reference_updates > 0
    assert a.solver.total.reference_updates == b.solver.total.reference_updates
    for name in ("x", "v", "rho", "p", "s", "e", "eps_p"):
        ref, got = getattr(a.state, name).numpy(), getattr(b.state, name).numpy()
        if device == "cpu":
            assert np.array_equal(ref, got), name
        else:
            tol = 1e-12 if precision == "f64" else 1e-5  # round-off of the scale, over 300 steps
            np.testing.assert_allclose(got, ref, rtol=0.0, atol=tol * np.abs(ref).max(), err_msg=name)
    assert np.abs(a.state.v.numpy()).max() > 1.0  # the bodies moved


def test_a_stored_list_that_does_not_fit_is_refused_naming_the_key(device, monkeypatch):
    """Stored rows that would not fit the device's memory (here: none fit) stop the build with a case error that
    names total_lagrangian.pairs and the way out; the grid source takes the same scene."""
    from sph_warp.errors import CaseError
    from sph_warp.formulations import total_lagrangian as TL

    monkeypatch.setattr(TL, "rows_fit", lambda device, n, width, held=0: False)
    with pytest.raises(CaseError) as e:
        _sim(2, "stored", "f64", device)
    assert e.value.key == "total_lagrangian.pairs" and 'pairs = "grid"' in str(e.value)
    assert _sim(2, "grid", "f64", device).solver.total.n_pairs > 100


def test_a_model_whose_stored_pairs_would_not_fit_sweeps_the_cells():
    """A total-Lagrangian model whose stored rows (4 B a pair, about 81 pairs a particle at h = 1.3 dx with 10 % to
    spare) and the rest of the model (TL_REST_BYTES) would not fit the device's free memory is given the grid
    source with a warning (the same sums, no list), as the updated-Lagrangian list hands such models to the hash
    grid: the 5e7-particle head (about 3.9e9 pairs, 16.2 GB; 36.2 GB with the rest) keeps its stored pairs with
    80 GB free, or where no free memory is given (the CPU), and sweeps the cells with 30 GB free."""
    from types import SimpleNamespace

    from sph_warp.neighbours import ROWS_MAX_PARTICLES
    from sph_warp.pipeline import _tl_pairs

    def case(n):  # (a range stands for the body's points: only their number is read)
        return SimpleNamespace(simulation={"smoothing_ratio": 1.3}, dim=3, path="big.toml",
                               bodies=[{"formulation": "total_lagrangian", "points": range(n)}])

    assert _tl_pairs(case(50_000_000), {}) == "stored"
    assert _tl_pairs(case(50_000_000), {}, free_bytes=80e9) == "stored"
    with pytest.warns(UserWarning, match="big.toml: total_lagrangian.pairs.*36.2 GB with the rest"):
        assert _tl_pairs(case(50_000_000), {}, free_bytes=30e9) == "grid"
    with pytest.warns(UserWarning, match="particles its rows reach"):
        assert _tl_pairs(case(ROWS_MAX_PARTICLES + 1), {}) == "grid"
    assert _tl_pairs(case(50_000_000), {"pairs": "grid"}, free_bytes=1e9) == "grid"
    assert _tl_pairs(case(1_000_000), {}, free_bytes=80e9) == "stored"
