"""Derivative accuracy of SPH, MPS and MLS operators (the numerical examples of Matsubara, Iraha, Yagawa & Song,
"Some consideration on derivative approximation of particle methods"), and what the corrected operators add at the
boundary: `sph-warp study derivatives --out DIR [--smoke]`.

Matsubara et al. (Matsubara et al., "Some consideration on derivative approximation of particle methods"):

- section 3.1, the Timoshenko cantilever (length L = 8, height D = 2, width 1, plane stress, E = 1e3, nu = 0.3,
  parabolic end shear P): the exact displacements eqs (17)-(18) are imposed on the seven regular patterns
  8x2 ... 56x14, strains are computed with each operator, stresses by sigma = D eps, and the standard deviation
  of the energy error norm S_E (eqs (19)-(20)) is compared with the exact strains eqs (21)-(23). SPH uses the
  biquadratic weight of eq (24) (kernel "quartic").
- section 3.2, the field u = sin r, v = cos r (eqs (26)-(30)) on 61 x 61 = 3721 particles over [0, 10]^2,
  regular and randomly perturbed: strains along the lines x = 1.0, 9.67 (inner) and x = 10 (boundary), and the
  errors of interior and boundary particles separately.
- beyond the paper: exactness for linear fields at every particle (regular and random, f64 and f32, 2D and 3D),
  and the convergence of interior and boundary errors under refinement, with fitted orders.

Choices the paper leaves open, fixed here (and printed in the markdown): P = 1 (S_E is proportional to P); the
beam patterns are cell-centred square lattices (spacing 8/nx = 2/ny, half a spacing from the faces, as
sph_warp's bodies are filled); the 61 x 61 set is a node lattice including the edges (x = k/6), so that the line
x = 10 exists and x = 9.67 is its third column; the random set moves every particle by a uniform offset of up to
`--jitter` spacings per axis, edge particles only along their edge; volumes are the lattice cell dx^2; the
smoothing length is h = `--smoothing-ratio` x dx with support 2h for every operator (Matsubara et al.'s h = 2h here);
MPS uses n0 of the regular lattice. sin r is a cone at the origin (its gradient is discontinuous there), so
error norms of the sin/cos field leave out r < 2.
"""

import argparse
import os
import time

import numpy as np

from ..kernels.smoothing import SUPPORT_FACTOR
from ..operators import METHODS, gradient
from . import fit_rate, have_matplotlib, markdown_table, write_csv
from ..devices import resolve_device

__all__ = ["LABELS", "timoshenko_exact", "timoshenko_study", "sincos_exact", "sincos_particles", "sincos_study",
           "linear_consistency", "sincos_convergence", "run", "main"]

LABELS = {
    "sph1": "SPH1 (eq 7)",
    "sph2": "SPH2 (eq 10)",
    "sph1_diff": "SPH, difference form (solver none)",
    "sph2_diff": "SPH, Shepard-normalised differences (solver shepard)",
    "mps": "MPS (eq 16, w = 1/r)",
    "mps_std": "MPS (eq 16, w = r_e/r - 1)",
    "mls": "MLS, first order",
    "mls_centred": "least squares through u_i (solver mls)",
    "kgc": "kernel-gradient corrected SPH (solver kernel_gradient)",
}

# Matsubara et al. section 3.1
E_YOUNG, NU, LENGTH, HEIGHT, LOAD = 1.0e3, 0.3, 8.0, 2.0, 1.0
INERTIA = HEIGHT**3 / 12.0  # width 1
PATTERNS = tuple((8 * k, 2 * k) for k in range(1, 8))  # 8x2 ... 56x14
R_EXCLUDE = 2.0  # sin/cos errors are measured at r >= 2 (the field is a cone at the origin)


