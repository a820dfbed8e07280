"""The explicit SPH solver: owns the step-control arrays, the shared core kernels and the formulations.

A step is the shared core (kernels/core.py: time step, leap-frog, walls, watchdog) followed by the force stages
of each formulation in the scene (sph_warp/formulations: updated- and total-Lagrangian bodies). The time step
lives on the device: `finalize_step` picks dt from the CFL and force criteria, limits its growth and lands exactly
on the target time of the current `advance`, so the host synchronises only when an advance returns (at output
and energy times, after `max_steps`, or when a formulation asks for host work such as a new total-Lagrangian
reference configuration). On CUDA one advance is a replay of a CUDA graph of several steps, gated on the device.

Each formulation's force stage writes the accelerations `a` and the time-step candidates `dt_cand` of its own
particles. Contact between bodies that are not bonded (sph_warp/contact.py) is one more stage after them, over the
hash grid of all particles: it adds its pair forces between particles of different bond groups to `a` and lowers
`dt_cand` with its own criterion, the same for updated- and total-Lagrangian bodies, which keep their positions in
`x` either way.
"""

import math
import types
import warnings

import numpy as np
import warp as wp

from .kernels.core import CTRL, ISTATE, MAX_TRIP_IDS, REQUEST, TRIP, make_core
from .kernels.formulations.total_lagrangian import make_total_lagrangian_kernels
from .kernels.contact import make_contact_kernels
from .kernels.rigid import make_rigid_kernels
from .kernels.formulations.updated_lagrangian import make_updated_lagrangian_kernels
from .kernels.neighbours import make_verlet_kernels
from .kernels.shifting import make_shifting_kernels
from .kernels.smoothing import SUPPORT_FACTOR

__all__ = ["Solver", "SolverSettings", "scene_kernels", "CTRL", "ISTATE", "TRIP", "REQUEST"]

_KERNEL_CACHE = {}
CHUNK = 256  # particles a thread of the reductions (bounding box, diagnostics) visits
DT_CHUNK = 32  # ... of the time-step reduction, every step: more threads, one coalesced read each per warp


def scene_kernels(pipeline):
    """The kernels of a pipeline (core, and each formulation it has), compiled once per process and configuration."""
    k = _KERNEL_CACHE.get(pipeline.module)
    if k is None:
        core = make_core(pipeline)
        k = types.SimpleNamespace(
            core=core,
            updated=make_updated_lagrangian_kernels(pipeline, core) if pipeline.has_updated else None,
            total=make_total_lagrangian_kernels(pipeline, core) if pipeline.has_total else None,
            contact=make_contact_kernels(pipeline, core) if pipeline.contact_stage else None,
            rigid=make_rigid_kernels(pipeline, core) if pipeline.rigid else None,
            verlet=make_verlet_kernels(pipeline, core) if pipeline.neighbour_list else None,
            shifting=make_shifting_kernels(pipeline, core) if pipeline.shifting else None,
        )
        _KERNEL_CACHE[pipeline.module] = k
    return k


class SolverSettings:
    """Run-time parameters of the solver (no recompilation when they change)."""

    def __init__(self, case):
        sim = case.simulation
        av = case.artificial_viscosity
        self.cfl = sim["cfl"]
        self.force_cfl = sim["force_cfl"]
        self.alpha = av["alpha"]
        self.beta = av["beta"]
        self.epsilon = av["epsilon"]
        self.dt_fixed = sim["time_step"] or 0.0
        self.dt_max = sim["max_time_step"] or 1.0e300
        self.growth = sim["dt_growth"]
        self.dt_collapse = sim["dt_collapse"]
        self.rho_ratio = tuple(sim["density_ratio_range"])
        ast = case.artificial_stress or {}
        self.as_epsilon = ast.get("epsilon", 0.0)
        self.as_exponent = ast.get("exponent", 4.0)
        self.dd_delta = (case.density_diffusion or {}).get("delta", 0.0)
        self.spacing = case.spacing
        tl = case.total_lagrangian
        self.hourglass = tl["hourglass"]
        self.reference_update_stretch = tl["reference_update_stretch"]
        self.contact = case.contact
        self.boundary_repulsion = case.boundary_repulsion or {"stiffness": 0.0, "distance": 0.0}
        self.particle_shifting = case.particle_shifting  # None: off
        d = case.damping
        # (zeta [1/s], until [s]) of the mass-proportional damping
        self.damping = (d["coefficient"], d["until"] if d["until"] is not None else 1.0e30) if d else (0.0, 0.0)
        if d:
            # the explicit damping kick is stable for zeta dt < 2; keep zeta dt <= 1
            self.dt_max = min(self.dt_max, 1.0 / d["coefficient"])
        self.case_path = case.path  # for errors that name the case file
        self.grid_cell = 1.0  # hash-grid cell over the support radius 2h (performance knob; queries stay at 2h)
        self.neighbour_skin = sim["neighbour_skin"]  # Verlet skin over 2h (simulation.neighbours = "list")


