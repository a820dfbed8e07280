"""Command line: `sph-warp run CASE.toml`, `sph-warp info`, `sph-warp keys`.

Exit codes: 0 done, 2 bad input (nothing is written), 3 the simulation became unstable (frames written so
far are kept, with a diagnosis), 130 interrupted.
"""

import argparse
import os
import sys
import time

from .errors import EXIT_BAD_INPUT, EXIT_OK, EXIT_UNSTABLE, InputError, UnstableError
from .render_cli import add_render_command, add_run_arguments, close_observers, cmd_render, make_observers
from .study_cli import add_study_command, cmd_study

__all__ = ["main"]


def _parser():
    p = argparse.ArgumentParser(prog="sph-warp", description="GPU-first SPH for impact mechanics (NVIDIA Warp)")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a case file")
    r.add_argument("case", help="case file (TOML)")
    r.add_argument("--device", default=None, help="cpu | cuda:0 | ... (default: a GPU if present)")
    r.add_argument("--out", default="out", help="output folder (default: out)")
    r.add_argument("--end-time", type=float, default=None, help="override simulation.end_time [s]")
    r.add_argument("--precision", choices=("f32", "f64"), default=None, help="override simulation.precision")
    r.add_argument("--quiet", action="store_true", help="no progress line")
    r.add_argument("--no-graph", action="store_true", help="do not capture the CUDA stepping loop in a graph")
    r.add_argument("--checkpoint-every", type=float, default=None, metavar="T",
                   help="write the full state every T seconds of simulated time to DIR/<case>.checkpoint.h5")
    r.add_argument("--restart", default=None, metavar="FILE", help="continue from a checkpoint file")
    add_run_arguments(r)
    add_render_command(sub)

    sub.add_parser("info", help="print the devices Warp sees")
    sub.add_parser("keys", help="print the reference of case-file keys (markdown)")
    c = sub.add_parser("check", help="validate a case file and print what it would run")
    c.add_argument("case")

    b = sub.add_parser("bench", help="solver throughput on the naive baseline's problem (see BENCHMARKS.md)")
    b.add_argument("--device", default=None)
    b.add_argument("--sizes", type=int, nargs="+", default=[30], help="particles per lattice edge")
    b.add_argument("--steps", type=int, default=20)
    b.add_argument("--precision", choices=("f32", "f64"), default="f32")
    b.add_argument("--kernel", default="cubic_spline")
    b.add_argument("--json", default=None, help="also write the rows to this JSON file")
    b.add_argument("--formulation", default="updated_lagrangian",
                   help="updated_lagrangian | total_lagrangian | fluid, comma-separated, or both (the two solid "
                        "forms) (default: updated_lagrangian)")
    b.add_argument("--variants", action="store_true",
                   help="also time the split constitutive pass and a hash-grid cell of h (half the support radius), "
                        "and for --tl-pairs grid a reference cell of 2h (one cell a support radius)")
    b.add_argument("--grid-cell", default="1", metavar="C[,C]",
                   help="hash-grid cell over the support radius 2h of the updated-Lagrangian rows, "
                        "comma-separated for several (with the list the grid serves only its builds, whose radius "
                        "is (1 + skin) 2h; default 1; --variants adds 0.5)")
    b.add_argument("--baseline", default=None, metavar="PATH",
                   help="the naive port (../shared/bench/naive_solid_sph.py) to run at the same N in this process; "
                        "the table gives its ms/step and the ratio")
    b.add_argument("--no-profile", action="store_true",
                   help="only the step time (no stage times, traffic floor, memory and frame-copy measurements)")
    b.add_argument("--particle-order", default="input", metavar="ORDER[,ORDER]",
                   help="input | cells (simulation.particle_order), comma-separated to time both (default input, the "
                        "baseline's layout)")
    b.add_argument("--tl-pairs", default="stored", metavar="SOURCE[,SOURCE]",
                   help="stored | grid (total_lagrangian.pairs) of the total-Lagrangian rows, comma-separated to time "
                        "both (default stored)")
    b.add_argument("--neighbours", default="list", metavar="SOURCE[,SOURCE]",
                   help="list | grid (simulation.neighbours) of the updated-Lagrangian and fluid rows, comma-separated "
                        "to time both (default list, the solver's default)")
    b.add_argument("--skin", default="0.1", metavar="S[,S]",
                   help="simulation.neighbour_skin of the list rows, comma-separated for several (0: the list is "
                        "rebuilt in every step of the bench's flow; default 0.1)")
    b.add_argument("--rebuild-every", default="0", metavar="K[,K]",
                   help="force a build of the neighbour list every K steps (the list rows; the bench's own flow "
                        "barely moves the particles, real impacts rebuild every 3-40 steps), comma-separated for "
                        "several; 0: only when the flow asks (default)")
    b.add_argument("--max-registers", default="0", metavar="R[,R]",
                   help="register cap of the neighbour passes on CUDA, comma-separated for several (0: each "
                        "formulation's default, 64 for the plain updated-Lagrangian passes in fp32 and 128 in fp64, "
                        "the compiler's choice otherwise; 255: no cap)")
    b.add_argument("--packed", default="2", metavar="P[,P]",
                   help="how the updated-Lagrangian and fluid pair passes read a neighbour: 2 from 16 columns "
                        "(default), 1 from one record of 16 values a particle, 0 from the state's arrays; "
                        "comma-separated for several")
    b.add_argument("--block-dim", default="0", metavar="B[,B]",
                   help="threads a block of the updated-Lagrangian and fluid pair passes on CUDA (0: Warp's 256), "
                        "comma-separated for several")
    b.add_argument("--prefetch", default="1", metavar="P[,P]",
                   help="the list passes (updated-Lagrangian, fluid) and the total-Lagrangian stored pairs load the "
                        "next pair's index (1, default), or its index and position (2), before computing the current "
                        "pair; 0 as each pair comes; comma-separated for several")
    b.add_argument("--list-branch", default="1", metavar="B[,B]",
                   help="the neighbour list's builds in a conditional node of the step's CUDA graph (1, default: a "
                        "step without a build launches none of them) or launched in every step and gated in their "
                        "kernels (0); comma-separated for both")
    b.add_argument("--list-cells", default="1", metavar="M[,M]",
                   help="the neighbour list's builds bin the particles in M cells an axis of each grid cell of 2h "
                        "(1, default; 2: cells of h, fewer candidates a build; 4); comma-separated for several")
    b.add_argument("--frame-every", type=int, default=100, metavar="K",
                   help="steps between the frame copies whose slowdown is measured (default 100)")

    add_study_command(sub)
    return p


