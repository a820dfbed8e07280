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
# # Quickstart: a ball hits a wall, rendered live
#
# We build a small case from an inline TOML text, run it in chunks with `sim.solver.advance`, and after every
# chunk ray-cast a field of the particles on the device (`sph_warp.render`, after Lu et al., section 3.2): the
# particles' SPH sums are splatted onto a grid, the rays composite front to back through a transfer function,
# and only the finished image comes back to the notebook.
#
# With `ipywidgets` installed the frame comes with controls for the field, the colour range, the style (the
# body's surface, a translucent volume or a slice), the volume's opacity and the camera (camera and
# transfer-function changes only re-cast the rays); without it the frame is simply re-displayed. `SPH_WARP_NOTEBOOK_SMOKE=1` shrinks everything to a tiny size (CI runs every notebook so).

# %%
import os

import warp as wp

import sph_warp
from sph_warp.movie import FIELDS, VIEW_STYLES, FieldRenderer, FrameSettings, case_info, sim_fields
from sph_warp.render import SHADING, png_bytes, shading_mode
from sph_warp.simulation import default_device

wp.config.log_level = wp.LOG_WARNING
SMOKE = os.environ.get("SPH_WARP_NOTEBOOK_SMOKE") == "1"
device = default_device()
print("device:", device, "| smoke test:", SMOKE)

# %% [markdown]
# ## The case: an aluminium ball at 150 m/s against a rigid wall
#
# SI units throughout; `sph-warp keys` lists every key.

# %%
spacing = 1.0e-3 if SMOKE else (0.25e-3 if device.startswith("cuda") else 0.5e-3)  # m
end_time = 1.5e-6 if SMOKE else 3.0e-5  # s
CASE = f"""
[simulation]
dimension = 3
end_time = {end_time}
output_interval = {end_time / 4}

[materials.aluminium]
density = 2700.0
shear_modulus = 26.0e9
eos = {{ type = "linear", bulk_modulus = 68.0e9 }}
yield_stress = 0.3e9
hardening_modulus = 0.5e9

[[bodies]]
name = "ball"
material = "aluminium"
shape = {{ type = "sphere", center = [0.0, 0.0, 0.0052], radius = 5.0e-3 }}
spacing = {spacing}
velocity = [0.0, 0.0, -150.0]

[[walls]]
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
"""
case = sph_warp.parse_case(CASE, "ball.toml")
sim = sph_warp.Simulation(case, device=device)
sim.solver.initialize()
print(f"{sim.model.n} particles, h = {sim.model.h * 1e3:.2f} mm;", sim.pipeline.describe())

# %% [markdown]
# ## A view of the running simulation
#
# `FieldRenderer` keeps a grid around the bodies (fixed at the initial box grown by 30 %, so the picture does
# not shift) and a camera fitted to the ball. `update` splats the current particle values; `render` ray-casts
# and adds the colour bar and the time.

# %%
settings = FrameSettings(
    field="von_mises",
    resolution=24 if SMOKE else 128,
    width=96 if SMOKE else 512,
    height=72 if SMOKE else 384,
    bounds="fixed",
    margin=0.3,
)
view = FieldRenderer(settings, sim.model.dim, sim.model.h, case.simulation["kernel"], sim.state.x.numpy(),
                     case_info(case), device)
scratch = {}


def draw(resplat=True):
    """Splat the current state (resplat) or only re-cast the rays; returns the RGB frame."""
    if resplat:
        view.update(*sim_fields(sim, view.settings.field, scratch))
    return view.render(sim.time)


image = draw()
print("frame", image.shape)

# %% [markdown]
# ## Display, with controls when ipywidgets is there

# %%
try:
    from IPython import get_ipython
    from IPython.display import Image, display

    in_notebook = get_ipython() is not None
except ImportError:
    in_notebook = False
try:
    import ipywidgets as widgets
except ImportError:
    widgets = None

if in_notebook and widgets is not None:
    screen = widgets.Image(value=png_bytes(image, level=1), format="png")
    field = widgets.Dropdown(options=list(FIELDS), value=settings.field, description="field")
    auto = widgets.Checkbox(value=True, description="auto range")
    vmin = widgets.FloatText(value=view.tf.vmin, description="vmin")
    vmax = widgets.FloatText(value=view.tf.vmax, description="vmax")
    opacity = widgets.FloatLogSlider(value=1.0, base=10, min=-1.5, max=1.5, step=0.05, description="opacity x")
    az0, el0 = view.camera.angles
    azimuth = widgets.FloatSlider(value=az0, min=-180.0, max=180.0, step=1.0, description="azimuth")
    elevation = widgets.FloatSlider(value=el0, min=-89.0, max=89.0, step=1.0, description="elevation")
    shading = widgets.Dropdown(options=list(SHADING), value=shading_mode(settings.shading), description="shading")
    style = widgets.Dropdown(options=list(VIEW_STYLES), value=settings.style, description="style")

    def show(img):
        screen.value = png_bytes(img, level=1)  # fast zlib level: the frame rate is the ray caster's

    def on_field(change):
        view.set_field(change["new"])
        show(draw())
        vmin.value, vmax.value = view.tf.vmin, view.tf.vmax

    def on_view(change):
        view.settings.vrange = None if auto.value else (vmin.value, max(vmax.value, vmin.value))
        if view.settings.vrange is not None:
            view.tf.set_range(*view.settings.vrange)
        view.settings.style = style.value
        view.tf.extinction = opacity.value * view.renderer.default_extinction() if style.value == "volume" else None
        view.settings.shading = shading.value
        view.camera = view.camera.orbited(azimuth.value, elevation.value)
        show(draw(resplat=False))  # camera and transfer function: rays only

    field.observe(on_field, names="value")
    for w in (auto, vmin, vmax, opacity, azimuth, elevation, shading, style):
        w.observe(on_view, names="value")
    display(widgets.VBox([screen, widgets.HBox([field, auto, vmin, vmax]),
                          widgets.HBox([style, opacity, azimuth, elevation, shading])]))
elif in_notebook:
    handle = display(Image(data=png_bytes(image)), display_id=True)

    def show(img):
        handle.update(Image(data=png_bytes(img, level=1)))
else:

    def show(img):
        pass


# %% [markdown]
# ## Run in chunks, updating the view after each

# %%
chunks = 3 if SMOKE else 30
for c in range(1, chunks + 1):
    sim.solver.advance(end_time * c / chunks)
    image = draw()
    show(image)
print(f"t = {sim.time:.3e} s after {sim.solver.step} steps; von Mises range shown "
      f"[{view.tf.vmin:.3g}, {view.tf.vmax:.3g}] Pa")

# %% [markdown]
# ## A slice and an isosurface of the same grid
#
# The slice through the ball's centre plane y = 0 shows the field with its colour bar; the isosurface of the
# coverage sum V W = 1/2 is the ball's free surface (outward normals), ready for pyvista or an STL file.

# %%
slice_image = view.renderer.slice("y", 0.0, view.tf, background=settings.background)
surface = view.renderer.isosurface(0.5, field="coverage")
print(f"slice {slice_image.shape}; free surface: {len(surface.triangles)} triangles, "
      f"area {surface.area() * 1e6:.1f} mm^2, volume {surface.volume() * 1e9:.1f} mm^3")
if in_notebook:
    display(Image(data=png_bytes(slice_image)))
