"""Head impact (Lu et al., Human body damage analysis by SPH method, section 4): coup and contrecoup pressures of the simple and precise models and
of a Nahum et al. (1977) style frontal blow; and the scale of the simple model on a GPU.

    sph-warp study head --out DIR [--device cuda:0] [--levels N] [--cases simple,precise,nahum] [--end-time T]
                        [--formulation updated_lagrangian|total_lagrangian] [--label NAME]
    sph-warp study head --out DIR --scale 0.75e-3 --steps 200     # simple model from a phantom of 0.75 mm voxels
                        [--neighbours grid|list] [--tl-pairs stored|grid]

Each case's probes (`coup`: frontal brain, `contrecoup`: occipital or posterior-fossa brain) give the mean pressure
over 12 mm spheres of brain; the study reports the peak positive coup pressure, the most negative contrecoup
pressure, their times, and the ratio of the peak posterior to the peak frontal pressure magnitude. Writes
DIR/head_study.md and DIR/head_study.csv. Measured values of Nahum et al. (1977, experiment 37) are printed beside
the Nahum-style case, with the case file's caveats.
"""

import argparse
import csv
import os
import re
import time

import numpy as np

__all__ = ["main", "probe_summary", "case_text", "ejecta_summary"]

CASES = {
    "simple": "head_simple.toml",
    "precise": "head_precise.toml",
    "nahum": "head_nahum.toml",
}
NAHUM_MEASURED = {"coup_kPa": 140.0, "contrecoup_kPa": -60.0, "force_kN": 7.9}


def cases_dir():
    here = os.path.dirname(os.path.abspath(__file__))
    return os.path.join(os.path.dirname(os.path.dirname(here)), "cases")


def with_formulation(text, formulation):
    """Case text with every body in `formulation`; for the updated-Lagrangian form the materials' hyperelastic
    laws (`elasticity = ...`, total-Lagrangian only) fall back to the default hypoelastic law."""
    text = re.sub(r'^formulation = "\w+".*\n', "", text, flags=re.M)
    text = text.replace("[[bodies]]\n", f'[[bodies]]\nformulation = "{formulation}"\n')
    if formulation == "updated_lagrangian":
        text = re.sub(r'^elasticity = "\w+".*\n', "", text, flags=re.M)
    return text


def case_text(name, levels=None, phantom=None, formulation=None, split=None):
    """The case file's text with the voxel body's Haar `levels`, phantom `path` and the bodies' `formulation`
    replaced when given; `split`: materials of the voxel body made bodies of their own (the body key `split`, e.g.
    ["csf"]: the CSF as a fluid body between skull and brain)."""
    path = os.path.join(cases_dir(), CASES[name])
    with open(path) as f:
        text = f.read()
    if formulation is not None:
        text = with_formulation(text, formulation)
    if levels is not None:
        text = re.sub(r"levels = \d+", f"levels = {int(levels)}", text)
    if split:
        missing = [m for m in split if f"[materials.{m}]" not in text]
        if missing:
            print(f"study head: {name} has no material {', '.join(missing)}: run without the split", flush=True)
        split = [m for m in split if m not in missing]
    if split:
        text = text.replace("[[bodies]]\n", f"[[bodies]]\nsplit = {list(split)!r}\n".replace("'", '"'), 1)
    folder = phantom or os.path.join(cases_dir(), "data", "head_phantom_2mm")
    text = text.replace('path = "data/head_phantom_2mm"', f'path = "{folder}"')
    return path, text