def _say(msg, quiet=False):
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def _init_warp():
    import warp as wp  # main() has set the log level already

    wp.init()
    return wp


def cmd_info(args):
    wp = _init_warp()
    from . import __version__

    print(f"sph_warp {__version__}, warp {wp.__version__}")
    for d in wp.get_devices():
        extra = ""
        if d.is_cuda:
            extra = f", {d.total_memory / 2**30:.1f} GiB, sm_{d.arch}"
        print(f"  {d.alias:8s} {d.name}{extra}")
    if not wp.is_cuda_available():
        print("  (no CUDA device: runs use the CPU backend)")
    return EXIT_OK


def _check_device(device):
    wp = _init_warp()
    if device is None:
        return None
    try:
        d = wp.get_device(device)
    except Exception:
        names = ", ".join(x.alias for x in wp.get_devices())
        raise InputError("--device", f"unknown device {device!r}; available: {names}") from None
    return d.alias


def cmd_run(args):
    from .case import load_case

    case = load_case(args.case)
    case = case.override(end_time=args.end_time, precision=args.precision)
    if args.checkpoint_every is not None and not (args.checkpoint_every > 0.0):
        raise InputError("--checkpoint-every", f"must be > 0 s, got {args.checkpoint_every}")
    if args.restart is not None:
        if not os.path.exists(args.restart):
            raise InputError(args.restart, "no such checkpoint file", key="--restart")
    device = _check_device(args.device)
    from .simulation import Simulation

    t0 = time.perf_counter()
    sim = Simulation(case, device=device, use_graph=False if args.no_graph else None)
    _say(f"sph-warp: {case.name}: {sim.model.n} particles on {sim.device}; {sim.pipeline.describe()}", args.quiet)
    observers = make_observers(args, sim)
    try:
        result = sim.run(out_dir=args.out, quiet=args.quiet, checkpoint_every=args.checkpoint_every,
                         restart=args.restart, observers=observers)
    finally:
        close_observers(observers, args.quiet)
    wall = time.perf_counter() - t0
    _say(f"sph-warp: done, {result.steps} steps, {result.frames} frames in {wall:.1f} s -> {result.path}", args.quiet)
    if sim.solver.verlet is not None:
        vl = sim.solver.verlet
        _say(f"sph-warp: neighbour list: {vl.builds} builds in {result.steps} steps, {vl.pairs / sim.model.n:.1f} "
             f"pairs a particle within {vl.radius:.3g} m, rows of {vl.width} pairs "
             f"({4.0 * vl.capacity / 1e6:.3g} MB)", args.quiet)
    e0, e1 = result.energy
    if e0 > 0.0:
        # the balance closes to < 1 % in a sound run (the work of clamps and driven walls taken out)
        unit = "J" if case.dim == 3 else "J/m"
        _say(f"sph-warp: energy balance: total minus the work done on the bodies {e0:.6g} {unit} -> {e1:.6g} {unit} "
             f"({(e1 - e0) / e0:+.2%})", args.quiet)
    _say(_summary(sim, result), args.quiet)
    return EXIT_OK


