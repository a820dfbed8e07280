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
# # A head impact from CT voxels
#
# The path a scan takes: a CT slice stack (here the project's synthetic head phantom, written as 16-bit PNG
# slices like an exported scan), read back in Hounsfield units, segmented by HU windows into bone and brain,
# every voxel turned into one particle, and the head thrown against a rigid wall at 30 m/s (the simple model of
# Lu et al., "Human body damage analysis by SPH method"). While it runs we watch the pressure on the head's
# surface and on the mid-sagittal slice, and at the end read the pressure of the frontal (coup) and occipital
# (contrecoup) brain probes.
#
# On a GPU the phantom is 4 mm voxels (about 30 000 particles, a minute); on a CPU 8 mm (about 4 000, a few
# minutes). `SPH_WARP_NOTEBOOK_SMOKE=1` shrinks it to a 12 mm phantom and 0.4 ms (CI runs
# every notebook so).

# %%
import math
import os
import tempfile

import numpy as np
import warp as wp

import sph_warp
from sph_warp.imaging import read_slices, segment
from sph_warp.movie import FieldRenderer, FrameSettings, case_info, sim_fields
from sph_warp.phantom import HEAD_EXTENT, make_head_phantom, write_slice_stack
from sph_warp.render import png_bytes
from sph_warp.simulation import default_device
from sph_warp.studies.head import case_text, probe_summary

wp.config.log_level = wp.LOG_WARNING
SMOKE = os.environ.get("SPH_WARP_NOTEBOOK_SMOKE") == "1"
device = default_device()
voxel = 12.0e-3 if SMOKE else (4.0e-3 if device.startswith("cuda") else 8.0e-3)  # m
end_time = 4.0e-4 if SMOKE else 2.0e-3  # s
print("device:", device, "| voxel", voxel * 1e3, "mm | smoke test:", SMOKE)

try:
    from IPython import get_ipython
    from IPython.display import Image, display

    in_notebook = get_ipython() is not None
except ImportError:
    in_notebook = False


def show(img):
    if in_notebook:
        display(Image(data=png_bytes(img)))


# %% [markdown]
# ## The scan: a slice stack in Hounsfield units
#
# `make_head_phantom` builds scalp, skull (outer and inner tables around the diploe), CSF, brain and ventricles
# with 3 HU of noise; `write_slice_stack` stores it as a scanner would export it (one PNG per slice, HU + 1024,
# and a `volume.json` with the voxel size). `read_slices` reads such a folder back into a `Volume` in HU.

# %%
shape = tuple(int(math.ceil(1.1 * e / voxel)) for e in HEAD_EXTENT[::-1])  # (nz, ny, nx)
scan_dir = os.path.join(tempfile.mkdtemp(prefix="sph_warp_ct_"), "scan")
write_slice_stack(make_head_phantom(shape, voxel, noise=3.0), scan_dir)
scan = read_slices(scan_dir)
print(f"{scan.shape} voxels of {voxel * 1e3:g} mm, HU from {scan.data.min():.0f} to {scan.data.max():.0f}")


def ct_window(slice_hu, lo=-200.0, hi=1200.0):
    """A grey image of one slice between `lo` and `hi` HU (bone white, brain grey, air black)."""
    g = np.clip((slice_hu - lo) / (hi - lo), 0.0, 1.0)
    img = np.repeat((255.0 * g[::-1]).astype(np.uint8)[..., None], 3, axis=2)  # row 0 at the top
    return np.kron(img, np.ones((4, 4, 1), dtype=np.uint8))  # 4 pixels a voxel


