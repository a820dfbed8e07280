"""Movies of a running simulation and stills of stored frames, through the device renderer (sph_warp.render).

    movie = MovieObserver("out/ball.mp4", field="von_mises", every=20)
    sim.run(out_dir="out", observers=[movie]); movie.close()
    image = render_result("out/ball.h5", frame=-1, field="von_mises")     # (h, w, 3) uint8 RGB

A frame: the field's particle values (device arrays of the solver: von Mises stress after
`solver.diagnostics()`, pressure, density, plastic strain, material id; volumes m/rho) are splatted onto a
grid around the bodies, ray-cast (a z = 0 slice in 2D), and annotated with a colour bar and the time. Only
the finished image leaves the device.

A stored frame renders to the same image as the live render of that step (bit for bit on the CPU; on CUDA
up to float atomics reordering, i.e. one uint8 level in rare pixels), provided both use the same settings:
the grid box follows the particles of the frame itself (or is fixed by frame 0), the camera depends on
frame 0 and the default colour ranges on the frame and the case, all of which the HDF5 file holds.
"""

import dataclasses
import json
import math
import os
import time as _time

import numpy as np
import warp as wp

from .errors import InputError
from .kernels.render import BIG
from .kernels.smoothing import KERNELS
from .render import (CHUNK, Camera, TransferFunction, VolumeRenderer, _splat_kernels, annotate, box_around,
                     check_grid_precision, shading_mode)

__all__ = ["FIELDS", "VIEW_STYLES", "FrameSettings", "FieldRenderer", "MovieObserver", "sim_fields", "render_result",
           "default_range", "case_info", "check_field", "body_selection", "impact_direction", "impact_view", "slice_plane", "SAMPLE"]

# name -> (unit, colour map)
FIELDS = {
    "von_mises": ("Pa", "viridis"),
    "pressure": ("Pa", "coolwarm"),
    "rho": ("kg/m^3", "viridis"),
    "plastic_strain": ("1", "inferno"),
    "material_id": ("1", "viridis"),
}


def check_field(field, where="--field"):
    """`field` if it is one of FIELDS, else InputError naming `where` (the option or argument)."""
    if field not in FIELDS:
        raise InputError(where, f"unknown field {field!r}; choose one of {', '.join(FIELDS)}")
    return field


