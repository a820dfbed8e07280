"""`python3 -m sph_warp.render_bench`: the renderer on the problem of ../shared/bench/naive_raycast.py.

Same problem as the naive baseline: 10^6 particles (2 10^4 on a CPU) uniformly random in a ball of radius
0.45 m centred in the unit cube, the field f = 1 - r/0.45; an n^3 grid over the cube (dx = 1/(n-1) m); a
1024 x 1024 image (64 x 64 on a CPU) seen from (0.5, 0.5, -1.2) m along +z with tan(fov/2) = 1/2; its
transfer function (r, g, b) = (s, 1 - |2s - 1|, 1 - s), opacity s above s = 0.05, with the extinction that
gives its per-sample alpha 0.01 s at half-voxel steps; early termination at 0.98.

Two smoothing lengths per grid: h = dx (the baseline's stencil: support radius 2 voxels, the same particle-node
pairs as its splat) and h = 1.3 (V/N)^(1/3) (what a simulation of these particles would use: the splat is an
exact SPH interpolation, so its cost grows as (h/dx)^3). Splat times include everything a splat does: the
count sort of the particles, the macro cells' value ranges, the memset of the grid (beside the sort on a GPU)
and the scatter; ray-cast times are shading off / on (the cell gradient, the default) / on with central
differences.

A live view (`--live-particles`, default 10^7): the ball splatted once with the simulation's h on a 512^3 grid,
then camera moves (shaded ray cast and the copy of the image to the host), the rate a notebook or viewer gets
between simulation updates.

Then the cost of rendering relative to one solver step: `sph_warp.bench`'s elastic-plastic cube of n1^3
particles, one step timed as in `sph-warp bench`, one frame (von Mises; splat + ray cast + annotation, grid of
`--sim-resolution` nodes, shading on) timed as MovieObserver renders it, and the fraction of the run that
rendering every K steps adds.

`--grid-precision f32 f16` times both grid precisions and compares each shaded image with the first one's (RGBA
levels of 255).

Run the baseline in the same device command and compare (`--baseline PATH` runs it and prints the ratios):
    python3 -m sph_warp.render_bench --baseline ../shared/bench/naive_raycast.py
"""

import argparse
import itertools
import json
import math
import re
import subprocess
import sys
import time

import numpy as np
import warp as wp

__all__ = ["ball", "bench_grid", "splat_phases", "bench_live", "bench_render_vs_step", "run_baseline", "main"]


def ball(npart, seed=0):
    """The naive baseline's particles: positions (n, 3) [m] in a ball of radius 0.45 m about (0.5, 0.5, 0.5)
    and the field 1 - r/0.45 (the same random draws)."""
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(npart, 3))
    p = p / np.linalg.norm(p, axis=1)[:, None] * rng.random((npart, 1)) ** (1 / 3)
    f = (1.0 - np.linalg.norm(p, axis=1)).astype(np.float32)
    return (p * 0.45 + 0.5).astype(np.float32), f


def _timeit(fn, device, repeats, warm=2):
    for _ in range(warm):
        fn()
    wp.synchronize_device(device)
    t = time.perf_counter()
    for _ in range(repeats):
        fn()
    wp.synchronize_device(device)
    return (time.perf_counter() - t) / repeats


def _baseline_tf(dx):
    from .render import TransferFunction

    s = np.linspace(0.0, 1.0, 256)
    colors = np.stack([s, 1.0 - np.abs(2.0 * s - 1.0), 1.0 - s], axis=1)
    opacity = np.where(s > 0.05, s, 0.0)
    # the baseline adds alpha = 0.02 s * 0.5 per half-voxel sample: -ln(1 - 0.01 s) / (0.5 dx) ~ 0.02 s / dx
    return TransferFunction(colors, 0.0, 1.0, opacity=opacity, extinction=-math.log(1.0 - 0.01) / (0.5 * dx))