# ---------------------------------------------------------------------------------------------- section 3.1
def timoshenko_exact(x, y):
    """Matsubara et al. eqs (17)-(18) and (21)-(23): (u, v, eps_x, eps_y, gamma_xy) at (x, y), length units of the paper."""
    P, E, nu, L, D, I = LOAD, E_YOUNG, NU, LENGTH, HEIGHT, INERTIA
    u = -P * y / (6.0 * E * I) * ((6.0 * L - 3.0 * x) * x + (2.0 + nu) * (y * y - D * D / 4.0))  # eq (17)
    v = P / (6.0 * E * I) * (3.0 * nu * y * y * (L - x) + D * D * x / 4.0 * (4.0 + 5.0 * nu) + (3.0 * L - x) * x * x)  # (18)
    ex = -P * y / (E * I) * (L - x)  # eq (21)
    ey = nu * P * y / (E * I) * (L - x)  # eq (22)
    gxy = P / (E * I) * (1.0 + nu) * (D * D / 4.0 - y * y)  # eq (23), engineering shear strain
    return u, v, ex, ey, gxy


def plane_stress_matrix(E=E_YOUNG, nu=NU):
    """sigma = D eps for (eps_x, eps_y, gamma_xy), plane stress."""
    return E / (1.0 - nu * nu) * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - nu)]])


def beam_particles(nx, ny):
    """Cell-centred nx x ny pattern on [0, L] x [-D/2, D/2]: positions (n, 2) and spacing."""
    dx = LENGTH / nx
    xs = (np.arange(nx) + 0.5) * dx
    ys = -0.5 * HEIGHT + (np.arange(ny) + 0.5) * (HEIGHT / ny)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([X.ravel(), Y.ravel()], axis=1), dx


def energy_error(G, ex, ey, gxy, Dm=None):
    """|e_i| of Matsubara et al. eq (20): sqrt((eps - eps_exact)^T (sigma - sigma_exact)) with sigma = D eps."""
    Dm = plane_stress_matrix() if Dm is None else Dm
    de = np.stack([G[:, 0, 0] - ex, G[:, 1, 1] - ey, G[:, 0, 1] + G[:, 1, 0] - gxy], axis=1)
    return np.sqrt(np.maximum(np.einsum("ni,ij,nj->n", de, Dm, de), 0.0))


def _max(a):
    return float(np.max(a)) if len(a) else float("nan")


def _rms(a):
    return float(np.sqrt(np.mean(np.square(a)))) if len(a) else float("nan")


def timoshenko_study(methods, patterns=PATTERNS, kernel="quartic", ratio=1.3, precision="f64", device=None):
    """Rows (method, pattern, N, dx, S_E (eq 19), RMS and max of |e_i|, RMS over interior and boundary particles)."""
    device = resolve_device(device)
    rows = []
    for nx, ny in patterns:
        x, dx = beam_particles(nx, ny)
        u, v, ex, ey, gxy = timoshenko_exact(x[:, 0], x[:, 1])
        h = ratio * dx
        R = SUPPORT_FACTOR * h
        dist = np.minimum.reduce([x[:, 0], LENGTH - x[:, 0], x[:, 1] + 0.5 * HEIGHT, 0.5 * HEIGHT - x[:, 1]])
        boundary = dist < R
        for m in methods:
            G = gradient(x, np.stack([u, v], 1), dx * dx, h, method=m, kernel=kernel, dim=2, device=device,
                         precision=precision)
            e = energy_error(G, ex, ey, gxy)
            rows.append({"method": m, "pattern": f"{nx}x{ny}", "N": nx * ny, "dx": dx,
                         "S_E": float(np.std(e)),  # eq (19): population standard deviation of |e_i|
                         "rms_e": _rms(e), "max_e": float(e.max()),
                         "rms_e_interior": _rms(e[~boundary]), "rms_e_boundary": _rms(e[boundary]),
                         "n_boundary": int(boundary.sum())})
    return rows


def timoshenko_rates(rows, methods):
    """Fitted rates: S_E ~ N^-rate_N; the orders in dx of S_E and of the interior/boundary RMS energy error."""
    out = []
    for m in methods:
        r = [q for q in rows if q["method"] == m]
        N = np.array([q["N"] for q in r], dtype=float)
        dx = np.array([q["dx"] for q in r])
        out.append({"method": m, "label": LABELS[m],
                    "rate_SE_vs_N": -fit_rate(N, [q["S_E"] for q in r]),
                    "order_SE_dx": fit_rate(dx, [q["S_E"] for q in r]),
                    "order_rms_interior_dx": fit_rate(dx, [q["rms_e_interior"] for q in r]),
                    "order_rms_boundary_dx": fit_rate(dx, [q["rms_e_boundary"] for q in r]),
                    "S_E_finest": r[-1]["S_E"], "rms_boundary_finest": r[-1]["rms_e_boundary"],
                    "rms_interior_finest": r[-1]["rms_e_interior"]})
    return out