class Solver:
    """Advances a State of a Model in time.

    `advance(t_target)` steps until the simulated time equals t_target [s] exactly (or `max_steps` were
    taken, or the watchdog tripped) and returns the number of steps taken.
    """

    def __init__(self, model, state, pipeline, settings, use_graph=None):
        from .contact import Contact
        from .rigid import RigidBodies
        from .shifting import ParticleShifting
        from .formulations import TotalLagrangian, UpdatedLagrangian

        self.model = model
        self.state = state
        self.pipeline = pipeline
        self.settings = settings
        self.device = wp.get_device(model.device)
        self.kernels = scene_kernels(pipeline)
        self.core = self.k = self.kernels.core
        real = model.real
        self.real = real
        self.cell = SUPPORT_FACTOR * model.h * settings.grid_cell
        n = model.n
        with wp.ScopedDevice(self.device):
            self.ctrl = wp.zeros(CTRL.SIZE, dtype=wp.float64)
            self.istate = wp.zeros(ISTATE.SIZE, dtype=wp.int32)
            self.trip_ids = wp.full(MAX_TRIP_IDS, -1, dtype=wp.int32)
            # cond[0]: the current step runs; cond[1]: keep stepping (written by finalize_step)
            self.cond = wp.zeros(2, dtype=wp.int32)
            # per-particle outputs of every formulation's force stage, read by the core
            self.dedt_visc = wp.zeros(n, dtype=real)
            self.dedt_e = wp.zeros(n, dtype=real) if pipeline.separate_heat else self.dedt_visc
            self.dt_cand = wp.zeros(n, dtype=real)
            self.v_sync = wp.zeros(n, dtype=self.k.vec3)
            self.von_mises = wp.zeros(n, dtype=real)
            self.totals = wp.zeros(16, dtype=wp.float64)
            self.wall_impulse = wp.zeros(max(model.n_walls, 1), dtype=wp.vec3d)
            # wall state (walls may move): position of the plane point [m], velocity [m/s]
            self.wall_p = wp.clone(model.wall_point)
            self.wall_v = wp.clone(model.wall_velocity)
            self.impulse_prev = wp.zeros_like(self.wall_impulse)
            self.bbox = wp.zeros(6, dtype=wp.float64)
        wv = model.wall_velocity.numpy()[: model.n_walls]
        self.moving_walls = bool(model.n_walls) and (bool(np.any(wv != 0.0)) or bool(np.any(model.wall_mass.numpy() > 0.0)))
        c = self.ctrl.numpy()
        c[CTRL.DT_CAND] = 1.0e300
        self.ctrl.assign(c)
        self._apply_settings()
        self.updated = UpdatedLagrangian(self) if pipeline.has_updated else None
        self.total = TotalLagrangian(self) if pipeline.has_total else None
        self.formulations = [f for f in (self.updated, self.total) if f is not None]
        self.contact = Contact(self) if pipeline.contact_stage else None
        self.rigid = RigidBodies(self) if pipeline.rigid else None
        self.shifting = ParticleShifting(self, settings.particle_shifting) if pipeline.shifting else None
        # what the drift moves the fluid particles by (kernels/shifting.py; a placeholder without shifting)
        self.shift = self.shifting.shift if self.shifting is not None else wp.zeros(1, dtype=self.k.vec3,
                                                                                     device=self.device)
        self.shift_ah = self.shifting.ah if self.shifting is not None else 0.0
        # the hash grid serves the passes that query it in every step; the Verlet list bins the particles itself,
        # in its builds only, on cells of the same size and count (grid_dims, grid_box)
        self.needs_grid = any(f.needs_grid for f in self.formulations) or self.contact is not None
        self.needs_cells = self.needs_grid or pipeline.neighbour_list
        self.e_hg = self.total.e_hg if self.total is not None else self.dedt_visc[:1]
        # the arrays the core's integrate updates for total-Lagrangian bodies (a placeholder otherwise)
        self.u = self.total.u if self.total is not None else wp.zeros(1, dtype=wp.vec3d, device=self.device)
        # velocities predicted at the time of the forces (the artificial stress books its work with them)
        self.v_pred = wp.clone(state.v) if pipeline.needs_v_pred else wp.zeros(1, dtype=self.k.vec3, device=self.device)
        self.grid = None
        self.grid_box = None
        self.grid_dims = (1, 1, 1)
        self.use_graph = self.device.is_cuda if use_graph is None else (use_graph and self.device.is_cuda)
        self.graph = None
        self.graph_steps = 16
        self.verlet = None
        if self.needs_cells:
            self._make_grid()
        if pipeline.neighbour_list:
            from .neighbours import VerletList
            self.verlet = VerletList(self, settings.neighbour_skin)
        self._initialized = False

    def _apply_settings(self):
        """Write the run-time settings into the step-control array (also after a restart)."""
        c = self.ctrl.numpy()
        st = self.settings
        c[CTRL.DT_MAX] = st.dt_max
        c[CTRL.DT_FIXED] = st.dt_fixed
        c[CTRL.GROWTH] = st.growth
        c[CTRL.DT_COLLAPSE] = st.dt_collapse
        self.ctrl.assign(c)

    # ------------------------------------------------------------------ neighbour grid
    def particle_box(self, x=None):
        """(lo, hi) of the positions x [m] (default: the particles'), reduced on the device."""
        x = self.state.x if x is None else x
        n = x.shape[0]
        self.bbox.assign(np.array([1e300, 1e300, 1e300, -1e300, -1e300, -1e300]))
        wp.launch(self.k.bounding_box, dim=(n + CHUNK - 1) // CHUNK, inputs=[x, n, CHUNK, self.bbox],
                  device=self.device)
        b = self.bbox.numpy()
        return b[:3].copy(), b[3:].copy()

    def grid_dimensions(self, lo, hi):
        """Cells per axis of a hash grid for the box (lo, hi) [m], with room to expand, at most 4n (>= 32^3) cells."""
        ext = (np.asarray(hi, dtype=np.float64) - np.asarray(lo, dtype=np.float64)) * 1.5 + 2.0 * self.cell
        dims = [max(1, int(math.ceil(e / self.cell))) + 1 for e in ext[: self.model.dim]]
        dims += [1] * (3 - len(dims))
        cap = max(4 * self.model.n, 32**3)
        total = dims[0] * dims[1] * dims[2]
        if total > cap:
            f = (cap / total) ** (1.0 / self.model.dim)
            dims = [max(1, int(d * f)) for d in dims[: self.model.dim]] + [1] * (3 - self.model.dim)
        return [int(d) for d in dims]

    def _make_grid(self, box=None, dims=None):
        """(Re)create the hash grid for the particles' box (lo, hi) [m], with room to expand; `dims` given
        (a restart) reproduces an earlier grid exactly."""
        lo, hi = box if box is not None else self.particle_box()
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        if dims is None:
            dims = self.grid_dimensions(lo, hi)
        if self.needs_grid:
            self.grid = wp.HashGrid(*[int(d) for d in dims], device=self.device, dtype=self.real)
            self.grid.reserve(self.model.n)
        self.grid_dims = tuple(int(d) for d in dims)
        self.grid_box = (lo, hi)
        if self.verlet is not None:
            self.verlet.cells.resize(self.grid_dims)
        self.graph = None

    @property
    def grid_id(self):
        """The hash grid's id for the kernels (0 where no pass queries it: they read the list's rows)."""
        return self.grid.id if self.grid is not None else wp.uint64(0)

    def maintain(self):
        """Re-size the neighbour grid if the particles spread far beyond it (call between advances; the driver
        does it at output and energy times only, so that a run's trajectory never depends on wall-clock chunking)."""
        if self.needs_cells and self._grid_needs_resize():
            self._make_grid(self.particle_box())
            self._build_grid()
        if self.verlet is not None:
            self.verlet.maintain()

    def _grid_needs_resize(self):
        lo, hi = self.particle_box()
        glo, ghi = self.grid_box
        size = np.maximum(ghi - glo, self.cell)
        grown = np.maximum(glo - lo, 0.0) + np.maximum(hi - ghi, 0.0)
        return bool(np.any(grown[: self.model.dim] > 0.5 * size[: self.model.dim]))

    # ------------------------------------------------------------------ stages
    def _integrate(self):
        m, st = self.model, self.state
        r = self.real
        vec3 = self.k.vec3
        wp.launch(
            self.k.integrate,
            dim=m.n,
            inputs=[m.mass, m.material_id, m.materials, m.constraint_id, m.constraint_velocity, self.wall_p,
                    m.wall_normal, self.wall_v, m.wall_friction, m.wall_stiffness, m.n_walls, r(0.5 * m.spacing), r(m.h),
                    vec3(*m.gravity), r(self.settings.damping[0]), wp.float64(self.settings.damping[1]), st.a, self.dedt_visc,
                    self.dedt_e, self.ctrl, vec3(*m.domain_lo), vec3(*m.domain_hi), self.shift, r(self.shift_ah),
                    st.x, st.v, st.e, st.w_v, self.u],
            outputs=[self.wall_impulse, self.istate, self.trip_ids, self.v_pred, self.cond],
            device=self.device,
        )
        if self.moving_walls:
            wp.launch(self.k.move_walls, dim=m.n_walls,
                      inputs=[self.ctrl, m.wall_mass, self.wall_impulse, self.cond],
                      outputs=[self.impulse_prev, self.wall_p, self.wall_v], device=self.device)
        if self.rigid is not None:
            self.rigid.after_integrate()

    def _build_grid(self):
        if self.needs_grid:
            self.grid.build(self.state.x, self.cell)

    def _forces(self):
        """Stress and accelerations at the current positions: every formulation's force stages."""
        self._build_grid()
        if self.verlet is not None:
            self.verlet.update()
        for f in self.formulations:
            f.forces()
        if self.rigid is not None:
            self.rigid.forces()
        if self.contact is not None:
            self.contact.forces()  # after the formulations: it adds to their accelerations and time-step candidates
        if self.shifting is not None:
            self.shifting.forces()  # the shift the next step's drift applies, from these positions

    def _step_body(self):
        n = self.model.n
        wp.launch(self.k.begin_step, dim=1, inputs=[self.cond], device=self.device)
        wp.launch(self.k.reduce_time_step, dim=(n + DT_CHUNK - 1) // DT_CHUNK,
                  inputs=[self.dt_cand, n, DT_CHUNK, self.ctrl, self.cond], device=self.device)
        wp.launch(self.k.finalize_step, dim=1, inputs=[self.ctrl, self.istate, self.cond], device=self.device)
        self._integrate()
        self._forces()

    def initialize(self):
        """Stress, density and accelerations at t = 0 (a zero-length step)."""
        self.cond.fill_(1)
        if self.pipeline.needs_v_pred:
            wp.copy(self.v_pred, self.state.v)  # v at t = 0 (callers may set velocities after construction)
        for f in self.formulations:
            f.initialize()
        if self.verlet is not None:
            self.verlet.allocate()
        self._forces()
        self._initialized = True

    # ------------------------------------------------------------------ advancing
    def advance(self, t_target, max_steps=1_000_000):
        """Step until time t_target [s]; returns the number of steps taken."""
        if not self._initialized:
            self.initialize()
        if self.trip() is not None:
            return 0
        c = self.ctrl.numpy()
        tol = 1.0e-9 * max(c[CTRL.DT_NATURAL], 0.0)
        if c[CTRL.T] >= t_target - tol:
            return 0
        step0 = self.arm(t_target, max_steps, c)
        while True:
            self.cond.fill_(1)
            self._run_steps()
            ist = self.istate.numpy()
            request = int(ist[ISTATE.REQUEST])
            if request == 0 or ist[ISTATE.TRIP] != 0:
                break
            # a formulation asked for host work between two steps (a new reference configuration): do it, go on
            for f in self.formulations:
                f.host_requests(request)
            if request & REQUEST.NEIGHBOUR_LIST:
                if self.verlet.grow():
                    warnings.warn(f"sph_warp: step {int(ist[ISTATE.STEP])}: the neighbour list was full (that step "
                                  f"listed the pairs within 2h alone); its rows now hold {self.verlet.width} pairs")
                else:  # rows that wide would not fit the device's memory: stop, with the diagnosis
                    ist[ISTATE.TRIP] = TRIP.NEIGHBOUR_LIST
                    ist[ISTATE.TRIP_STEP] = ist[ISTATE.STEP]
                    ist[ISTATE.TRIP_ID] = -1
            ist[ISTATE.REQUEST] = 0
            self.istate.assign(ist)
            self.graph = None  # the work may have reallocated arrays the graph points at
            if ist[ISTATE.TRIP] != 0:
                break
            if ist[ISTATE.CALL_STEPS] >= ist[ISTATE.MAX_CALL_STEPS] or self.time >= t_target - tol:
                break
        return int(self.istate.numpy()[ISTATE.STEP]) - step0

    def arm(self, t_target, max_steps, ctrl=None):
        """Write the target time [s] and a budget of `max_steps` steps into the device's step control and reset
        its per-call counter (outside any graph); `ctrl`: the host copy of the control array if one is at hand.
        Returns the step count before the call."""
        c = self.ctrl.numpy() if ctrl is None else ctrl
        c[CTRL.T_TARGET] = t_target
        self.ctrl.assign(c)
        ist = self.istate.numpy()
        ist[ISTATE.CALL_STEPS] = 0
        ist[ISTATE.MAX_CALL_STEPS] = max_steps
        self.istate.assign(ist)
        return int(ist[ISTATE.STEP])

    def _run_steps(self):
        """Steps until the device says stop (target time, step budget, watchdog or a host request)."""
        if self.use_graph:
            try:
                if self.graph is None:
                    # K steps unrolled in one graph; steps past the target are gated off on the device
                    with wp.ScopedCapture(device=self.device) as cap:
                        for _ in range(self.graph_steps):
                            self._step_body()
                    self.graph = cap.graph
                while True:
                    wp.capture_launch(self.graph)
                    if not self.cond.numpy()[1]:
                        return
            except Exception as e:
                self.graph = None
                if self.verlet is not None and self.verlet.conditional:
                    # (the device's graphs branch, as checked when the list was made: try once without the branch
                    # before giving up the graph; the list's builds are gated in their kernels as well)
                    warnings.warn(f"sph_warp: a CUDA graph with the neighbour list's builds in a conditional node "
                                  f"failed ({e}); capturing it again with the builds gated in their kernels")
                    self.verlet.conditional = False
                    return self._run_steps()
                warnings.warn(f"sph_warp: CUDA graph stepping failed ({e}); stepping from the host instead")
                self.use_graph = False
        cond = self.cond.numpy() if self.device.is_cpu else None
        while True:
            self._step_body()
            go = cond[1] if cond is not None else self.cond.numpy()[1]
            if not go:
                return

    # ------------------------------------------------------------------ queries
    @property
    def time(self):
        """Current simulated time [s]."""
        return float(self.ctrl.numpy()[CTRL.T])

    @property
    def dt(self):
        """Last time step [s]."""
        return float(self.ctrl.numpy()[CTRL.DT])

    @property
    def step(self):
        return int(self.istate.numpy()[ISTATE.STEP])

    def trip(self):
        """None while healthy; else a dict describing why the watchdog stopped the run: code, reason, step,
        time, the first offending particle and up to MAX_TRIP_IDS offenders with their values."""
        ist = self.istate.numpy()
        code = int(ist[ISTATE.TRIP])
        if code == TRIP.OK:
            return None
        pid = int(ist[ISTATE.TRIP_ID])
        ids = [int(i) for i in self.trip_ids.numpy() if i >= 0]
        info = {"code": code, "reason": TRIP.NAMES.get(code, "unknown"), "particle": pid, "step": int(ist[ISTATE.TRIP_STEP]),
                "time": self.time, "dt": self.dt, "failures": int(ist[ISTATE.TRIP_COUNT]), "particles": ids}
        if code == TRIP.DT_COLLAPSE:
            c = self.ctrl.numpy()
            info["field"] = "dt"
            info["value"] = float(c[CTRL.DT])
            info["first_dt"] = float(c[CTRL.DT_FIRST])
        if pid >= 0:
            field = {TRIP.NONFINITE_STATE: "x/v", TRIP.NONFINITE_STRESS: "p/s/e", TRIP.DENSITY_RATIO: "rho/rho0",
                     TRIP.OUT_OF_DOMAIN: "x"}.get(code, "")
            info["field"] = field
            info.update(self.particle_report(pid, ids))
            if code == TRIP.DENSITY_RATIO:
                info["value"] = info["values"]["rho"] / info["values"]["rho0"]
            elif code == TRIP.OUT_OF_DOMAIN:
                info["value"] = info["values"]["x"]
        return self.model_ids(info)

    def model_ids(self, info):
        """`info` with its "particle" and "particles" given as input indices (the output's order)."""
        m = self.model
        if info.get("particle", -1) >= 0:
            info["particle"] = m.to_input_id(info["particle"])
        info["particles"] = [m.to_input_id(i) for i in info.get("particles", [])]
        return info

    def particle_report(self, pid, ids):
        """State of particle `pid` ({"values": x, v, rho, rho0, p, material, body}) and rho/rho0 of `ids`."""
        st, m = self.state, self.model
        x, v, rho, p = st.x.numpy(), st.v.numpy(), st.rho.numpy(), st.p.numpy()
        return {
            "values": {
                "x": x[pid].tolist(),
                "v": v[pid].tolist(),
                "rho": float(rho[pid]),
                "rho0": float(m.rho0_particle[pid]),
                "p": float(p[pid]),
                "material": m.material_names[int(m.material_id.numpy()[pid])],
                "body": m.body_names[int(m.body_id.numpy()[pid])],
            },
            "particles_rho_ratio": [float(rho[i] / m.rho0_particle[i]) for i in ids],
        }

    def fastest_particles(self, count=MAX_TRIP_IDS):
        """Indices of the `count` particles of largest speed, fastest first (where energy that appeared went)."""
        speed = np.linalg.norm(self.state.v.numpy().astype(np.float64), axis=1)
        speed = np.nan_to_num(speed, nan=np.inf)
        return [int(i) for i in np.argsort(-speed)[:count]]

    # ------------------------------------------------------------------ checkpoint data
    SCRATCH = ("dedt_visc", "dedt_e", "dt_cand", "v_pred")

    def checkpoint_arrays(self):
        """Everything a restart needs to continue bit for bit: {name: numpy array}."""
        out = {f"state/{k}": getattr(self.state, k).numpy() for k in self.state.FIELDS}
        for k in self.SCRATCH:
            out[f"solver/{k}"] = getattr(self, k).numpy()
        for f in self.stages_with_state():
            for k, a in f.checkpoint_arrays().items():
                out[f"{f.NAME}/{k}"] = a
        out["solver/ctrl"] = self.ctrl.numpy()
        out["solver/istate"] = self.istate.numpy()
        out["solver/wall_impulse"] = self.wall_impulse.numpy()
        out["solver/impulse_prev"] = self.impulse_prev.numpy()
        out["solver/wall_p"] = self.wall_p.numpy()
        out["solver/wall_v"] = self.wall_v.numpy()
        if self.needs_cells:
            out["solver/grid_dims"] = np.asarray(self.grid_dims, dtype=np.int64)
            out["solver/grid_box"] = np.concatenate(self.grid_box)
        return out

    def stages_with_state(self):
        """The stages whose arrays a restart needs: the formulations, contact, rigid bodies, the neighbour list,
        particle shifting."""
        return self.formulations + [s for s in (self.contact, self.rigid, self.verlet, self.shifting) if s is not None]

    def restore_arrays(self, arrays):
        """Inverse of checkpoint_arrays (shapes and dtypes are checked by the caller)."""
        for k in self.state.FIELDS:
            getattr(self.state, k).assign(arrays[f"state/{k}"])
        for k in self.SCRATCH:
            getattr(self, k).assign(arrays[f"solver/{k}"])
        if self.needs_cells and "solver/grid_box" in arrays:  # (before the stages: a neighbour list without its
            box = arrays["solver/grid_box"]                   # arrays is built on these cells)
            self._make_grid((box[:3], box[3:]), dims=arrays["solver/grid_dims"])
            self._build_grid()
        for f in self.stages_with_state():
            prefix = f.NAME + "/"
            f.restore_arrays({k[len(prefix):]: a for k, a in arrays.items() if k.startswith(prefix)})
        self.ctrl.assign(arrays["solver/ctrl"])
        self._apply_settings()
        self.istate.assign(arrays["solver/istate"])
        self.wall_impulse.assign(arrays["solver/wall_impulse"])
        self.impulse_prev.assign(arrays["solver/impulse_prev"])
        self.wall_p.assign(arrays["solver/wall_p"])
        self.wall_v.assign(arrays["solver/wall_v"])
        self.graph = None
        self._initialized = True

    def diagnostics(self):
        """Energies [J] (J/m in 2D) and momentum at the current time; fills v_sync and von_mises."""
        m, st = self.model, self.state
        r = self.real
        vec3 = self.k.vec3
        self.totals.zero_()
        n = m.n
        wp.launch(
            self.k.diagnostics,
            dim=(n + CHUNK - 1) // CHUNK,
            inputs=[st.x, st.v, st.a, m.mass, m.material_id, m.materials, st.s, st.e, st.w_p, st.w_v, self.e_hg, self.ctrl,
                    vec3(*m.gravity), self.wall_p, m.wall_normal, m.n_walls, r(0.5 * m.spacing), m.wall_stiffness,
                    r(m.h), n, CHUNK],
            outputs=[self.v_sync, self.von_mises, self.totals],
            device=self.device,
        )
        t = self.totals.numpy()
        c = self.ctrl.numpy()
        out = {
            "time": float(c[CTRL.T]),
            "kinetic": float(t[0]),
            "internal": float(t[1]),
            "plastic_work": float(t[2]),
            "viscous_dissipation": float(t[3]),
            "contact": float(t[4]),
            "hourglass": float(t[9]),
            "gravity_potential": float(t[5]),
            "friction_work": float(c[CTRL.FRICTION_WORK]),
            "damping_work": float(c[CTRL.DAMPING_WORK]),
            "external_work": float(c[CTRL.EXTERNAL_WORK]),
            "momentum": t[6:9].copy(),
        }
        # free rigid walls (impactors) carry kinetic energy and momentum of their own
        wm = m.wall_mass.numpy()[: m.n_walls]
        wv = self.wall_v.numpy()[: m.n_walls].astype(np.float64)
        free = wm > 0.0
        out["wall_kinetic"] = float(np.sum(0.5 * wm[free] * np.sum(wv[free] ** 2, axis=1)))
        out["momentum"] = out["momentum"] + np.sum(wm[free, None] * wv[free], axis=0)
        if self.contact is not None:
            out["contact"] += self.contact.energy()  # walls' penalty (above) and the contacts between bodies
            out["contact_impulse"] = self.contact.impulses()
        if self.rigid is not None:
            out["rigid"] = self.rigid.trajectory()
        out["total"] = sum(out[k] for k in ("kinetic", "internal", "plastic_work", "viscous_dissipation", "contact",
                                           "hourglass", "gravity_potential", "friction_work", "damping_work",
                                           "wall_kinetic"))
        out["wall_impulse"] = self.wall_impulse.numpy()[: m.n_walls].copy()
        out["wall_position"] = self.wall_p.numpy()[: m.n_walls].astype(np.float64)
        out["wall_velocity"] = wv
        return out
