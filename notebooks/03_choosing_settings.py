# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.16.4
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Choosing settings: error against wall time
#
# Resolution, smoothing kernel and method (the updated-Lagrangian solver with or without a gradient correction,
# or the total-Lagrangian form) trade speed for accuracy. This notebook measures that trade on a problem with an
# exact answer: the fundamental axial vibration of a free-free aluminium strip (40 mm x 4 mm, plane strain),
# whose period follows from beam theory with Love's lateral-inertia correction. Every run is timed (the stepping
# alone) and its period compared with the analytic one; the plot shows which settings are worth their cost.
#
# `sph-warp study tradeoff` runs the full sweep (two cases, three kernels, every method, f32 and f64) and writes
# the recommended settings; docs/guide/choosing-settings.md summarises it. `SPH_WARP_NOTEBOOK_SMOKE=1` runs two
# coarse levels of two methods (CI runs every notebook so).

# %%
import os

import numpy as np
import warp as wp

from sph_warp.simulation import default_device
from sph_warp.studies.tradeoff import BarVibration, pareto, run_sweep

wp.config.log_level = wp.LOG_WARNING
SMOKE = os.environ.get("SPH_WARP_NOTEBOOK_SMOKE") == "1"
device = default_device()
bar = BarVibration()
print("device:", device, "| smoke test:", SMOKE)
print(bar.describe())

# %% [markdown]
# ## The sweep
#
# Resolution is the number of particles across the strip's thickness, H / dx. The methods: `none` (the plain SPH
# gradient), `kernel_gradient` (the corrected kernel gradient of Bonet & Lok 1999, exact for linear fields) and
# `total_lagrangian` (gradients on the reference configuration, with hourglass control). Each row holds the
# measured period, its error |T / T_exact - 1| and the wall time of the stepping [s].

# %%
levels = [3, 4] if SMOKE else [3, 4, 6, 8]
methods = ["none", "total_lagrangian"] if SMOKE else ["none", "kernel_gradient", "total_lagrangian"]
rows = run_sweep([(bar, levels)], ["cubic_spline"], methods, ["f64"], device, say=print)
print(f"\n{'H/dx':>5} {'method':>17} {'particles':>9} {'error':>9} {'wall [s]':>9}")
for r in rows:
    print(f"{r['level']:5d} {r['correction']:>17} {r.get('n', 0):9d} {r['error']:9.2e} {r.get('wall_s', np.nan):9.3f}")

# %% [markdown]
# ## Error against wall time
#
# Lines join the resolutions of one method. The runs that no other run beats on both time and error (the Pareto
# front) are ringed: the settings to choose from. A method whose line lies lower at the same wall time is the
# better buy.

# %%
import matplotlib

try:
    from IPython import get_ipython

    in_notebook = get_ipython() is not None
except ImportError:
    in_notebook = False
if not in_notebook:
    matplotlib.use("Agg")  # a script: draw off screen
import matplotlib.pyplot as plt

fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=100)
for m in methods:
    pts = sorted((r["wall_s"], r["error"]) for r in rows if r["correction"] == m and r["status"] == "ok")
    if pts:
        ax.loglog(*zip(*pts), "o-", label=m)
front = pareto(rows)
ax.loglog([r["wall_s"] for r in front], [r["error"] for r in front], "o", ms=12, mfc="none", mec="k",
          label="Pareto front")
ax.set_xlabel("wall time of the run [s]")
ax.set_ylabel("period error |T / T_exact - 1|")
ax.set_title(f"free-free strip, fundamental mode ({device})")
ax.grid(True, which="both", alpha=0.3)
ax.legend()
fig.tight_layout()
fig.canvas.draw()
image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()  # the plot as an RGB array
best = min((r for r in rows if r["status"] == "ok"), key=lambda r: r["error"])
print(f"smallest error {best['error']:.2e}: H/dx = {best['level']}, {best['correction']}, {best['wall_s']:.2f} s")
if not in_notebook:
    plt.close(fig)