def _summary(sim, result):
    """What the run left and where: the last frame's extremes and the files to open next."""
    st = sim.state
    vm = sim.solver.von_mises.numpy()
    p = st.p.numpy()
    ep = st.eps_p.numpy()
    xdmf = os.path.splitext(result.path)[0] + ".xdmf"
    lines = [f"sph-warp: at t = {sim.solver.time:.4g} s: von Mises stress up to {vm.max() / 1e6:.4g} MPa, pressure "
             f"{p.min() / 1e6:.4g} to {p.max() / 1e6:.4g} MPa, plastic strain up to {ep.max():.3g}",
             f"sph-warp: next: open {xdmf} in ParaView (Xdmf reader), or "
             f"`sph-warp render {result.path} --frame -1 --out still.png`; the frames are in "
             f"{os.path.splitext(result.path)[0]}.frames/"]
    return "\n".join(lines)


def cmd_check(args):
    from .case import load_case
    from .pipeline import Pipeline

    case = load_case(args.case)
    print(f"{case.path}: ok, {case.num_particles} particles")
    print(Pipeline.from_case(case).describe())
    return EXIT_OK


def cmd_keys(args):
    from .case import key_reference

    print(key_reference())
    return EXIT_OK


def cmd_bench(args):
    _check_device(args.device)
    from . import bench

    return bench.main(args)


COMMANDS = {"run": cmd_run, "info": cmd_info, "keys": cmd_keys, "check": cmd_check, "bench": cmd_bench,
            "render": cmd_render, "study": cmd_study}


def main(argv=None):
    args = _parser().parse_args(argv)
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no banner or per-module load lines
    from .simulation import Interrupted

    try:
        return COMMANDS[args.command](args)
    except InputError as e:
        print(f"sph-warp: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except UnstableError as e:
        print(f"\nsph-warp: {e}", file=sys.stderr)
        return EXIT_UNSTABLE
    except Interrupted as e:
        print(f"\nsph-warp: {e}; the frames written so far are kept. Resume with: sph-warp run {getattr(args, 'case', 'CASE')} "
              f"--out {getattr(args, 'out', 'DIR')} --restart {e.checkpoint}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("\nsph-warp: interrupted; the frames written so far are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