@dataclasses.dataclass
class FrameSettings:
    """How frames look. All of it is plain data, so a live and a stored render can share it.

    field: one of FIELDS.
    resolution: grid nodes along the longest edge of the box, or None for two nodes per smoothing length on
        frame 0's box (an SPH field holds no detail finer than h, and the splat costs (h/dx)^3 per particle;
        clamped to 16..512).
    width, height: image [pixels] (the colour bar is appended on the right).
    camera: a Camera; or (azimuth [deg], elevation [deg], distance [m] or None), an orbit about the centre of
        frame 0's particle box (None: fitted to the particles); None is (30, 20, None).
    vrange: (vmin, vmax) in the field's units, or None for `default_range` of each frame.
    cmap, opacity, extinction: the transfer function (see TransferFunction; None: the field's defaults).
    shading ("cell", "central", "none" or a bool), step [voxels], termination: the ray caster (see
        VolumeRenderer.render).
    precision: the grid's sums, "f32" or "f16" (half the memory and the splat's and ray caster's memory
        traffic; values to a few 1e-3 of the range of the field's values, see VolumeRenderer).
    bounds: 'follow' (each frame's particle box grown by `margin` times its size plus 2h), 'fixed' (frame
        0's box, grown the same way) or ((x, y, z), (x, y, z)) [m].
    background: RGB in [0, 1]. colorbar, timestamp: annotations.
    style (3D): "surface" (default: the bodies' surfaces, opaque, coloured by the field, and the case's walls
        as checkerboards), "volume" (the field as a translucent volume through the bodies) or "slice" (the
        field on a plane through the bodies). 2D frames are always the plane itself.
    slice: the plane of the slice style, an axis "x" | "y" | "z" or (axis, position [m]); None: the axis
        closest to the camera's line of sight, through the centre of the grid box.
    walls: draw the case's walls (surface style).
    bodies: names of the bodies to draw (None: all), e.g. the water of a tank without its walls.

    Without a camera the view looks across the impact (see `impact_direction`): from the side, 15 degrees
    above the plane of the motion, with the motion running left to right, or from the front, 12 degrees up,
    for a body that moves vertically.
    """

    field: str = "von_mises"
    resolution: int = None
    width: int = 640
    height: int = 480
    camera: object = None
    vrange: tuple = None
    cmap: str = None
    opacity: object = None
    extinction: float = None
    shading: object = "cell"
    step: float = 0.5
    termination: float = 0.99
    precision: str = "f32"
    bounds: object = "follow"
    margin: float = 0.15
    background: tuple = (0.08, 0.08, 0.1)
    colorbar: bool = True
    timestamp: bool = True
    style: str = "surface"
    slice: object = None
    walls: bool = True
    bodies: tuple = None

    def __post_init__(self):
        check_field(self.field)
        if self.style not in VIEW_STYLES:
            raise ValueError(f"style must be one of {', '.join(VIEW_STYLES)}, got {self.style!r}")
        self.slice = slice_plane(self.slice)
        if self.bodies is not None:
            if isinstance(self.bodies, str):
                self.bodies = tuple(b.strip() for b in self.bodies.split(",") if b.strip())
            self.bodies = tuple(str(b) for b in self.bodies)
            if not self.bodies:
                raise ValueError("bodies must name at least one body (None draws them all)")
        self.shading = shading_mode(self.shading)
        if (self.resolution is not None and self.resolution < 2) or self.width < 1 or self.height < 1:
            raise ValueError("resolution must be >= 2 and the image at least 1 x 1 pixels")
        check_grid_precision(self.precision)

    def to_record(self):
        """The settings as plain JSON values (a Camera as its eye, target, up [m] and fov [deg], numpy values as
        numbers and lists); None when one does not go into strict JSON (a callable opacity, a NaN)."""
        def plain(o):
            if isinstance(o, Camera):
                return {"eye": o.eye.tolist(), "target": o.target.tolist(), "up": o.up.tolist(), "fov": o.fov}
            if isinstance(o, (np.ndarray, np.generic)):
                return o.tolist()
            raise TypeError(f"{type(o).__name__} is not JSON")

        try:
            return json.loads(json.dumps(dataclasses.asdict(self), default=plain, allow_nan=False))
        except (TypeError, ValueError):
            return None

    @classmethod
    def from_record(cls, record, where="view", key=None):
        """FrameSettings from `to_record`'s dict (tuples back from lists); InputError naming `where` (a file)
        and `key` for a record that does not make settings."""
        names = {f.name for f in dataclasses.fields(cls)}
        if not isinstance(record, dict) or not set(record) <= names:
            what = sorted(record) if isinstance(record, dict) else record
            raise InputError(where, f"is not a stored view (got {what!r})", key=key)

        def numbers(v, n, what):
            if not (isinstance(v, list) and len(v) == n and all(isinstance(a, (int, float)) for a in v)):
                raise ValueError(f"{what} must be {n} numbers, got {v!r}")
            return tuple(float(a) for a in v)

        kw = dict(record)
        kw.setdefault("style", "volume")  # views stored before the surface style drew volumes
        try:
            cam = kw.get("camera")
            if isinstance(cam, dict):
                kw["camera"] = Camera(numbers(cam["eye"], 3, "camera eye"), numbers(cam["target"], 3, "camera target"),
                                      numbers(cam["up"], 3, "camera up"), float(cam["fov"]))
            elif cam is not None:
                if not (isinstance(cam, list) and len(cam) in (2, 3)):
                    raise ValueError(f"camera must be a camera or (azimuth, elevation[, distance]), got {cam!r}")
                kw["camera"] = numbers(cam[:2], 2, "camera angles") + (
                    (None if len(cam) < 3 or cam[2] is None else numbers(cam[2:], 1, "camera distance")[0]),)
            if kw.get("vrange") is not None:
                kw["vrange"] = numbers(kw["vrange"], 2, "vrange")
                if not kw["vrange"][1] > kw["vrange"][0]:
                    raise ValueError(f"vrange needs vmin < vmax, got {kw['vrange']}")
            if "background" in kw:
                kw["background"] = numbers(kw["background"], 3, "background")
            if kw.get("bounds", "follow") not in ("follow", "fixed"):
                b = kw["bounds"]
                if not (isinstance(b, list) and len(b) == 2):
                    raise ValueError(f"bounds must be follow, fixed or two corners, got {b!r}")
                kw["bounds"] = (numbers(b[0], 3, "bounds corner"), numbers(b[1], 3, "bounds corner"))
            for name in ("step", "termination", "margin", "extinction"):
                if kw.get(name) is not None:
                    kw[name] = float(kw[name])
            s = cls(**kw)
            tf = TransferFunction("viridis", 0.0, 1.0, extinction=s.extinction)  # (what FieldRenderer builds)
            tf.set_colormap(s.cmap or FIELDS[s.field][1])
            tf.set_opacity(s.opacity)
            return s
        except (TypeError, ValueError, KeyError, IndexError, InputError) as e:
            raise InputError(where, f"is not a usable view ({getattr(e, 'message', e)})", key=key) from None