def bench_grid(n, npart, image, device, h_mode="voxel", repeats=10, precision="f32"):
    """Splat and ray-cast timings on an n^3 grid of `precision` sums; returns a dict (times in ms; "image":
    the shaded image, host uint8)."""
    from .render import Camera, VolumeRenderer

    x, f = ball(npart)
    vol_each = 4.0 / 3.0 * math.pi * 0.45**3 / npart
    r = VolumeRenderer((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), resolution=n, device=device, precision=precision)
    h = r.dx if h_mode == "voxel" else 1.3 * vol_each ** (1.0 / 3.0)
    xa = wp.array(x, dtype=wp.vec3, device=device)
    fa = wp.array(f, dtype=wp.float32, device=device)
    va = wp.full(npart, vol_each, dtype=wp.float32, device=device)
    t_splat = _timeit(lambda: r.splat(xa, fa, va, h), device, repeats)
    phases = splat_phases(lambda: r.splat(xa, fa, va, h), device)
    tf = _baseline_tf(r.dx)
    cam = Camera.look_at((0.5, 0.5, -1.2), (0.5, 0.5, 0.0), up=(0.0, 1.0, 0.0), fov=2.0 * math.degrees(math.atan(0.5)))
    out = wp.empty((image, image, 4), dtype=wp.uint8, device=device)
    row = {"grid": n, "grid_precision": precision, "particles": npart, "image": image, "h_mode": h_mode,
           "h_over_dx": h / r.dx,
           "pairs_per_particle": 4.0 / 3.0 * math.pi * (2.0 * h / r.dx) ** 3, "splat_ms": t_splat * 1e3,
           "splat_phases_ms": phases}
    for name, shading in (("flat", "none"), ("shaded", "cell"), ("central", "central")):
        t = _timeit(lambda: r.render(cam, tf, image, image, shading=shading, termination=0.98, out=out), device,
                    2 * repeats)
        row[f"raycast_{name}_ms"] = t * 1e3
        if shading == "cell":
            shaded = out.numpy()
    t = _timeit(lambda: r.render(cam, tf, image, image, shading=False, termination=0.98, skip_empty=False, out=out),
                device, repeats)
    row["raycast_flat_noskip_ms"] = t * 1e3
    row["mean_alpha"] = float(out.numpy()[..., 3].mean() / 255.0)
    return row, shaded


def splat_phases(fn, device):
    """Device time [ms] of each kernel, memset and copy of one call of fn, summed by name (Warp's activity
    timing, CUDA only; {} on a CPU). The sum is below the wall time by the launch gaps."""
    if not wp.get_device(device).is_cuda:
        return {}
    fn()
    try:
        wp.timing_begin(cuda_filter=wp.TIMING_ALL)
        fn()
        results = wp.timing_end()
    except Exception as e:  # the breakdown is a diagnostic: never lose the benchmark for it
        try:
            wp.timing_end()  # stop recording if fn() raised while timing was on
        except Exception:
            pass
        print(f"(no splat breakdown: {e})", file=sys.stderr)
        return {}
    out = {}
    for t in results:
        name = re.sub(r"_[0-9a-f]{6,}$", "", t.name.replace("forward kernel ", "").strip())  # scatter_<hash> -> scatter
        out[name] = out.get(name, 0.0) + t.elapsed
    return out


def bench_live(npart, n, image, device, moves=20, precision="f32"):
    """A live view between simulation updates: `npart` particles of the baseline's ball splatted once onto an
    n^3 grid with the simulation's h (1.3 (V/N)^(1/3)), then the camera orbits; each move is one shaded ray
    cast plus the copy of the image to the host. Times in ms."""
    from .render import Camera, VolumeRenderer

    x, f = ball(npart)
    vol_each = 4.0 / 3.0 * math.pi * 0.45**3 / npart
    r = VolumeRenderer((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), resolution=n, device=device, precision=precision)
    h = 1.3 * vol_each ** (1.0 / 3.0)
    xa = wp.array(x, dtype=wp.vec3, device=device)
    fa = wp.array(f, dtype=wp.float32, device=device)
    va = wp.full(npart, vol_each, dtype=wp.float32, device=device)
    t_splat = _timeit(lambda: r.splat(xa, fa, va, h), device, 2, warm=1)
    tf = _baseline_tf(r.dx)
    out = wp.empty((image, image, 4), dtype=wp.uint8, device=device)
    cams = [Camera.orbit((0.5, 0.5, 0.5), 360.0 * i / moves, 20.0, 1.7, fov=40.0) for i in range(moves)]
    state = {"i": 0}

    def move():
        cam = cams[state["i"] % moves]
        state["i"] += 1
        r.render(cam, tf, image, image, shading=True, termination=0.98, out=out).numpy()

    t = _timeit(move, device, moves, warm=2)
    return {"live_particles": npart, "grid": n, "grid_precision": precision, "image": image, "h_over_dx": h / r.dx,
            "splat_ms": t_splat * 1e3, "camera_move_ms": t * 1e3}