# ---------------------------------------------------------------------------------------------- section 3.2
def sincos_exact(x, y):
    """Matsubara et al. eqs (26)-(30): (u, v, eps_xx, eps_yy, eps_xy) with eps_xy the engineering shear strain."""
    r = np.sqrt(x * x + y * y)
    rs = np.where(r > 0.0, r, 1.0)
    u, v = np.sin(r), np.cos(r)  # eqs (26), (27)
    exx = x * np.cos(r) / rs  # eq (28)
    eyy = -y * np.sin(r) / rs  # eq (29)
    exy = y * np.cos(r) / rs - x * np.sin(r) / rs  # eq (30)
    return u, v, exx, eyy, exy


def sincos_particles(n=61, size=10.0, jitter=0.0, seed=1):
    """n x n node lattice over [0, size]^2 (edges included), optionally perturbed by uniform offsets of up to
    `jitter` spacings per axis (edge particles move only along their edge). Returns (x (n^2, 2), dx, i, j)."""
    dx = size / (n - 1)
    I, J = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    I, J = I.ravel(), J.ravel()
    x = np.stack([I * dx, J * dx], axis=1).astype(np.float64)
    if jitter > 0.0:
        rng = np.random.default_rng(seed)
        off = rng.uniform(-jitter, jitter, x.shape) * dx
        off[(I == 0) | (I == n - 1), 0] = 0.0
        off[(J == 0) | (J == n - 1), 1] = 0.0
        x += off
    return x, dx, I, J


def _strains(G):
    return G[:, 0, 0], G[:, 1, 1], G[:, 0, 1] + G[:, 1, 0]


SINCOS_LINES = (1.0, 9.67, 10.0)


def sincos_study(methods, n=61, jitter=0.25, kernel="quartic", ratio=1.3, precision="f64", device=None, seed=1):
    """Matsubara et al. section 3.2 on regular and random particles.

    Returns (error rows: arrangement, method, region, component, rms, max; line rows: arrangement, line, y,
    exact and computed strains per method)."""
    device = resolve_device(device)
    errs, lines = [], []
    for arrangement, jit in (("regular", 0.0), ("random", jitter)):
        x, dx, I, _ = sincos_particles(n, jitter=jit, seed=seed)
        u, v, exx, eyy, exy = sincos_exact(x[:, 0], x[:, 1])
        h = ratio * dx
        R = SUPPORT_FACTOR * h
        size = dx * (n - 1)
        dist = np.minimum.reduce([x[:, 0], size - x[:, 0], x[:, 1], size - x[:, 1]])
        r = np.hypot(x[:, 0], x[:, 1])
        keep = r >= R_EXCLUDE
        regions = {"interior": keep & (dist >= R), "boundary": keep & (dist < R)}
        comp = {}
        for m in methods:
            G = gradient(x, np.stack([u, v], 1), dx * dx, h, method=m, kernel=kernel, dim=2, device=device,
                         precision=precision)
            comp[m] = _strains(G)
            for reg, mask in regions.items():
                for name, num, ex in zip(("eps_xx", "eps_yy", "eps_xy"), comp[m], (exx, eyy, exy)):
                    d = (num - ex)[mask]
                    errs.append({"arrangement": arrangement, "method": m, "region": reg, "component": name,
                                 "rms": _rms(d), "max": float(np.abs(d).max()), "n": int(mask.sum())})
        for xl in SINCOS_LINES:
            col = int(round(xl / dx))
            sel = np.nonzero(I == col)[0]
            sel = sel[np.argsort(x[sel, 1])]
            for k in sel:
                row = {"arrangement": arrangement, "line": f"x={xl:g}", "x": x[k, 0], "y": x[k, 1],
                       "exact_eps_xx": exx[k], "exact_eps_yy": eyy[k], "exact_eps_xy": exy[k]}
                for m in methods:
                    row[f"{m}_eps_xx"], row[f"{m}_eps_yy"], row[f"{m}_eps_xy"] = (float(c[k]) for c in comp[m])
                lines.append(row)
    return errs, lines


