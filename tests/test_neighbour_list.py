"""The Verlet list of the updated-Lagrangian sums (simulation.neighbours = "list"): the same run as the grid's
candidates, the pairs it stores, and what happens when it fills up."""

import numpy as np
import pytest
import warp as wp

from sph_warp.case import parse_case
from sph_warp.simulation import Simulation

# a 2D aluminium disc at 150 m/s into a wall (plastic, viscous): particles cross cells, so the list is rebuilt
DISC = """
[simulation]
dimension = 2
end_time = 1.2e-5
output_interval = 2.0e-6
precision = "f64"
neighbours = "{neighbours}"
neighbour_skin = {skin}
[artificial_viscosity]
alpha = 1.0
beta = 1.0
[materials.aluminium]
density = 2700.0
shear_modulus = 26.0e9
eos = {{ type = "linear", bulk_modulus = 68.0e9 }}
yield_stress = 0.3e9
hardening_modulus = 0.5e9
[[bodies]]
name = "disc"
material = "aluminium"
shape = {{ type = "circle", center = [0.0, 3.2e-3], radius = 3.0e-3 }}
spacing = 0.25e-3
velocity = [30.0, -150.0]
[[walls]]
point = [0.0, 0.0]
normal = [0.0, 1.0]
"""

# a total-Lagrangian ball into a clamped updated-Lagrangian plate: mixed formulations and contact
from test_particle_order import CASE as MIXED  # noqa: E402


def _fields(sim):
    """The run's state fields (copies), by name."""
    st = sim.solver.state
    return {k: getattr(st, k).numpy().copy() for k in ("x", "v", "rho", "p", "s", "e")}


def _run(text, device, t_end):
    sim = Simulation(parse_case(text, "list.toml"), device=device)
    sim.solver.advance(t_end)
    return sim, _fields(sim)


def disc(neighbours="list", skin=0.1):
    return DISC.format(neighbours=neighbours, skin=skin)


def mixed(neighbours="list", skin=0.1):
    return MIXED.format(order="cells").replace('particle_order = "cells"',
                                               f'particle_order = "cells"\nneighbours = "{neighbours}"\n'
                                               f'neighbour_skin = {skin}')


@pytest.mark.parametrize("scene,t_end", [(disc, 1.2e-5), (mixed, 2.0e-6)], ids=["disc_2d", "mixed_3d_contact"])
def test_list_without_skin_is_the_grid_run(scene, t_end, device):
    """With no skin the list is rebuilt in every step in which an updated-Lagrangian particle moved, from the same
    grid in the same order, so the run is the grid's bit for bit (the mixed scene's plate starts at rest: its list
    waits for the ball)."""
    _, ref = _run(scene("grid"), device, t_end)
    sim, got = _run(scene("list", 0.0), device, t_end)
    builds, steps = sim.solver.verlet.builds, sim.solver.step
    if scene is disc:
        assert builds == steps + 1  # the first build at t = 0, then every step
    else:
        assert 1 < builds < steps
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)


@pytest.mark.parametrize("skin", [0.1, 0.3])
def test_list_with_a_skin_is_the_grid_run_to_round_off(skin, device):
    """With a skin the list is rebuilt only now and then, and each sum visits the same pairs (those within 2h) in
    another order: the disc's fields equal the grid run's to round-off (fp64)."""
    _, ref = _run(disc("grid"), device, 1.2e-5)
    sim, got = _run(disc("list", skin), device, 1.2e-5)
    steps, builds = sim.solver.step, sim.solver.verlet.builds
    assert 2 <= builds <= steps // 4, (builds, steps)
    for k in ref:
        scale = np.abs(ref[k]).max()
        np.testing.assert_allclose(got[k], ref[k], rtol=0.0, atol=1e-10 * scale, err_msg=k)
    assert np.abs(ref["x"][:, 1].min()) < 1e-3  # the disc did reach the wall and flatten (plastic strain below)


