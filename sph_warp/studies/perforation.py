"""Plate perforation: a projectile through a thin plate, normal or oblique; residual velocity, hole, debris cloud,
their convergence with the particle spacing, and the ballistic limit velocity by bisection.

    sph-warp study perforation --out DIR [--case cases/plate_normal_2d.toml] [--device cuda:0]
        [--velocities 3000,2000,1200] [--spacings 0.5e-3,0.25e-3,0.125e-3] [--limit] [--smoke]

The case names a body `projectile` (a circle or sphere); the other bodies are the target (a plate, or bonded
layers, whose top face is normal to the last coordinate, y in 2D, z in 3D); the study sets the projectile's speed along the direction of
its `velocity` in the file (the obliquity of plate_oblique.toml is kept), one spacing for all bodies, and the
projectile's start at 1.5 spacings above the plate. One shot runs until the projectile has stopped (its speed
along the plate normal <= 0: not perforated), its centre of mass is 1.5 diameters beyond the plate's rear face
(perforated: the residual velocity is its mass-weighted mean velocity then), or a time limit (embedded).

Measured per shot [SI]: residual velocity (normal and tangential components), hole diameter (2D: the largest gap
between intact plate particles, damage < 1, still inside the original slab; 3D: twice the smallest distance of such
particles from the shot line through the impact point), debris cloud (length beyond the rear face and width of the particles there,
the plate mass in it), failed plate particles (Johnson-Cook damage >= 1), energy error. The ballistic limit v_bl is
bracketed and bisected to --tolerance; the sweep's residual velocities are compared with the Recht & Ipson (1963)
law v_r = a sqrt(v0^2 - v_bl^2) (a fitted, with the plug-momentum value a = m_p / (m_p + m_plug) beside it).
Writes DIR/perforation.csv, DIR/perforation.md and, with matplotlib, DIR/perforation.png.
"""

import argparse
import os
import time
import tomllib

import numpy as np

from . import place_projectile, with_spacing
from ..devices import resolve_device

__all__ = ["shot", "ballistic_limit", "recht_ipson", "main"]

COLUMNS = ["case", "spacing_mm", "particles", "speed", "angle_deg", "outcome", "t_end_us", "v_residual",
           "v_residual_normal", "v_residual_tangential", "hole_mm", "debris_length_mm", "debris_width_mm",
           "debris_plate_mass", "failed_plate", "energy_error", "steps", "wall_s", "device"]


def _case_text(path, spacing=None):
    """The case text with one spacing [m] for every body and the projectile 1.5 spacings above the plate."""
    with open(path) as f:
        text = f.read()
    data = tomllib.loads(text)
    dim = data["simulation"].get("dimension", 3)
    bodies = {b["name"]: b for b in data.get("bodies", [])}
    if "projectile" not in bodies or len(bodies) < 2:
        from ..errors import InputError

        raise InputError(path, f"the perforation study needs a body named 'projectile' and a target body; the case "
                               f"has {sorted(bodies)}", key="bodies")
    text = with_spacing(text, spacing)
    text, proj = place_projectile(text, path, spacing if spacing is not None else bodies["projectile"]["spacing"])
    return text, dim, proj


def _plate_slab(case):
    """(top, bottom) of the target (every body but the projectile) along the last coordinate [m]."""
    z = np.concatenate([b["points"][:, case.dim - 1] for b in case.bodies if b["name"] != "projectile"])
    return float(z.max() + 0.5 * case.spacing), float(z.min() - 0.5 * case.spacing)