def line_errors(lines, methods):
    """RMS strain error along each plotted line (all three components together) per method and arrangement."""
    out = []
    for arrangement in ("regular", "random"):
        for xl in SINCOS_LINES:
            sel = [q for q in lines if q["arrangement"] == arrangement and q["line"] == f"x={xl:g}"]
            if not sel:
                continue
            row = {"arrangement": arrangement, "line": f"x={xl:g}"}
            for m in methods:
                d = [q[f"{m}_{c}"] - q[f"exact_{c}"] for q in sel for c in ("eps_xx", "eps_yy", "eps_xy")]
                row[m] = _rms(np.array(d))
            out.append(row)
    return out


# ---------------------------------------------------------------------------------------------- beyond the paper
def _linear_sets(n2=61, n3=10, jitter=0.25, seed=3):
    """Particle sets for the linear-field check: (name, dim, x (n, dim), dx, boundary mask)."""
    sets = []
    for arrangement, jit in (("regular", 0.0), ("random", jitter)):
        x, dx, _, _ = sincos_particles(n2, jitter=jit, seed=seed)
        size = dx * (n2 - 1)
        dist = np.minimum.reduce([x[:, 0], size - x[:, 0], x[:, 1], size - x[:, 1]])
        sets.append((f"2D {n2}x{n2} {arrangement}", 2, x, dx, dist))
        dx3 = 1.0 / n3
        ax = (np.arange(n3) + 0.5) * dx3
        X = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)
        if jit > 0.0:
            X = X + np.random.default_rng(seed).uniform(-jit, jit, X.shape) * dx3
        dist3 = np.minimum(X, 1.0 - X).min(axis=1)
        sets.append((f"3D {n3}^3 {arrangement}", 3, X, dx3, dist3))
    return sets


def linear_consistency(methods, kernel="quartic", ratio=1.3, precisions=("f64", "f32"), device=None, n2=61, n3=10,
                       jitter=0.25):
    """Max relative gradient error of a linear field u = A x + b at interior and boundary particles."""
    device = resolve_device(device)
    rows = []
    rng = np.random.default_rng(11)
    for name, dim, x, dx, dist in _linear_sets(n2, n3, jitter):
        A = rng.uniform(-1.0, 1.0, (dim, dim))
        b = rng.uniform(-1.0, 1.0, dim)
        u = x @ A.T + b
        h = ratio * dx
        boundary = dist < SUPPORT_FACTOR * h
        for prec in precisions:
            for m in methods:
                G = gradient(x, u, dx**dim, h, method=m, kernel=kernel, dim=dim, device=device, precision=prec)
                e = np.abs(G - A).max(axis=(1, 2)) / np.abs(A).max()
                rows.append({"set": name, "precision": prec, "method": m, "interior_max": _max(e[~boundary]),
                             "boundary_max": _max(e[boundary])})
    return rows


def sincos_convergence(methods, sizes=(31, 61, 121, 241), jitter=0.25, kernel="quartic", ratio=1.3,
                       precision="f64", device=None):
    """RMS strain error (three components) of the sin/cos field at interior and boundary particles (r >= 2)
    against dx, regular and random; rows per (arrangement, method, n)."""
    device = resolve_device(device)
    rows = []
    for arrangement, jit in (("regular", 0.0), ("random", jitter)):
        for n in sizes:
            x, dx, _, _ = sincos_particles(n, jitter=jit, seed=7)
            u, v, exx, eyy, exy = sincos_exact(x[:, 0], x[:, 1])
            h = ratio * dx
            size = dx * (n - 1)
            dist = np.minimum.reduce([x[:, 0], size - x[:, 0], x[:, 1], size - x[:, 1]])
            keep = np.hypot(x[:, 0], x[:, 1]) >= R_EXCLUDE
            bnd = keep & (dist < SUPPORT_FACTOR * h)
            inn = keep & ~bnd
            for m in methods:
                G = gradient(x, np.stack([u, v], 1), dx * dx, h, method=m, kernel=kernel, dim=2, device=device,
                             precision=precision)
                d = np.stack([a - b for a, b in zip(_strains(G), (exx, eyy, exy))], 1)
                rows.append({"arrangement": arrangement, "method": m, "n": n, "N": n * n, "dx": dx,
                             "rms_interior": _rms(d[inn].ravel()), "rms_boundary": _rms(d[bnd].ravel()),
                             "max_boundary": float(np.abs(d[bnd]).max())})
    return rows


