"""Speed against accuracy: error against wall time over resolution, kernel and method, measured
(`sph-warp study tradeoff --out DIR [--device cpu|cuda:0] [--smoke]`).

Two dynamic cases with reference answers are run over resolution x smoothing kernel x method (the
updated-Lagrangian form with each gradient correction, and the total-Lagrangian form) x precision through
parse_case + Simulation, every run timed (the stepping only: setup and kernel compilation are
recorded apart):

- bar: the fundamental axial mode of a free-free plane-strain aluminium strip (length 40 mm, thickness 4 mm,
  rho 2700 kg/m^3, G 26 GPa, K 68 GPa), started with the mode's velocity field (1 m/s amplitude). Reference: the
  analytic period T = 2 pi / omega, omega = c0 k / sqrt(1 + nu'^2 k^2 r^2) (Love's lateral-inertia correction,
  0.1 % here), c0 = sqrt(E' / rho), E' = E / (1 - nu^2), nu' = nu / (1 - nu) (plane strain, free lateral faces),
  k = pi / L, r^2 = H^2 / 12. Measured: the time at which the end-to-end extension crosses zero the second
  time (one full period). Error: |T / T_ref - 1|. Resolution: particles across the thickness, H / dx.
- impact: an elastic-plastic aluminium disc (radius 2 mm, yield 0.3 GPa, hardening 0.5 GPa) hits a rigid
  frictionless wall at 200 m/s (the IMPACT case of tests/test_robustness.py without friction). Measured: the
  permanent flattening delta = 1 - H_f / H_0 at 8 us (after rebound), H the disc's height (particle extent + dx).
  Reference: fine f64 runs (cubic spline; corrections none and kernel_gradient, and the total-Lagrangian form) extrapolated to dx -> 0 by a
  first-order least-squares fit (the error of artificial viscosity and penalty contact is O(h)); the larger of
  the corrections' half spread and half the extrapolation distance is quoted as its uncertainty. Error:
  |delta / delta_ref - 1|. Resolution: particles across the radius, R / dx.

Outputs: runs.csv (every run), pareto.csv and tradeoff.md (Pareto-optimal runs per case, the error of every
setting at the finest level, the recommended settings for "fast preview", "engineering answer" and
"converged reference", the per-step cost of each correction relative to none), tradeoff.png (error against
wall time) and convergence.png (error against particle count) when matplotlib is installed.

A long sweep (a GPU machine with a per-command time limit) can be split: `--max-minutes M` starts no new run
after M minutes and `--resume` reuses the runs already in --out.

The per-step cost of the corrections is measured in one process on the problem of `sph-warp bench` (a 3D
elastic-plastic cube with a shear velocity field, sph_warp/bench.py) with gradient_correction set in the case
text, the corrections timed in interleaved rounds (the minimum over rounds is kept).
"""

import argparse
import math
import os
import platform
import time

import numpy as np
import warp as wp

from ..bench import bench_case_text
from ..case import parse_case
from ..errors import UnstableError
from ..simulation import Simulation
from . import have_matplotlib, markdown_table, write_csv
from ..devices import resolve_device

__all__ = ["BarVibration", "DiscImpact", "CASES", "CORRECTIONS", "METHODS", "method_text", "run_sweep", "impact_reference",
           "pareto", "recommend", "correction_summary", "correction_cost", "run", "main"]

CORRECTIONS = ("none", "shepard", "kernel_gradient", "mls")
METHODS = CORRECTIONS + ("total_lagrangian",)
"""The method axis: the updated-Lagrangian solver with each gradient correction, and the total-Lagrangian form
(corrected reference gradients, hourglass control at its default coefficient). Rows keep it in `correction`."""


def method_text(text, method):
    """Case text for a method of the axis: `gradient_correction = "<method>"` stays for the corrections; the
    total-Lagrangian method drops it and puts every body in that formulation."""
    if method != "total_lagrangian":
        return text
    from .head import with_formulation

    return with_formulation(text.replace('gradient_correction = "total_lagrangian"\n', ""), "total_lagrangian")
KERNEL_NAMES = ("cubic_spline", "wendland_c2", "quartic")
AL = {"density": 2700.0, "shear": 26.0e9, "bulk": 68.0e9}

_MATERIAL = """
[materials.al]
density = {rho}
shear_modulus = {G}
eos = {{ type = "linear", bulk_modulus = {K} }}
"""