def probe_summary(h5_path):
    """Peak pressures [Pa] and times [s] from a head result: dict with coup_peak, coup_time, contrecoup_min,
    contrecoup_min_time, contrecoup_max, ratio (peak posterior / peak frontal magnitude), coup_end and
    contrecoup_end (the last rows), peak_force [N], and the same peaks within the contact pulse (pulse_start,
    pulse_end: the wall force above 5 % of its peak; pulse_coup_peak, pulse_coup_time, pulse_contrecoup_min,
    pulse_contrecoup_time)."""
    import h5py

    with h5py.File(h5_path) as f:
        coup = f["probes/coup"][:]
        cc = f["probes/contrecoup"][:]
        force = f["walls/force"][:] if "walls/force" in f else None
    i = int(np.argmax(coup[:, 1]))
    j = int(np.argmin(cc[:, 1]))
    out = {
        "coup_peak": float(coup[i, 1]),
        "coup_time": float(coup[i, 0]),
        "contrecoup_min": float(cc[j, 1]),
        "contrecoup_min_time": float(cc[j, 0]),
        "contrecoup_max": float(cc[:, 1].max()),
        "ratio": float(np.max(np.abs(cc[:, 1])) / max(np.max(np.abs(coup[:, 1])), 1e-30)),
    }
    out["coup_end"], out["contrecoup_end"] = float(coup[-1, 1]), float(cc[-1, 1])
    if force is not None and force.shape[0]:
        fm = np.linalg.norm(force[:, 1:4], axis=1)
        out["peak_force"] = float(np.max(fm))
        # the contact pulse: from the first to the last row with the wall force above 5 % of its peak (what a
        # cadaver test's transducers see; pressures that linger after the head has left the wall stay out)
        on = np.flatnonzero(fm >= 0.05 * fm.max()) if fm.max() > 0.0 else []
        if len(on):
            t0, t1 = float(force[on[0], 0]), float(force[on[-1], 0])
            w = (coup[:, 0] >= t0) & (coup[:, 0] <= t1)
            if w.any():
                i, j = np.flatnonzero(w)[np.argmax(coup[w, 1])], np.flatnonzero(w)[np.argmin(cc[w, 1])]
                out.update(pulse_start=t0, pulse_end=t1, pulse_coup_peak=float(coup[i, 1]),
                           pulse_coup_time=float(coup[i, 0]), pulse_contrecoup_min=float(cc[j, 1]),
                           pulse_contrecoup_time=float(cc[j, 0]))
    return out


def ejecta_summary(h5_path, factor=2.0):
    """Where the particles that broke away came from, from a result the watchdog stopped.

    Particles in the diagnosis state faster than `factor` times the fastest initial speed of the particles and of
    the walls (a moving impactor) count as ejected: an impact slows things down, nothing in it should outrun the
    impactor. Returns None without a diagnosis state or when nothing moved at first; else a dict with `threshold`
    [m/s], `ejected` (their number), and where any: `ejected_by_material` {material: count}, `box0` (lower and
    upper corner of their initial positions [m]); and for the tripped particle `material`, `x0` (its initial
    position [m]) and `speed` [m/s]."""
    import h5py

    with h5py.File(h5_path) as f:
        if "diagnosis" not in f or "state" not in f["diagnosis"]:
            return None
        g = f["diagnosis"]
        x0 = f["frames/000000/x"][:]
        v0 = f["frames/000000/v"][:]
        v1 = g["state/v"][:]
        mid = f["particles/material_id"][:]
        names = [str(n) for n in f["particles"].attrs.get("material_names", [])]
        k = int(g.attrs.get("particle", -1))
        motion = f["walls/motion"][:] if "walls/motion" in f else None
    name = lambda m: names[m] if m < len(names) else str(m)  # noqa: E731
    v_ref = float(np.max(np.linalg.norm(v0, axis=1))) if v0.size else 0.0
    if motion is not None and motion.shape[0]:
        walls = motion[0, 1:].reshape(-1, 2, 3)[:, 1]  # per wall: point, velocity
        v_ref = max(v_ref, float(np.max(np.linalg.norm(walls, axis=1))))
    if not v_ref > 0.0:
        return None
    threshold = factor * v_ref
    speed = np.linalg.norm(np.nan_to_num(v1, nan=np.inf), axis=1)
    sel = speed > threshold
    out = {"threshold": threshold, "ejected": int(np.sum(sel))}
    if 0 <= k < x0.shape[0]:
        out.update(material=name(int(mid[k])), x0=x0[k].tolist(), speed=float(speed[k]))
    if sel.any():
        out["box0"] = [x0[sel].min(axis=0).tolist(), x0[sel].max(axis=0).tolist()]
        out["ejected_by_material"] = {name(int(m)): int(np.sum(mid[sel] == m)) for m in np.unique(mid[sel])}
    return out