def convergence_rates(rows, methods):
    out = []
    for arrangement in ("regular", "random"):
        for m in methods:
            r = [q for q in rows if q["arrangement"] == arrangement and q["method"] == m]
            if not r:
                continue
            dx = [q["dx"] for q in r]
            out.append({"arrangement": arrangement, "method": m,
                        "order_interior": fit_rate(dx, [q["rms_interior"] for q in r]),
                        "order_boundary": fit_rate(dx, [q["rms_boundary"] for q in r]),
                        "rms_interior_finest": r[-1]["rms_interior"], "rms_boundary_finest": r[-1]["rms_boundary"]})
    return out


# ---------------------------------------------------------------------------------------------- plots
def _plots(out, methods, trows, rates, lines, conv, note):
    plt = have_matplotlib()
    if plt is None:
        note.append("matplotlib is not installed: plots skipped (pip install matplotlib).")
        return []
    files = []
    style = {"sph1": ("o", "-"), "sph2": ("s", "-"), "sph1_diff": ("o", ":"), "sph2_diff": ("s", ":"),
             "mps": ("^", "-"), "mps_std": ("v", ":"), "mls": ("D", "-"), "mls_centred": ("d", ":"), "kgc": ("*", "-")}
    rate = {q["method"]: q["rate_SE_vs_N"] for q in rates}
    fig, ax = plt.subplots(figsize=(7, 5))
    for m in methods:
        r = [q for q in trows if q["method"] == m]
        mk, ls = style.get(m, ("o", "-"))
        ax.loglog([q["N"] for q in r], [q["S_E"] for q in r], marker=mk, ls=ls,
                  label=f"{LABELS[m]}: S_E ~ N^{-rate[m]:.2f}")
    ax.set_xlabel("number of particles N")
    ax.set_ylabel("S_E, standard deviation of the energy error norm (eq 19)")
    ax.set_title("Timoshenko cantilever, Matsubara et al. section 3.1 (cf. Fig. 4)")
    ax.grid(True, which="both", alpha=0.3)
    ax.xaxis.set_minor_formatter(plt.NullFormatter())
    ax.legend(fontsize=7)
    fig.tight_layout()
    files.append("timoshenko_SE.png")
    fig.savefig(os.path.join(out, files[-1]), dpi=130)
    plt.close(fig)

    paper = [m for m in ("sph1", "sph2", "mps", "mls", "kgc") if m in methods]
    for arrangement, comps in (("regular", ("eps_xx", "eps_yy", "eps_xy")), ("random", ("eps_xy",))):
        fig, axes = plt.subplots(len(comps), len(SINCOS_LINES), figsize=(4 * len(SINCOS_LINES), 3 * len(comps)),
                                 squeeze=False)
        for a, c in enumerate(comps):
            for b, xl in enumerate(SINCOS_LINES):
                sel = [q for q in lines if q["arrangement"] == arrangement and q["line"] == f"x={xl:g}"]
                ax = axes[a][b]
                y = [q["y"] for q in sel]
                ax.plot(y, [q[f"exact_{c}"] for q in sel], "k-", lw=2, label="exact")
                for m in paper:
                    ax.plot(y, [q[f"{m}_{c}"] for q in sel], marker=style[m][0], ms=3, lw=0.8, label=LABELS[m])
                lo = min(q[f"exact_{c}"] for q in sel)
                hi = max(q[f"exact_{c}"] for q in sel)
                pad = 0.5 * (hi - lo) + 0.1
                ax.set_ylim(lo - pad, hi + pad)
                ax.set_title(f"{c} along x = {xl:g} ({arrangement})", fontsize=9)
                ax.set_xlabel("y")
        axes[0][0].legend(fontsize=6)
        fig.tight_layout()
        files.append(f"sincos_lines_{arrangement}.png")
        fig.savefig(os.path.join(out, files[-1]), dpi=120)
        plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, arrangement in zip(axes, ("regular", "random")):
        for m in methods:
            r = [q for q in conv if q["arrangement"] == arrangement and q["method"] == m]
            if not r:
                continue
            mk, _ = style.get(m, ("o", "-"))
            line, = ax.loglog([q["dx"] for q in r], [q["rms_boundary"] for q in r], marker=mk, ls="-", label=LABELS[m])
            ax.loglog([q["dx"] for q in r], [q["rms_interior"] for q in r], marker=mk, ls=":", color=line.get_color())
        ax.set_xlabel("particle spacing dx")
        ax.set_ylabel("RMS strain error (solid: boundary, dotted: interior)")
        ax.set_title(f"sin/cos field, {arrangement} particles")
        ax.grid(True, which="both", alpha=0.3)
        ax.xaxis.set_minor_formatter(plt.NullFormatter())
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    files.append("boundary_convergence.png")
    fig.savefig(os.path.join(out, files[-1]), dpi=130)
    plt.close(fig)
    return files


