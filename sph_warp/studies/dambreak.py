"""Dam break: the surge front of a collapsing water column against Martin & Moyce (1952), over resolutions.

    sph-warp study dambreak --out DIR [--case cases/dambreak_2d.toml] [--resolutions 10,20,40] [--device cuda:0]

The case has a body `water` (a column of width a from x = 0, the back wall) and fixed boundary bodies; the study sets
the spacing to a / N for each N of --resolutions (the boundary layers stay three particles thick), runs to T = t
sqrt(2 g / a) = 3.5 and records the surge front Z = x_front / a, x_front the largest x of the water's particles.
The measurements (docs/reference_data/martin_moyce_1952_surge_front.csv, a = 1.125 in and 2.25 in) are
compared at their own times up to T = 3: the table gives Z and the relative error |Z - Z_exp| / Z_exp per point,
the largest one per resolution. Writes DIR/dambreak.csv, DIR/dambreak.md and, with matplotlib, DIR/dambreak.png.
"""

import argparse
import os
import re
import time
import tomllib

import numpy as np

from . import with_spacing
from ..devices import resolve_device

__all__ = ["reference", "case_text", "surge_front", "main"]

G = 9.81


def reference():
    """Martin & Moyce (1952) surge front: {a [in]: (T, Z)} from docs/reference_data (a copy of the file in the
    project's shared data, with its source in the header; the shared folder is not part of a clone)."""
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(os.path.dirname(here))
    for p in (os.path.join(root, "docs", "reference_data", "martin_moyce_1952_surge_front.csv"),
              os.path.join(os.path.dirname(root), "shared", "data", "martin_moyce_1952_surge_front.csv")):
        if os.path.exists(p):
            d = np.loadtxt(p, delimiter=",", comments="#", skiprows=1 + sum(
                1 for line in open(p) if line.startswith("#")))
            return {float(a): (d[d[:, 0] == a, 1], d[d[:, 0] == a, 2]) for a in np.unique(d[:, 0])}
    raise FileNotFoundError("martin_moyce_1952_surge_front.csv not found in docs/reference_data")


def case_text(path, n):
    """The case with spacing a / n [m] for every body and boundary layers three spacings thick (every coordinate
    written as -3 old spacings, or as a coordinate of the water's far corner plus 3 old spacings, moves with the
    spacing); returns (text, a)."""
    with open(path) as f:
        text = f.read()
    data = tomllib.loads(text)
    water = next(b for b in data["bodies"] if b["name"] == "water")
    a = float(water["shape"]["max"][0] - water["shape"]["min"][0])
    old_dx = float(water["spacing"])
    dx = a / n
    text = with_spacing(text, dx)
    # the boundary layers: every coordinate written as -3 old spacings becomes -3 new ones, and one written as a
    # coordinate c of the water's far corner plus 3 old spacings becomes c + 3 new ones (3D side walls)
    moves = {-3.0 * old_dx: -3.0 * dx}
    moves.update({float(c) + 3.0 * old_dx: float(c) + 3.0 * dx for c in water["shape"]["max"]})

    def swap(m):
        v = float(m.group(0))
        for old, new in moves.items():
            if abs(v - old) < 1e-9 * abs(old):
                return repr(new)
        return m.group(0)

    text = re.sub(r"(?<![\w.])-?[0-9]+\.?[0-9]*(?:[eE][-+]?[0-9]+)?", swap, text)
    return text, a


def surge_front(path, n, t_end_T=3.5, samples=70, device=None, precision=None):
    """(T, Z, row) of one run at spacing a / n."""
    device = resolve_device(device)
    from ..case import parse_case
    from ..simulation import Simulation

    text, a = case_text(path, n)
    case = parse_case(text, path)
    scale = np.sqrt(2.0 * G / a)
    sim = Simulation(case, device=device, precision=precision, keep_last_good=False)
    s = sim.solver
    water = sim.model.body_id.numpy() == sim.model.body_names.index("water")
    t0 = time.perf_counter()
    s.initialize()
    e0 = s.diagnostics()
    T, Z = [0.0], [float(sim.state.x.numpy()[water, 0].max()) / a]
    for k in range(1, samples + 1):
        s.advance(k * t_end_T / samples / scale)
        if s.trip() is not None:
            break
        T.append(s.time * scale)
        Z.append(float(sim.state.x.numpy()[water, 0].max()) / a)
    d = s.diagnostics()
    x = sim.state.x.numpy()
    up = sim.model.dim - 1  # the vertical axis (y in 2D, z in 3D); in 3D the channel's side walls bound y
    inside = bool(np.all(x[water, up] > -0.5 * case.spacing) and np.all(x[water, 0] > -0.5 * case.spacing))
    if sim.model.dim == 3:
        width = float(tomllib.loads(text)["bodies"][0]["shape"]["max"][1])
        inside = inside and bool(np.all(x[water, 1] > -0.5 * case.spacing) and np.all(x[water, 1] < width + 0.5 * case.spacing))
    row = {"resolution": n, "spacing_mm": case.spacing * 1e3, "particles": sim.model.n, "steps": s.step,
           "wall_s": time.perf_counter() - t0, "stopped": s.trip()["reason"] if s.trip() else "",
           "no_leak": inside, "energy_error": (d["total"] - d["external_work"] - e0["total"]) / abs(e0["total"]),
           "device": str(sim.device)}
    return np.asarray(T), np.asarray(Z), row