class BarVibration:
    """Free-free plane-strain strip, fundamental axial mode; the analytic period is the reference."""

    name = "bar"
    quantity = "period T [s]"
    level_name = "H/dx"

    def __init__(self, length=40.0e-3, thickness=4.0e-3, amplitude=1.0, periods=1.0, x0=0.0):
        """length, thickness [m]; amplitude of the mode's velocity [m/s]; x0: x of the bar's left end [m]."""
        self.L, self.H, self.V0, self.periods, self.x0 = length, thickness, amplitude, periods, x0
        rho, G, K = AL["density"], AL["shear"], AL["bulk"]
        E = 9.0 * K * G / (3.0 * K + G)
        nu = (3.0 * K - 2.0 * G) / (2.0 * (3.0 * K + G))
        self.E_plane = E / (1.0 - nu * nu)  # plane strain with free lateral faces: sigma_xx = E' eps_xx
        self.nu_plane = nu / (1.0 - nu)  # its lateral contraction ratio
        self.c0 = math.sqrt(self.E_plane / rho)
        self.k = math.pi / length
        r2 = thickness**2 / 12.0
        self.omega = self.c0 * self.k / math.sqrt(1.0 + self.nu_plane**2 * self.k**2 * r2)  # Love (lateral inertia)
        self.reference = 2.0 * math.pi / self.omega
        self.love_correction = self.reference * self.c0 * self.k / (2.0 * math.pi) - 1.0

    def describe(self):
        return (f"bar: L = {self.L * 1e3:g} mm, H = {self.H * 1e3:g} mm, c0 = {self.c0:.1f} m/s, analytic period "
                f"T = {self.reference:.6e} s (Love correction {100 * self.love_correction:.3f} %)")

    def text(self, level, kernel, correction, precision):
        dx = self.H / level
        return f"""
[simulation]
name = "bar_{level}"
dimension = 2
end_time = {3.0 * self.reference}
precision = "{precision}"
kernel = "{kernel}"
gradient_correction = "{correction}"
{_MATERIAL.format(rho=AL["density"], G=AL["shear"], K=AL["bulk"])}
[[bodies]]
name = "bar"
material = "al"
shape = {{ type = "rectangle", min = [{self.x0}, {-0.5 * self.H}], max = [{self.x0 + self.L}, {0.5 * self.H}] }}
spacing = {dx}
"""

    def run(self, level, kernel, correction, precision, device, samples_per_period=200):
        """One run; returns a dict with value (the period [s]), n, steps, wall_s (stepping), setup_s."""
        t0 = time.perf_counter()
        sim = Simulation(parse_case(method_text(self.text(level, kernel, correction, precision), correction), "bar.toml"),
                         device=device)
        dx = self.H / level
        x = sim.state.x.numpy().astype(np.float64)
        xi = x[:, 0] - self.x0  # distance from the left end
        v = np.zeros_like(x)
        # the mode's velocity: u_t = V0 cos(k x), with the lateral (Poisson) part v_t = -nu' y d(u_t)/dx
        v[:, 0] = self.V0 * np.cos(self.k * xi)
        v[:, 1] = self.nu_plane * x[:, 1] * self.V0 * self.k * np.sin(self.k * xi)
        sim.state.v.assign(v)
        left, right = xi < dx, xi > self.L - dx
        ext0 = x[right, 0].mean() - x[left, 0].mean()
        s = sim.solver
        s.initialize()
        wp.synchronize_device(sim.device)
        setup = time.perf_counter() - t0
        dt_s = self.reference / samples_per_period
        ts, ext = [0.0], [0.0]
        wall, up, down, k = 0.0, None, None, 0
        while down is None and k * dt_s < 1.8 * self.periods * self.reference:
            k += 1
            ta = time.perf_counter()
            s.advance(k * dt_s)
            wall += time.perf_counter() - ta
            xn = sim.state.x.numpy()
            trip = s.trip()
            if trip is not None:
                raise UnstableError(trip, f"bar {level} {kernel} {correction} {precision}: {trip['reason']}")
            ts.append(s.time)
            ext.append(float(xn[right, 0].mean() - xn[left, 0].mean()) - ext0)
            a, b = ext[-2], ext[-1]
            # extension ~ -sin(omega t): up-crossing at T/2, down-crossing at T
            if up is None and a < 0.0 <= b and ts[-1] > 0.2 * self.reference:
                up = ts[-2] + (0.0 - a) * (ts[-1] - ts[-2]) / (b - a)
            elif up is not None and a > 0.0 >= b:
                down = ts[-2] + (0.0 - a) * (ts[-1] - ts[-2]) / (b - a)
        e = np.array(ext)
        return {"value": down if down is not None else float("nan"), "half_period": up,
                "amplitude": float(-e.min()), "amplitude_exact": 2.0 * self.V0 / self.omega,
                "n": sim.model.n, "steps": s.step, "wall_s": wall, "setup_s": setup}

    def error(self, value, reference=None):
        ref = self.reference if reference is None else reference
        return abs(value / ref - 1.0)


class DiscImpact:
    """Elastic-plastic disc on a rigid wall; the permanent flattening against a converged fine reference."""

    name = "impact"
    quantity = "flattening 1 - H_f/H_0"
    level_name = "R/dx"

    def __init__(self, radius=2.0e-3, speed=200.0, end_time=8.0e-6):
        self.R, self.speed, self.end = radius, speed, end_time
        self.reference = None
        self.reference_info = {}

    def describe(self):
        return (f"impact: aluminium disc R = {self.R * 1e3:g} mm at {self.speed:g} m/s on a rigid frictionless wall, "
                f"flattening at {self.end * 1e6:g} us")

    def text(self, level, kernel, correction, precision):
        dx = self.R / level
        return f"""
[simulation]
name = "impact_{level}"
dimension = 2
end_time = {self.end}
precision = "{precision}"
kernel = "{kernel}"
gradient_correction = "{correction}"

[artificial_viscosity]
alpha = 1.0
beta = 1.0
{_MATERIAL.format(rho=AL["density"], G=AL["shear"], K=AL["bulk"])}yield_stress = 0.3e9
hardening_modulus = 0.5e9

[[bodies]]
name = "disc"
material = "al"
shape = {{ type = "circle", center = [0.0, {self.R + 0.5 * dx}], radius = {self.R} }}
spacing = {dx}
velocity = [0.0, {-self.speed}]

[[walls]]
point = [0.0, 0.0]
normal = [0.0, 1.0]
"""

    def run(self, level, kernel, correction, precision, device):
        t0 = time.perf_counter()
        sim = Simulation(parse_case(method_text(self.text(level, kernel, correction, precision), correction),
                                    "impact.toml"), device=device)
        dx = self.R / level
        s = sim.solver
        s.initialize()
        d0 = s.diagnostics()
        y0 = sim.state.x.numpy()[:, 1]
        H0 = float(y0.max() - y0.min()) + dx
        setup = time.perf_counter() - t0
        ta = time.perf_counter()
        s.advance(self.end)
        wp.synchronize_device(sim.device)
        wall = time.perf_counter() - ta
        trip = s.trip()
        if trip is not None:
            raise UnstableError(trip, f"impact {level} {kernel} {correction} {precision}: {trip['reason']}")
        d = s.diagnostics()
        y = sim.state.x.numpy()[:, 1]
        mass = sim.model.mass.numpy().astype(np.float64)
        return {"value": 1.0 - (float(y.max() - y.min()) + dx) / H0,
                "rebound": float(d["momentum"][1] / mass.sum()) / self.speed,
                "plastic_work_fraction": d["plastic_work"] / d0["kinetic"],
                "viscous_fraction": d["viscous_dissipation"] / d0["kinetic"],
                "mean_plastic_strain": float(np.mean(sim.state.eps_p.numpy())),
                "n": sim.model.n, "steps": s.step, "wall_s": wall, "setup_s": setup}

    def error(self, value, reference=None):
        ref = self.reference if reference is None else reference
        return abs(value / ref - 1.0)