def bench_render_vs_step(n1, device, resolution, image, steps=10):
    """Cost of one rendered frame of a running simulation against one solver step (times in ms)."""
    from .bench import bench_case_text, bench_solid
    from .case import parse_case
    from .movie import FieldRenderer, FrameSettings, case_info, sim_fields
    from .simulation import Simulation

    step = bench_solid(n1, device=device, steps=steps, count_neighbours=False)
    sim = Simulation(parse_case(bench_case_text(n1), f"<bench {n1}>"), device=device)
    sim.solver.initialize()
    settings = FrameSettings(field="von_mises", resolution=resolution, width=image, height=image)
    fr = FieldRenderer(settings, 3, sim.model.h, sim.case.simulation["kernel"], sim.state.x.numpy(),
                       case_info(sim.case), sim.device)
    scratch = {}

    def frame():
        x, v, vol = sim_fields(sim, "von_mises", scratch)
        fr.frame(x, v, vol, sim.time)

    t = _timeit(frame, sim.device, 5, warm=2)
    return {"N": sim.model.n, "step_ms": step["ms_per_step"], "frame_ms": t * 1e3, "resolution": resolution,
            "image": image, "grid": list(fr.renderer.dims), "h_over_dx": sim.model.h / fr.renderer.dx}


_NAIVE = re.compile(r"grid (\d+)\^3 image (\d+)\^2: splat [\d,]+ particles ([\d.]+) ms, raycast ([\d.]+) ms")


def run_baseline(path):
    """Run the naive baseline script; {grid: (splat_ms, raycast_ms)} from its output."""
    out = subprocess.run([sys.executable, path], capture_output=True, text=True, check=False)
    text = out.stdout + out.stderr
    rows = {int(m.group(1)): (float(m.group(3)), float(m.group(4))) for m in _NAIVE.finditer(text)}
    if not rows:
        print(f"baseline {path} printed nothing usable:\n{text}", file=sys.stderr)
    else:
        print(text.strip())
    return rows


