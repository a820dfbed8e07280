"""`sph-warp bench`: throughput of the solver on the problem of ../shared/bench/naive_solid_sph.py, and where
its time goes.

Same physics and sizes as the naive baseline: a cube of n^3 particles at dx = 1 mm, h = 1.3 dx, cubic spline,
an elastic-plastic material (rho 1000 kg/m^3, G 1 MPa, K 2 GPa, Y 0.1 MPa), a shear velocity field
v_x = 10 sin(pi y / L) m/s, artificial viscosity, fixed dt = 1e-8 s; in the updated- or total-Lagrangian form,
or (formulation `fluid`) the same cube as weakly compressible water (Tait, c0 = 50 m/s, delta-SPH, gravity).

For each size and formulation: ms/step and particle-steps/s of graph-captured stepping, pair evaluations per
second (particles x neighbours x the two neighbour passes of a step, over the step time), mean neighbours, the
time of every stage (each kernel and the grid build, host-driven with a synchronisation around each; see
sph_warp.profile), the traffic floor (bytes a step must move) against the measured copy bandwidth, device bytes
per particle, and the slowdown of a frame every 100 steps: its fields copied to the host, and also written to
files (by the result writer's worker thread, and, for comparison, in the loop). `--baseline PATH` runs
the naive port at the same N in the same process and reports the ratio (naive time over ours). One table is
printed last; `--json` keeps every row.
"""

import gc
import json
import os
import time

import numpy as np
import warp as wp

from .case import parse_case
from .neighbours import neighbour_counts
from .simulation import Simulation

__all__ = ["bench_case_text", "bench_solid", "main"]


FORMULATIONS = ("updated_lagrangian", "total_lagrangian", "fluid")


def bench_case_text(n1, precision="f32", kernel="cubic_spline", formulation="updated_lagrangian",
                    particle_order="input", tl_pairs="stored", neighbours="list", skin=0.1):
    """The benchmark's case: the naive baseline's cube (see the module docstring) of n1^3 particles."""
    dx = 1.0e-3
    L = n1 * dx
    fluid = formulation == "fluid"
    head = f"""
[simulation]
name = "bench_{'fluid_' if fluid else ''}{n1}"
dimension = 3
end_time = 1.0
time_step = 1.0e-8
precision = "{precision}"
kernel = "{kernel}"
smoothing_ratio = 1.3
particle_order = "{particle_order}"
neighbours = "{neighbours}"
neighbour_skin = {skin}
"""
    cube = f"""shape = {{ type = "box", min = [0.0, 0.0, 0.0], max = [{L}, {L}, {L}] }}
spacing = {dx}
"""
    if fluid:
        return head + f"""gravity = [0.0, 0.0, -9.81]
density_ratio_range = [0.01, 100.0]

[artificial_viscosity]
alpha = 0.02
beta = 0.0

[density_diffusion]
delta = 0.1

[materials.water]
density = 1000.0
shear_modulus = 0.0
eos = {{ type = "tait", sound_speed = 50.0, gamma = 7.0 }}

[[bodies]]
name = "water"
material = "water"
""" + cube
    tl = f"""
[total_lagrangian]
pairs = "{tl_pairs}"
""" if formulation == "total_lagrangian" else ""
    return head + f"""density_ratio_range = [0.01, 100.0]
{tl}
[artificial_viscosity]
alpha = 1.0
beta = 2.0

[materials.gel]
density = 1000.0
shear_modulus = 1.0e6
eos = {{ type = "linear", bulk_modulus = 2.0e9 }}
yield_stress = 1.0e5

[[bodies]]
name = "cube"
material = "gel"
""" + cube + f"""formulation = "{formulation}"
"""


