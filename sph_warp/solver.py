"""The explicit SPH solver: owns the neighbour grid, the step-control arrays and the compiled kernels.

The time step lives on the device: `finalize_step` picks dt from the CFL and force criteria, limits its
growth and lands exactly on the target time of the current `advance`, so the host synchronises only when an
advance returns (at output and energy times, or after `max_steps`). On CUDA one advance is a single CUDA
graph launch whose body loops on the device (`wp.capture_while`) until the target time is reached.
"""

import math
import warnings

import numpy as np
import warp as wp

from .kernels.solid import CTRL, ISTATE, MAX_TRIP_IDS, TRIP, make_solid_kernels
from .kernels.smoothing import SUPPORT_FACTOR

__all__ = ["Solver", "SolverSettings", "CTRL", "ISTATE", "TRIP"]

_KERNEL_CACHE = {}
CHUNK = 256


def solid_kernels(pipeline):
    """Kernels for a pipeline, compiled once per process and configuration."""
    k = _KERNEL_CACHE.get(pipeline.module)
    if k is None:
        k = make_solid_kernels(pipeline)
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
        self.grid_cell = 1.0  # hash-grid cell over the support radius 2h (performance knob; queries stay at 2h)


class Solver:
    """Advances a State of a Model in time.

    `advance(t_target)` steps until the simulated time equals t_target [s] exactly (or `max_steps` were
    taken, or the watchdog tripped) and returns the number of steps taken.
    """

    def __init__(self, model, state, pipeline, settings, use_graph=None):
        self.model = model
        self.state = state
        self.pipeline = pipeline
        self.settings = settings
        self.device = wp.get_device(model.device)
        self.k = solid_kernels(pipeline)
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
            self.dedt_visc = wp.zeros(n, dtype=real)
            # arrays of optional terms are allocated only when the term is compiled in
            self.dedt_e = wp.zeros(n, dtype=real) if pipeline.artificial_stress else self.dedt_visc
            self.R_as = wp.zeros(n if pipeline.artificial_stress else 1, dtype=self.k.vec6)
            self.v_pred = wp.clone(state.v) if pipeline.artificial_stress else wp.zeros(1, dtype=self.k.vec3)
            self.needs_rho_prev = (pipeline.density_diffusion or pipeline.gradient_correction != "none"
                                   or pipeline.sph_form == "volume")
            self.rho_prev = wp.zeros(n if self.needs_rho_prev else 1, dtype=real)
            mat33 = wp.types.matrix((3, 3), dtype=real)
            self.corr_m = wp.zeros(n if pipeline.gradient_correction == "kernel_gradient" else 1, dtype=mat33)
            self.corr_s = wp.zeros(n if pipeline.gradient_correction == "shepard" else 1, dtype=real)
            self.L_out = wp.zeros(n if pipeline.split_stress else 1, dtype=mat33)
            self.rho_old_out = wp.zeros(n if pipeline.split_stress else 1, dtype=real)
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
        self.grid = None
        self.grid_box = None
        self.use_graph = self.device.is_cuda if use_graph is None else (use_graph and self.device.is_cuda)
        self.graph = None
        self.graph_steps = 16
        self._make_grid()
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
    def _particle_box(self):
        """(lo, hi) of the particle positions [m], reduced on the device."""
        n = self.model.n
        self.bbox.assign(np.array([1e300, 1e300, 1e300, -1e300, -1e300, -1e300]))
        wp.launch(self.k.bounding_box, dim=(n + CHUNK - 1) // CHUNK, inputs=[self.state.x, n, CHUNK, self.bbox],
                  device=self.device)
        b = self.bbox.numpy()
        return b[:3].copy(), b[3:].copy()

    def _make_grid(self, box=None, dims=None):
        """(Re)create the hash grid for the particles' box (lo, hi) [m], with room to expand; `dims` given
        (a restart) reproduces an earlier grid exactly."""
        lo, hi = box if box is not None else self._particle_box()
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        if dims is None:
            ext = (hi - lo) * 1.5 + 2.0 * self.cell
            dims = [max(1, int(math.ceil(e / self.cell))) + 1 for e in ext[: self.model.dim]]
            dims += [1] * (3 - len(dims))
            cap = max(4 * self.model.n, 32**3)
            total = dims[0] * dims[1] * dims[2]
            if total > cap:
                f = (cap / total) ** (1.0 / self.model.dim)
                dims = [max(1, int(d * f)) for d in dims[: self.model.dim]] + [1] * (3 - self.model.dim)
        self.grid = wp.HashGrid(*[int(d) for d in dims], device=self.device, dtype=self.real)
        self.grid.reserve(self.model.n)
        self.grid_dims = tuple(int(d) for d in dims)
        self.grid_box = (lo, hi)
        self.graph = None

    def maintain(self):
        """Re-size the neighbour grid if the particles spread far beyond it (call between advances; the driver
        does it at output and energy times only, so that a run's trajectory never depends on wall-clock chunking)."""
        if self._grid_needs_resize():
            self._make_grid(self._particle_box())
            self._build_grid()

    def _grid_needs_resize(self):
        lo, hi = self._particle_box()
        glo, ghi = self.grid_box
        size = np.maximum(ghi - glo, self.cell)
        grown = np.maximum(glo - lo, 0.0) + np.maximum(hi - ghi, 0.0)
        return bool(np.any(grown[: self.model.dim] > 0.5 * size[: self.model.dim]))

    # ------------------------------------------------------------------ stages
    def _strain_rate(self):
        m, s, st = self.model, self.settings, self.state
        wp.launch(
            self.k.strain_rate,
            dim=m.n,
            inputs=[self.grid.id, st.x, st.v, m.mass, m.material_id, m.materials, self.real(m.h), self.ctrl,
                    self.real(s.rho_ratio[0]), self.real(s.rho_ratio[1]), self.rho_prev, self.real(s.dd_delta),
                    self.real(s.as_epsilon),
                    st.rho, st.drho, st.s, st.p, st.e, st.eps_p, st.w_p],
            outputs=[st.c, self.R_as, self.corr_m, self.corr_s, self.L_out, self.rho_old_out, self.istate,
                     self.trip_ids, self.cond],
            device=self.device,
        )
        if self.pipeline.split_stress:
            wp.launch(
                self.k.stress_update,
                dim=m.n,
                inputs=[self.L_out, self.rho_old_out, m.material_id, m.materials, self.ctrl, self.real(s.rho_ratio[0]),
                        self.real(s.rho_ratio[1]), self.real(s.as_epsilon), self.cond, st.rho, st.drho, st.s, st.p,
                        st.e, st.eps_p, st.w_p],
                outputs=[st.c, self.R_as, self.istate, self.trip_ids],
                device=self.device,
            )

    def _momentum(self):
        m, s, st = self.model, self.settings, self.state
        r = self.real
        wp.launch(
            self.k.momentum,
            dim=m.n,
            inputs=[self.grid.id, st.x, st.v, m.mass, st.rho, st.s, st.p, st.c, r(m.h), r(s.alpha), r(s.beta),
                    r(s.epsilon), r(s.cfl), r(s.force_cfl), self.R_as, r(s.spacing), r(s.as_exponent), self.corr_m,
                    self.corr_s, self.v_pred],
            outputs=[st.a, self.dedt_visc, self.dedt_e, self.dt_cand, self.cond],
            device=self.device,
        )

    def _integrate(self):
        m, st = self.model, self.state
        r = self.real
        vec3 = self.k.vec3
        wp.launch(
            self.k.integrate,
            dim=m.n,
            inputs=[m.mass, m.material_id, m.materials, m.constraint_id, m.constraint_velocity, self.wall_p,
                    m.wall_normal, self.wall_v, m.wall_friction, m.wall_stiffness, m.n_walls, r(0.5 * m.spacing), r(m.h),
                    vec3(*m.gravity), st.a, self.dedt_visc, self.dedt_e, self.ctrl, vec3(*m.domain_lo), vec3(*m.domain_hi),
                    st.x, st.v, st.e, st.w_v],
            outputs=[self.wall_impulse, self.istate, self.trip_ids, self.v_pred, self.cond],
            device=self.device,
        )
        if self.moving_walls:
            wp.launch(self.k.move_walls, dim=m.n_walls,
                      inputs=[self.ctrl, m.wall_mass, self.wall_impulse, self.cond],
                      outputs=[self.impulse_prev, self.wall_p, self.wall_v], device=self.device)

    def _build_grid(self):
        self.grid.build(self.state.x, self.cell)

    def _step_body(self):
        n = self.model.n
        wp.launch(self.k.begin_step, dim=1, inputs=[self.cond], device=self.device)
        wp.launch(self.k.reduce_time_step, dim=(n + CHUNK - 1) // CHUNK,
                  inputs=[self.dt_cand, n, CHUNK, self.ctrl, self.cond], device=self.device)
        wp.launch(self.k.finalize_step, dim=1, inputs=[self.ctrl, self.istate, self.cond], device=self.device)
        self._integrate()
        self._build_grid()
        if self.needs_rho_prev:
            wp.copy(self.rho_prev, self.state.rho)
        self._strain_rate()
        self._momentum()

    def initialize(self):
        """Stress, density and accelerations at t = 0 (a zero-length step)."""
        self.cond.fill_(1)
        if self.pipeline.artificial_stress:
            wp.copy(self.v_pred, self.state.v)  # v at t = 0 (callers may set velocities after construction)
        self._build_grid()
        if self.needs_rho_prev:
            wp.copy(self.rho_prev, self.state.rho)
        self._strain_rate()
        self._momentum()
        self._initialized = True

    # ------------------------------------------------------------------ advancing
    def advance(self, t_target, max_steps=1_000_000):
        """Step until time t_target [s]; returns the number of steps taken."""
        if not self._initialized:
            self.initialize()
        if self.trip() is not None:
            return 0
        c = self.ctrl.numpy()
        if c[CTRL.T] >= t_target - 1.0e-9 * max(c[CTRL.DT_NATURAL], 0.0):
            return 0
        # write the target and reset the per-call counter on the device (outside any graph)
        c = self.ctrl.numpy()
        c[CTRL.T_TARGET] = t_target
        self.ctrl.assign(c)
        ist = self.istate.numpy()
        step0 = int(ist[ISTATE.STEP])
        ist[ISTATE.CALL_STEPS] = 0
        ist[ISTATE.MAX_CALL_STEPS] = max_steps
        self.istate.assign(ist)
        self.cond.fill_(1)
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
                        break
            except Exception as e:
                warnings.warn(f"sph_warp: CUDA graph stepping failed ({e}); stepping from the host instead")
                self.use_graph = False
                self.graph = None
        if not self.use_graph:
            cond = self.cond.numpy() if self.device.is_cpu else None
            while True:
                self._step_body()
                go = cond[1] if cond is not None else self.cond.numpy()[1]
                if not go:
                    break
        return int(self.istate.numpy()[ISTATE.STEP]) - step0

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
            st = self.state
            m = self.model
            x, v, rho, p = st.x.numpy(), st.v.numpy(), st.rho.numpy(), st.p.numpy()
            field = {TRIP.NONFINITE_STATE: "x/v", TRIP.NONFINITE_STRESS: "p/s/e", TRIP.DENSITY_RATIO: "rho/rho0",
                     TRIP.OUT_OF_DOMAIN: "x"}.get(code, "")
            info["field"] = field
            if code == TRIP.DENSITY_RATIO:
                info["value"] = float(rho[pid] / m.rho0_particle[pid])
            elif code == TRIP.OUT_OF_DOMAIN:
                info["value"] = x[pid].tolist()
            mats = m.material_id.numpy()
            bodies = m.body_id.numpy()
            info["values"] = {
                "x": x[pid].tolist(),
                "v": v[pid].tolist(),
                "rho": float(rho[pid]),
                "rho0": float(m.rho0_particle[pid]),
                "p": float(p[pid]),
                "material": m.material_names[int(mats[pid])],
                "body": m.body_names[int(bodies[pid])],
            }
            info["particles_rho_ratio"] = [float(rho[i] / m.rho0_particle[i]) for i in ids]
        return info

    # ------------------------------------------------------------------ checkpoint data
    SCRATCH = ("dedt_visc", "dedt_e", "dt_cand", "R_as", "corr_m", "corr_s", "v_pred")

    def checkpoint_arrays(self):
        """Everything a restart needs to continue bit for bit: {name: numpy array}."""
        out = {f"state/{k}": getattr(self.state, k).numpy() for k in self.state.FIELDS}
        for k in self.SCRATCH:
            out[f"solver/{k}"] = getattr(self, k).numpy()
        out["solver/ctrl"] = self.ctrl.numpy()
        out["solver/istate"] = self.istate.numpy()
        out["solver/wall_impulse"] = self.wall_impulse.numpy()
        out["solver/impulse_prev"] = self.impulse_prev.numpy()
        out["solver/wall_p"] = self.wall_p.numpy()
        out["solver/wall_v"] = self.wall_v.numpy()
        out["solver/grid_dims"] = np.asarray(self.grid_dims, dtype=np.int64)
        out["solver/grid_box"] = np.concatenate(self.grid_box)
        return out

    def restore_arrays(self, arrays):
        """Inverse of checkpoint_arrays (shapes and dtypes are checked by the caller)."""
        for k in self.state.FIELDS:
            getattr(self.state, k).assign(arrays[f"state/{k}"])
        for k in self.SCRATCH:
            getattr(self, k).assign(arrays[f"solver/{k}"])
        self.ctrl.assign(arrays["solver/ctrl"])
        self._apply_settings()
        self.istate.assign(arrays["solver/istate"])
        self.wall_impulse.assign(arrays["solver/wall_impulse"])
        self.impulse_prev.assign(arrays["solver/impulse_prev"])
        self.wall_p.assign(arrays["solver/wall_p"])
        self.wall_v.assign(arrays["solver/wall_v"])
        box = arrays["solver/grid_box"]
        self._make_grid((box[:3], box[3:]), dims=arrays["solver/grid_dims"])
        self._build_grid()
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
            inputs=[st.x, st.v, st.a, m.mass, m.material_id, m.materials, st.s, st.e, st.w_p, st.w_v, self.ctrl,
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
            "gravity_potential": float(t[5]),
            "friction_work": float(c[CTRL.FRICTION_WORK]),
            "momentum": t[6:9].copy(),
        }
        # free rigid walls (impactors) carry kinetic energy and momentum of their own
        wm = m.wall_mass.numpy()[: m.n_walls]
        wv = self.wall_v.numpy()[: m.n_walls].astype(np.float64)
        free = wm > 0.0
        out["wall_kinetic"] = float(np.sum(0.5 * wm[free] * np.sum(wv[free] ** 2, axis=1)))
        out["momentum"] = out["momentum"] + np.sum(wm[free, None] * wv[free], axis=0)
        out["total"] = sum(out[k] for k in ("kinetic", "internal", "plastic_work", "viscous_dissipation", "contact",
                                           "gravity_potential", "friction_work", "wall_kinetic"))
        out["wall_impulse"] = self.wall_impulse.numpy()[: m.n_walls].copy()
        out["wall_position"] = self.wall_p.numpy()[: m.n_walls].astype(np.float64)
        out["wall_velocity"] = wv
        return out
