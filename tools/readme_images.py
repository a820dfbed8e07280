"""Pictures for the README and the guide, made from the project's own runs (CPU, about 20 minutes):

    python3 tools/readme_images.py [OUT_DIR] [--only quickstart,head,dambreak3d,perforation,dambreak] [--runs DIR]
                                   (default docs/images; --runs: render an earlier call's results again)

- quickstart.png, quickstart.mp4: cases/quickstart.toml rendered by sph_warp's own ray caster: the von Mises
  stress on the ball's surface at 40 us and the plastic strain on the slice through its middle; the movie of the
  von Mises stress (41 frames).
- dambreak.mp4: cases/dambreak_2d.toml at a/40, the water's pressure to t = 0.2 s (T = 3.7), one frame every 4 ms.
- dambreak_3d.png, dambreak_3d.mp4: cases/dambreak_3d.toml at a/15, the water's surface coloured by pressure over the
  floor and the back wall (the side walls are not drawn), T = 1 and 2; the movie one frame every 5 ms.
- head.png, head.mp4: cases/head_simple.toml at 4 mm (about 30 000 particles), the first 0.8 ms of the blow:
  the pressure on the head's surface and on the mid-sagittal slice at the coup peak, coloured over the brain's range
  (the skull saturates at the contact); the movie (21 frames).

- perforation.png: cases/plate_normal_2d.toml at 0.125 mm, 3 km/s, 4 us after impact: particles coloured by the
  Johnson-Cook damage (the plate) and grey (the projectile).
- dambreak.png: cases/dambreak_2d.toml at a/40, T = 1 and 2: water particles coloured by pressure.
"""

import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def _side_by_side(images, gap=6, background=(20, 20, 26)):
    h = max(i.shape[0] for i in images)
    parts = []
    for k, im in enumerate(images):
        pad = np.zeros((h, im.shape[1], 3), np.uint8) + np.array(background, np.uint8)
        pad[: im.shape[0]] = im
        parts.append(pad)
        if k + 1 < len(images):
            parts.append(np.zeros((h, gap, 3), np.uint8) + np.array(background, np.uint8))
    return np.concatenate(parts, axis=1)


def _movie(path, frames, fps):
    import cv2

    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    for f in frames:
        writer.write(cv2.cvtColor(np.ascontiguousarray(f[:h, :w]), cv2.COLOR_RGB2BGR))
    writer.release()


def _run(text, name, out_dir):
    from sph_warp.case import parse_case
    from sph_warp.simulation import Simulation

    sim = Simulation(parse_case(text, name), device="cpu")
    return sim.run(out_dir=out_dir, quiet=True).path


def _quickstart_text():
    with open(os.path.join(ROOT, "cases", "quickstart.toml")) as f:
        return f.read().replace("output_interval = 4.0e-6", "output_interval = 1.0e-6")


def _head_text():
    import re

    from sph_warp.studies.head import case_text as head_text

    _, text = head_text("simple", levels=1)
    text = re.sub(r"end_time = [0-9.eE+-]+", "end_time = 8.0e-4", text, count=1)
    return re.sub(r"output_interval = [0-9.eE+-]+", "output_interval = 4.0e-5", text, count=1)


def _dambreak_text(case, n, interval):
    """The dam-break `case` at a/n with a frame every `interval` [s]."""
    import re

    from sph_warp.studies.dambreak import case_text as db_text

    text, _ = db_text(os.path.join(ROOT, "cases", case), n)
    return re.sub(r"output_interval = [0-9.eE+-]+", f"output_interval = {interval!r}", text, count=1)


def rendered_pictures(out, which, runs=None):
    """The ray-cast pictures and movies (see the module docstring) through sph_warp.movie.render_result.
    `runs`: a folder with the results of an earlier call (renders again without running)."""
    import tempfile

    tmp = runs or tempfile.mkdtemp(prefix="sph_warp_images_")
    jobs = {  # picture set -> (result name, its case text, what draws it)
        "quickstart": ("quickstart", _quickstart_text, quickstart_pictures),
        "head": ("head_simple", _head_text, head_pictures),
        "dambreak": ("dambreak_2d", lambda: _dambreak_text("dambreak_2d.toml", 40, 0.004), dambreak_movie),
        "dambreak3d": ("dambreak_3d", lambda: _dambreak_text("dambreak_3d.toml", 15, 0.005), dambreak_3d_pictures),
    }
    for key, (name, text, draw) in jobs.items():
        if key in which:
            res = os.path.join(tmp, f"{name}.h5") if runs is not None else _run(text(), name, tmp)
            draw(res, out)
    print(f"runs in {tmp}")