# ---------------------------------------------------------------------------------------------- driver
def run(out, smoke=False, kernel="quartic", ratio=1.3, precision="f64", device=None, jitter=0.25, methods=METHODS,
        quiet=False):
    """Run the whole study and write CSV, markdown and PNG files into `out`; returns a dict of the results."""
    device = resolve_device(device)
    os.makedirs(out, exist_ok=True)
    t0 = time.perf_counter()
    say = (lambda *a: None) if quiet else (lambda *a: print("study derivatives:", *a, flush=True))
    patterns = PATTERNS[:3] if smoke else PATTERNS
    n61 = 31 if smoke else 61
    sizes = (21, 41) if smoke else (31, 61, 121, 241)
    methods = tuple(methods)
    note = []

    trows = timoshenko_study(methods, patterns, kernel, ratio, precision, device)
    rates = timoshenko_rates(trows, methods)
    say(f"Timoshenko done ({time.perf_counter() - t0:.1f} s)")
    errs, lines = sincos_study(methods, n61, jitter, kernel, ratio, precision, device)
    lerr = line_errors(lines, methods)
    say(f"sin/cos {n61}x{n61} done ({time.perf_counter() - t0:.1f} s)")
    lin = linear_consistency(methods, kernel, ratio, ("f64",) if smoke else ("f64", "f32"), device,
                             n2=21 if smoke else 61, n3=8 if smoke else 10, jitter=jitter)
    say(f"linear consistency done ({time.perf_counter() - t0:.1f} s)")
    conv = sincos_convergence(methods, sizes, jitter, kernel, ratio, precision, device)
    crates = convergence_rates(conv, methods)
    say(f"convergence done ({time.perf_counter() - t0:.1f} s)")

    write_csv(os.path.join(out, "timoshenko_SE.csv"), trows)
    write_csv(os.path.join(out, "timoshenko_rates.csv"), rates)
    write_csv(os.path.join(out, "sincos_errors.csv"), errs)
    write_csv(os.path.join(out, "sincos_lines.csv"), lines)
    write_csv(os.path.join(out, "sincos_line_errors.csv"), lerr)
    write_csv(os.path.join(out, "linear_consistency.csv"), lin)
    write_csv(os.path.join(out, "sincos_convergence.csv"), conv)
    write_csv(os.path.join(out, "sincos_convergence_rates.csv"), crates)
    pngs = _plots(out, methods, trows, rates, lines, conv, note)
    wall = time.perf_counter() - t0
    md = _markdown(methods, trows, rates, errs, lerr, lin, crates, pngs, note, kernel, ratio, precision, jitter, n61,
                   patterns, smoke, wall, device)
    with open(os.path.join(out, "derivatives.md"), "w") as f:
        f.write(md)
    say(f"wrote {out}/derivatives.md ({wall:.1f} s)")
    return {"timoshenko": trows, "timoshenko_rates": rates, "sincos_errors": errs, "sincos_lines": lines,
            "line_errors": lerr, "linear": lin, "convergence": conv, "convergence_rates": crates, "plots": pngs,
            "wall_s": wall}