def shot(path, speed, spacing=None, device=None, precision=None, t_max=None, quiet=True):
    """One shot of the case at `path` with the projectile at `speed` [m/s] (along the file's velocity direction).

    Returns a dict with the columns of COLUMNS (SI except where the name says mm or us)."""
    device = resolve_device(device)
    from ..case import parse_case
    from ..simulation import Simulation

    text, dim, proj = _case_text(path, spacing)
    case = parse_case(text, path)
    ax = dim - 1
    pb = next(b for b in case.bodies if b["name"] == "projectile")
    v_dir = np.zeros(3)
    v_dir[:dim] = pb["velocity"][:dim]
    if np.linalg.norm(v_dir) == 0.0 or v_dir[ax] >= 0.0:
        raise ValueError(f"{path}: the projectile's velocity must point into the plate (negative {'yz'[dim - 2]})")
    v_dir /= np.linalg.norm(v_dir)
    pb["velocity"] = [float(c) for c in speed * v_dir[:dim]]
    angle = float(np.degrees(np.arccos(-v_dir[ax])))
    top, bottom = _plate_slab(case)
    thick = top - bottom
    r = proj["shape"]["radius"]
    if t_max is None:
        t_max = max(6.0e-6, 8.0 * (thick + 2.0 * r) / speed)
    sim = Simulation(case, device=device, precision=precision, keep_last_good=False)
    s = sim.solver
    names = sim.model.body_names
    bid = sim.model.body_id.numpy()
    mass = sim.model.mass.numpy().astype(np.float64)
    ip = bid == names.index("projectile")
    iq = ~ip  # the target: the plate and its layers
    mp = mass[ip].sum()
    t0 = time.perf_counter()
    s.initialize()
    e0 = s.diagnostics()["total"]
    chunk = max(0.25e-6, 0.25 * r / speed)
    outcome = "embedded"
    vc = np.zeros(3)
    while s.time < t_max * (1.0 - 1e-12):
        s.advance(min(s.time + chunk, t_max))
        if s.trip() is not None:
            outcome = "unstable: " + s.trip()["reason"]
            break
        s.diagnostics()  # fills the synchronised velocities
        x = sim.state.x.numpy().astype(np.float64)
        v = s.v_sync.numpy().astype(np.float64)
        vc = (mass[ip, None] * v[ip]).sum(0) / mp
        xc = (mass[ip, None] * x[ip]).sum(0) / mp
        if -vc[ax] <= 0.0:
            outcome = "stopped"
            break
        if xc[ax] < bottom - 3.0 * r:
            outcome = "perforated"
            break
    d = s.diagnostics()
    x = sim.state.x.numpy().astype(np.float64)
    v = s.v_sync.numpy().astype(np.float64)
    vc = (mass[ip, None] * v[ip]).sum(0) / mp
    lat = [k for k in range(dim) if k != ax]
    # impact point: where the shot line meets the plate's top face
    x_start = np.asarray(pb["points"], dtype=np.float64).mean(0)
    hit = x_start + v_dir * (x_start[ax] - top) / (-v_dir[ax])
    intact = iq if not s.pipeline.failure else iq & (sim.state.damage.numpy() < 1.0)
    in_slab = intact & (x[:, ax] > bottom - case.spacing) & (x[:, ax] < top + case.spacing)
    hole = float("nan")
    if in_slab.any():
        if dim == 2:
            xs = np.sort(x[in_slab, 0])
            gaps = np.diff(xs)
            k = int(np.argmax(gaps))
            hole = float(gaps[k] - case.spacing) if gaps[k] > 2.0 * case.spacing else 0.0
        else:
            rad = np.hypot(x[in_slab, lat[0]] - hit[lat[0]], x[in_slab, lat[1]] - hit[lat[1]])
            hole = float(2.0 * rad.min() - case.spacing) if rad.min() > case.spacing else 0.0
    behind = x[:, ax] < bottom - case.spacing
    debris_len = float(bottom - x[behind, ax].min()) if behind.any() else 0.0
    debris_w = float(2.0 * np.max(np.abs(x[behind][:, lat] - hit[lat]))) if behind.any() else 0.0
    failed = int((sim.state.damage.numpy()[iq] >= 1.0).sum()) if s.pipeline.failure else 0
    tang = float(np.linalg.norm(vc[lat]))
    return {"case": case.name, "spacing_mm": case.spacing * 1e3, "particles": sim.model.n, "speed": float(speed),
            "angle_deg": angle, "outcome": outcome, "t_end_us": s.time * 1e6,
            "v_residual": float(np.linalg.norm(vc[:dim])) if outcome == "perforated" else 0.0,
            "v_residual_normal": float(-vc[ax]), "v_residual_tangential": float(tang),
            "hole_mm": hole * 1e3, "debris_length_mm": debris_len * 1e3, "debris_width_mm": debris_w * 1e3,
            "debris_plate_mass": float(mass[iq & behind].sum()), "failed_plate": failed,
            "energy_error": (d["total"] - d["external_work"] - e0) / e0, "steps": s.step,
            "wall_s": time.perf_counter() - t0, "device": str(sim.device), "projectile_mass": mp,
            "plate_areal_mass": float(mass[iq].sum() / _plate_area(case, dim))}