def dambreak_3d_pictures(res, out):
    """dambreak_3d.png and .mp4: the 3D column's water, floor and back wall (the side walls left out so that the
    water shows), surface style coloured by pressure."""
    import h5py

    from sph_warp.movie import render_result
    from sph_warp.render import write_image

    with h5py.File(res) as f:
        names = sorted(f["frames"])
        times = np.array([float(f["frames"][k].attrs["time"]) for k in names])
    view = dict(bodies=("water", "floor", "back_wall"), vrange=(0.0, 1.2e3), bounds="fixed", camera=(-60.0, 25.0))
    scale = np.sqrt(2.0 * 9.81 / 0.05715)
    picks = [int(np.argmin(np.abs(times * scale - T))) for T in (1.0, 2.0)]
    still = [render_result(res, i, "pressure", device="cpu", width=560, height=360, shading="central", **view)
             for i in picks]
    write_image(os.path.join(out, "dambreak_3d.png"), _side_by_side(still))
    _movie(os.path.join(out, "dambreak_3d.mp4"),
           [render_result(res, i, "pressure", device="cpu", width=480, height=300, **view) for i in range(len(names))],
           12.0)


def dambreak_movie(res, out):
    """dambreak.mp4: the water's pressure over the collapse (2D frames are the plane itself)."""
    import h5py

    from sph_warp.movie import render_result

    with h5py.File(res) as f:
        n = len(f["frames"])
    _movie(os.path.join(out, "dambreak.mp4"),
           [render_result(res, i, "pressure", device="cpu", vrange=(0.0, 1.2e3), width=600, height=220)
            for i in range(n)], 12.0)


def quickstart_pictures(res, out):
    import h5py

    from sph_warp.movie import render_result
    from sph_warp.render import write_image

    with h5py.File(res) as f:
        n = len(f["frames"])
        top = float(np.percentile(f["frames"][f"{n - 1:06d}"]["plastic_strain"][:], 99.0))
    view = dict(width=560, height=420, shading="central")
    still = [render_result(res, -1, "von_mises", device="cpu", **view),
             render_result(res, -1, "plastic_strain", device="cpu", style="slice",
                           vrange=(0.0, float(f"{top:.2g}")), **view)]
    write_image(os.path.join(out, "quickstart.png"), _side_by_side(still))
    view.update(width=400, height=300)
    _movie(os.path.join(out, "quickstart.mp4"),
           [render_result(res, i, "von_mises", device="cpu", **view) for i in range(n)], 10.0)


def head_pictures(res, out):
    import h5py

    from sph_warp.movie import render_result
    from sph_warp.render import write_image

    with h5py.File(res) as f:
        names = sorted(f["frames"])
        times = np.array([float(f["frames"][k].attrs["time"]) for k in names])
        coup = f["probes/coup"][:]
        # the frame nearest the coup peak of the frontal brain probe (its column 1: mean pressure [Pa])
        peak = int(np.argmin(np.abs(times - coup[int(np.argmax(coup[:, 1])), 0])))
        brain = list(f["particles"].attrs["material_names"]).index("brain")
        g = f["frames"][names[peak]]
        # the colour range: the brain's pressure (the skull's contact spike is 100 times larger and saturates)
        a = float(np.percentile(np.abs(g["pressure"][:][g["material_id"][:] == brain]), 99.0))
    view = dict(vrange=(-float(f"{a:.1g}"), float(f"{a:.1g}")), width=560, height=420, shading="central")
    still = [render_result(res, peak, "pressure", device="cpu", **view),
             render_result(res, peak, "pressure", device="cpu", style="slice", **view)]
    write_image(os.path.join(out, "head.png"), _side_by_side(still))
    view.update(width=400, height=300)
    _movie(os.path.join(out, "head.mp4"),
           [render_result(res, i, "pressure", device="cpu", **view) for i in range(len(names))], 6.0)