def main(argv=None):
    from . import have_matplotlib, markdown_table, write_csv
    from ..simulation import default_device
    from .head import cases_dir

    p = argparse.ArgumentParser(prog="sph-warp study dambreak", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="folder for the tables and the plot")
    p.add_argument("--case", default=os.path.join(cases_dir(), "dambreak_2d.toml"), help="case (default: cases/dambreak_2d.toml)")
    p.add_argument("--resolutions", default="10,20,40", help="particles across the column width a")
    p.add_argument("--device", default=None, help="cpu | cuda:0 (default: the GPU when there is one)")
    p.add_argument("--precision", default=None, help="f32 | f64 (default: the case's)")
    a = p.parse_args(argv)
    device = a.device or default_device()
    os.makedirs(a.out, exist_ok=True)
    ref = reference()
    rows, curves = [], []
    for n in [int(v) for v in a.resolutions.split(",") if v]:
        T, Z, row = surge_front(a.case, n, device=device, precision=a.precision)
        worst = 0.0
        for a_in, (Te, Ze) in ref.items():
            sel = Te <= 3.0
            err = np.abs(np.interp(Te[sel], T, Z) / Ze[sel] - 1.0)
            row[f"max_error_a{a_in:g}in"] = float(err.max())
            worst = max(worst, float(err.max()))
            row[f"error_T2_a{a_in:g}in"] = float(abs(np.interp(2.0, T, Z) / np.interp(2.0, Te, Ze) - 1.0))
        row["Z_at_T1"], row["Z_at_T2"], row["Z_at_T3"] = (float(np.interp(t, T, Z)) for t in (1.0, 2.0, 3.0))
        rows.append(row)
        curves.append((n, T, Z))
        print(f"a/{n}: {row['particles']} particles, {row['steps']} steps, {row['wall_s']:.0f} s: Z(T=1,2,3) = "
              f"{row['Z_at_T1']:.3f}, {row['Z_at_T2']:.3f}, {row['Z_at_T3']:.3f}; largest error against the "
              f"measurements up to T = 3: {worst:.1%}; water inside the tank: {row['no_leak']}", flush=True)
    first = ["resolution", "spacing_mm", "particles", "Z_at_T1", "Z_at_T2", "Z_at_T3"]
    cols = first + sorted(k for k in rows[0] if k.startswith(("max_error", "error_T2"))) + \
        ["no_leak", "energy_error", "steps", "wall_s", "stopped", "device"]
    write_csv(os.path.join(a.out, "dambreak.csv"), rows, cols)
    lines = [f"# Dam break: {os.path.basename(a.case)} against Martin & Moyce (1952)", "",
             f"device {device}. Z = x_front / a at T = t sqrt(2 g / a); errors relative to the measured Z at the "
             "measured times up to T = 3 (a = 1.125 in and 2.25 in columns).", "",
             markdown_table(rows, cols[:-1], formats={"spacing_mm": ".3f", "wall_s": ".0f", "energy_error": "+.1e",
                                                       "Z_at_T1": ".3f", "Z_at_T2": ".3f", "Z_at_T3": ".3f"})]
    with open(os.path.join(a.out, "dambreak.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    plt = have_matplotlib()
    if plt is not None:
        fig, ax = plt.subplots(figsize=(5, 4))
        for n, T, Z in curves:
            ax.plot(T, Z, "-", label=f"SPH a/{n}")
        for a_in, (Te, Ze) in ref.items():
            ax.plot(Te, Ze, "o", mfc="none", label=f"Martin & Moyce, a = {a_in:g} in")
        ax.set_xlim(0, 3.5)
        ax.set_ylim(1, 5)
        ax.set_xlabel("T = t sqrt(2g/a)")
        ax.set_ylabel("Z = x / a")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(os.path.join(a.out, "dambreak.png"), dpi=120)
    else:
        print("(matplotlib is not installed: no plot; pip install 'sph-warp[viz]')")
    return 0


if __name__ == "__main__":
    import sys

    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    sys.exit(main())