mid_sagittal = scan.data[:, :, scan.shape[2] // 2]  # (nz, ny): a side view, anterior to the right
show(ct_window(mid_sagittal))

# %% [markdown]
# ## Segmentation: HU windows per tissue
#
# The windows are [lo, hi) in HU. The simple model keeps two tissues: bone (cortical and cancellous) and brain
# (the CSF and the ventricles count as brain here; `cases/head_precise.toml` resolves them). `single_region`
# keeps the brain in one piece: noise puts a few scalp voxels into the brain window outside the skull.

# %%
windows = {"brain": [0.0, 50.0], "bone": [300.0, 3072.0]}
seg = segment(scan, windows, min_island_voxels=8, min_region_voxels=2, single_region=["brain"], device=device)
for name, count in seg.counts().items():
    print(f"{name:6s} {count:7d} voxels")

# %% [markdown]
# ## The case: the head against an inclined wall at 30 m/s
#
# `cases/head_simple.toml` holds the materials (bone: rho 2100 kg/m^3, E 10 GPa; brain: rho 1040 kg/m^3,
# K 2.19 GPa, G 7 kPa), the wall 15 degrees off the impact direction and the two brain probes. We point its voxel
# body at our scan (the case file segments it with the same windows) and shorten the run.

# %%
_, text = case_text("simple", levels=0, phantom=scan_dir)
text = text.replace("end_time = 4.0e-3", f"end_time = {end_time}")
text = text.replace("output_interval = 2.5e-4", f"output_interval = {end_time / 4}")
case = sph_warp.parse_case(text, "head_from_ct.toml")
sim = sph_warp.Simulation(case, device=device)
print(f"{sim.model.n} particles, h = {sim.model.h * 1e3:.1f} mm;", sim.pipeline.describe())

# %% [markdown]
# ## Watching the pressure while it runs
#
# Two views of one grid: the surface style (the head's surface coloured by the pressure, the wall as a
# checkerboard; the camera looks across the impact) and a slice through the middle of the head facing the camera.
# A small observer renders both every few steps; `Simulation.run` calls it between steps.

# %%
size = dict(width=96, height=72) if SMOKE else dict(width=480, height=360)
view = FieldRenderer(FrameSettings(field="pressure", vrange=(-1.0e6, 1.0e6), resolution=24 if SMOKE else None,
                                   **size), 3, sim.model.h, case.simulation["kernel"], sim.state.x.numpy(),
                     case_info(case), device)


class LiveView:
    """Renders the surface and the slice of the current state; `every_steps` tells Simulation.run how often."""

    every_steps = 20 if SMOKE else 100

    def __init__(self):
        self.scratch = {}
        self.frames = 0
        self.image = None

    def __call__(self, sim):
        walls = sim.solver.wall_p.numpy()[: sim.model.n_walls]
        view.settings.style = "surface"
        view.update(*sim_fields(sim, "pressure", self.scratch), walls)
        surface = view.render(sim.time)
        view.settings.style = "slice"
        cut = view.render(sim.time)
        self.image = np.concatenate([surface, cut], axis=1)
        self.frames += 1
        if in_notebook:
            from IPython.display import clear_output

            clear_output(wait=True)
            show(self.image)


live = LiveView()
result = sim.run(out_dir=os.path.join(os.path.dirname(scan_dir), "run"), quiet=SMOKE, observers=[live])
image = live.image
print(f"{live.frames} frames rendered; result in {result.path}")

# %% [markdown]
# ## The probes: coup and contrecoup pressure
#
# Each probe is the mean pressure of the brain particles in a 12 mm sphere behind the forehead (coup) and at the
# back of the head (contrecoup), sampled every 25 us. The coup side is compressed, the contrecoup side pulled into
# tension. At 2 mm and 4 ms (`sph-warp study head`, docs/guide/head-impact.md) the peaks settle; this coarse, short
# run only shows the shape of the pulse.

# %%
summary = probe_summary(result.path)
print(f"coup peak {summary['coup_peak'] / 1e3:+.1f} kPa at {summary['coup_time'] * 1e3:.3f} ms; "
      f"contrecoup minimum {summary['contrecoup_min'] / 1e3:+.1f} kPa at {summary['contrecoup_min_time'] * 1e3:.3f} ms")
print(f"peak wall force {summary['peak_force'] / 1e3:.2f} kN")
show(image)
