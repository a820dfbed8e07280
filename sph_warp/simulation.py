"""The Python driver: builds model, state and solver from a case, steps time, writes results.

    sim = Simulation(load_case("cases/quickstart.toml"), device="cpu")
    result = sim.run(out_dir="out")      # writes out/quickstart.h5, out/quickstart.frames/, out/quickstart.xdmf

The driver advances the solver from event to event (energy rows, frames, checkpoints); between events the
time step is chosen on the device. Observers (renderers, probes) are called every `every_steps` steps with the
simulation as argument. SIGINT (Ctrl-C) stops at the next synchronisation point after writing a checkpoint.
"""

import json
import math
import os
import signal
import threading
import time
import tomllib
import warnings

import numpy as np
import warp as wp

from .checkpoint import read_checkpoint, write_checkpoint
from .errors import InputError, UnstableError
from .model import build_model
from .neighbours import device_free_bytes
from .output import ResultWriter
from .pipeline import Pipeline
from .kernels import materials as KM
from .progress import Progress
from .devices import default_device  # noqa: F401 (re-exported: sph_warp.simulation.default_device)
from .solver import TRIP, Solver, SolverSettings

__all__ = ["Simulation", "RunResult", "Interrupted", "EnergyWatch", "default_device", "advice_for"]


def advice_for(info):
    """One line on what to change when the watchdog trips."""
    code = info["code"]
    if code in (1, 2):
        return "lower simulation.cfl (e.g. halve it) or raise artificial_viscosity.alpha/beta"
    if code == 3:
        return ("the material was compressed or stretched beyond simulation.density_ratio_range: lower the CFL, "
                "raise artificial viscosity, or widen the range if the deformation is physical")
    if code == 4:
        return "a particle escaped: enlarge simulation.domain, or check walls and velocities"
    if code == 5:
        return "the time step collapsed: look for a particle pair that came too close (raise viscosity, lower CFL)"
    if code == 6:
        return ("energy appeared that no boundary put in: a term that is not energy-stable (gradient_correction or "
                "[artificial_stress] on an updated_lagrangian body in tension: use formulation = \"total_lagrangian\" "
                "for elastic solids), or a step too large (lower simulation.cfl); raise "
                "simulation.energy_growth_limit only if the growth is physical")
    if code == 7:
        return ("the particles crowded together faster than the neighbour list could grow between two steps: set "
                "simulation.neighbours = \"grid\" (no list to fill), and look for a collapse (density ratio)")
    return "see the diagnosis in the HDF5 file"