CASES = {"bar": BarVibration, "impact": DiscImpact}


def _richardson(levels, values):
    """Fit f(h) = f0 + C h^p (h = 1/level) to the three finest values with p free (clipped to [0.5, 3]);
    returns (f0, p). A diagnostic: an irregular sequence drives p to a clip."""
    h = 1.0 / np.asarray(levels, dtype=np.float64)
    f = np.asarray(values, dtype=np.float64)
    if len(f) < 3:
        return _extrapolate(levels, values, 1.0), float("nan")
    h1, h2, h3 = h[-3:]
    f1, f2, f3 = f[-3:]
    q = (f1 - f2) / (f2 - f3) if f2 != f3 else float("nan")

    def g(pp):
        return (h1**pp - h2**pp) / (h2**pp - h3**pp) - q

    lo, hi = 0.5, 3.0
    if not (np.isfinite(q) and q > 0):
        p = float("nan")
    elif g(lo) * g(hi) < 0:
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if g(lo) * g(mid) <= 0:
                hi = mid
            else:
                lo = mid
        p = 0.5 * (lo + hi)
    else:
        p = lo if abs(g(lo)) < abs(g(hi)) else hi
    if not np.isfinite(p):
        return _extrapolate(levels, values, 1.0), p
    return _extrapolate(levels[-3:], values[-3:], p), float(p)


def _extrapolate(levels, values, order=1.0):
    """Least-squares fit of f(h) = f0 + C h^order (h = 1/level) to all values; returns f0."""
    h = 1.0 / np.asarray(levels, dtype=np.float64)
    f = np.asarray(values, dtype=np.float64)
    A = np.stack([np.ones_like(h), h**order], axis=1)
    return float(np.linalg.lstsq(A, f, rcond=None)[0][0])


def _run_one(case, level, kernel, correction, precision, device):
    """One run as a result row (a failed or unstable run is a row too, with status and detail)."""
    row = {"case": case.name, "level": level, "kernel": kernel, "correction": correction, "precision": precision,
           "device": wp.get_device(device).name}
    try:
        row.update(case.run(level, kernel, correction, precision, device))
        row["status"] = "ok" if np.isfinite(row["value"]) else "no period found"
    except UnstableError as e:
        row.update({"status": "unstable", "value": float("nan"), "detail": str(e)[:200]})
    except Exception as e:  # a failed run is a result of the sweep, not its end
        row.update({"status": "failed", "value": float("nan"), "detail": repr(e)[:200]})
    if row.get("steps"):
        row["ms_per_step"] = 1e3 * row["wall_s"] / max(row["steps"], 1)
    return row


def _key(r):
    return (r["case"], int(r["level"]), r["kernel"], r["correction"], r["precision"])


def impact_reference(case, levels, device, corrections=("none", "kernel_gradient", "total_lagrangian"), say=print,
                     done=None):
    """Set case.reference from fine f64 cubic-spline runs: the mean over `corrections` of the Richardson
    extrapolations (order fitted from the three finest levels); returns the rows of the reference runs.
    `done`: rows of an earlier call to reuse (resume)."""
    have = {_key(r): r for r in (done or []) if r.get("status") == "ok"}
    rows, ext = [], {}
    for corr in corrections:
        vals = []
        for lv in levels:
            r = have.get((case.name, lv, "cubic_spline", corr, "f64")) or _run_one(case, lv, "cubic_spline", corr,
                                                                                  "f64", device)
            if r["status"] != "ok":
                raise UnstableError({}, f"impact reference run R/dx = {lv} ({corr}) did not finish: {r.get('detail')}")
            rows.append(r)
            vals.append(r["value"])
            say(f"reference impact R/dx={lv} {corr}: flattening {r['value']:.5f} ({r['wall_s']:.1f} s)")
        free, p = _richardson(levels, vals)
        ext[corr] = {"extrapolated": _extrapolate(levels, vals, 1.0), "finest": vals[-1], "free_order": p,
                     "free_order_extrapolated": free}
    vals = [e["extrapolated"] for e in ext.values()]
    case.reference = float(np.mean(vals))
    # uncertainty: the spread between the corrections, or half the distance from the finest runs to the
    # extrapolation, whichever is larger
    reach = max(abs(e["extrapolated"] - e["finest"]) for e in ext.values())
    case.reference_info = {"levels": list(levels), "per_correction": ext,
                           "uncertainty": max(0.5 * (max(vals) - min(vals)), 0.5 * reach) / case.reference}
    return rows