def main(argv=None):
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    cuda = wp.is_cuda_available()
    from .render import GRID_PRECISIONS

    p = argparse.ArgumentParser(prog="python3 -m sph_warp.render_bench", description=__doc__.split("\n")[0])
    p.add_argument("--device", default=None, help="default: cuda:0 when present, else cpu")
    p.add_argument("--particles", type=int, default=None, help="default 1e6 (2e4 on a CPU)")
    p.add_argument("--grids", type=int, nargs="+", default=None, help="grid nodes per edge (default 256 512 1024)")
    p.add_argument("--image", type=int, default=None, help="image edge [pixels] (default 1024, 64 on a CPU)")
    p.add_argument("--h-modes", nargs="+", default=["voxel", "sph"], choices=("voxel", "sph"))
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--sim-size", type=int, default=None, help="solver cube edge n1 (default 100, 10 on a CPU)")
    p.add_argument("--sim-resolution", type=int, default=None, help="frame grid nodes (default 256, 32 on a CPU)")
    p.add_argument("--no-sim", action="store_true", help="skip the render-vs-step comparison")
    p.add_argument("--live-particles", type=int, default=None,
                   help="live-view test: particles (default 1e7, 2e4 on a CPU; 0 skips it)")
    p.add_argument("--live-grid", type=int, default=None, help="live-view grid nodes per edge (default 512, 32)")
    p.add_argument("--grid-precision", nargs="+", default=["f32"], choices=GRID_PRECISIONS,
                   help="precision of the grid's sums (several: each is timed, and its shaded image compared with "
                        "the first one's)")
    p.add_argument("--baseline", default=None, help="path of naive_raycast.py: run it first and print ratios")
    p.add_argument("--json", default=None, help="also write all rows to this JSON file")
    a = p.parse_args(argv)
    device = a.device or ("cuda:0" if cuda else "cpu")
    on_gpu = wp.get_device(device).is_cuda
    npart = a.particles or (1_000_000 if on_gpu else 20_000)
    grids = a.grids or ([256, 512, 1024] if on_gpu else [32, 48])
    image = a.image or (1024 if on_gpu else 64)
    repeats = a.repeats or (10 if on_gpu else 2)
    dev = wp.get_device(device)
    target = f", kernels built as {dev.get_cuda_output_format()} for sm_{dev.get_cuda_compile_arch()}" if dev.is_cuda else ""
    print(f"render_bench on {dev.name} ({device}), warp {wp.__version__}: {npart:,} particles, {image}^2 image{target}",
          flush=True)
    base = run_baseline(a.baseline) if a.baseline else {}
    rows = []
    print(f"{'grid':>6} {'prec':>4} {'h':>6} {'h/dx':>5} {'pairs':>7} {'splat ms':>9} {'flat ms':>8} "
          f"{'shaded ms':>9} "
          f"{'central ms':>10} {'noskip ms':>9} {'FPS shaded':>10} {'FPS +splat':>10} {'vs naive':>22}", flush=True)
    first = {}
    for n, mode, prec in itertools.product(grids, a.h_modes, a.grid_precision):
        r, shaded = bench_grid(n, npart, image, device, mode, repeats, prec)
        rows.append(r)
        if prec == a.grid_precision[0]:
            first[n, mode] = shaded
        else:  # the image against the first precision's (RGBA levels of 255)
            d = np.abs(shaded.astype(np.int16) - first[n, mode].astype(np.int16))
            r["image_vs_" + a.grid_precision[0]] = {"max": int(d.max()), "mean": float(d.mean()),
                                                   "over_2": float((d > 2).mean())}
        ratio = ""
        if n in base:
            bs, br = base[n]
            r["naive_splat_ms"], r["naive_raycast_ms"] = bs, br
            ratio = f"splat {bs / r['splat_ms']:.2f}x cast {br / r['raycast_shaded_ms']:.2f}x"
        fps = 1e3 / r["raycast_shaded_ms"]
        both = 1e3 / (r["raycast_shaded_ms"] + r["splat_ms"])
        print(f"{n:>5}^3 {prec:>4} {mode:>6} {r['h_over_dx']:>5.2f} {r['pairs_per_particle']:>7.0f} "
              f"{r['splat_ms']:>9.3f} "
              f"{r['raycast_flat_ms']:>8.3f} {r['raycast_shaded_ms']:>9.3f} {r['raycast_central_ms']:>10.3f} "
              f"{r['raycast_flat_noskip_ms']:>9.3f} "
              f"{fps:>10.0f} {both:>10.0f} {ratio:>22}", flush=True)
        if r["splat_phases_ms"]:
            print("        splat phases [ms]: " + ", ".join(f"{k} {v:.3f}" for k, v in
                                                     sorted(r["splat_phases_ms"].items(), key=lambda e: -e[1])),
                  flush=True)
        for key, d in r.items():
            if key.startswith("image_vs_"):
                print(f"        shaded image against {key[9:]}: max {d['max']} levels, mean {d['mean']:.4f}, "
                      f"{100.0 * d['over_2']:.3f} % of channels off by more than 2", flush=True)
    live_n = a.live_particles if a.live_particles is not None else (10_000_000 if on_gpu else 20_000)
    if live_n > 0:
        lg = a.live_grid or (512 if on_gpu else 32)
        for prec in a.grid_precision:
            lv = bench_live(live_n, lg, image, device, precision=prec)
            rows.append(lv)
            print(f"\nlive view ({prec} grid): {live_n:,} particles on {lg}^3 (h/dx = {lv['h_over_dx']:.2f}): "
                  f"splat {lv['splat_ms']:.2f} ms per simulation update; camera move (shaded ray cast + copy of "
                  f"the {image}^2 image) {lv['camera_move_ms']:.2f} ms = {1e3 / lv['camera_move_ms']:.0f} FPS",
                  flush=True)
    if not a.no_sim:
        n1 = a.sim_size or (100 if on_gpu else 10)
        res = a.sim_resolution or (256 if on_gpu else 32)
        s = bench_render_vs_step(n1, device, res, image)
        rows.append(s)
        ratio = s["frame_ms"] / s["step_ms"]
        print(f"\nsimulation: N={s['N']:,}, {s['step_ms']:.3f} ms/step; one frame ({s['grid'][0]}x{s['grid'][1]}x"
              f"{s['grid'][2]} grid, h/dx = {s['h_over_dx']:.2f}, {image}^2, shaded) {s['frame_ms']:.3f} ms "
              f"= {ratio:.2f} steps", flush=True)
        for K in (1, 10, 100, 1000):
            print(f"  rendering every {K:>4} steps adds {100.0 * ratio / K:8.2f} % to the run time")
    if a.json:
        with open(a.json, "w") as fp:
            json.dump(rows, fp, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
