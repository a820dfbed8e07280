"""Host side of the updated-Lagrangian force stages (kernels/formulations/updated_lagrangian.py): the arrays of
the optional terms and the launches, over the solver's hash grid of current positions."""

import warp as wp

__all__ = ["UpdatedLagrangian"]


class UpdatedLagrangian:
    """Strain rate, stress and momentum of the updated-Lagrangian bodies of a scene.

    Arrays of optional terms are allocated only when the term is compiled in (a one-element placeholder
    otherwise): R_as artificial stress tensor [m^5/(kg s^2)], rho_prev density at
    the step's start [kg/m^3], corr_m / corr_s kernel-gradient and Shepard corrections, L_out / rho_old_out the
    split stress pass's inputs, f_av the Balsara factor of the artificial viscosity.
    """

    NAME = "updated_lagrangian"
    SCRATCH = ("R_as", "corr_m", "corr_s")  # what a restart needs besides the state

    def __init__(self, solver):
        self.solver = solver
        p = solver.pipeline
        self.needs_grid = not p.neighbour_list  # (with the list, the passes read its rows)
        self.k = solver.kernels.updated
        n = solver.model.n
        real = solver.real
        mat33 = solver.core.mat33
        with wp.ScopedDevice(solver.device):
            self.R_as = wp.zeros(n if p.artificial_stress else 1, dtype=solver.core.vec6)
            self.needs_rho_prev = p.density_diffusion or p.gradient_correction != "none" or p.sph_form == "volume"
            self.rho_prev = wp.zeros(n if self.needs_rho_prev else 1, dtype=real)
            self.corr_m = wp.zeros(n if p.gradient_correction == "kernel_gradient" else 1, dtype=mat33)
            self.corr_s = wp.zeros(n if p.gradient_correction == "shepard" else 1, dtype=real)
            self.L_out = wp.zeros(n if p.split_stress else 1, dtype=mat33)
            self.rho_old_out = wp.zeros(n if p.split_stress else 1, dtype=real)
            self.f_av = wp.zeros(n if p.av_switch else 1, dtype=real)  # Balsara factor [-], set each step
            self._no_counts = wp.zeros(1, dtype=wp.int32)
            self._no_rows = wp.zeros((1, 1), dtype=wp.int32)
            # the momentum pass's neighbour records (pipeline.packed_gather), 16 values a particle: in records (1)
            # or in columns (2)
            self.rec = wp.zeros(n if p.packed_gather == 1 else 1, dtype=self.k.rec16)
            self.cols = wp.zeros((16, n) if p.packed_gather == 2 else (1, 1), dtype=real)

    def initialize(self):
        pass

    def _pairs(self):
        """The Verlet list's particle order (its cells' at the last build), its rows (pairs a particle, neighbours
        by column) when the scene keeps one, else placeholders."""
        vl = self.solver.verlet
        return (vl.cells.ids, vl.counts, vl.nbr) if vl is not None else (self._no_counts, self._no_counts,
                                                                           self._no_rows)

    def forces(self):
        """The strain-rate (and stress) pass, then the momentum pass, at the current positions."""
        sv = self.solver
        m, s, st, r = sv.model, sv.settings, sv.state, sv.real
        if self.needs_rho_prev:
            wp.copy(self.rho_prev, st.rho)
        if sv.pipeline.packed_gather == 2:
            wp.launch(self.k.pack_kinematics, dim=m.n, inputs=[st.x, st.v, m.mass, sv.cond], outputs=[self.cols],
                      device=sv.device)
        wp.launch(
            self.k.strain_rate,
            dim=m.n,
            inputs=[sv.grid_id, *self._pairs(), st.x, st.v, m.mass, m.material_id, m.materials, r(m.h), sv.ctrl,
                    r(s.rho_ratio[0]),
                    r(s.rho_ratio[1]), self.rho_prev, m.is_total, m.group, r(s.dd_delta), sv.k.vec3(*m.gravity),
                    r(s.as_epsilon),
                    st.rho, st.drho, st.s, st.p, st.e, st.eps_p, st.w_p, st.damage],
            outputs=[st.c, self.R_as, self.corr_m, self.corr_s, self.L_out, self.rho_old_out, self.f_av, sv.istate,
                     sv.trip_ids, sv.cond, self.cols],
            device=sv.device,
            block_dim=sv.pipeline.block_dim or None,
        )
        if sv.pipeline.split_stress:
            wp.launch(
                self.k.stress_update,
                dim=m.n,
                inputs=[self.L_out, self.rho_old_out, m.material_id, m.materials, sv.ctrl, r(s.rho_ratio[0]),
                        r(s.rho_ratio[1]), r(s.as_epsilon), r(m.h), m.is_total, sv.cond, st.rho, st.drho, st.s, st.p,
                        st.e, st.eps_p, st.w_p, st.damage],
                outputs=[st.c, self.R_as, self.f_av, sv.istate, sv.trip_ids],
                device=sv.device,
            )
        if sv.pipeline.packed_gather == 1 or (sv.pipeline.packed_gather == 2 and sv.pipeline.split_stress):
            # (in columns without the split, the strain-rate pass has written the stress columns)
            wp.launch(self.k.pack_gather, dim=m.n, inputs=[st.x, st.v, m.mass, st.rho, st.s, st.p, st.c, self.f_av,
                                                         sv.cond], outputs=[self.rec, self.cols], device=sv.device)
        wp.launch(
            self.k.momentum,
            dim=m.n,
            inputs=[sv.grid_id, *self._pairs(), st.x, st.v, m.mass, st.rho, st.s, st.p, st.c, r(m.h), r(s.alpha),
                    r(s.beta),
                    r(s.epsilon), r(s.cfl), r(s.force_cfl), self.R_as, r(s.spacing), r(s.as_exponent), self.corr_m,
                    self.corr_s, sv.v_pred, m.is_total, m.group, self.f_av, self.rec, self.cols],
            outputs=[st.a, sv.dedt_visc, sv.dedt_e, sv.dt_cand, sv.cond],
            device=sv.device,
            block_dim=sv.pipeline.block_dim or None,
        )

    def host_requests(self, request):
        """Nothing of this formulation is done on the host between steps."""
        return False

    def checkpoint_arrays(self):
        return {k: getattr(self, k).numpy() for k in self.SCRATCH}

    def restore_arrays(self, arrays):
        for k in self.SCRATCH:
            getattr(self, k).assign(arrays[k])