def load_baseline(path):
    """The naive baseline module (../shared/bench/naive_solid_sph.py: `run(n1, device, steps, warm)` returns
    (N, seconds per step)) loaded from its file."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("naive_solid_sph", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def bench_solid(n1, device=None, steps=20, warm=3, precision="f32", kernel="cubic_spline", count_neighbours=True,
                split_stress=False, grid_cell=1.0, formulation="updated_lagrangian", profile=False, baseline=None,
                frame_every=100, particle_order="input", tl_pairs="stored", tl_sweep=2, neighbours="list", skin=0.1,
                max_registers=0, rebuild_every=0, packed=None, block_dim=0, prefetch=None, list_branch=True,
                list_cells=1):
    """Time `steps` solver steps on an n1^3 lattice; returns a dict of N, ms/step, particle-steps/s.

    split_stress: constitutive update in its own pass; grid_cell: hash-grid cell over the support radius;
    formulation: of the cube, one of FORMULATIONS (the total-Lagrangian step also has the hourglass control,
    default coefficient). profile: also the stage times, traffic floor, copy bandwidth, device bytes and the
    frame-copy slowdown (copying a frame's fields to the host every `frame_every` steps) of sph_warp.profile.
    baseline: the naive baseline module (load_baseline), run at the same n1 in this process.
    particle_order: simulation.particle_order of the cube ('input' | 'cells'); tl_pairs: total_lagrangian.pairs
    ('stored' | 'grid') of a total-Lagrangian cube; tl_sweep: cells of its reference cell list per support radius;
    neighbours, skin: simulation.neighbours ('grid' | 'list') and neighbour_skin of an updated-Lagrangian or fluid
    cube (the row counts the list's builds in the timed steps); rebuild_every: a list build forced every that many
    steps (0: only when the flow asks for one; the bench's flow barely moves); max_registers: register cap of the
    pair passes (0: each formulation's default); packed: pipeline.packed_gather (how the pair passes read a
    neighbour's values: 2 in one column a value, the default; 1 in one record a particle; 0 from the state's
    arrays; None: the default); block_dim: threads a block of the updated-Lagrangian pair passes (0: 256);
    prefetch: pipeline.prefetch_pairs (the pair loops of the list and of the total-Lagrangian stored pairs load
    the next pair's index, 1, or index and position, 2, before the current pair is computed; 0 as each iteration
    comes; None: the default); list_branch: the list's builds in a conditional node of the step's graph (True,
    the solver's default) or launched in every step and gated in their kernels (False); list_cells:
    pipeline.list_cells (the list's build cells per grid cell of 2h along an axis)."""
    import dataclasses

    from .pipeline import Pipeline
    from .solver import Solver, SolverSettings

    case = parse_case(bench_case_text(n1, precision, kernel, formulation, particle_order, tl_pairs, neighbours, skin),
                      f"<bench {n1}>")
    sim = Simulation(case, device=device)
    packed = Pipeline.packed_gather if packed is None else int(packed)
    prefetch = Pipeline.prefetch_pairs if prefetch is None else int(prefetch)
    if (split_stress or grid_cell != 1.0 or tl_sweep != 2 or max_registers or packed != Pipeline.packed_gather
            or block_dim or prefetch != Pipeline.prefetch_pairs or int(list_cells) != Pipeline.list_cells):
        sim.pipeline = dataclasses.replace(sim.pipeline, split_stress=split_stress, tl_sweep=tl_sweep,
                                           max_registers=max_registers, packed_gather=packed, block_dim=int(block_dim),
                                           prefetch_pairs=prefetch, list_cells=int(list_cells))
        settings = SolverSettings(sim.case)
        settings.grid_cell = grid_cell
        sim.solver = Solver(sim.model, sim.state, sim.pipeline, settings)
    if sim.solver.verlet is not None:
        sim.solver.verlet.force_every = int(rebuild_every)
        # (the branch only where the device's graphs can take one: list_branch=False turns it off, never on)
        sim.solver.verlet.conditional = sim.solver.verlet.conditional and bool(list_branch)
    st = sim.state
    x = st.x.numpy().copy()  # (on the CPU a view of the state, which the steps move)
    v = np.zeros_like(x)
    v[:, 0] = 10.0 * np.sin(x[:, 1] / (n1 * 1.0e-3) * np.pi)
    st.v.assign(v)
    s = sim.solver
    s.initialize()
    s.advance(1.0, max_steps=warm)
    wp.synchronize_device(sim.device)
    builds0 = s.verlet.builds if s.verlet is not None else 0
    t0 = time.perf_counter()
    s.advance(1.0, max_steps=steps)
    wp.synchronize_device(sim.device)
    dt = (time.perf_counter() - t0) / steps
    out = {"N": sim.model.n, "steps": steps, "ms_per_step": dt * 1e3, "particle_steps_per_s": sim.model.n / dt,
           "device": wp.get_device(sim.device).name, "precision": precision, "kernel": kernel,
           "warp": wp.__version__, "graph": s.use_graph and s.graph is not None, "split_stress": split_stress,
           "grid_cell": grid_cell, "formulation": formulation, "particle_order": particle_order,
           "neighbours": "list" if s.verlet is not None else "grid",  # (a model too large for the list: the grid)
           "max_registers": max_registers, "packed_gather": sim.pipeline.packed_gather,
           "block_dim": sim.pipeline.block_dim, "prefetch_pairs": sim.pipeline.prefetch_pairs}
    if s.verlet is not None:
        out["skin"] = skin
        out["list_branch"] = s.verlet.conditional  # (False also where the graph could not branch)
        out["list_cells"] = sim.pipeline.list_cells
        out["list_builds"] = s.verlet.builds - builds0
        out["list_pairs_per_particle"] = s.verlet.pairs / sim.model.n
    if s.total is not None:
        out["tl_pairs"] = sim.pipeline.tl_pairs  # (a model past the stored list's reach takes the grid)
        out["tl_sweep"] = tl_sweep
        out["pairs_per_particle"] = s.total.n_pairs / sim.model.n
    if profile:
        from .profile import copy_bandwidth, device_bytes, stage_times, traffic_floor

        out["stages_ms"] = {k: v * 1e3 for k, v in stage_times(s, steps=min(steps, 5)).items()}
        floor = traffic_floor(s)
        bw = copy_bandwidth(sim.device)
        out["floor_bytes_per_particle_step"] = floor / sim.model.n
        out["copy_bandwidth_GBs"] = bw / 1e9
        out["step_over_floor"] = dt / (floor / bw)
        arrays, pool = device_bytes(sim)
        out["device_bytes_per_particle"] = arrays / sim.model.n
        if pool is not None:
            out["pool_bytes_per_particle"] = pool / sim.model.n
        out["frame_slowdown"] = _frame_slowdown(sim, frame_every)
        out["frame_write_slowdown"] = _frame_slowdown(sim, frame_every, "background")
        out["frame_write_sync_slowdown"] = _frame_slowdown(sim, frame_every, "synchronous")
    h, n, device = sim.model.h, sim.model.n, sim.device
    # the model's device memory released before the neighbour count and the naive port allocate theirs: the
    # largest N is the one the run itself fits, and the port gets the card the model had
    del s, st, sim
    gc.collect()
    if count_neighbours or profile:
        counts = neighbour_counts(x, 2.0 * h, dim=3, device=device, precision="f32")
        out["neighbours_per_particle"] = float(counts.mean())
        # two neighbour passes a step in every formulation (strain rate and momentum; deformation and momentum)
        out["pair_evaluations_per_s"] = 2.0 * n * out["neighbours_per_particle"] / dt
    if baseline is not None:
        n_naive, t_naive = baseline.run(n1, device, steps=steps, warm=warm)
        out["naive_ms_per_step"] = t_naive * 1e3
        out["naive_N"] = n_naive
        out["ratio_to_naive"] = t_naive / dt
    return out


def _frame_slowdown(sim, every, write=None):
    """Wall time of 2 `every` steps with a frame's fields copied to the host after each `every` (what a run
    hands its writer: Simulation.stage_frame, diagnostics included; on a GPU the copy runs beside the next steps),
    over the same steps without: the slowdown a run writing a frame every `every` steps pays for the copies. write = "background" | "synchronous": the frames
    are also written to files (sph_warp.output.ResultWriter, in a temporary folder), by the writer's worker thread
    while the steps go on, or in the loop; the last frame's writing is waited for (inside the timing: with two
    frames that overstates the background cost, which in a long run pays that wait once)."""
    import tempfile

    from .output import ResultWriter

    s = sim.solver

    def run(copy, writer=None):
        wp.synchronize_device(sim.device)
        t0 = time.perf_counter()
        staged = []
        for _ in range(2):
            s.advance(1.0, max_steps=every)
            if copy:
                fields = sim.stage_frame()
                if writer is not None:
                    writer.write_frame(s.time, s.step, fields)
                else:
                    if staged and hasattr(staged[-1], "fields"):
                        staged[-1].fields()  # a consumer that needs each frame by the next one
                    staged.append(fields)
        if writer is not None:
            writer.wait_frames()
        for f in staged[-1:]:
            if hasattr(f, "fields"):
                f.fields()
        wp.synchronize_device(sim.device)
        return time.perf_counter() - t0

    run(False)  # (the graph for this step budget)
    staged = sim.stage_frame()  # (the output kernels compiled and the pinned buffers made before the timing)
    if hasattr(staged, "fields"):
        staged.fields()
    plain = run(False)
    if write is None:
        return run(True) / plain - 1.0
    with tempfile.TemporaryDirectory() as d:
        w = ResultWriter(os.path.join(d, "bench.h5"), sim.case, sim.model, sim.device,
                         background=write == "background")
        try:
            return run(True, w) / plain - 1.0
        finally:
            w.close()


def _table(rows, frame_every=100):
    """The summary table (markdown) and the stage table of the profiled rows."""
    def f(v, fmt):
        return format(v, fmt) if isinstance(v, (int, float)) else "-"

    head = ["formulation", "N", "neighbours", "precision", "ms/step", "particle-steps/s", "pair evals/s",
            "naive ms/step", "naive/ours", "floor B/particle-step", "step/floor", "device B/particle",
            f"frame copy every {frame_every} steps"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join([
            r["formulation"] + ("" if (not r["split_stress"] and r["grid_cell"] == 1.0) else
                                f" (split {r['split_stress']}, cell {r['grid_cell']})")
            + (" (cells)" if r.get("particle_order") == "cells" else "")
            + (f" (list, skin {r['skin']:g}, {r['list_builds']} builds in {r['steps']} steps"
               + ("" if r.get("list_branch", True) else ", builds gated in their kernels")
               + (f", builds in cells of 2h/{r['list_cells']}" if r.get("list_cells", 1) != 1 else "") + ")"
               if r.get("neighbours") == "list" else "")
            + (f" (at most {r['max_registers']} registers)" if r.get("max_registers") else "")
            + ({0: " (neighbour values from the arrays)", 1: " (packed records)"}.get(r.get("packed_gather"), "")
               if r["formulation"] != "total_lagrangian" else "")
            + (f" ({r['block_dim']}-thread blocks)" if r.get("block_dim") and r["formulation"] != "total_lagrangian"
               else "")
            + ({0: " (no prefetch)", 2: " (next index and position prefetched)"}.get(
                r.get("prefetch_pairs"), "") if r.get("neighbours") == "list" or r.get("tl_pairs") == "stored" else "")
            + (" (grid pairs" + (f", {r['tl_sweep']} cell{'s' if r['tl_sweep'] != 1 else ''} a radius"
                                    if r.get("tl_sweep", 2) != 2 else "") + ")"
               if r.get("tl_pairs") == "grid" else ""),
            str(r["N"]), f(r.get("neighbours_per_particle"), ".1f"), r["precision"], f(r["ms_per_step"], ".3f"),
            f(r["particle_steps_per_s"], ".3e"), f(r.get("pair_evaluations_per_s"), ".3e"),
            f(r.get("naive_ms_per_step"), ".3f"), f(r.get("ratio_to_naive"), ".2f"),
            f(r.get("floor_bytes_per_particle_step"), ".0f"), f(r.get("step_over_floor"), ".1f"),
            f(r.get("device_bytes_per_particle"), ".0f"),
            f(100.0 * r["frame_slowdown"], "+.1f") + " %" if "frame_slowdown" in r else "-"]) + " |")
    prof = [r for r in rows if "stages_ms" in r]
    if prof:
        lines += ["", "stages [ms/step, host-driven with a synchronisation around each]", ""]
        for r in prof:
            st = sorted(r["stages_ms"].items(), key=lambda kv: -kv[1])
            total = sum(v for _, v in st)
            lines.append(f"{r['formulation']} N={r['N']}: " + ", ".join(
                f"{k} {v:.3f} ({100 * v / total:.0f} %)" for k, v in st if v >= 0.01 * total)
                + f"; sum {total:.3f} (graph step {r['ms_per_step']:.3f}); copy bandwidth "
                  f"{r['copy_bandwidth_GBs']:.1f} GB/s")
        lines += ["", f"frames every {frame_every} steps, slowdown of the run: fields copied to the host / also "
                      "written to files by the writer's worker thread / written in the loop", ""]
        for r in prof:
            lines.append(f"{r['formulation']} N={r['N']}: {100 * r['frame_slowdown']:+.1f} % / "
                         f"{100 * r['frame_write_slowdown']:+.1f} % / {100 * r['frame_write_sync_slowdown']:+.1f} %")
    return "\n".join(lines)


def main(args):
    rows = []
    text = str(getattr(args, "grid_cell", "1"))
    try:
        cells = [float(c) for c in text.split(",")]
    except ValueError:
        cells = []
    if not cells or any(not 0.0 < c <= 2.0 for c in cells):
        from .errors import InputError

        raise InputError("--grid-cell", f"{text!r}: cells of more than 0 and at most 2 support radii, comma-separated")
    if args.variants and 0.5 not in cells:
        cells.append(0.5)
    # (split constitutive pass, hash-grid cell / 2h) of the updated-Lagrangian rows
    variants = [(split, c) for c in cells for split in ((False, True) if args.variants else (False,))]
    forms = ["updated_lagrangian", "total_lagrangian"] if args.formulation == "both" else args.formulation.split(",")
    bad = [f for f in forms if f not in FORMULATIONS]
    if bad:
        from .errors import InputError

        raise InputError("--formulation", f"unknown {bad[0]!r}; choose from {', '.join(FORMULATIONS)} or both")
    baseline = load_baseline(args.baseline) if getattr(args, "baseline", None) else None
    profile = not getattr(args, "no_profile", False)
    orders = getattr(args, "particle_order", "input").split(",")
    naive = {}  # n1 -> the naive port's ms/step
    if any(o not in ("input", "cells") for o in orders):
        from .errors import InputError

        raise InputError("--particle-order", f"unknown {orders!r}; choose input, cells or input,cells")
    sources = getattr(args, "tl_pairs", "stored").split(",")
    if any(o not in ("stored", "grid") for o in sources):
        from .errors import InputError

        raise InputError("--tl-pairs", f"unknown {sources!r}; choose stored, grid or stored,grid")
    lists = getattr(args, "neighbours", "list").split(",")
    if any(o not in ("grid", "list") for o in lists):
        from .errors import InputError

        raise InputError("--neighbours", f"unknown {lists!r}; choose grid, list or grid,list")
    skins = [float(x) for x in str(getattr(args, "skin", "0.1")).split(",")]
    caps = [int(x) for x in str(getattr(args, "max_registers", "0")).split(",")]
    rebuilds = [int(x) for x in str(getattr(args, "rebuild_every", "0")).split(",")]
    branches = [int(x) for x in str(getattr(args, "list_branch", "1")).split(",")]
    if any(k not in (0, 1) for k in branches):
        from .errors import InputError

        raise InputError("--list-branch", f"unknown {branches!r}; choose from 1 (a conditional node), 0 (gated kernels)")
    nests = [int(x) for x in str(getattr(args, "list_cells", "1")).split(",")]
    from .neighbours import LIST_CELLS

    if any(k not in LIST_CELLS for k in nests):
        from .errors import InputError

        raise InputError("--list-cells", f"unknown {nests!r}; choose from 1 (cells of 2h), 2 (of h), 4 (of h/2): "
                                         "powers of 2 nest exactly in the grid's cells")
    packs = [int(x) for x in str(getattr(args, "packed", "2")).split(",")]
    if any(k not in (0, 1, 2) for k in packs):
        from .errors import InputError

        raise InputError("--packed", f"unknown {packs!r}; choose from 0 (arrays), 1 (records), 2 (columns)")
    blocks = [int(x) for x in str(getattr(args, "block_dim", "0")).split(",")]
    if any(k < 0 or k > 1024 or k % 32 for k in blocks):
        from .errors import InputError

        raise InputError("--block-dim", f"{blocks!r}: threads a block are a multiple of 32 up to 1024 (0: 256)")
    prefetches = [int(x) for x in str(getattr(args, "prefetch", "1")).split(",")]
    if any(k not in (0, 1, 2) for k in prefetches):
        from .errors import InputError

        raise InputError("--prefetch", f"unknown {prefetches!r}; choose from 0, 1 (the next index), 2 (and position)")
    # register cap, packing, block size, prefetch
    knobs = [(c, pk, bd, pf) for c in caps for pk in packs for bd in blocks for pf in prefetches]
    for n1 in args.sizes:
        for form in forms:
            pair_src = [(nb, sk, k, br, lc) for nb in lists for sk in (skins if nb == "list" else [0.1])
                        for k in (rebuilds if nb == "list" else [0]) for br in (branches if nb == "list" else [1])
                        for lc in (nests if nb == "list" else [1])] \
                if form != "total_lagrangian" else [("grid", 0.1, 0, 1, 1)]
            for order, src, (nbs, skin, every, branch, nest), (cap, pk, bd, pf) in [(o, p, q, c) for o in orders
                                                 for p in (sources if form == "total_lagrangian" else ["stored"])
                                                 for q in pair_src for c in knobs
                                                 if (form != "total_lagrangian" or c[1:3] == knobs[0][1:3])
                                                 # the prefetch acts on the list and the stored pairs only
                                                 and ((q[0] == "list" if form != "total_lagrangian" else p == "stored")
                                                      or c[3] == knobs[0][3])]:
                tl_variants = [(False, 1.0, 2), (False, 1.0, 1)] if args.variants and src == "grid" else [(False, 1.0, 2)]
                for split, cell, sweep in ([v + (2,) for v in variants] if form == "updated_lagrangian" else tl_variants):
                    # the row that is profiled and whose neighbours are counted
                    first = (split, sweep) == (False, 2) and cell == (variants[0][1] if form == "updated_lagrangian"
                                                                      else 1.0) and (cap, pk, bd, pf) == knobs[0]
                    with_base = first and n1 not in naive and form != "fluid"
                    r = bench_solid(n1, device=args.device, steps=args.steps, precision=args.precision,
                                    kernel=args.kernel, split_stress=split, grid_cell=cell, count_neighbours=first,
                                    formulation=form, profile=profile and first,
                                    baseline=baseline if with_base else None,
                                    frame_every=getattr(args, "frame_every", 100), particle_order=order,
                                    tl_pairs=src, tl_sweep=sweep, neighbours=nbs, skin=skin, max_registers=cap,
                                    rebuild_every=every, packed=pk, block_dim=bd, prefetch=pf,
                                    list_branch=bool(branch), list_cells=nest)
                    if "naive_ms_per_step" in r:
                        naive[n1] = r["naive_ms_per_step"]
                    elif n1 in naive and not split and form != "fluid":  # this process's naive run
                        r["naive_ms_per_step"] = naive[n1]
                        r["ratio_to_naive"] = naive[n1] / r["ms_per_step"]
                    r["commit"] = _commit()
                    rows.append(r)
                    print(f"sph_warp {form} N={r['N']} {r['ms_per_step']:.3f} ms/step "
                          f"{r['particle_steps_per_s']:.3e} particle-steps/s "
                          f"neighbours={r.get('neighbours_per_particle', 0):.1f} graph={r['graph']} "
                          f"split_stress={split} grid_cell={cell} particle_order={order}"
                          + (f" tl_pairs={src} tl_sweep={sweep}" if form == "total_lagrangian" else "")
                          + (f" neighbours=list skin={skin} builds={r['list_builds']} list_pairs="
                             f"{r['list_pairs_per_particle']:.1f} rebuild_every={every} "
                             f"list_branch={int(r['list_branch'])} list_cells={nest}"
                             if r["neighbours"] == "list" else "")
                          + (f" max_registers={cap} packed={int(r['packed_gather'])} block_dim={bd} prefetch={pf}"
                             if form != "total_lagrangian" else f" max_registers={cap} prefetch={pf}"), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    dev = rows[0]["device"] if rows else "?"
    print(f"\nsph-warp bench on {dev}, warp {wp.__version__}, commit {rows[0]['commit'] if rows else '?'}")
    print(_table(rows, getattr(args, "frame_every", 100)))
    return 0


def _commit():
    """The git commit of the working tree (with '+' when it has changes), or 'unknown'."""
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (head + ("+" if dirty else "")) or "unknown"