def _physics(text):
    """A case's content without the keys that only say how long and how often to write."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return text
    for k in ("end_time", "output_interval", "energy_interval", "name"):
        d.get("simulation", {}).pop(k, None)
    return d


class EnergyWatch:
    """The energy watchdog: the total energy may not exceed its value at the start of the run plus the work done on
    the bodies since then (clamps, pistons, driven walls) by more than `limit` times the energy in play: the largest
    of the mechanical energy without the gravity potential seen so far, the magnitude of that work, and a floor of
    1e-9 sum m c^2 (so that round-off in a body at rest never trips it)."""

    ACTIVE = ("kinetic", "internal", "plastic_work", "viscous_dissipation", "contact", "hourglass", "friction_work",
              "damping_work", "wall_kinetic")

    def __init__(self, limit, diag, floor):
        self.limit = limit
        self.start = diag["total"] - diag["external_work"]
        self.work0 = diag["external_work"]
        self.scale = max(floor, self._active(diag))

    def _active(self, diag):
        return abs(sum(diag[k] for k in self.ACTIVE))

    def check(self, diag):
        """None, or (growth [J], scale [J]) when the energy grew past the limit."""
        self.scale = max(self.scale, self._active(diag), abs(diag["external_work"] - self.work0))
        growth = diag["total"] - diag["external_work"] - self.start
        if growth > self.limit * self.scale:
            return growth, self.scale
        return None


class Interrupted(Exception):
    """The run was stopped by SIGINT after writing a checkpoint (`checkpoint` is its path)."""

    def __init__(self, checkpoint, time_s):
        self.checkpoint = checkpoint
        self.time = time_s
        super().__init__(f"interrupted at t = {time_s:.6e} s; checkpoint written to {checkpoint}")


class RunResult:
    def __init__(self, path, status, steps, wall_time, frames, checkpoint=None, energy=None):
        self.path = path
        # (total - external work at the start of this run [J], the same at its end [J]) (per metre in 2D)
        self.energy = energy
        self.status = status
        self.steps = steps
        self.wall_time = wall_time
        self.frames = frames
        self.checkpoint = checkpoint

    def __repr__(self):
        return (f"RunResult({self.path!r}, status={self.status!r}, steps={self.steps}, frames={self.frames}, "
                f"wall={self.wall_time:.2f}s)")


class Simulation:
    """One run of a case on one device.

    Args:
        case: a validated Case (sph_warp.load_case).
        device: 'cpu', 'cuda:0', ... (default: a GPU if present).
        precision: 'f32' | 'f64' to override the case's precision.
        end_time: override of simulation.end_time [s].
        use_graph: CUDA graph capture of the stepping loop (default: on for CUDA).
        keep_last_good: keep a device copy of the output fields at every energy time, so that a blow-up can
            still write the last good state as a frame (costs memory for 7 fields per particle).
    """

    def __init__(self, case, device=None, precision=None, end_time=None, use_graph=None, keep_last_good=True):
        self.case = case.override(end_time=end_time, precision=precision)
        self.device = device or default_device()
        self.pipeline = Pipeline.from_case(self.case, free_bytes=device_free_bytes(self.device))
        self.model, self.state = build_model(self.case, self.device, self.pipeline.precision)
        self.solver = Solver(self.model, self.state, self.pipeline, SolverSettings(self.case), use_graph=use_graph)
        self.keep_last_good = keep_last_good
        self._good = None
        self._stop = False
        self._setup_probes()

    # ------------------------------------------------------------------ probes
    PROBE_COLUMNS = ("time", "pressure_mean", "pressure_min", "pressure_max", "von_mises_mean", "von_mises_max")

    def _setup_probes(self):
        offsets = np.cumsum([0] + [len(b["points"]) for b in self.case.bodies])
        self.probes = []
        for pr in self.case.probes:
            ids = np.concatenate([np.nonzero(m)[0] + offsets[k] for k, m in enumerate(pr["_select"])]).astype(np.int32)
            self.probes.append((pr["name"], wp.array(self.model.stored(ids).astype(np.int32), dtype=wp.int32,
                                                     device=self.device)))
        self._probe_out = wp.zeros(max(5 * len(self.probes), 1), dtype=wp.float64, device=self.device)

    def probe_values(self):
        """{probe name: (time, pressure mean, min, max [Pa], von Mises mean, max [Pa])} at the current time;
        call after solver.diagnostics() (which computes the von Mises stress)."""
        if not self.probes:
            return {}
        init = np.tile(np.array([0.0, 1e300, -1e300, 0.0, -1e300]), len(self.probes))
        self._probe_out.assign(init)
        for k, (_, ids) in enumerate(self.probes):
            n = ids.shape[0]
            wp.launch(self.solver.k.probe_reduce, dim=(n + 255) // 256,
                      inputs=[ids, self.state.p, self.solver.von_mises, 256, 5 * k, self._probe_out], device=self.device)
        out = self._probe_out.numpy()
        t = self.solver.time
        res = {}
        for k, (name, ids) in enumerate(self.probes):
            n = ids.shape[0]
            v = out[5 * k: 5 * k + 5]
            res[name] = (t, v[0] / n, v[1], v[2], v[3] / n, v[4])
        return res

    @property
    def time(self):
        return self.solver.time

    # ------------------------------------------------------------------ fields
    def frame_fields(self, diag_done=False):
        """Host copies of the output fields at the current time (runs diagnostics for v and von Mises), in the
        input order; arrays of their own (on a CPU device too), so that a writer may keep them while the run goes
        on."""
        if not diag_done:
            self.solver.diagnostics()
        m = self.model
        own = m.order is None and wp.get_device(self.device).is_cpu  # .numpy() is then a view of the state
        return {k: m.to_input(a.numpy().copy() if own else a.numpy()) for k, a in self._device_fields().items()}

    def stage_frame(self, diag_done=False):
        """The output fields at the current time for the writer without waiting for them: on a GPU a StagedFrame
        (sph_warp.output.FrameStager: gathered into the input order on the device, copied to pinned host memory
        on a stream of its own while the next steps run); on a CPU the host copies of frame_fields."""
        if wp.get_device(self.device).is_cpu:
            return self.frame_fields(diag_done)
        if not diag_done:
            self.solver.diagnostics()
        if getattr(self, "_stager", None) is None:
            from .output import FrameStager

            self._stager = FrameStager(self.model, self.device)
        return self._stager.stage(self._device_fields())

    def _device_fields(self):
        st = self.state
        out = {
            "x": st.x,
            "v": self.solver.v_sync,
            "rho": st.rho,
            "pressure": st.p,
            "von_mises": self.solver.von_mises,
            "plastic_strain": st.eps_p,
            "internal_energy": st.e,
            "material_id": self.model.material_id,
        }
        if self.solver.pipeline.failure:
            out["damage"] = st.damage
        return out

    def _keep_good(self):
        """Device copy of the output fields after a healthy diagnostics pass."""
        if not self.keep_last_good:
            return
        src = self._device_fields()
        if self._good is None:
            self._good = {k: wp.empty_like(a) for k, a in src.items() if k != "material_id"}
        for k, a in self._good.items():
            wp.copy(a, src[k])
        self._good_time = self.solver.time
        self._good_step = self.solver.step

    # ------------------------------------------------------------------ schedule
    def schedule(self, checkpoint_every=None, after=0.0):
        """Sorted (time [s], is_frame, is_checkpoint) events after `after` up to end_time.

        Event times are exactly k * interval; events of different streams closer than 1e-9 end_time merge."""
        sim = self.case.simulation
        end = sim["end_time"]
        tol = 1.0e-9 * end
        raw = []
        streams = [(sim["energy_interval"], 0), (sim["output_interval"], 1)]
        if checkpoint_every:
            streams.append((checkpoint_every, 2))
        for interval, kind in streams:
            k = 1
            while k * interval <= end + tol:
                raw.append((k * interval, kind))
                k += 1
        raw.append((end, 1))
        events = []
        for t, kind in sorted(raw):
            if events and t - events[-1][0] <= tol:
                events[-1][1].add(kind)
            else:
                events.append((min(t, end), {kind}))
        out = [(t, 1 in kinds, 2 in kinds) for t, kinds in events]
        return [e for e in out if e[0] > after + tol]

    # ------------------------------------------------------------------ running
    @staticmethod
    def _store_views(writer, observers):
        """The result's `views` attribute: how each movie of this run (an observer with `view_record`, called
        once) draws, by file name, added to those of the run a restart continues."""
        try:
            views = json.loads(writer.attrs.get("views", "{}"))
        except ValueError:
            views = None
        if not isinstance(views, dict):
            warnings.warn(f"{writer.path}: the stored views of the run continued here are unreadable; replaced")
            views = {}
        seen = set()
        for o in observers:
            if not hasattr(o, "view_record"):
                continue
            name, record = o.view_record()
            if name in seen:
                warnings.warn(f"two movies are named {name}: the result stores the view of the last one")
            seen.add(name)
            if record is None:
                warnings.warn(f"the view of movie {name} does not go into JSON; `render --view` will not find it")
                views.pop(name, None)
            else:
                views[name] = record
        if views:
            writer.attrs["views"] = json.dumps(views)

    def run(self, out_dir=".", quiet=False, observers=(), checkpoint_every=None, restart=None, background_frames=True):
        """Run to end_time writing `<out_dir>/<case>.h5` (+ frames folder and XDMF).

        checkpoint_every: time between checkpoints [s] (written to `<out_dir>/<case>.checkpoint.h5`).
        restart: path of a checkpoint to continue from; the existing result in out_dir is continued.
        background_frames: write frame files in the result writer's worker thread while the steps go on.
        Returns RunResult. Raises UnstableError on a watchdog trip, Interrupted on SIGINT."""
        os.makedirs(out_dir, exist_ok=True)
        path = os.path.join(out_dir, f"{self.case.name}.h5")
        ckpt_path = os.path.join(out_dir, f"{self.case.name}.checkpoint.h5")
        solver = self.solver
        t_start = 0.0
        ck_attrs = None
        if restart is not None:
            arrays, ck_attrs = read_checkpoint(restart, self)
            if _physics(ck_attrs.get("case", "")) != _physics(self.case.text):
                warnings.warn(f"{self.case.path}: its physics differs from the case stored in {restart}; "
                              "continuing with the new settings")
            t_start = float(ck_attrs["time"])
            if t_start >= self.case.simulation["end_time"]:
                raise InputError(restart, f"was written at t = {t_start:.6e} s, at or after end_time = "
                                          f"{self.case.simulation['end_time']:.6e} s: nothing to continue",
                                 key="simulation.end_time")
            solver.restore_arrays(arrays)
            if checkpoint_every is None and ck_attrs.get("checkpoint_every", 0.0) > 0.0:
                checkpoint_every = float(ck_attrs["checkpoint_every"])
        writer = ResultWriter(path, self.case, self.model, self.device, attrs={"pipeline": self.pipeline.describe()},
                              resume_time=t_start if restart is not None else None,
                              probes={name: ids.shape[0] for name, ids in self.probes}, background=background_frames)
        if ck_attrs is not None and "impulse" in ck_attrs:
            writer.set_impulse_reference(ck_attrs["impulse_time"], ck_attrs["impulse"])
        progress = Progress(self.case.simulation["end_time"], enabled=not quiet)
        t_wall = time.perf_counter()
        status = "running"
        old_handler = self._install_sigint()
        try:
            if restart is None:
                solver.initialize()
                diag = solver.diagnostics()
                writer.append_energy(diag, solver.step)
                writer.append_probes(self.probe_values())
                writer.write_frame(0.0, 0, self.stage_frame(diag_done=True))
                self._keep_good()
            else:
                diag = solver.diagnostics()
                self._keep_good()
            e_start = e_end = diag["total"] - diag["external_work"]
            masses = self.model.mass.numpy().astype(np.float64)
            c_ref = self.model.materials.numpy()[self.model.material_id.numpy(), KM.C_REF].astype(np.float64)
            watch = EnergyWatch(self.case.simulation["energy_growth_limit"], diag, 1.0e-9 * float(np.sum(masses * c_ref**2)))
            for obs in observers:
                obs(self)
            self._store_views(writer, observers)
            steps_per_call = 64
            next_obs = {id(o): solver.step + o.every_steps if getattr(o, "every_steps", None) else None for o in observers}
            for t_event, is_frame, is_ckpt in self.schedule(checkpoint_every, after=t_start):
                while solver.time < t_event:
                    limit = steps_per_call
                    for o in observers:
                        due = next_obs[id(o)]
                        if due is not None:
                            limit = min(limit, max(1, due - solver.step))
                    t0 = time.perf_counter()
                    taken = solver.advance(t_event, max_steps=limit)
                    elapsed = time.perf_counter() - t0
                    # grow the calls until each takes ~0.25 s: progress stays live, host syncs stay rare
                    if taken >= limit and elapsed < 0.25:
                        steps_per_call = min(2 * steps_per_call, 100_000)
                    trip = solver.trip()
                    if trip is not None:
                        raise self._unstable(writer, trip)
                    for o in observers:
                        due = next_obs[id(o)]
                        if due is not None and solver.step >= due:
                            o(self)
                            next_obs[id(o)] = solver.step + o.every_steps
                    progress.update(solver.time, solver.step)
                    if self._stop:
                        raise self._interrupt(writer, ckpt_path, checkpoint_every)
                    if taken == 0:
                        break
                solver.maintain()
                diag = solver.diagnostics()
                diag["dt"] = solver.dt
                if not all(math.isfinite(diag[k]) for k in ("kinetic", "internal", "total")):
                    raise self._unstable(writer, {"code": 1, "reason": "non-finite energy", "particle": -1,
                                                  "step": solver.step, "time": solver.time})
                writer.append_energy(diag, solver.step)
                e_end = diag["total"] - diag["external_work"]
                grown = watch.check(diag)
                if grown is not None:
                    fast = solver.fastest_particles()
                    raise self._unstable(writer, solver.model_ids({
                        "code": TRIP.ENERGY_GROWTH, "reason": TRIP.NAMES[TRIP.ENERGY_GROWTH], "particle": fast[0],
                        "particles": fast, **solver.particle_report(fast[0], fast),
                        "step": solver.step, "time": solver.time, "field": "energy", "value": grown[0] / grown[1],
                        "growth": grown[0], "energy_scale": grown[1], "limit": watch.limit,
                        "detail": f"the total energy exceeds its start plus the work done on the bodies by "
                                  f"{grown[0]:.4g} J, {grown[0] / grown[1]:.1%} of the {grown[1]:.4g} J in play "
                                  f"(simulation.energy_growth_limit = {watch.limit:g})"}))
                writer.append_probes(self.probe_values())
                if is_frame:
                    writer.write_frame(solver.time, solver.step, self.stage_frame(diag_done=True))
                if is_ckpt:
                    writer.flush()  # first the rows up to now, then the checkpoint that a restart continues from
                    write_checkpoint(ckpt_path, self, checkpoint_every, (writer._last_time, writer._last_impulse))
                self._keep_good()
            status = "done"
        except UnstableError:
            status = "unstable"
            raise
        except (Interrupted, KeyboardInterrupt):
            status = "interrupted"
            raise
        finally:
            self._restore_sigint(old_handler)
            progress.update(solver.time, solver.step, force=True)
            progress.close()
            writer.close(status)
        wall = time.perf_counter() - t_wall
        return RunResult(path, status, solver.step, wall, len(writer.frames),
                         checkpoint=ckpt_path if checkpoint_every else None, energy=(e_start, e_end))

    # ------------------------------------------------------------------ signals and failures
    def _install_sigint(self):
        self._stop = False
        if threading.current_thread() is not threading.main_thread():
            return None

        def handler(signum, frame):
            if self._stop:  # a second Ctrl-C: stop right now
                raise KeyboardInterrupt
            self._stop = True

        return signal.signal(signal.SIGINT, handler)

    @staticmethod
    def _restore_sigint(old):
        if old is not None:
            signal.signal(signal.SIGINT, old)

    def _interrupt(self, writer, ckpt_path, checkpoint_every):
        writer.wait_frames(raise_errors=False)  # a frame that failed must not cost the checkpoint (frame_error says it)
        writer.flush()
        write_checkpoint(ckpt_path, self, checkpoint_every, (writer._last_time, writer._last_impulse))
        return Interrupted(ckpt_path, self.solver.time)

    def _unstable(self, writer, trip):
        advice = advice_for(trip)
        trip = dict(trip, advice=advice)
        where = f" at particle {trip['particle']}" if trip.get("particle", -1) >= 0 else ""
        vals = trip.get("values")
        detail = ""
        if vals:
            detail = (f" ({vals['body']}/{vals['material']}: rho = {vals['rho']:.4g} kg/m^3 (rho0 {vals['rho0']:.4g}), "
                      f"p = {vals['p']:.4g} Pa, x = {np.round(vals['x'], 6).tolist()} m)")
        if trip.get("failures", 0) > 1:
            detail += f"; {trip['failures']} failures in that step"
        if trip.get("detail"):
            detail += f": {trip['detail']}"
        if self._good is not None:
            good = {k: self.model.to_input(a.numpy().copy()) for k, a in self._good.items()}
            good["material_id"] = self.model.to_input(self.model.material_id.numpy())
            writer.wait_frames(raise_errors=False)  # (a failed frame is in frame_error; the diagnosis comes first)
            last_t = writer.frames[-1][1] if writer.frames else -1.0
            if self._good_time > last_t:
                writer.write_frame(self._good_time, self._good_step, good, last_good=True)
            trip["last_good_time"] = self._good_time
        try:
            fields = self.frame_fields()
        except Exception:  # the state may be beyond saving; the diagnosis attributes still go in
            fields = None
        writer.write_diagnosis(trip, fields)
        trip["result"] = writer.path  # for the caller (UnstableError.diagnosis), not stored in the file
        msg = (f"simulation became unstable: {trip['reason']}{where} at step {trip['step']}, t = {trip['time']:.6e} s"
               f"{detail}. The frames written so far are kept in {writer.path} (last good state at "
               f"t = {trip.get('last_good_time', float('nan')):.6e} s). Try: {advice}")
        return UnstableError(trip, msg)