def run_case(name, out_dir, device, levels, end_time, quiet, phantom=None, append=None, label=None, formulation=None,
             split=None):
    """One head case; a run the watchdog stops is reported up to its last good state (column `stopped`).
    `append`: TOML text added at the end of the case (a table the case does not have, e.g. "[density_diffusion]");
    `label`: the row's name (default: the case's)."""
    from ..case import parse_case
    from ..errors import UnstableError
    from ..simulation import Simulation

    path, text = case_text(name, levels, phantom, formulation, split)
    if append:
        text += "\n" + append + "\n"
    case = parse_case(text, path)
    print(f"study head: {label or name}: {os.path.relpath(path)} (levels {levels if levels is not None else 'of the case'}"
          f"{', ' + formulation if formulation else ''}) -> {out_dir}", flush=True)
    t0 = time.perf_counter()
    sim = Simulation(case, device=device, end_time=end_time)
    stopped = None
    try:
        res = sim.run(out_dir=out_dir, quiet=quiet)
        h5, steps = res.path, res.steps
    except UnstableError as e:
        d = e.diagnosis
        h5, steps = d["result"], int(d.get("step", -1))
        stopped = f"at t = {d.get('time', float('nan')) * 1e3:.3f} ms: {d.get('reason', '?')}"
        ej = ejecta_summary(h5)
        if ej:
            stopped += f"; {ej['ejected']} particles faster than {ej['threshold']:.0f} m/s"
            if "material" in ej:
                stopped += (f"; the tripped one ({ej['material']}, {ej['speed']:.0f} m/s) started at "
                            f"{np.round(np.asarray(ej['x0']) * 1e3, 1).tolist()} mm")
            if "ejected_by_material" in ej:
                lo, hi = (np.round(np.asarray(b) * 1e3, 1).tolist() for b in ej["box0"])
                stopped += f"; by material {ej['ejected_by_material']}, from the box {lo} - {hi} mm"
        if not quiet:
            print(f"{name}: stopped {stopped}")
    wall = time.perf_counter() - t0
    s = probe_summary(h5)
    s.update(case=label or name, model=name, particles=sim.model.n, steps=steps, wall_s=wall, device=str(sim.device),
             end_time=sim.case.simulation["end_time"], spacing=sim.model.spacing,
             tissues=case.bodies[0].get("tissue_counts", {}), stopped=stopped)
    return s


def scale_run(out_dir, device, spacing, steps, quiet, formulation=None, neighbours=None, tl_pairs=None):
    """The simple model from a phantom of `spacing` [m] voxels (its bodies in `formulation`, default the case's;
    the updated-Lagrangian pairs from `neighbours`, "grid" | "list", and the total-Lagrangian ones from `tl_pairs`,
    "stored" | "grid", default the case's): N, steps/s,
    particle-steps/s, device memory [B]."""
    import warp as wp

    from ..case import parse_case
    from ..phantom import make_head_phantom, write_slice_stack
    from ..simulation import Simulation

    folder = os.path.join(out_dir, f"phantom_{spacing * 1e3:.3g}mm")
    n = [int(np.ceil(e * 1.1 / spacing)) for e in (0.22, 0.19, 0.15)]  # z, y, x
    if not os.path.isdir(folder):
        write_slice_stack(make_head_phantom(shape=tuple(n), spacing=spacing, noise=3.0), folder)
    path, text = case_text("simple", levels=0, phantom=folder, formulation=formulation)
    if neighbours is not None:
        text = text.replace("[simulation]\n", f'[simulation]\nneighbours = "{neighbours}"\n', 1)
    if tl_pairs is not None:
        text += f'\n[total_lagrangian]\npairs = "{tl_pairs}"\n'
    t0 = time.perf_counter()
    case = parse_case(text, path)
    t_load = time.perf_counter() - t0
    sim = Simulation(case, device=device)
    s = sim.solver
    s.initialize()
    s.advance(1.0, max_steps=10)  # warm-up (compilation, graph capture)
    wp.synchronize_device(sim.device)
    t0 = time.perf_counter()
    taken = s.advance(1.0, max_steps=steps)
    wp.synchronize_device(sim.device)
    dt = time.perf_counter() - t0
    d = wp.get_device(sim.device)
    mem = None
    if d.is_cuda:
        mem = wp.get_mempool_used_mem_high(d) if wp.is_mempool_enabled(d) else d.total_memory - d.free_memory
    return {"particles": sim.model.n, "spacing": spacing, "steps": taken, "steps_per_s": taken / dt,
            "particle_steps_per_s": sim.model.n * taken / dt, "memory_bytes": mem, "device": d.name,
            "load_s": t_load, "trip": s.trip(), "formulations": sorted(set(sim.pipeline.formulations)),
            "neighbours": ("list" if s.verlet is not None else "grid") if s.updated is not None else None,
            "tl_pairs": sim.pipeline.tl_pairs if s.total is not None else None}