def main(out, which=("quickstart", "head", "dambreak3d", "perforation", "dambreak"), runs=None):
    os.makedirs(out, exist_ok=True)
    rendered_pictures(out, which, runs)
    if "perforation" in which or "dambreak" in which:
        plotted_pictures(out, which)


def plotted_pictures(out, which):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from sph_warp.case import parse_case
    from sph_warp.simulation import Simulation
    from sph_warp.studies.dambreak import case_text as db_text
    from sph_warp.studies.perforation import _case_text as pf_text

    os.makedirs(out, exist_ok=True)
    if "perforation" in which:
        text, _, _ = pf_text(os.path.join(ROOT, "cases", "plate_normal_2d.toml"), 0.125e-3)
        sim = Simulation(parse_case(text, "plate_normal_2d"), device="cpu")
        s = sim.solver
        s.initialize()
        fig, axs = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
        for ax, t in zip(axs, (1.5e-6, 4.5e-6)):
            s.advance(t)
            x = sim.state.x.numpy()
            d = np.minimum(sim.state.damage.numpy(), 1.0)
            bid = sim.model.body_id.numpy()
            p = bid == 0
            ax.scatter(x[p, 0] * 1e3, x[p, 1] * 1e3, s=0.3, c="0.45")
            sc = ax.scatter(x[~p, 0] * 1e3, x[~p, 1] * 1e3, s=0.3, c=d[~p], cmap="inferno", vmin=0, vmax=1)
            ax.set_aspect("equal")
            ax.set_xlim(-15, 15)
            ax.set_ylim(-16, 6)
            ax.set_title(f"t = {t * 1e6:.1f} us")
            ax.set_xlabel("x [mm]")
        axs[0].set_ylabel("y [mm]")
        fig.colorbar(sc, ax=axs, label="damage (1: failed)", shrink=0.8)
        fig.suptitle("4340 steel at 3 km/s through 3 mm of 2024 aluminium (plate_normal_2d, 0.125 mm)")
        fig.savefig(os.path.join(out, "perforation.png"), dpi=110, bbox_inches="tight")
        plt.close(fig)

    if "dambreak" in which:
        text, a = db_text(os.path.join(ROOT, "cases", "dambreak_2d.toml"), 40)
        sim = Simulation(parse_case(text, "dambreak_2d"), device="cpu")
        s = sim.solver
        s.initialize()
        scale = np.sqrt(2 * 9.81 / a)
        fig, axs = plt.subplots(2, 1, figsize=(8, 4.6), constrained_layout=True)
        for ax, T in zip(axs, (1.0, 2.0)):
            s.advance(T / scale)
            x = sim.state.x.numpy()
            pr = sim.state.p.numpy()
            w = sim.model.body_id.numpy() == 0
            ax.scatter(x[~w, 0] / a, x[~w, 1] / a, s=0.5, c="0.6")
            sc = ax.scatter(x[w, 0] / a, x[w, 1] / a, s=0.5, c=pr[w] / 1e3, cmap="viridis", vmin=0, vmax=1.2)
            ax.set_aspect("equal")
            ax.set_xlim(-0.2, 6.1)
            ax.set_ylim(-0.2, 2.1)
            ax.set_title(f"T = t sqrt(2g/a) = {T:g}", fontsize=9)
        axs[1].set_xlabel("x / a")
        fig.colorbar(sc, ax=axs, label="pressure [kPa]", shrink=0.8)
        fig.savefig(os.path.join(out, "dambreak.png"), dpi=110, bbox_inches="tight")
        plt.close(fig)


if __name__ == "__main__":
    args = sys.argv[1:]
    only = None
    if "--only" in args:
        i = args.index("--only")
        only = tuple(args[i + 1].split(","))
        del args[i:i + 2]
    runs = None
    if "--runs" in args:  # render the results of an earlier call again
        i = args.index("--runs")
        runs = args[i + 1]
        del args[i:i + 2]
    main(args[0] if args else os.path.join(ROOT, "docs", "images"),
         only or ("quickstart", "head", "dambreak3d", "perforation", "dambreak"), runs)