VIEW_STYLES = ("surface", "volume", "slice")
"""How a 3D frame is drawn (FrameSettings.style)."""


def slice_plane(plane):
    """(axis, position [m] or None) of a slice setting ("x", ("y", 0.01), "z,0.002"), None for None;
    ValueError otherwise."""
    if plane is None:
        return None
    if isinstance(plane, str):
        parts = plane.split(",")
        plane = (parts[0].strip(), float(parts[1])) if len(parts) == 2 else (parts[0].strip(), None)
    if isinstance(plane, (list, tuple)) and len(plane) == 2 and plane[0] in ("x", "y", "z"):
        pos = plane[1]
        if pos is not None and not (isinstance(pos, (int, float, np.floating)) and math.isfinite(float(pos))):
            raise ValueError(f"slice position must be a number [m], got {pos!r}")
        return (plane[0], None if pos is None else float(pos))
    raise ValueError(f"slice must be x, y or z, optionally with a position [m] (e.g. 'y,0.01'), got {plane!r}")


def _vec(v):
    try:
        a = [float(c) for c in v]
    except (TypeError, ValueError):
        return None
    return np.array((a + [0.0] * 3)[:3]) if len(a) in (2, 3) else None


def case_info(case=None, text=None):
    """What the default ranges and view need from a case, from a Case or from its TOML text (as stored in a
    result file; read without validation, so a case whose files moved still gives the same defaults):
    {'yields': yield stresses [Pa], 'n_materials': count, 'walls': [(point [m], unit normal)],
    'impact': unit direction of the impact or None (see impact_direction)}."""
    if case is not None:
        mats = list(case.materials.values())
        walls, bodies = case.walls, case.bodies
    elif text is not None:
        import tomllib

        try:
            doc = tomllib.loads(str(text))
        except tomllib.TOMLDecodeError:
            doc = {}
        mats = list(doc.get("materials", {}).values()) if isinstance(doc.get("materials"), dict) else []
        walls = doc.get("walls", []) if isinstance(doc.get("walls"), list) else []
        bodies = doc.get("bodies", []) if isinstance(doc.get("bodies"), list) else []
    else:
        return {"yields": [], "n_materials": None, "walls": [], "impact": None}
    yields = [float(m["yield_stress"]) for m in mats if isinstance(m, dict) and m.get("yield_stress")]
    wl = []
    for w in walls:
        p, n = (_vec(w.get("point")), _vec(w.get("normal"))) if isinstance(w, dict) else (None, None)
        if p is not None and n is not None and np.linalg.norm(n) > 0.0:
            wl.append((p, n / np.linalg.norm(n)))
    vel = [_vec(b.get("velocity", (0.0, 0.0, 0.0))) for b in bodies if isinstance(b, dict)]
    return {"yields": yields, "n_materials": len(mats) or None, "walls": wl,
            "impact": impact_direction([v for v in vel if v is not None], wl)}


def body_selection(bodies, body_id, body_names, where="--bodies"):
    """Indices of the particles of the named bodies (None for None: every particle); InputError naming `where`
    for a name the scene does not have."""
    if bodies is None:
        return None
    names = [str(n) for n in body_names]
    unknown = [b for b in bodies if b not in names]
    if unknown:
        raise InputError(where, f"no body {unknown[0]!r}; the bodies are {', '.join(names)}")
    ids = [names.index(b) for b in bodies]
    return np.flatnonzero(np.isin(np.asarray(body_id), ids)).astype(np.int32)


def impact_direction(velocities, walls):
    """Unit direction of a scene's impact: that of the fastest body's initial velocity [m/s], or against the
    first wall's normal when nothing moves (a moving wall); None for a scene at rest without walls."""
    fast = max(velocities, key=lambda v: float(np.linalg.norm(v)), default=None)
    if fast is not None and np.linalg.norm(fast) > 0.0:
        return fast / np.linalg.norm(fast)
    if walls:
        return -walls[0][1]
    return None