def _plate_area(case, dim):
    pts = np.concatenate([b["points"][:, : dim - 1] for b in case.bodies if b["name"] != "projectile"])
    ext = pts.max(0) - pts.min(0) + case.spacing
    return float(np.prod(ext))


def ballistic_limit(path, v_lo, v_hi, tolerance=0.05, log=print, **kw):
    """Bisect the ballistic limit [m/s] between a speed that does not perforate and one that does.

    v_lo is lowered (halved) while it perforates and v_hi raised (doubled) while it does not; the bracket is then
    halved until (v_hi - v_lo) / v_hi < tolerance. Returns (v_bl = the bracket's midpoint, half-width, shots)."""
    shots = []

    def run(v):
        r = shot(path, v, **kw)
        shots.append(r)
        log(f"  {v:7.1f} m/s: {r['outcome']}, v_r {r['v_residual']:.1f} m/s ({r['wall_s']:.0f} s)")
        return r["outcome"] == "perforated"

    while run(v_lo):
        v_hi, v_lo = v_lo, 0.5 * v_lo
    while not run(v_hi):
        v_lo, v_hi = v_hi, 2.0 * v_hi
    while (v_hi - v_lo) / v_hi > tolerance:
        mid = 0.5 * (v_lo + v_hi)
        if run(mid):
            v_hi = mid
        else:
            v_lo = mid
    return 0.5 * (v_lo + v_hi), 0.5 * (v_hi - v_lo), shots


def recht_ipson(v0, vr, v_bl):
    """Least-squares a of the Recht & Ipson (1963) law v_r = a sqrt(v0^2 - v_bl^2) over the shots above v_bl, and
    the largest relative deviation of the shots from the fitted law."""
    v0 = np.asarray(v0, dtype=np.float64)
    vr = np.asarray(vr, dtype=np.float64)
    ok = v0 > v_bl
    if not ok.any():
        return float("nan"), float("nan")
    g = np.sqrt(v0[ok] ** 2 - v_bl ** 2)
    a = float(np.dot(g, vr[ok]) / np.dot(g, g))
    dev = float(np.max(np.abs(a * g - vr[ok]) / vr[ok]))
    return a, dev