def run_sweep(cases_levels, kernels, corrections, precisions, device, say=print, done=None, budget_s=None):
    """Run every (case, level, kernel, correction, precision), coarse levels of every setting first; returns the
    rows (error against the case's reference; status 'ok' | 'unstable' | 'failed' | 'no period found').

    done: rows of an earlier call to reuse (resume); budget_s: start no new run after this many seconds (the
    rows not run are left out and counted in the returned `skipped`)."""
    have = {_key(r): r for r in (done or [])}
    tasks = []
    for c_idx, (case, levels) in enumerate(cases_levels):
        for l_idx, lv in enumerate(levels):
            for kernel in kernels:
                for corr in corrections:
                    for prec in precisions:
                        tasks.append(((l_idx, c_idx), case, lv, kernel, corr, prec))
    tasks.sort(key=lambda t: t[0])
    rows, skipped, t0 = [], 0, time.perf_counter()
    for _, case, lv, kernel, corr, prec in tasks:
        row = have.get((case.name, lv, kernel, corr, prec))
        if row is None:
            if budget_s is not None and time.perf_counter() - t0 > budget_s:
                skipped += 1
                continue
            row = _run_one(case, lv, kernel, corr, prec, device)
            say(f"{case.name} {case.level_name}={lv} {kernel} {corr} {prec}: {row['status']} "
                f"value {row['value']:.6g} wall {row.get('wall_s', float('nan')):.2f} s "
                f"(n {row.get('n', 0)}, {row.get('steps', 0)} steps)")
        row = dict(row)
        row["error"] = case.error(row["value"]) if np.isfinite(row["value"]) else float("nan")
        rows.append(row)
    run_sweep.skipped = skipped
    return rows


def pareto(rows):
    """The runs that no other run of the same case beats on both wall time and error, fastest first."""
    ok = sorted((r for r in rows if r["status"] == "ok" and np.isfinite(r["error"])),
                key=lambda r: (r["wall_s"], r["error"]))
    front, best = [], float("inf")
    for r in ok:
        if r["error"] < best:
            front.append(r)
            best = r["error"]
    return front


def _settings(rows):
    """{(kernel, correction, precision): {case: [rows by level]}}."""
    out = {}
    for r in rows:
        out.setdefault((r["kernel"], r["correction"], r["precision"]), {}).setdefault(r["case"], []).append(r)
    for d in out.values():
        for lst in d.values():
            lst.sort(key=lambda q: q["level"])
    return out


def _level_needed(runs, tol):
    """The coarsest run from which this and every finer run of the setting has error <= tol (None if none):
    a setting that meets the tolerance only by a lucky cancellation at one level does not count."""
    pick = None
    for r in reversed(runs):
        if r["status"] == "ok" and np.isfinite(r["error"]) and r["error"] <= tol:
            pick = r
        else:
            break
    return pick


def recommend(rows, case_names, tolerances):
    """Recommended settings (kernel, correction, precision) per preset.

    A preset with a tolerance: the setting whose total wall time over the cases is least, each case run at the
    coarsest level from which the error stays <= tol under refinement (_level_needed); settings within 15 % of
    the least total time count as equally fast and the one with the smaller sum of errors wins. A preset with tolerance
    None ("converged reference"): at the finest level of each case, the setting whose worst error relative to
    the best error any setting reached on that case is smallest (so a case where every setting is
    resolution-limited does not hide large differences on the other). Returns a list of dicts."""
    settings = _settings(rows)
    tie = 1.15  # totals within 15 % of the fastest count as equally fast (single timed runs): the lower errors win
    finest = {c: max((r["level"] for r in rows if r["case"] == c), default=None) for c in case_names}
    best_fin = {}
    for c in case_names:
        errs = [r["error"] for r in rows if r["case"] == c and r["level"] == finest[c] and r["status"] == "ok"
                and np.isfinite(r["error"])]
        best_fin[c] = max(min(errs), 1e-12) if errs else float("nan")
    out = []
    for preset, tol in tolerances.items():
        best = None
        cands = []
        for key, per_case in settings.items():
            if any(c not in per_case for c in case_names):
                continue
            pick = {}
            for c in case_names:
                if tol is None:
                    cand = [q for q in per_case[c] if q["level"] == finest[c] and q["status"] == "ok"
                            and np.isfinite(q["error"])]
                    pick[c] = cand[0] if cand else None
                else:
                    pick[c] = _level_needed(per_case[c], tol)
                if pick[c] is None:
                    break
            if any(v is None for v in pick.values()) or len(pick) < len(case_names):
                continue
            total = sum(pick[c]["wall_s"] for c in case_names)
            worst = max(pick[c]["error"] for c in case_names)
            if tol is None:
                score = (max(pick[c]["error"] / best_fin[c] for c in case_names), total)
            else:
                score = (sum(pick[c]["error"] for c in case_names), total)
            cands.append((score, key, pick, total, worst))
        if cands and tol is not None:
            fastest = min(c[3] for c in cands)
            cands = [c for c in cands if c[3] <= tie * fastest]
        if cands:
            best = min(cands, key=lambda c: c[0])
        if best is None:
            out.append({"preset": preset, "tolerance": tol, "found": False})
            continue
        score, key, pick, total, worst = best
        out.append({"preset": preset, "tolerance": tol, "found": True, "kernel": key[0], "correction": key[1],
                    "precision": key[2], "total_wall_s": total, "worst_error": worst,
                    "relative_to_best": score[0] if tol is None else None,
                    "levels": {c: pick[c]["level"] for c in case_names},
                    "errors": {c: pick[c]["error"] for c in case_names},
                    "walls": {c: pick[c]["wall_s"] for c in case_names},
                    "particles": {c: pick[c]["n"] for c in case_names}})
    return out