def _markdown(methods, trows, rates, errs, lerr, lin, crates, pngs, note, kernel, ratio, precision, jitter, n61,
              patterns, smoke, wall, device):
    L = [f"# Derivative operators: Matsubara et al. reproduced, and the boundary{' (smoke run)' if smoke else ''}", ""]
    L += [f"Generated by `sph-warp study derivatives` in {wall:.1f} s on `{device}`; kernel `{kernel}` for the SPH "
          f"operators (Matsubara et al. eq (24) when quartic), h = {ratio} dx, support 2h, {precision}. Operators "
          "(kernels/operators.py):", ""]
    L += [f"- `{m}`: {LABELS[m]}" for m in methods]
    L += ["", "Choices the paper leaves open: P = 1 (S_E scales with P); beam patterns cell-centred (spacing 8/nx = "
          "2/ny); the sin/cos set is a node lattice over [0, 10]^2 with the edges included; random particles move by "
          f"up to {jitter} dx per axis (edge particles along their edge); volumes dx^2; MPS n0 from the regular "
          "lattice; sin/cos errors at r >= 2 (the field is a cone at the origin). Boundary particles: closer than "
          "the support radius 2h to an edge; interior: the rest.", ""]
    L += ["## Section 3.1: Timoshenko cantilever, S_E against particle count", ""]
    by = {}
    for q in trows:
        by.setdefault(q["pattern"], {"pattern": q["pattern"], "N": q["N"]})[q["method"]] = q["S_E"]
    L += [markdown_table(list(by.values()), ["pattern", "N", *methods], formats={m: ".3e" for m in methods}), ""]
    L += ["Fitted rates (least squares over all patterns): S_E ~ N^-rate; orders in dx of S_E and of the RMS energy "
          "error of boundary and interior particles (interior: patterns that have one).", ""]
    L += [markdown_table(rates, ["label", "rate_SE_vs_N", "order_SE_dx", "order_rms_boundary_dx",
                                 "order_rms_interior_dx", "S_E_finest", "rms_boundary_finest", "rms_interior_finest"],
                         headers=["operator", "rate vs N", "order dx (S_E)", "order dx (boundary)",
                                  "order dx (interior)", f"S_E at {patterns[-1][0]}x{patterns[-1][1]}",
                                  "RMS boundary", "RMS interior"],
                         formats={"rate_SE_vs_N": ".2f", "order_SE_dx": ".2f", "order_rms_boundary_dx": ".2f",
                                  "order_rms_interior_dx": ".2f", "S_E_finest": ".3e",
                                  "rms_boundary_finest": ".3e", "rms_interior_finest": ".3e"}), ""]
    if "timoshenko_SE.png" in pngs:
        L += ["![S_E against N](timoshenko_SE.png)", ""]
    L += [f"## Section 3.2: u = sin r, v = cos r on {n61}x{n61} particles", "",
          "RMS strain error (eps_xx, eps_yy, eps_xy together) along the lines Matsubara et al. plots (Figs. 7-8):", ""]
    L += [markdown_table(lerr, ["arrangement", "line", *methods], formats={m: ".2e" for m in methods}), ""]
    L += ["RMS and max error of eps_xy, interior against boundary particles:", ""]
    tab = []
    for arrangement in ("regular", "random"):
        for m in methods:
            row = {"arrangement": arrangement, "operator": m}
            for reg in ("interior", "boundary"):
                q = next(e for e in errs if e["arrangement"] == arrangement and e["method"] == m and e["region"] == reg
                         and e["component"] == "eps_xy")
                row[f"{reg}_rms"], row[f"{reg}_max"] = q["rms"], q["max"]
            row["boundary/interior"] = row["boundary_rms"] / row["interior_rms"]
            tab.append(row)
    L += [markdown_table(tab, ["arrangement", "operator", "interior_rms", "interior_max", "boundary_rms", "boundary_max",
                               "boundary/interior"], formats={"boundary/interior": ".1f"}), ""]
    for p in ("sincos_lines_regular.png", "sincos_lines_random.png"):
        if p in pngs:
            L += [f"![{p}]({p})", ""]
    L += ["## Beyond the paper: first-order consistency at the boundary", "",
          "Linear field u = A x + b: max over particles of |grad u - A| / max|A| (exact operators reach round-off):", ""]
    L += [markdown_table(lin, ["set", "precision", "method", "interior_max", "boundary_max"],
                         formats={"interior_max": ".1e", "boundary_max": ".1e"}), ""]
    L += ["Convergence of the sin/cos strain error under refinement (fitted order in dx; RMS at the finest level):", ""]
    L += [markdown_table(crates, ["arrangement", "method", "order_interior", "order_boundary", "rms_interior_finest",
                                  "rms_boundary_finest"],
                         formats={"order_interior": ".2f", "order_boundary": ".2f", "rms_interior_finest": ".2e",
                                  "rms_boundary_finest": ".2e"}), ""]
    if "boundary_convergence.png" in pngs:
        L += ["![boundary convergence](boundary_convergence.png)", ""]
    L += ["How much better the corrected operator is at the boundary (ratio of each operator's boundary RMS error to "
          "kgc's, finest level):", ""]
    gain = []
    kg_t = next(q for q in rates if q["method"] == "kgc") if "kgc" in methods else None
    kg_c = {q["arrangement"]: q for q in crates if q["method"] == "kgc"}
    if kg_t is not None:
        for m in methods:
            t = next(q for q in rates if q["method"] == m)
            row = {"operator": m, "Timoshenko S_E": t["S_E_finest"] / kg_t["S_E_finest"],
                   "Timoshenko boundary": t["rms_boundary_finest"] / kg_t["rms_boundary_finest"]}
            for arrangement in ("regular", "random"):
                c = next((q for q in crates if q["arrangement"] == arrangement and q["method"] == m), None)
                if c is not None and arrangement in kg_c:
                    row[f"sin/cos boundary, {arrangement}"] = c["rms_boundary_finest"] / kg_c[arrangement]["rms_boundary_finest"]
            gain.append(row)
        L += [markdown_table(gain, ["operator", "Timoshenko S_E", "Timoshenko boundary", "sin/cos boundary, regular",
                                    "sin/cos boundary, random"], formats={k: ".3g" for k in gain[0]}), ""]
    L += [n for n in note]
    L += [""]
    return "\n".join(L)