def main(argv=None):
    from . import have_matplotlib, markdown_table, write_csv
    from ..simulation import default_device
    from .head import cases_dir

    p = argparse.ArgumentParser(prog="sph-warp study perforation", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="folder for the tables and the plot")
    p.add_argument("--case", default=os.path.join(cases_dir(), "plate_normal_2d.toml"),
                   help="case file with bodies 'projectile' and 'plate' (default: cases/plate_normal_2d.toml)")
    p.add_argument("--device", default=None, help="cpu | cuda:0 (default: the GPU when there is one)")
    p.add_argument("--precision", default=None, help="f32 | f64 (default: the case's)")
    p.add_argument("--velocities", default="3000,2000,1500,1200", help="impact speeds of the sweep [m/s]")
    p.add_argument("--spacings", default="", help="particle spacings [m] for the convergence at the first speed "
                                                  "(default: the case's only)")
    p.add_argument("--limit", action="store_true", help="bisect the ballistic limit (at the case's spacing)")
    p.add_argument("--bracket", default="300,1200", help="starting bracket of the bisection [m/s]")
    p.add_argument("--tolerance", type=float, default=0.05, help="relative width at which the bisection stops")
    p.add_argument("--smoke", action="store_true", help="one coarse shot at the first speed (0.5 mm)")
    a = p.parse_args(argv)
    device = a.device or default_device()
    os.makedirs(a.out, exist_ok=True)
    speeds = [float(v) for v in a.velocities.split(",") if v]
    rows = []

    def keep(r, study):
        r["study"] = study
        rows.append(r)
        print(f"{study:11s} dx {r['spacing_mm']:.3f} mm N {r['particles']:7d} {r['speed']:7.1f} m/s "
              f"{r['angle_deg']:4.1f} deg: {r['outcome']}, v_r {r['v_residual']:7.1f} m/s (normal "
              f"{r['v_residual_normal']:.1f}, tangential {r['v_residual_tangential']:.1f}), hole {r['hole_mm']:.2f} mm, "
              f"debris {r['debris_length_mm']:.1f} x {r['debris_width_mm']:.1f} mm, energy {r['energy_error']:+.2e}, "
              f"{r['steps']} steps, {r['wall_s']:.0f} s", flush=True)
        write_csv(os.path.join(a.out, "perforation.csv"), rows, ["study"] + COLUMNS)

    if a.smoke:
        keep(shot(a.case, speeds[0], spacing=0.5e-3, device=device, precision=a.precision), "smoke")
        return 0
    spacings = [float(v) for v in a.spacings.split(",") if v]
    for dx in spacings:
        keep(shot(a.case, speeds[0], spacing=dx, device=device, precision=a.precision), "convergence")
    for v in speeds:
        keep(shot(a.case, v, device=device, precision=a.precision), "sweep")
    v_bl = hw = None
    if a.limit:
        lo, hi = (float(v) for v in a.bracket.split(","))
        print(f"ballistic limit: bisection from [{lo:.0f}, {hi:.0f}] m/s to {a.tolerance:.0%}")
        v_bl, hw, shots = ballistic_limit(a.case, lo, hi, a.tolerance, device=device, precision=a.precision)
        for r in shots:
            keep(r, "limit")
    sweep = [r for r in rows if r["study"] == "sweep"]
    lines = [f"# Perforation: {os.path.basename(a.case)}", "",
             f"device {device}; speeds in m/s, lengths in mm, debris_plate_mass in kg (kg/m in 2D); outcome: perforated "
             "(centre of mass 1.5 diameters beyond the rear face; the rim is clamped), stopped (normal speed <= 0) or embedded (time limit).", ""]
    if v_bl is not None:
        lines.append(f"Ballistic limit: {v_bl:.0f} +- {hw:.0f} m/s (bisection at {sweep[0]['spacing_mm'] if sweep else ''} mm).")
        if sweep:
            a_fit, dev = recht_ipson([r["speed"] for r in sweep], [r["v_residual"] for r in sweep], v_bl)
            mp = sweep[0]["projectile_mass"]
            lines.append(f"Recht-Ipson v_r = a sqrt(v0^2 - v_bl^2): a = {a_fit:.3f} (largest deviation of a shot "
                         f"{dev:.1%}); plug of the projectile's width: a = m_p / (m_p + m_plug) = "
                         f"{mp / (mp + _plug_mass(sweep[0], a.case)):.3f}.")
        lines.append("")
    cols = ["study"] + COLUMNS[1:-1]
    lines.append(markdown_table(rows, cols, formats={"spacing_mm": ".3f", "energy_error": "+.1e", "wall_s": ".0f",
                                                     "t_end_us": ".1f", "debris_plate_mass": ".3g", "speed": ".0f",
                                                     "v_residual": ".0f", "v_residual_normal": ".0f",
                                                     "v_residual_tangential": ".0f", "angle_deg": ".0f",
                                                     "hole_mm": ".2f", "debris_length_mm": ".1f",
                                                     "debris_width_mm": ".1f"}))
    with open(os.path.join(a.out, "perforation.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    plt = have_matplotlib()
    if plt is not None and sweep:
        fig, ax = plt.subplots(figsize=(5, 4))
        ax.plot([r["speed"] for r in sweep], [r["v_residual"] for r in sweep], "o", label="SPH")
        if v_bl is not None:
            vv = np.linspace(v_bl, max(r["speed"] for r in sweep), 100)
            ax.plot(vv, a_fit * np.sqrt(vv ** 2 - v_bl ** 2), "-", label=f"Recht-Ipson, a = {a_fit:.2f}")
        ax.set_xlabel("impact speed [m/s]")
        ax.set_ylabel("residual speed [m/s]")
        ax.legend()
        fig.tight_layout()
        fig.savefig(os.path.join(a.out, "perforation.png"), dpi=120)
    elif plt is None:
        print("(matplotlib is not installed: no plot; pip install 'sph-warp[viz]')")
    return 0


def _plug_mass(row, path):
    """Mass of a plug of the projectile's width through the plate [kg] (kg/m in 2D)."""
    data = tomllib.load(open(path, "rb"))
    dim = data["simulation"].get("dimension", 3)
    r = next(b for b in data["bodies"] if b["name"] == "projectile")["shape"]["radius"]
    area = 2.0 * r if dim == 2 else np.pi * r * r
    return row["plate_areal_mass"] * area


if __name__ == "__main__":
    import sys

    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    sys.exit(main())