def correction_summary(rows, cost, case_names):
    """Per correction: the best error at each case's finest level (over kernels, f64 and f32 apart) and the
    per-step cost relative to none."""
    finest = {c: max((r["level"] for r in rows if r["case"] == c), default=None) for c in case_names}
    rel = {r["correction"]: r["relative_to_none"] for r in cost}
    out = []
    for corr in sorted({r["correction"] for r in rows}, key=lambda c: CORRECTIONS.index(c) if c in CORRECTIONS else 9):
        row = {"correction": corr, "cost_vs_none": rel.get(corr, float("nan"))}
        for c in case_names:
            for prec in ("f64", "f32"):
                errs = [(r["error"], r["kernel"]) for r in rows if r["case"] == c and r["correction"] == corr
                        and r["precision"] == prec and r["level"] == finest[c] and r["status"] == "ok"
                        and np.isfinite(r["error"])]
                if errs:
                    e, k = min(errs)
                    row[f"{c}_{prec}"] = e
                    row[f"{c}_{prec}_kernel"] = k
        out.append(row)
    return out


def _read_rows(path):
    """Rows of a CSV written by this study (numbers converted back), [] when the file does not exist."""
    import csv

    if not os.path.exists(path):
        return []
    ints = {"level", "n", "steps"}
    text = {"case", "kernel", "correction", "precision", "status", "detail", "device", "preset"}
    out = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            row = {}
            for k, v in r.items():
                if k in text:
                    row[k] = v
                elif v == "":
                    row[k] = float("nan")
                elif k in ints:
                    row[k] = int(float(v))
                else:
                    try:
                        row[k] = float(v)
                    except ValueError:
                        row[k] = v
            out.append(row)
    return out


def correction_cost(device, n1=12, steps=20, rounds=5, corrections=CORRECTIONS, precision="f32", say=print):
    """ms per step of `sph-warp bench`'s problem (an n1^3 elastic-plastic cube) for each gradient correction,
    all in this process, timed in `rounds` interleaved rounds (minimum kept). Returns rows with the ratio to
    'none'."""
    sims = {}
    for corr in corrections:
        if corr == "total_lagrangian":
            text = bench_case_text(n1, precision, formulation=corr)
        else:
            text = bench_case_text(n1, precision).replace("[simulation]\n", f'[simulation]\ngradient_correction = "{corr}"\n',
                                                          1)
        sim = Simulation(parse_case(text, f"<bench {n1} {corr}>"), device=device)
        x = sim.state.x.numpy()
        v = np.zeros_like(x)
        v[:, 0] = 10.0 * np.sin(x[:, 1] / (n1 * 1.0e-3) * np.pi)
        sim.state.v.assign(v)
        sim.solver.initialize()
        sim.solver.advance(1.0, max_steps=3)  # warm: compile, capture the graph
        wp.synchronize_device(sim.device)
        sims[corr] = sim
    best = {c: float("inf") for c in corrections}
    for _ in range(rounds):
        for corr, sim in sims.items():
            wp.synchronize_device(sim.device)
            t0 = time.perf_counter()
            sim.solver.advance(1.0, max_steps=steps)
            wp.synchronize_device(sim.device)
            best[corr] = min(best[corr], (time.perf_counter() - t0) / steps)
    base = best.get("none", float("nan"))
    rows = []
    for corr in corrections:
        rows.append({"correction": corr, "N": sims[corr].model.n, "ms_per_step": 1e3 * best[corr],
                     "relative_to_none": best[corr] / base, "precision": precision,
                     "device": wp.get_device(sims[corr].device).name})
        say(f"cost {corr}: {1e3 * best[corr]:.3f} ms/step ({best[corr] / base:.2f} x none)")
    return rows