def test_builds_in_a_branch_or_gated_in_their_kernels_are_the_same_run(device):
    """The list's builds sit in a conditional node of the step's graph (CUDA; on the CPU a branch taken on the
    host), or are launched in every step and return at once where no build is due: the same run bit for bit,
    with the same builds; and no hash grid is built for a scene whose pairs all come from the list."""
    def run(conditional):
        sim = Simulation(parse_case(disc("list", 0.1), "list.toml"), device=device)
        sim.solver.verlet.conditional = conditional
        sim.solver.advance(1.2e-5)
        return sim, _fields(sim)

    a, ra = run(True)
    b, rb = run(False)
    assert a.solver.grid is None and a.solver.verlet.conditional
    assert a.solver.verlet.builds == b.solver.verlet.builds > 2
    for k in ra:
        np.testing.assert_array_equal(ra[k], rb[k], err_msg=k)


def _with_pipeline(text, device, **knobs):
    """A Simulation of the case text whose solver is built on its pipeline with `knobs` replaced."""
    import dataclasses

    from sph_warp.solver import Solver, SolverSettings

    sim = Simulation(parse_case(text, "list.toml"), device=device)
    sim.pipeline = dataclasses.replace(sim.pipeline, **knobs)
    sim.solver = Solver(sim.model, sim.state, sim.pipeline, SolverSettings(sim.case))
    return sim


@pytest.mark.parametrize("dims,nest", [((7, 5, 3), 1), ((40, 30, 1), 1), ((130, 90, 100), 1), ((3, 2, 1), 1),
                                       ((7, 5, 3), 2), ((40, 30, 1), 2)],
                         ids=["wrapped", "2d", "three_levels", "crowded", "nested_wrapped", "nested_2d"])