def write_report(rows, out_dir, extra="", suffix=""):
    """DIR/head_study{suffix}.md and .csv from the rows of run_case; returns the markdown."""
    os.makedirs(out_dir, exist_ok=True)
    keys = ["case", "particles", "spacing", "end_time", "steps", "wall_s", "coup_peak", "coup_time", "contrecoup_min",
            "contrecoup_min_time", "contrecoup_max", "ratio", "peak_force", "pulse_start", "pulse_end",
            "pulse_coup_peak", "pulse_coup_time", "pulse_contrecoup_min", "pulse_contrecoup_time", "coup_end",
            "contrecoup_end", "device", "stopped"]
    with open(os.path.join(out_dir, f"head_study{suffix}.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)
    lines = ["# Head impact study", "",
             "Mean brain pressure over the 12 mm probe spheres (`coup`: frontal, `contrecoup`: occipital/posterior). "
             "posterior/frontal: the largest pressure magnitude of the contrecoup probe over that of the coup probe, "
             "over the whole run.",
             "", "| case | particles | dx [mm] | coup peak [kPa] at [ms] | contrecoup min [kPa] at [ms] | "
                 "contrecoup max [kPa] | posterior/frontal | peak wall force [kN] | steps | wall [s] | device |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['particles']} | {r['spacing'] * 1e3:.2f} | {r['coup_peak'] / 1e3:.1f} at "
                     f"{r['coup_time'] * 1e3:.2f} | {r['contrecoup_min'] / 1e3:.1f} at {r['contrecoup_min_time'] * 1e3:.2f} | "
                     f"{r['contrecoup_max'] / 1e3:.1f} | {r['ratio']:.2f} | {r.get('peak_force', float('nan')) / 1e3:.2f} | "
                     f"{r['steps']} | {r['wall_s']:.1f} | {r['device']} |")
    pulses = [r for r in rows if "pulse_start" in r]
    if pulses:
        lines += ["", "Within the contact pulse (wall force above 5 % of its peak) and at the end of the run:", "",
                  "| case | pulse [ms] | coup peak [kPa] at [ms] | contrecoup min [kPa] at [ms] | coup at the end [kPa] | "
                  "contrecoup at the end [kPa] |", "| --- | --- | --- | --- | --- | --- |"]
        for r in pulses:
            lines.append(f"| {r['case']} | {r['pulse_start'] * 1e3:.2f} - {r['pulse_end'] * 1e3:.2f} | "
                         f"{r['pulse_coup_peak'] / 1e3:.1f} at {r['pulse_coup_time'] * 1e3:.2f} | "
                         f"{r['pulse_contrecoup_min'] / 1e3:.1f} at {r['pulse_contrecoup_time'] * 1e3:.2f} | "
                         f"{r['coup_end'] / 1e3:.1f} | {r['contrecoup_end'] / 1e3:.1f} |")
    for r in rows:
        if r.get("stopped"):
            lines += ["", f"{r['case']}: the watchdog stopped the run {r['stopped']}. Its row holds the probes up to "
                          "the last good state."]
    if any(r.get("model", r["case"]) == "nahum" for r in rows):
        m = NAHUM_MEASURED
        lines += ["", f"Nahum et al. (1977), experiment 37, measured (during the blow): coup about +{m['coup_kPa']:.0f} kPa, posterior fossa "
                      f"about {m['contrecoup_kPa']:.0f} kPa, peak force about {m['force_kN']} kN. The model is the synthetic "
                      "phantom, free (no neck), struck along its anterior-posterior axis by a rigid plane with a soft "
                      "penalty contact standing in for the padding; see cases/head_nahum.toml for every caveat."]
    lines += ["", extra] if extra else []
    with open(os.path.join(out_dir, f"head_study{suffix}.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(prog="sph-warp study head", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="folder for the tables (head_study.md, .csv) and the runs")
    p.add_argument("--device", default=None, help="cpu | cuda:0 (default: the GPU when there is one)")
    p.add_argument("--cases", default="simple,precise,nahum",
                   help="comma-separated head cases: simple, precise, nahum (cases/head_<name>.toml)")
    p.add_argument("--levels", type=int, default=None, help="Haar levels of the voxel bodies (default: the case's)")
    p.add_argument("--end-time", type=float, default=None, help="simulated time [s] (default: the case's)")
    p.add_argument("--phantom", default=None, help="phantom slice folder (default: cases/data/head_phantom_2mm)")
    p.add_argument("--scale", type=float, default=None, metavar="DX",
                   help="only the scale run: simple model from a phantom of DX [m] voxels")
    p.add_argument("--steps", type=int, default=200, help="steps of the scale run")
    p.add_argument("--neighbours", default=None, choices=("grid", "list"),
                   help="the scale run's updated-Lagrangian pairs (default: the case's list, or the grid where the "
                        "list would not fit the device's memory)")
    p.add_argument("--tl-pairs", default=None, choices=("stored", "grid"),
                   help="the scale run's total-Lagrangian pairs (default: the case's stored list, or the reference "
                        "cells where it would not fit the device's memory)")
    p.add_argument("--append", default=None, metavar="TOML",
                   help='text added to every case, e.g. "[density_diffusion]\\ndelta = 0.1" (a literal \\n breaks lines)')
    p.add_argument("--label", default=None,
                   help="suffix of the rows' names, output folders and report (head_study_LABEL.md), e.g. dd")
    p.add_argument("--formulation", default=None, choices=("updated_lagrangian", "total_lagrangian"),
                   help="run every body in this formulation (default: the case's); updated_lagrangian drops the "
                        "materials' hyperelastic laws")
    p.add_argument("--split", default=None, metavar="MATERIALS",
                   help="materials of the voxel body that become bodies of their own, comma-separated (e.g. csf: the "
                        "CSF as a fluid between skull and brain, meeting both through contact)")
    p.add_argument("--quiet", action="store_true", help="no progress lines from the runs")
    a = p.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    if a.scale:
        r = scale_run(a.out, a.device, a.scale, a.steps, a.quiet, a.formulation, a.neighbours, a.tl_pairs)
        mem = f"{r['memory_bytes'] / 2**30:.2f} GiB" if r["memory_bytes"] else "n/a"
        print(f"scale: {r['particles']} particles at {r['spacing'] * 1e3:.3g} mm on {r['device']}: {r['steps']} steps, "
              f"{r['steps_per_s']:.2f} steps/s, {r['particle_steps_per_s']:.3e} particle-steps/s, peak device memory "
              f"{mem} ({r['memory_bytes'] / r['particles'] if r['memory_bytes'] else float('nan'):.0f} B a particle), "
              f"{'/'.join(r['formulations'])}"
              + (f", updated-Lagrangian pairs from the {r['neighbours']}" if r["neighbours"] else "")
              + (f", total-Lagrangian pairs {r['tl_pairs']}" if r["tl_pairs"] else "")
              + f", case loading {r['load_s']:.1f} s, trip {r['trip']}")
        return 0
    rows = []
    report = ""
    append = a.append.replace("\\n", "\n") if a.append else None  # the command line's literal \n breaks lines
    for name in a.cases.split(","):
        name = name.strip()
        label = f"{name}+{a.label}" if a.label else name
        rows.append(run_case(name, os.path.join(a.out, label), a.device, a.levels, a.end_time, a.quiet,
                             a.phantom, append, label, a.formulation,
                             [m for m in a.split.split(",") if m] if a.split else None))
        report = write_report(rows, a.out, suffix=f"_{a.label}" if a.label else "")  # after every case: a run cut by a time limit keeps the finished ones
    print(report)
    suffix = f"_{a.label}" if a.label else ""
    print(f"study head: tables in {os.path.join(a.out, f'head_study{suffix}.md')} and "
          f"{os.path.join(a.out, f'head_study{suffix}.csv')}; each case's result (.h5, .xdmf) in its folder under {a.out}")
    return 0


if __name__ == "__main__":
    import sys

    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    sys.exit(main())