def main(argv=None):
    p = argparse.ArgumentParser(prog="sph-warp study derivatives",
                                description="Matsubara et al.'s derivative-accuracy examples for SPH1, SPH2, MPS, MLS and the "
                                            "corrected operators; writes CSV, markdown and PNG into --out")
    p.add_argument("--out", default="study_derivatives", help="output folder")
    p.add_argument("--smoke", action="store_true", help="a coarse version that runs in seconds")
    p.add_argument("--kernel", default="quartic", choices=("quartic", "cubic_spline", "wendland_c2"),
                   help="smoothing kernel of the SPH operators (default: Matsubara et al. eq (24))")
    p.add_argument("--smoothing-ratio", type=float, default=1.3, help="h / dx (support radius 2h)")
    p.add_argument("--precision", choices=("f64", "f32"), default="f64")
    p.add_argument("--device", default=None, help="cpu | cuda:0 (default: the GPU when there is one)")
    p.add_argument("--jitter", type=float, default=0.25, help="random arrangement: max offset per axis [dx]")
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    run(a.out, smoke=a.smoke, kernel=a.kernel, ratio=a.smoothing_ratio, precision=a.precision, device=a.device,
        jitter=a.jitter, methods=a.methods, quiet=a.quiet)
    return 0


if __name__ == "__main__":
    import sys

    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    sys.exit(main())