def test_the_list_cells_are_a_stable_sort_by_cell(dims, nest, device):
    """The list's own cells: ids sorted by HashGrid's periodic cell of each point (ascending within a cell) and
    start[c] the first of cell c, for points that wrap around a small grid (negative coordinates too), a 2D
    grid, 1.17e6 cells (a prefix sum over three levels of tiles), and six cells of some 80 particles each.
    Nested (pipeline.list_cells = 2: cells of h, two to an axis of a grid cell, numbered grid cell by grid cell;
    the 3D mixed scene's cells), the ids are HashGrid's order refined: sorted by (grid cell, cell within it)."""
    sim = _with_pipeline(disc("list", 0.1) if nest == 1 else mixed("list", 0.1), device, list_cells=nest)
    cells = sim.solver.verlet.cells
    n, cell = cells.n, sim.solver.cell
    rng = np.random.default_rng(3)
    x = rng.uniform(-2.0, 3.0, (n, 3)) * np.array(dims) * cell
    if dims[2] == 1:
        x[:, 2] = 0.0
    cells.resize(dims)
    m = np.array([nest, nest, nest])
    assert tuple(int(d) for d in cells.dims) == tuple(np.array(dims) * m)
    cells.build(wp.array(x, dtype=sim.solver.k.vec3, device=device))
    g = np.floor(x * float(sim.solver.real(1.0 / sim.solver.cell))).astype(np.int64)  # the grid cells of 2h
    c = np.floor(x * float(cells.inv)).astype(np.int64)
    np.testing.assert_array_equal(c // m, g)  # (cells of h inside their grid cell: the factor 2 is exact)
    g %= np.array(dims)
    c %= np.array(dims) * m
    inner = ((c[:, 2] % nest) * nest + c[:, 1] % nest) * nest + c[:, 0] % nest
    key = ((g[:, 2] * dims[1] + g[:, 1]) * dims[0] + g[:, 0]) * nest**3 + inner
    ids = np.argsort(key, kind="stable")
    np.testing.assert_array_equal(cells.ids.numpy()[:n], ids)
    if nest == 1:  # HashGrid's own order
        np.testing.assert_array_equal(ids, np.argsort(g[:, 2] * dims[1] * dims[0] + g[:, 1] * dims[0] + g[:, 0],
                                                      kind="stable"))
    else:  # within a grid cell only
        np.testing.assert_array_equal(np.sort(key[ids] // nest**3), key[ids] // nest**3)
    start = np.searchsorted(key[ids], np.arange(cells.cells + 1))
    np.testing.assert_array_equal(cells.start.numpy(), start)


@pytest.mark.parametrize("scene,t_end", [(disc, 1.2e-5), (mixed, 2.0e-6)], ids=["disc_2d", "mixed_3d_contact"])
def test_a_list_built_in_cells_of_h_holds_the_same_pairs(scene, t_end, device):
    """pipeline.list_cells = 2: the builds bin the particles in cells of h and sweep fewer of them; the list
    holds the same pairs (each particle's within R_list, nothing else) in another order, and the pair passes take
    the particles in another order, so the run equals the one built in cells of 2h to round-off (fp64)."""
    def run(nest):
        sim = _with_pipeline(scene("list"), device, list_cells=nest)
        sim.solver.advance(t_end)
        return sim, _fields(sim)

    a, ref = run(1)
    b, got = run(2)
    assert b.solver.verlet.cells.nest[0] == 2 and b.solver.verlet.builds == a.solver.verlet.builds > 1
    _assert_complete(b.solver.verlet, device)
    for k in ref:
        np.testing.assert_allclose(got[k], ref[k], rtol=0.0, atol=1e-10 * np.abs(ref[k]).max(), err_msg=k)
    assert np.abs(ref["v"]).max() > 1.0  # the bodies moved


def _assert_complete(vl, device):
    """The list holds, for each particle, exactly the others within R_list of its positions at the last build (of
    an updated-Lagrangian particle, the updated-Lagrangian others of its bond group)."""
    x_b = vl.positions_at_build()
    counts, nbr = vl.counts.numpy(), vl.nbr.numpy()  # the k-th pair of i at nbr[k, i]
    assert nbr.shape == (vl.width, vl.n)
    d2 = ((x_b[:, None, :] - x_b[None, :, :]) ** 2).sum(-1)
    within = d2 < vl.radius**2
    np.fill_diagonal(within, False)
    m = vl.solver.model
    is_total, group = m.is_total.numpy(), m.group.numpy()
    if len(is_total) == vl.n:  # (one entry: every particle updated-Lagrangian)
        within &= (is_total[:, None] == 0) & (is_total[None, :] == 0)
    if len(group) == vl.n:
        within &= group[:, None] == group[None, :]
    for i in range(x_b.shape[0]):
        row = nbr[:counts[i], i]
        assert len(set(row.tolist())) == len(row)
        assert set(row.tolist()) == set(np.flatnonzero(within[i]).tolist()), i


@pytest.mark.parametrize("scene,nest,dims", [(disc, 1, (3, 2, 1)), (disc, 1, (6, 5, 1)), (mixed, 2, (3, 2, 2)),
                                             (mixed, 1, (40, 2, 1))],
                         ids=["disc_2d_wrapped", "disc_2d_rows_cut_and_wrapped", "mixed_nested_wrapped",
                              "mixed_one_axis_wrapped"])
def test_a_build_on_a_few_cells_that_wrap_holds_every_pair(scene, nest, dims, device):
    """A build's sweep keeps the cells that reach a particle's ball, except along an axis it sweeps whole, where
    the periodic hashing puts far cells in near ones: on grids of a few cells that wrap along some axes and not
    others (nested cells of h too), the list still holds exactly the pairs within its radius."""
    sim = _with_pipeline(scene("list"), device, list_cells=nest)
    sv = sim.solver
    sv.initialize()
    vl = sv.verlet
    vl.cells.resize(dims)
    vl.invalidate()
    vl._build(sv.state.x)
    assert vl.flag.numpy()[0] == 0  # the build ran and fitted
    _assert_complete(vl, device)


@pytest.mark.parametrize("cells", [-2.0e9 - 0.3, 2.0e9 + 0.3, -1.99999e9])
def test_a_particle_flown_past_the_cells_range_does_not_break_a_build(cells, device):
    """A particle some 2e9 cells from the origin (a blown-up run before the watchdog stops it; the cells' range
    ends there) reads no cell outside the grid: the build counts the other particles' pairs as before and none
    for it."""
    sim = Simulation(parse_case(disc("list", 0.1), "list.toml"), device=device)
    sv = sim.solver
    sv.initialize()
    vl = sv.verlet
    vl._count()
    ref = vl.counts.numpy().copy()
    x = sv.state.x.numpy()
    far = int(np.argmin(ref))  # a particle at the rim: its pairs are the fewest
    x[far, 0] = cells / float(vl.cells.inv)
    sv.state.x.assign(x)
    vl._count()
    got = vl.counts.numpy()
    assert got[far] == 0
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    within = (d2 < vl.radius**2).sum(1) - 1
    np.testing.assert_array_equal(np.delete(got, far), np.delete(within, far))
    assert (np.delete(ref, far) - np.delete(got, far)).max() == 1  # its neighbours lost it, and only it


def test_a_body_flying_as_a_whole_keeps_its_list_until_it_deforms(device):
    """The list also measures a group's motion from its reference particle (kernels/neighbours.py
    verlet_decide): a translation moves no pair closer, so a disc in free flight at 153 m/s keeps the list of its
    first build (Verlet's criterion alone rebuilds it every 0.0325 mm: 24 times in these 0.75 mm), and once it hits
    the wall it rebuilds for its deformation. The run equals the grid's to round-off (fp64)."""
    text = lambda nb: disc(nb).replace("center = [0.0, 3.2e-3]", "center = [0.0, 4.4e-3]").replace(
        "end_time = 1.2e-5", "end_time = 1.6e-5")

    def run(nb):
        sim = Simulation(parse_case(text(nb), "list.toml"), device=device)
        sim.solver.advance(0.5e-5)  # 0.75 mm of flight, the disc still 0.7 mm above the wall
        flight = sim.solver.verlet.builds if sim.solver.verlet is not None else None
        assert np.abs(sim.solver.state.x.numpy()[:, 1]).min() > 0.5e-3
        sim.solver.advance(1.6e-5)
        return sim, flight, _fields(sim)

    _, _, ref = run("grid")
    sim, flight, got = run("list")
    assert flight == 1
    assert sim.solver.verlet.builds > 2  # the impact deforms it
    for k in ref:
        scale = np.abs(ref[k]).max()
        np.testing.assert_allclose(got[k], ref[k], rtol=0.0, atol=1e-10 * scale, err_msg=k)
    assert np.abs(ref["x"][:, 1].min()) < 0.3e-3  # it did reach the wall


def test_list_holds_every_pair_within_its_radius(device):
    sim, _ = _run(disc("list", 0.1), device, 8.0e-6)
    _assert_complete(sim.solver.verlet, device)


def test_a_full_list_grows_and_the_run_stays_exact(device):
    """A list left without room for the compressing disc: the step that finds it full lists the pairs within 2h
    alone (exact for that step), warns and asks the host, which enlarges it; the run equals the grid run to
    round-off all the same, and ends with a complete list."""
    _, ref = _run(disc("grid"), device, 1.2e-5)
    sim = Simulation(parse_case(disc("list", 0.1), "list.toml"), device=device)
    sv = sim.solver
    sv.initialize()
    vl = sv.verlet
    vl.width = vl.widest  # no room beyond the first count: the impact's compression overflows it
    with pytest.warns(UserWarning, match="neighbour list was full"):
        sv.advance(1.2e-5)
    assert vl.grown >= 1 and vl.width >= vl.widest
    assert sv.time == pytest.approx(1.2e-5) and sv.trip() is None
    got = {k: getattr(sv.state, k).numpy() for k in ref}
    for k in ref:
        np.testing.assert_allclose(got[k], ref[k], rtol=0.0, atol=1e-10 * np.abs(ref[k]).max(), err_msg=k)
    _assert_complete(vl, device)


def test_a_list_that_cannot_widen_stops_the_run_with_a_diagnosis(device, monkeypatch):
    """Where rows wide enough for the compressing disc would not fit the device's memory (here: no rows wider than
    the list's first size fit), the step that found the list full still runs exactly (its pairs within
    2h alone), and the run then stops with the watchdog's TRIP.NEIGHBOUR_LIST and its advice, not an exception."""
    from sph_warp.neighbours import VerletList
    from sph_warp.simulation import advice_for
    from sph_warp.solver import TRIP

    sim = Simulation(parse_case(disc("list", 0.1), "list.toml"), device=device)
    sv = sim.solver
    sv.initialize()
    vl = sv.verlet
    vl.width = vl.widest  # no room beyond the first count
    first = vl.width
    monkeypatch.setattr(VerletList, "_fits", lambda self, width: width <= first)  # and none to widen into
    sv.advance(1.2e-5)
    trip = sv.trip()
    assert trip is not None and trip["code"] == TRIP.NEIGHBOUR_LIST and vl.grown == 0
    assert 0.0 < sv.time < 1.2e-5
    assert np.all(np.isfinite(sv.state.x.numpy())) and np.all(np.isfinite(sv.state.p.numpy()))
    assert 'neighbours = "grid"' in advice_for(trip)


def test_a_checkpoint_without_a_list_continues_with_one(tmp_path, device):
    """A checkpoint written without a neighbour list (neighbours = "grid", as every version before the list) is
    continued by a run with the list: the list is built at the checkpoint's positions, and the run ends where the
    uninterrupted grid run does, to round-off."""
    import warnings

    import h5py

    grid = disc("grid")
    full = Simulation(parse_case(grid, "list.toml"), device=device).run(str(tmp_path / "full"), quiet=True)
    half = Simulation(parse_case(grid.replace("end_time = 1.2e-5", "end_time = 6.0e-6"), "list.toml"),
                      device=device).run(str(tmp_path / "split"), quiet=True, checkpoint_every=6.0e-6)
    with h5py.File(half.checkpoint) as f:
        assert not any(k.startswith("verlet") for k in f)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (the case's text differs from the checkpoint's: neighbours)
        rr = Simulation(parse_case(disc("list", 0.1), "list.toml"), device=device).run(
            str(tmp_path / "split"), quiet=True, restart=half.checkpoint)
    with h5py.File(full.path) as f, h5py.File(rr.path) as g:
        last = sorted(f["frames"])[-1]
        for name in ("x", "v", "pressure"):
            a, b = f["frames"][last][name][:], g["frames"][last][name][:]
            np.testing.assert_allclose(b, a, rtol=0.0, atol=1e-10 * np.abs(a).max(), err_msg=name)


def test_a_model_whose_list_would_not_fit_runs_with_the_grid():
    """The list's rows take 4 B a pair (about 570 B a particle in 3D at h = 1.3 dx and skin 0.1, 143 pairs of room
    each) besides the rest of the model (REST_BYTES): a 5e7-particle model keeps the list on a card with 80 GB
    free, as it does where no free memory is given (the CPU), and takes the grid, saying so, on one with 16 GB free;
    past the 2^29 particles whose column stride Warp's int32 strides reach it takes the grid anywhere."""
    from types import SimpleNamespace

    from sph_warp.neighbours import ROWS_MAX_PARTICLES
    from sph_warp.pipeline import _list_fits

    def case(n, precision="f32"):
        return SimpleNamespace(path="big.toml", dim=3, simulation={"smoothing_ratio": 1.3, "neighbour_skin": 0.1,
                                                                   "precision": precision},
                               bodies=[{"points": range(n), "formulation": "updated_lagrangian"}])

    assert _list_fits(case(1_000_000))
    assert _list_fits(case(50_000_000))
    assert _list_fits(case(50_000_000), free_bytes=80e9)
    with pytest.warns(UserWarning, match="more than the device's 16.0 GB free: this case runs with the grid"):
        assert not _list_fits(case(50_000_000), free_bytes=16e9)
    # 5e7 particles: 28.6 GB of rows; with the rest 41.1 GB in f32 and 53.6 GB in f64
    with pytest.warns(UserWarning, match="53.6 GB with the rest of the model"):
        assert not _list_fits(case(50_000_000, "f64"), free_bytes=50e9)
    assert _list_fits(case(50_000_000), free_bytes=50e9)
    with pytest.warns(UserWarning, match="particles its rows reach"):
        assert not _list_fits(case(ROWS_MAX_PARTICLES + 1))
    # a mixed scene's total-Lagrangian stored pairs count too: 7.5e7 particles' rows (42.9 GB) and the rest
    # (18.8 GB) fit the 63 GB (90 % of 70 GB free) without them, not with the 8.1 GB of 2.5e7 such particles' pairs
    mixed = case(50_000_000)
    mixed.bodies.append({"points": range(25_000_000), "formulation": "total_lagrangian"})
    assert _list_fits(mixed, free_bytes=70e9, tl_pairs="grid")
    with pytest.warns(UserWarning, match="runs with the grid"):
        assert not _list_fits(mixed, free_bytes=70e9, tl_pairs="stored")


@pytest.mark.parametrize("scene,t_end,switch,packed", [(disc, 1.2e-5, False, 1), (disc, 1.2e-5, False, 2),
                                                        (mixed, 2.0e-6, True, 2)],
                         ids=["disc_2d_records", "disc_2d_columns", "mixed_3d_contact_balsara_columns"])
def test_packed_neighbour_records_give_the_same_bits(scene, t_end, switch, packed, device):
    """pipeline.packed_gather: the momentum pass reads x, v, sigma / rho^2, m, rho, c and the Balsara factor of a
    neighbour from 16 values written just before it (in one record a particle, or one column a value, the
    strain-rate pass then reading x, v and m from the columns too), with the same arithmetic, so the run is the
    unpacked run bit for bit on the CPU (list and grid). On CUDA the compiler may fuse the same arithmetic into
    other multiply-adds where the loads differ (an H100 gave records 2e-14 apart in fp64): there, to round-off."""
    def run(text, packed):
        sim = _with_pipeline(text, device, packed_gather=packed)
        sim.solver.advance(t_end)
        return sim.solver, _fields(sim)

    for source in ("list", "grid"):
        text = scene(source)
        if switch:
            text = text.replace("[artificial_viscosity]", '[artificial_viscosity]\nswitch = "balsara"', 1)
            assert 'switch = "balsara"' in text
        _, ref = run(text, 0)
        solver, got = run(text, packed)
        assert solver.pipeline.packed_gather == packed and solver.pipeline.av_switch == switch
        assert solver.step > 10
        for k in ref:
            if device == "cpu":
                np.testing.assert_array_equal(got[k], ref[k], err_msg=f"{source} {k}")
            else:
                np.testing.assert_allclose(got[k], ref[k], rtol=0.0, atol=1e-12 * np.abs(ref[k]).max(),
                                           err_msg=f"{source} {k}")
        assert np.abs(ref["v"]).max() > 1.0  # the bodies moved


@pytest.mark.parametrize("scene,t_end,packed,prefetch", [(disc, 1.2e-5, 2, 1), (disc, 1.2e-5, 0, 2),
                                                          (disc, 1.2e-5, 1, 2), (mixed, 2.0e-6, 2, 2)],
                         ids=["disc_2d_columns_index", "disc_2d_arrays_position", "disc_2d_records_position",
                              "mixed_3d_contact_columns_position"])
def test_prefetched_pairs_give_the_same_bits(scene, t_end, packed, prefetch, device):
    """pipeline.prefetch_pairs: the list's pair loops load the next pair's index (1), or its index and position (2),
    before computing the current pair. Only the loads move, so the run is the one without prefetch bit for bit on
    the CPU; on CUDA to round-off (the compiler may fuse the arithmetic differently around other loads)."""
    def run(prefetch):
        sim = _with_pipeline(scene("list"), device, packed_gather=packed, prefetch_pairs=prefetch)
        sim.solver.advance(t_end)
        return sim.solver, _fields(sim)

    solver0, ref = run(0)
    solver, got = run(prefetch)
    assert solver0.pipeline.prefetch_pairs == 0 and solver.pipeline.prefetch_pairs == prefetch
    assert solver0.pipeline.module != solver.pipeline.module  # compiled apart
    assert solver.verlet is not None and solver.verlet.builds > 1
    assert solver.step > 10
    for k in ref:
        if device == "cpu":
            np.testing.assert_array_equal(got[k], ref[k], err_msg=k)
        else:
            np.testing.assert_allclose(got[k], ref[k], rtol=0.0, atol=1e-12 * np.abs(ref[k]).max(), err_msg=k)
    assert np.abs(ref["v"]).max() > 1.0  # the bodies moved