def impact_view(direction):
    """(azimuth, elevation) [deg] of the orbit camera (about z) that looks across `direction` (unit, or None
    for the default 30, 20): motion left to right seen from 15 degrees up; a vertical motion from the front
    (-y side), 12 degrees up."""
    if direction is None:
        return 30.0, 20.0
    u = np.asarray(direction, dtype=np.float64)
    horiz = np.array([u[0], u[1], 0.0])
    if np.linalg.norm(horiz) < 0.6 * np.linalg.norm(u):
        return -90.0, 12.0
    e = np.cross(horiz / np.linalg.norm(horiz), [0.0, 0.0, 1.0])  # eye side: the motion runs to the right
    return math.degrees(math.atan2(e[1], e[0])), 15.0


SAMPLE = 4096
"""Particles (a fixed stride through the arrays) whose values set the default colour ranges."""


def default_range(field, info, sample):
    """Default (vmin, vmax) of a field from `sample`, values of the frame's particles (see SAMPLE): von Mises
    0 to the largest yield stress of the case's materials (elastic: the 99th percentile), material ids 0 to
    the last id, pressure symmetric about 0 (99th percentile of |p|: a contact spike does not wash the rest
    out), plastic strain 0 to its 99th percentile, density its 1st to 99th percentiles. A range that
    collapses widens to the sample's extremes, a uniform field to a range about its value. `info` comes from
    `case_info`."""
    v = np.asarray(sample, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        v = np.zeros(1)
    info = info or {}
    if field == "material_id":
        n = info.get("n_materials") or int(v.max()) + 1
        return (0.0, float(max(n - 1, 1)))
    if field == "von_mises":
        yields = info.get("yields") or []
        lo, hi = (0.0, max(yields)) if yields else (0.0, float(np.percentile(v, 99.0)))
        if not hi > lo:
            hi = float(v.max())
    elif field == "pressure":
        a = float(np.percentile(np.abs(v), 99.0))
        a = a if a > 0.0 else float(np.abs(v).max())
        lo, hi = -a, a
    elif field == "plastic_strain":
        lo, hi = 0.0, float(np.percentile(v, 99.0))
        if not hi > lo:
            hi = float(v.max())
    else:
        lo, hi = float(np.percentile(v, 1.0)), float(np.percentile(v, 99.0))
        if not hi > lo:
            lo, hi = float(v.min()), float(v.max())
    lo, hi = lo + 0.0, hi + 0.0  # no negative zeros on the colour bar
    if not hi - lo > 1e-9 * max(abs(lo), abs(hi)):  # a uniform field: a range around its value
        half = max(0.1 * abs(hi), 1.0)
        if field in ("von_mises", "plastic_strain") and lo >= 0.0:
            lo, hi = lo, lo + 2.0 * half
        else:
            lo, hi = hi - half, hi + half
    return (lo, hi)


class FieldRenderer:
    """Renders frames of one field of particle data held in Warp arrays.

    Args:
        settings: FrameSettings. dim: 2 | 3. h: smoothing length [m]. kernel: smoothing kernel name.
        x0: positions of frame 0 (n, 3) [m] (host), which fix the camera (and the box when bounds='fixed').
        info: `case_info(...)` of the case (for the default ranges), or None. device: Warp device.

    `frame(...)` = `update(...)` (splat the particles) + `render(time)` (ray cast and annotate); between
    simulation updates `render` alone redraws after a change of camera or transfer function.
    Attributes `renderer` (VolumeRenderer), `tf` (TransferFunction) and `camera` (Camera) may be edited.
    """

    def __init__(self, settings, dim, h, kernel, x0, info=None, device=None, select=None):
        if kernel not in KERNELS:
            raise ValueError(f"unknown smoothing kernel {kernel!r}")
        # the particles drawn (indices, e.g. of some bodies: see body_selection), or None for all
        self.select = None
        if select is not None:
            select = np.asarray(select, dtype=np.int32)
            if select.size == 0:
                raise ValueError("the selection of particles to draw is empty")
            x0 = np.asarray(x0)[select]
            self.select = wp.array(select, dtype=wp.int32, device=device)
        self.settings = s = settings
        self.dim = int(dim)
        self.h = float(h)
        self.kernel = kernel
        self.info = info
        self.device = wp.get_device(device)
        lo0, hi0 = box_around(x0, self.h, s.margin, self.dim)
        if s.bounds in ("follow", "fixed"):
            box = (lo0, hi0)
        else:
            box = tuple(np.asarray(b, dtype=np.float64) for b in s.bounds)
        res = s.resolution
        if res is None:
            longest = float(np.max((hi0 - lo0)[: self.dim]))
            res = int(min(max(math.ceil(longest / (0.5 * self.h)) + 1, 16), 512))
        self.renderer = VolumeRenderer(box[0], box[1], res, self.device, self.dim, s.precision)
        self.tf = TransferFunction("viridis", 0.0, 1.0, extinction=s.extinction)
        self.set_field(s.field)
        self.camera = self._camera(s.camera, np.asarray(x0, dtype=np.float64))
        self.walls = [(np.array(p, dtype=np.float64), np.array(n, dtype=np.float64))
                      for p, n in ((self.info or {}).get("walls") or [])] if s.walls else []
        self.last_render_s = 0.0
        # what frame 0 fixed, for a stored view that renders as this one wherever it starts (MovieObserver)
        self.resolved = {"resolution": res, "bounds": box if s.bounds == "fixed" else s.bounds}

    def resolved_settings(self):
        """FrameSettings as this renderer draws: the camera, the resolution and a 'fixed' box that frame 0
        fixed made explicit (a render of another frame 0 then draws the same view)."""
        return dataclasses.replace(self.settings, camera=self.camera, **self.resolved)

    def set_field(self, field):
        """Switch the field: its colour map, default opacity and label (takes effect at the next update)."""
        s = self.settings
        s.field = check_field(field, "field")
        self.unit, cmap = FIELDS[field]
        self.label = f"{field} [{self.unit}]"
        if s.style != "volume" and cmap == "inferno" and not s.cmap:  # (its black end hides an opaque body)
            cmap = "viridis"
        self.tf.set_colormap(s.cmap or cmap)
        self.tf.set_opacity(s.opacity)
        self.tf.label = self.label

    def _camera(self, cam, x0):
        """The camera: given, or an orbit around the centre of frame 0's particle box that frames the
        particles' bounding sphere about that centre (grown by 2h, the reach of the rendered bodies)."""
        if isinstance(cam, Camera):
            return cam
        if cam is None:
            az, el = impact_view((self.info or {}).get("impact"))
            dist = None
        else:
            az, el, dist = (list(cam) + [None] * 3)[:3]
        lo, hi = x0.min(axis=0), x0.max(axis=0)
        radius = float(np.linalg.norm(x0 - 0.5 * (lo + hi), axis=1).max()) + 2.0 * self.h
        fit = Camera.fit(lo, hi, az, el, margin=1.1, radius=radius, aspect=self.settings.width / self.settings.height)
        return fit if dist is None else fit.orbited(distance=float(dist))

    def _reduce(self, kernel, arr, init):
        """Chunked min/max reduction on the device; returns the small result on the host."""
        out = wp.array(np.asarray(init, dtype=np.float32), dtype=wp.float32, device=self.device)
        n = arr.shape[0]
        wp.launch(kernel, dim=(n + CHUNK - 1) // CHUNK, inputs=[arr, n, CHUNK], outputs=[out], device=self.device)
        return out.numpy()

    def update(self, x, values, volume, wall_points=None):
        """Splat particle `values` at positions x [m] with volumes m/rho (Warp arrays on this device); moves
        the grid box ('follow') and sets the colour range (`settings.vrange` or `default_range`).
        wall_points: the walls' current plane points [m] (n_walls, 3) when they move."""
        s = self.settings
        if wall_points is not None and self.walls:
            self.walls = [(np.array(p, dtype=np.float64).reshape(-1)[:3], n)
                          for p, (_, n) in zip(np.asarray(wall_points, dtype=np.float64), self.walls)]
        real = getattr(x.dtype, "_wp_scalar_type_", x.dtype)
        k = _splat_kernels(self.kernel, self.dim, real, s.precision)
        r = self.renderer
        if values.dtype == wp.int32:
            cast = r.scratch_array("field_values", values.shape[0], real)
            wp.launch(k.cast_int, dim=values.shape[0], inputs=[values], outputs=[cast], device=self.device)
            values = cast
        if self.select is not None:
            m = self.select.shape[0]
            xs, fs, vs = (r.scratch_array("sel_x", m, k.vec3), r.scratch_array("sel_f", m, real),
                          r.scratch_array("sel_v", m, real))
            wp.launch(k.gather, dim=m, inputs=[self.select, x, values, volume], outputs=[xs, fs, vs],
                      device=self.device)
            x, values, volume = xs, fs, vs
        if s.bounds == "follow":
            b = self._reduce(k.bounding_box, x, [BIG] * 3 + [-BIG] * 3)
            lo, hi = box_around(np.array([b[0:3], b[3:6]], dtype=np.float64), self.h, s.margin, self.dim)
            r.set_bounds(lo, hi)
        if s.vrange is not None:
            vmin, vmax = s.vrange
        else:
            n = values.shape[0]
            stride = max(1, -(-n // SAMPLE))
            sample = wp.empty(-(-n // stride), dtype=wp.float32, device=self.device)
            wp.launch(k.strided_sample, dim=sample.shape[0], inputs=[values, stride], outputs=[sample],
                      device=self.device)
            vmin, vmax = default_range(s.field, self.info, sample.numpy())
        self.tf.set_range(vmin, max(vmax, vmin))
        r.splat(x, values, volume, self.h, self.kernel)

    def render(self, time=None):
        """Annotated RGB frame (height, width + colour bar, 3) uint8 of the grid as it stands, stamped with
        simulated time `time` [s]: ray cast in 3D, the z = 0 plane in 2D."""
        s = self.settings
        r = self.renderer
        if self.dim == 3 and s.style == "slice":
            axis, pos = s.slice or (self.slice_axis(), None)
            img = r.slice_device(axis, pos, self.tf, s.width, s.height, background=s.background, sharp=True).numpy()
        elif self.dim == 3:
            img = r.render(self.camera, self.tf, s.width, s.height, shading=s.shading, step=s.step,
                           termination=s.termination, background=s.background, style=s.style,
                           walls=self.walls).numpy()
        else:
            img = r.slice_device("z", 0.0, self.tf, s.width, s.height, background=s.background).numpy()
        return annotate(img, self.tf if s.colorbar else None, time if s.timestamp else None, self.label,
                        s.background)

    def slice_axis(self):
        """The axis ("x", "y" or "z") closest to the camera's line of sight: the slice style's default plane."""
        fwd = self.camera.basis()[0]
        return "xyz"[int(np.argmax(np.abs(fwd)))]

    def frame(self, x, values, volume, time=None, wall_points=None):
        """update(x, values, volume, wall_points) then render(time); `last_render_s` records its wall time [s]."""
        t0 = _time.perf_counter()
        self.update(x, values, volume, wall_points)
        out = self.render(time)
        self.last_render_s = _time.perf_counter() - t0
        return out


def sim_fields(sim, field, scratch=None):
    """(x, values, volume) Warp arrays of a running Simulation for `field` (no host copies). `scratch`: a dict
    in which the volume array m/rho is kept between calls."""
    check_field(field, "field")
    st, model, solver = sim.state, sim.model, sim.solver
    if field == "von_mises":
        solver.diagnostics()  # fills solver.von_mises from the deviatoric stress
    values = {"von_mises": solver.von_mises, "pressure": st.p, "rho": st.rho, "plastic_strain": st.eps_p,
              "material_id": model.material_id}[field]
    scratch = {} if scratch is None else scratch
    vol = scratch.get("volume")
    if vol is None or vol.shape[0] != model.n:
        vol = wp.empty(model.n, dtype=model.real, device=sim.device)
        scratch["volume"] = vol
    k = _splat_kernels(sim.case.simulation["kernel"], model.dim, model.real)
    wp.launch(k.particle_volume, dim=model.n, inputs=[model.mass, st.rho], outputs=[vol], device=sim.device)
    return st.x, values, vol


class MovieObserver:
    """Simulation observer (Simulation.run(observers=[...])) that renders `field` every `every` steps and
    appends the frames to an mp4 (cv2.VideoWriter, mp4v) at `fps` frames per second.

    Keyword arguments are FrameSettings fields. `keep_frames` keeps every RGB frame in `images` (tests,
    notebooks); `steps` and `times` [s] list the rendered steps. Call `close()` (or use `with`) to finish
    the file. `render_seconds` accumulates the wall time of rendering (splat, ray cast, copy, annotation).
    """

    def __init__(self, path, field="von_mises", every=20, fps=24.0, keep_frames=False, **settings):
        try:
            import cv2  # noqa: F401
        except ImportError:
            raise InputError(path, "writing a movie needs opencv-python-headless (pip install opencv-python-headless)",
                             key="--movie") from None
        if int(every) < 1:
            raise InputError("--every", f"must be >= 1 step, got {every}")
        self.path = str(path)
        self.every_steps = int(every)
        self.fps = float(fps)
        self.settings = FrameSettings(field=check_field(field), **settings)
        self.keep_frames = keep_frames
        self.images = []
        self.steps = []
        self.times = []
        self.render_seconds = 0.0
        self.frame_size = None
        self._writer = None
        self._renderer = None
        self._scratch = {}
        self._t_first = self._t_last = None

    def _setup(self, sim):
        select = body_selection(self.settings.bodies, sim.model.body_id.numpy(), sim.model.body_names)
        self._renderer = FieldRenderer(self.settings, sim.model.dim, sim.model.h, sim.case.simulation["kernel"],
                                       sim.state.x.numpy(), case_info(sim.case), sim.device, select)

    def __call__(self, sim):
        import cv2

        if self._renderer is None:
            self._setup(sim)
        t0 = _time.perf_counter()
        if self._t_first is None:
            self._t_first = t0
        x, values, vol = sim_fields(sim, self.settings.field, self._scratch)
        walls = sim.solver.wall_p.numpy()[: sim.model.n_walls] if sim.model.n_walls else None
        rgb = self._renderer.frame(x, values, vol, sim.time, walls)
        if self._writer is None:
            h, w = rgb.shape[:2]
            self.frame_size = (w, h)
            os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
            self._writer = cv2.VideoWriter(self.path, cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self._writer.isOpened():
                raise InputError(self.path, "cannot open the movie file for writing", key="--movie")
        w, h = self.frame_size
        if rgb.shape[:2] != (h, w):  # a writer drops frames of another size: pad or crop to the first one's
            fitted = np.zeros((h, w, 3), np.uint8)
            fitted[: min(h, rgb.shape[0]), : min(w, rgb.shape[1])] = rgb[:h, :w]
            rgb = fitted
        self._writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        self._t_last = _time.perf_counter()
        self.render_seconds += self._t_last - t0
        self.steps.append(sim.solver.step)
        self.times.append(sim.time)
        if self.keep_frames:
            self.images.append(rgb)

    @property
    def view(self):
        """The FieldRenderer (grid, transfer function, camera) once the first frame is rendered, else None."""
        return self._renderer

    @property
    def frames(self):
        """Number of frames written."""
        return len(self.steps)

    def view_record(self):
        """(name, settings) that Simulation.run stores in the result file's `views` attribute, so that
        `render_result(..., view=name)` and `sph-warp render --view` render its frames as this movie does:
        the movie's file name and the settings as drawn (after the first frame the camera, the resolution and
        a 'fixed' box that it fixed; FrameSettings.to_record(), None when not storable)."""
        s = self.settings if self._renderer is None else self._renderer.resolved_settings()
        return os.path.basename(self.path), s.to_record()

    def close(self):
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def cost(self):
        """(seconds per frame, seconds per simulation step between frames, fraction of the wall time spent
        rendering) measured over the frames so far (the step time is nan before two frames)."""
        per_frame = self.render_seconds / max(self.frames, 1)
        per_step = math.nan
        share = math.nan
        if self.frames >= 2 and self.steps[-1] > self.steps[0]:
            elapsed = self._t_last - self._t_first  # from the first frame's start to the last one's end
            per_step = max(elapsed - self.render_seconds, 0.0) / (self.steps[-1] - self.steps[0])
            share = self.render_seconds / elapsed if elapsed > 0.0 else math.nan
        return per_frame, per_step, share

    def summary(self):
        """One line: frames written, the rendering cost per frame and relative to the simulation steps."""
        per_frame, per_step, share = self.cost()
        text = f"movie {self.path}: {self.frames} frames, {per_frame * 1e3:.1f} ms per frame"
        if math.isfinite(per_step) and per_step > 0.0:
            text += (f" = {per_frame / per_step:.1f} steps ({per_step * 1e3:.2f} ms each); rendering every "
                     f"{self.every_steps} steps took {100.0 * share:.0f} % of the run")
        return text


def stored_views(attrs, path):
    """{movie name: settings record} of a result file's `views` attribute ({} when it has none)."""
    text = attrs.get("views")
    if text is None:
        return {}
    try:
        views = json.loads(text.decode() if isinstance(text, bytes) else str(text))
    except ValueError:
        views = None
    if not isinstance(views, dict):
        raise InputError(path, "its views attribute is not a JSON object of stored views", key="views")
    return views


def render_result(h5_path, frame=-1, field=None, device=None, view=None, **settings):
    """Render stored frame `frame` (index into /frames; negative counts from the end) of a result file as
    the live MovieObserver with the same settings renders that step: (h, w, 3) uint8 RGB.

    field: the field to render (None: the view's, else von_mises). view: None renders with `settings` (keyword
    arguments, FrameSettings fields) over the defaults; a movie's file name takes the settings that
    Simulation.run stored for that MovieObserver (the result's `views` attribute), `settings` overriding
    them; True takes the only stored view. Raises InputError for an unreadable file, a missing frame or view,
    or an unknown or absent field."""
    from .output import open_result

    path = str(h5_path)
    with open_result(path) as f:
        frames = sorted(f["frames"])
        attrs = dict(f.attrs)
        if view is not None:
            views = stored_views(attrs, path)
            names = ", ".join(sorted(views))
            if not views:
                raise InputError(path, "has no stored views (its run made no movie, or an older sph-warp wrote it)",
                                 key="views")
            if view is not True and view not in views:
                view = os.path.basename(str(view))  # a movie's path names it too
            if view is True:
                if len(views) != 1:
                    raise InputError(path, f"holds {len(views)} stored views ({names}); name one", key="views")
                view = next(iter(views))
            if view not in views:
                raise InputError(path, f"has no stored view {view!r} (stored: {names})", key=f"views/{view}")
            base = dataclasses.asdict(FrameSettings.from_record(views[view], path, f"views/{view}"))
            stored_field = base.pop("field")
            field = field or stored_field
            settings = {**base, **settings}
        field = check_field(field or "von_mises")
        s = FrameSettings(field=field, **settings)
        if not frames:
            raise InputError(path, "the file holds no frames", key="frames")
        idx = int(frame) + (len(frames) if int(frame) < 0 else 0)
        name = f"{idx:06d}"
        if not 0 <= idx < len(frames) or name not in f["frames"]:
            raise InputError(path, f"no frame {frame}; the file holds frames 0..{len(frames) - 1}",
                             key=f"frames/{int(frame):06d}" if int(frame) >= 0 else "frames")
        try:
            dim = int(attrs["dimension"])
            h = float(attrs["smoothing_length"])
            kernel = str(attrs["kernel"])
            mass = f["particles/mass"][:]
            g = f["frames"][name]
            missing = [k for k in ("x", "rho", field) if k not in g]
            if missing:
                raise InputError(path, f"frame {idx} has no dataset {missing[0]!r}",
                                 key=f"frames/{name}/{missing[0]}")
            x = g["x"][:]
            rho = g["rho"][:]
            values = g[field][:]
            t = float(g.attrs.get("time", 0.0))
            x0 = f["frames"][frames[0]]["x"][:]
            wall_points = None
            if "walls/motion" in f and len(f["walls/motion"]):  # moving walls: their points at the frame's time
                m = f["walls/motion"][:]
                row = m[min(int(np.searchsorted(m[:, 0], t * (1.0 + 1e-12), side="right")) - 1, len(m) - 1)]
                wall_points = row[1:].reshape(-1, 6)[:, :3] if t >= m[0, 0] else None
        except (KeyError, OSError) as e:
            raise InputError(path, f"cannot read frame {idx} ({e}); keep the index and its frames folder together",
                             key=f"frames/{name}") from None
        names = f["particles"].attrs.get("material_names") if "particles" in f else None
        select = None
        if s.bodies is not None:
            if "particles" not in f or "body_id" not in f["particles"]:
                raise InputError(path, "the file records no bodies (an older sph-warp wrote it)", key="particles/body_id")
            select = body_selection(s.bodies, f["particles/body_id"][:], f["particles"].attrs["body_names"])
    info = case_info(text=attrs.get("case"))
    if names is not None and len(names):
        info["n_materials"] = len(names)
    device = wp.get_device(device)
    real = wp.float64 if x.dtype == np.float64 else wp.float32
    vec3 = wp.types.vector(3, dtype=real)
    npr = np.float64 if real == wp.float64 else np.float32
    xa = wp.array(x.astype(npr), dtype=vec3, device=device)
    if values.dtype.kind in "iu":
        va = wp.array(values.astype(np.int32), dtype=wp.int32, device=device)
    else:
        va = wp.array(values.astype(npr), dtype=real, device=device)
    k = _splat_kernels(kernel, dim, real)
    vol = wp.empty(len(x), dtype=real, device=device)
    wp.launch(k.particle_volume, dim=len(x), inputs=[wp.array(mass.astype(npr), dtype=real, device=device),
                                                     wp.array(rho.astype(npr), dtype=real, device=device)],
              outputs=[vol], device=device)
    fr = FieldRenderer(s, dim, h, kernel, x0, info, device, select)
    return fr.frame(xa, va, vol, t, wall_points)