# ------------------------------------------------------------------------------------------------ output
def _plots(out, rows, cases, note):
    plt = have_matplotlib()
    if plt is None:
        note.append("matplotlib is not installed: plots skipped (pip install matplotlib).")
        return []
    colours = {"none": "tab:red", "shepard": "tab:orange", "kernel_gradient": "tab:blue", "mls": "tab:green"}
    markers = {"cubic_spline": "o", "wendland_c2": "s", "quartic": "^"}
    files = []
    fig, axes = plt.subplots(1, len(cases), figsize=(6 * len(cases), 4.8), squeeze=False)
    for ax, case in zip(axes[0], cases):
        rs = [r for r in rows if r["case"] == case.name and r["status"] == "ok"]
        for r in rs:
            ax.loglog(r["wall_s"], max(r["error"], 1e-7), marker=markers.get(r["kernel"], "o"), ls="none",
                      color=colours.get(r["correction"], "k"), mfc=colours.get(r["correction"], "k") if r["precision"] == "f64" else "none",
                      alpha=0.8)
        front = pareto(rs)
        ax.loglog([r["wall_s"] for r in front], [max(r["error"], 1e-7) for r in front], "k-", drawstyle="steps-post",
                  lw=1, label="Pareto front")
        ax.set_xlabel("wall time of the run [s]")
        ax.set_ylabel(f"relative error of the {case.quantity.split(' [')[0]}")
        ax.set_title(f"{case.name}: colour = correction, marker = kernel, hollow = f32", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.xaxis.set_minor_formatter(plt.NullFormatter())
        for c, col in colours.items():
            ax.plot([], [], color=col, marker="o", ls="none", label=c)
        for k, mk in markers.items():
            ax.plot([], [], color="grey", marker=mk, ls="none", label=k)
        ax.legend(fontsize=7)
    fig.tight_layout()
    files.append("tradeoff.png")
    fig.savefig(os.path.join(out, files[-1]), dpi=130)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(cases), figsize=(6 * len(cases), 4.8), squeeze=False)
    for ax, case in zip(axes[0], cases):
        for (kernel, corr, prec), per_case in sorted(_settings(rows).items()):
            rs = [r for r in per_case.get(case.name, []) if r["status"] == "ok"]
            if not rs or prec != "f64":
                continue
            ax.loglog([r["n"] for r in rs], [max(r["error"], 1e-7) for r in rs], marker=markers.get(kernel, "o"),
                      color=colours.get(corr, "k"), lw=1, label=f"{kernel}, {corr}")
        ax.set_xlabel("particles")
        ax.set_ylabel("relative error")
        ax.set_title(f"{case.name} (f64): error against particle count", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.xaxis.set_minor_formatter(plt.NullFormatter())
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
    fig.tight_layout()
    files.append("convergence.png")
    fig.savefig(os.path.join(out, files[-1]), dpi=130)
    plt.close(fig)
    return files


def _markdown(rows, cases, recs, cost, summary, pngs, note, device, wall, smoke, incomplete):
    L = [f"# Speed and accuracy: resolution x kernel x gradient correction x precision{' (smoke run)' if smoke else ''}",
         ""]
    dev = wp.get_device(device)
    L += [f"Generated by `sph-warp study tradeoff --device {device}` ({dev.name}; host "
          f"{platform.processor() or platform.machine()}, warp {wp.__version__}); {len(rows)} runs whose stepping took "
          f"{sum(r.get('wall_s', 0.0) or 0.0 for r in rows if np.isfinite(r.get('wall_s', 0.0) or 0.0)) / 60:.1f} min "
          f"(this call: {wall / 60:.1f} min). Wall times are the stepping only (setup and kernel compilation "
          "excluded), one run at a time, each run timed once.", ""]
    if incomplete:
        L += [f"**Incomplete:** {incomplete} runs were not started within the time budget; rerun the same command with "
              "`--resume` to add them.", ""]
    for c in cases:
        L += [f"- {c.describe()}"]
    imp = next((c for c in cases if c.name == "impact"), None)
    if imp is not None and imp.reference is not None:
        info = imp.reference_info
        per = "; ".join(f"{k}: finest {v['finest']:.5f}, extrapolated {v['extrapolated']:.5f} (a free-order fit to "
                        f"the three finest gives order {v['free_order']:.2f}, {v['free_order_extrapolated']:.5f})"
                        for k, v in info["per_correction"].items())
        L += [f"- impact reference: flattening {imp.reference:.5f} +- {100 * info['uncertainty']:.2f} % (first-order "
              f"least-squares extrapolation of R/dx = {info['levels']}, f64 cubic spline, mean over the "
              f"{len(info['per_correction'])} methods {', '.join(info['per_correction'])}; "
              f"the uncertainty is the larger of their half spread and half the extrapolation distance; {per})"]
    L += [""]
    names = [c.name for c in cases]
    lvl = {c.name: c.level_name for c in cases}
    L += ["## Recommended settings", "",
          "Picked by rule from the runs below. *fast preview* and *engineering answer*: the setting (kernel, gradient "
          "correction, precision) with the least total wall time over both cases (settings within 15 % of the least "
          "count as equally fast; the smaller sum of the two errors wins), each case at the coarsest resolution from which "
          "the error stays within the tolerance under refinement. *converged reference*: at "
          "the finest resolution, the setting whose worst error relative to the best error reached on each case is "
          "smallest.", ""]
    for r in recs:
        tol = "most accurate" if r["tolerance"] is None else f"error <= {100 * r['tolerance']:g} %"
        if not r["found"]:
            L += [f"- **{r['preset']}** ({tol}): no setting of this sweep meets it on every case."]
            continue
        per = "; ".join(f"{n}: {lvl[n]} = {r['levels'][n]} ({r['particles'][n]} particles, error "
                        f"{100 * r['errors'][n]:.3g} %, {r['walls'][n]:.2f} s)" for n in names)
        method = ('`bodies[].formulation = "total_lagrangian"`' if r["correction"] == "total_lagrangian"
                  else f'`gradient_correction = "{r["correction"]}"`')
        L += [f"- **{r['preset']}** ({tol}): `kernel = \"{r['kernel']}\"`, {method}, "
              f"`precision = \"{r['precision']}\"`; {per}."]
    L += [""]
    if summary:
        cols, heads, fmts = ["correction", "cost_vs_none"], ["correction", "cost per step vs none"], {"cost_vs_none": ".2f"}
        for c in names:
            top = max((r["level"] for r in rows if r["case"] == c), default=None)
            for prec in ("f64", "f32"):
                cols.append(f"{c}_{prec}")
                heads.append(f"{c} {prec} ({lvl[c]} = {top})")
                fmts[f"{c}_{prec}"] = ".2e"
        L += ["Each correction at a glance: the best error over kernels at each case's finest resolution, and the "
              "per-step cost of the 3D bench problem:", ""]
        L += [markdown_table(summary, cols, headers=heads, formats=fmts), ""]
    for c in cases:
        front = pareto([r for r in rows if r["case"] == c.name])
        L += [f"## {c.name}: Pareto-optimal runs (no other run is both faster and more accurate)", ""]
        L += [markdown_table(front, ["level", "n", "kernel", "correction", "precision", "error", "wall_s", "steps",
                                     "ms_per_step"],
                             headers=[c.level_name, "particles", "kernel", "correction", "precision", "rel. error",
                                      "wall [s]", "steps", "ms/step"],
                             formats={"error": ".2e", "wall_s": ".3g", "ms_per_step": ".3g"}), ""]
        top = max((r["level"] for r in rows if r["case"] == c.name), default=None)
        fin = [r for r in rows if r["case"] == c.name and r["level"] == top]
        fin.sort(key=lambda r: (r["error"] if np.isfinite(r["error"]) else 1e9))
        L += [f"Every setting at the finest level ({c.level_name} = {top}):", ""]
        L += [markdown_table(fin, ["kernel", "correction", "precision", "status", "value", "error", "wall_s",
                                   "ms_per_step"],
                             formats={"value": ".5g", "error": ".2e", "wall_s": ".3g", "ms_per_step": ".3g"}), ""]
        bad = [r for r in rows if r["case"] == c.name and r["status"] != "ok"]
        if bad:
            L += ["Runs that did not finish: " + "; ".join(f"{c.level_name}={r['level']} {r['kernel']} "
                                                            f"{r['correction']} {r['precision']}: {r['status']}"
                                                            for r in bad), ""]
    if cost:
        L += [f"## Cost of each correction per step ({cost[0]['device']}, one process)", "",
              f"`sph-warp bench`'s problem ({cost[0]['N']} particles, 3D, elastic-plastic, {cost[0]['precision']}); "
              "the corrections in interleaved rounds in one process, minimum kept:", ""]
        L += [markdown_table(cost, ["correction", "N", "ms_per_step", "relative_to_none"],
                             formats={"ms_per_step": ".3f", "relative_to_none": ".2f"}), ""]
        top_bar = [r for r in rows if r["case"] == "bar" and r["status"] == "ok"]
        if top_bar:
            lv = max(r["level"] for r in top_bar)
            base = {(r["kernel"], r["precision"]): r["ms_per_step"] for r in top_bar
                    if r["level"] == lv and r["correction"] == "none"}
            tab = []
            for r in top_bar:
                if r["level"] == lv and (r["kernel"], r["precision"]) in base:
                    tab.append({"kernel": r["kernel"], "precision": r["precision"], "correction": r["correction"],
                                "ms_per_step": r["ms_per_step"],
                                "relative_to_none": r["ms_per_step"] / base[(r["kernel"], r["precision"])]})
            n_lv = next(r["n"] for r in top_bar if r["level"] == lv)
            L += [f"For comparison, ms per step of the bar runs (2D elastic, H/dx = {lv}, {n_lv} particles; each run "
                  "timed once on its own, so noisier):", ""]
            L += [markdown_table(tab, ["kernel", "precision", "correction", "ms_per_step", "relative_to_none"],
                                 formats={"ms_per_step": ".3f", "relative_to_none": ".2f"}), ""]
    for p in pngs:
        L += [f"![{p}]({p})", ""]
    L += note
    L += [""]
    return "\n".join(L)


COLUMNS = ["case", "level", "n", "kernel", "correction", "precision", "status", "value", "error", "wall_s", "steps",
           "ms_per_step", "setup_s", "device", "half_period", "amplitude", "amplitude_exact", "rebound",
           "plastic_work_fraction", "viscous_fraction", "mean_plastic_strain", "detail"]


def run(out, device=None, smoke=False, bar_levels=None, impact_levels=None, reference_levels=None, kernels=None,
        corrections=None, precisions=None, bench_size=None, bench_steps=None, tolerances=None, cost=True, quiet=False,
        resume=False, max_minutes=None):
    """Run the study and write runs.csv, pareto.csv, reference.csv, correction_cost.csv, recommendations.csv,
    tradeoff.md and the plots into `out`; returns a dict of the results.

    resume: reuse the runs of an earlier call with the same `out` and device (runs.csv, reference.csv);
    max_minutes: start no new sweep run after this many minutes (the markdown says how many are missing)."""
    device = resolve_device(device)
    os.makedirs(out, exist_ok=True)
    wp.init()
    gpu = wp.get_device(device).is_cuda
    say = (lambda *a: None) if quiet else (lambda *a: print("study tradeoff:", *a, flush=True))
    if smoke:
        bar_levels = bar_levels or (4,)
        impact_levels = impact_levels or (4,)
        reference_levels = reference_levels or (6, 8)
        kernels = kernels or ("cubic_spline",)
        corrections = corrections or ("none", "kernel_gradient", "total_lagrangian")
        precisions = precisions or ("f64",)
        bench_size, bench_steps = bench_size or 6, bench_steps or 3
    bar_levels = bar_levels or ((4, 6, 8, 12, 16, 24, 32) if gpu else (4, 6, 8, 12, 16))
    impact_levels = impact_levels or ((4, 6, 8, 12, 16, 24, 32, 48) if gpu else (4, 6, 8, 12, 16, 24))
    reference_levels = reference_levels or ((48, 64, 96) if gpu else (24, 32, 48))
    kernels = kernels or KERNEL_NAMES
    corrections = corrections or METHODS
    precisions = precisions or ("f32", "f64")
    bench_size = bench_size or (40 if gpu else 12)
    bench_steps = bench_steps or (100 if gpu else 20)
    tolerances = tolerances or {"fast preview": 0.2, "engineering answer": 0.05, "converged reference": None}
    t0 = time.perf_counter()
    note = []
    dev_name = wp.get_device(device).name
    done, done_ref = [], []
    if resume:
        done = [r for r in _read_rows(os.path.join(out, "runs.csv")) if r.get("device") == dev_name]
        done_ref = [r for r in _read_rows(os.path.join(out, "reference.csv")) if r.get("device") == dev_name]
        say(f"resuming: {len(done)} sweep runs and {len(done_ref)} reference runs reused")
    bar, impact = BarVibration(), DiscImpact()
    say(bar.describe())
    ref_rows = impact_reference(impact, reference_levels, device, say=say, done=done_ref)
    write_csv(os.path.join(out, "reference.csv"), ref_rows, COLUMNS)
    say(f"impact reference flattening {impact.reference:.5f} (+- {100 * impact.reference_info['uncertainty']:.2f} %)")
    budget = None if max_minutes is None else max(0.0, 60.0 * max_minutes - (time.perf_counter() - t0))
    rows = run_sweep([(bar, bar_levels), (impact, impact_levels)], kernels, corrections, precisions, device, say=say,
                     done=done, budget_s=budget)
    incomplete = run_sweep.skipped
    costs = correction_cost(device, bench_size, bench_steps, corrections=corrections, say=say) if cost else []
    cases = [bar, impact]
    names = [c.name for c in cases]
    recs = recommend(rows, names, tolerances)
    summary = correction_summary(rows, costs, names)
    write_csv(os.path.join(out, "runs.csv"), rows, COLUMNS)
    write_csv(os.path.join(out, "pareto.csv"), [r for c in cases for r in pareto([q for q in rows if q["case"] == c.name])],
              COLUMNS)
    if costs:
        write_csv(os.path.join(out, "correction_cost.csv"), costs)
    write_csv(os.path.join(out, "recommendations.csv"),
              [{"preset": r["preset"], "tolerance": r["tolerance"], "found": r["found"], "kernel": r.get("kernel", ""),
                "correction": r.get("correction", ""), "precision": r.get("precision", ""),
                **{f"{c}_level": r.get("levels", {}).get(c, "") for c in names},
                **{f"{c}_error": r.get("errors", {}).get(c, "") for c in names},
                "total_wall_s": r.get("total_wall_s", "")} for r in recs])
    write_csv(os.path.join(out, "correction_summary.csv"), summary)
    pngs = _plots(out, rows, cases, note)
    wall = time.perf_counter() - t0
    with open(os.path.join(out, "tradeoff.md"), "w") as f:
        f.write(_markdown(rows, cases, recs, costs, summary, pngs, note, device, wall, smoke, incomplete))
    say(f"wrote {out}/tradeoff.md ({wall:.1f} s)" + (f"; {incomplete} runs left for --resume" if incomplete else ""))
    return {"rows": rows, "reference_rows": ref_rows, "impact_reference": impact.reference,
            "impact_reference_info": impact.reference_info, "bar_reference": bar.reference, "recommendations": recs,
            "cost": costs, "summary": summary, "plots": pngs, "wall_s": wall, "incomplete": incomplete}


def _levels(s):
    return tuple(int(v) for v in s.split(","))


def main(argv=None):
    p = argparse.ArgumentParser(prog="sph-warp study tradeoff",
                                description="error against wall time over resolution x kernel x gradient correction x "
                                            "precision for a vibrating bar and a plastic impact; writes CSV, markdown "
                                            "and PNG into --out")
    p.add_argument("--out", default="study_tradeoff", help="output folder")
    p.add_argument("--device", default=None, help="cpu | cuda:0 (default: the GPU when there is one)")
    p.add_argument("--smoke", action="store_true", help="a coarse version that runs in seconds")
    p.add_argument("--bar-levels", type=_levels, default=None, metavar="N,N,...",
                   help="particles across the bar's thickness H/dx (default 4,6,8,12,16; on a GPU up to 32)")
    p.add_argument("--impact-levels", type=_levels, default=None, metavar="N,N,...",
                   help="particles across the disc's radius R/dx (default 4,6,8,12,16,24; on a GPU up to 48)")
    p.add_argument("--reference-levels", type=_levels, default=None, metavar="N,N,...",
                   help="R/dx of the impact reference runs (default 24,32,48; on a GPU 48,64,96)")
    p.add_argument("--kernels", nargs="+", choices=KERNEL_NAMES, default=None)
    p.add_argument("--corrections", nargs="+", choices=METHODS, default=None,
                   help="gradient corrections of the updated-Lagrangian form and the total-Lagrangian form "
                        "(default: all)")
    p.add_argument("--precisions", nargs="+", choices=("f32", "f64"), default=None)
    p.add_argument("--bench-size", type=int, default=None, help="particles per edge of the correction-cost cube "
                                                                "(default 12 on the CPU, 40 on a GPU)")
    p.add_argument("--bench-steps", type=int, default=None)
    p.add_argument("--no-cost", action="store_true", help="skip the per-step correction cost")
    p.add_argument("--tol-preview", type=float, default=0.2, help="relative error of a fast preview (default 0.2)")
    p.add_argument("--tol-engineering", type=float, default=0.05, help="relative error of an engineering answer "
                                                                       "(default 0.05)")
    p.add_argument("--resume", action="store_true", help="reuse the runs already in --out (same device)")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="start no new run after this many minutes; finish with --resume")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    if a.corrections is not None and "none" not in a.corrections:
        a.corrections = ["none", *a.corrections]  # the baseline of the cost ratios
    run(a.out, device=a.device, smoke=a.smoke, bar_levels=a.bar_levels, impact_levels=a.impact_levels,
        reference_levels=a.reference_levels, kernels=a.kernels, corrections=a.corrections, precisions=a.precisions,
        bench_size=a.bench_size, bench_steps=a.bench_steps, cost=not a.no_cost, quiet=a.quiet, resume=a.resume,
        max_minutes=a.max_minutes,
        tolerances={"fast preview": a.tol_preview, "engineering answer": a.tol_engineering,
                    "converged reference": None})
    return 0


if __name__ == "__main__":
    import sys

    wp.config.log_level = wp.LOG_WARNING
    sys.exit(main())
