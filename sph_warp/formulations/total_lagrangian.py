"""Host side of the total-Lagrangian stages (kernels/formulations/total_lagrangian.py): the reference
configuration, its cell list and fixed pair list (built on the device), the shape matrices, and the launches.

`total_lagrangian.pairs` picks where the passes take the pairs from: "stored" (the default) lists them once (rows
as wide as the longest, stored by column: the k-th pair of particle i at pairs[k, i]; 4 bytes a pair, about 300
bytes a particle in 3D), "grid" sweeps the reference cell list in every pass (about 8 bytes a particle: the ids
sorted by cell and the cells' ranges; more candidates per pass). Both visit the same pairs in the same order: the
results are identical.

Pairs join particles of one bond group (a body and the bodies `bonded_to` it) within the support radius 2h of the
reference configuration; a body of several materials (a voxel head: skull, brain) is one bonded body. Bodies of
other formulations and other groups are not seen by these sums: they meet through the contact stage
(sph_warp/contact.py), and walls act on every particle.
"""

import numpy as np
import warp as wp

from ..kernels.smoothing import SUPPORT_FACTOR
from ..neighbours import rows_fit  # the stored rows are a (width, n) int32 array like the Verlet list's

__all__ = ["TotalLagrangian"]


class TotalLagrangian:
    """Deformation gradient, stress and momentum of the total-Lagrangian bodies of a scene.

    Arrays (shape (n,), the scene's particles; entries of other formulations unused):
    X reference positions [m], u displacements x - X [m] (integrated by the core with x), vol reference volumes
    [m^3] (m^2 in 2D), H displacement gradient F - I relative to the reference [-], Q first Piola-Kirchhoff stress
    times the inverse shape matrix [Pa], hg_C V Q less the per-particle part of the hourglass force [Pa m^3] and
    hg_q its other part [Pa/m], e_hg the hourglass energy a particle holds [J/kg], s_u deviatoric stress in the
    frame of the polar rotation [Pa] (hypoelastic materials), H0 deformation of earlier references (with
    reference updates), counts the pairs of each particle and pairs their rows of `width` by column ("grid": pairs
    holds the particle ids sorted by reference cell, cell_start / cell_end their range per cell), Minv the
    (pseudo-)inverse shape matrices, null_dir their missing direction (shells), rank the number of directions the
    pairs span.
    """

    NAME = "total_lagrangian"
    needs_grid = False
    STATE = ("X", "u", "vol", "s_u", "H0", "e_hg", "hg_kappa")  # what a restart needs (the pairs are rebuilt from X)

    def __init__(self, solver):
        from ..kernels import materials as KM

        self.solver = solver
        self.k = solver.kernels.total
        p = solver.pipeline
        m = solver.model
        n = m.n
        real = solver.real
        core = solver.core
        hypo = KM.HYPOELASTIC in p.elasticity_kinds
        self.stretch_max = solver.settings.reference_update_stretch
        with wp.ScopedDevice(solver.device):
            self.X = wp.clone(solver.state.x)
            self.u = wp.zeros(n, dtype=wp.vec3d)  # float64 in every precision (kernels/core.py)
            self.vol = wp.array((m.mass.numpy().astype(np.float64) / m.rho0_particle).astype(m.mass.numpy().dtype),
                                dtype=real)
            self.H = wp.zeros(n, dtype=core.mat33)
            self.Q = wp.zeros(n, dtype=core.mat33)
            hg = p.hourglass
            self.hg_C = wp.zeros(n if hg else 1, dtype=core.mat33)
            self.hg_q = wp.zeros(n if hg else 1, dtype=core.vec3)
            self.e_hg = wp.zeros(n if hg else 1, dtype=real)
            self.f_av = wp.zeros(n if p.av_switch else 1, dtype=real)  # Balsara factor [-], set each step
            self.hg_kappa = wp.full(n if hg else 1, 1.0e30, dtype=real)  # none yet: the first pass sets alpha E
            self.s_u = wp.zeros(n if hypo else 1, dtype=core.vec6)
            self.H0 = wp.zeros(n if p.reference_update else 1, dtype=core.mat33)
            self.Minv = wp.zeros(n, dtype=core.mat33)
            self.null_dir = wp.zeros(n, dtype=core.vec3)
            self.rank = wp.zeros(n, dtype=wp.int32)
        self.grid_source = p.tl_pairs == "grid"
        self.reference_updates = 0
        self.build_pairs()

    # ------------------------------------------------------------------ reference configuration
    def build_pairs(self):
        """The reference cell list, the pair list ("stored") and the shape matrices of the reference configuration
        X (on the device)."""
        sv = self.solver
        m = sv.model
        n = m.n
        dim = m.dim
        radius = SUPPORT_FACTOR * m.h
        lo, hi = sv.particle_box(self.X)
        # cells of radius / tl_sweep (kernels' SWEEP by default), larger where a sparse box would need more than 2n of them (still correct: the
        # swept cells then reach further than the radius)
        ext = np.maximum(hi - lo, 0.0)[:dim]
        cell = radius / sv.pipeline.tl_sweep
        cap = max(2 * n, 1024)
        if np.prod(np.floor(ext / cell) + 1.0) > cap:
            cell = max(cell, float(np.prod(ext + cell)) ** (1.0 / dim) / cap ** (1.0 / dim))
            while np.prod(np.floor(ext / cell) + 1.0) > cap:
                cell *= 1.1
        dims = [int(np.floor(e / cell)) + 1 for e in ext] + [1] * (3 - dim)
        n_cells = dims[0] * dims[1] * dims[2]
        real, vec3 = sv.real, sv.k.vec3
        self.cell_args = [vec3(*[float(v) for v in lo]), real(1.0 / cell), wp.vec3i(*dims)]
        with wp.ScopedDevice(sv.device):
            keys = wp.zeros(2 * n, dtype=wp.int32)
            ids = wp.zeros(2 * n, dtype=wp.int32)
            wp.launch(self.k.cell_keys, dim=n, inputs=[self.X, m.is_total, *self.cell_args], outputs=[keys, ids])
            wp.utils.radix_sort_pairs(keys, ids, n)
            self.cell_start = wp.zeros(n_cells, dtype=wp.int32)
            self.cell_end = wp.zeros(n_cells, dtype=wp.int32)
            wp.launch(self.k.cell_bounds, dim=n, inputs=[keys[:n], n_cells],
                      outputs=[self.cell_start, self.cell_end])
            ids = wp.clone(ids[:n])
            del keys
            cells = [*self.cell_args, self.cell_start, self.cell_end, ids]
            counts = wp.zeros(n, dtype=wp.int32)
            wp.launch(self.k.count_pairs, dim=n, inputs=[self.X, m.group, m.is_total, real(radius), *cells],
                      outputs=[counts])
            cn = counts.numpy()
            self.n_pairs = int(cn.sum(dtype=np.int64))
            self.width = int(cn.max()) if n else 0  # the stored rows' width: the longest row
            held = 4 * self.pairs.size if getattr(self, "pairs", None) is not None and not self.grid_source else 0
            if not self.grid_source and not rows_fit(sv.device, n, self.width, held):
                from ..errors import CaseError

                raise CaseError(sv.settings.case_path, f"{n} particles in rows of {self.width} reference pairs "
                                f"({4e-9 * n * self.width:.1f} GB) do not fit the device's free memory as a stored "
                                f'list; set pairs = "grid" (the same results, no list)',
                                key="total_lagrangian.pairs")
            self.counts = counts
            if self.grid_source:
                self.pairs = ids.reshape((1, max(n, 1))) if n else wp.zeros((1, 1), dtype=wp.int32)
            else:
                self.pairs = None  # the old rows released first (a reference update)
                self.pairs = wp.zeros((max(self.width, 1), max(n, 1)), dtype=wp.int32)
                wp.launch(self.k.fill_pairs, dim=n, inputs=[self.X, m.group, m.is_total, real(radius), *cells],
                          outputs=[self.pairs])
                # the passes do not sweep the cells: drop the list
                self.cell_start = wp.zeros(1, dtype=wp.int32)
                self.cell_end = wp.zeros(1, dtype=wp.int32)
                del ids
            wp.launch(self.k.shape_matrix, dim=n, inputs=[self.X, self.vol, *self.pair_args(), sv.real(m.h)],
                      outputs=[self.Minv, self.null_dir, self.rank])
        sv.graph = None

    def pair_args(self):
        """The kernels' arguments that say where the pairs are: counts, pairs, group, lo, 1 / cell, dims,
        cell_start, cell_end, the support radius."""
        m = self.solver.model
        return [self.counts, self.pairs, m.group, *self.cell_args, self.cell_start, self.cell_end,
                self.solver.real(SUPPORT_FACTOR * m.h)]

    def host_requests(self, request):
        """A pair stretched past `total_lagrangian.reference_update_stretch`: the current configuration becomes
        the reference (state carried over), and the pairs are rebuilt from it."""
        from ..kernels.core import REQUEST

        if not request & REQUEST.REFERENCE_UPDATE:
            return False
        sv = self.solver
        wp.launch(self.k.new_reference, dim=sv.model.n, inputs=[sv.model.is_total, sv.state.s, self.H],
                  outputs=[self.X, self.u, self.vol, self.H0, self.s_u, sv.state.e, self.e_hg], device=sv.device)
        self.build_pairs()
        self.reference_updates += 1
        return True

    # ------------------------------------------------------------------ stages
    def initialize(self):
        pass

    def stress(self):
        """The deformation pass alone: F, stress, density, energy at the current displacements u and velocities.
        It applies one step's increments (stress rate, plastic strain, energy) over the solver's last dt: call it
        once per step (forces() does)."""
        sv = self.solver
        m, s, st, r = sv.model, sv.settings, sv.state, sv.real
        wp.launch(
            self.k.deformation,
            dim=m.n,
            inputs=[self.X, self.u, st.v, self.vol, *self.pair_args(), self.Minv, self.null_dir, self.H0,
                    m.is_total, m.material_id, m.materials, r(m.h), sv.ctrl, r(s.rho_ratio[0]), r(s.rho_ratio[1]),
                    sv.cond, st.rho, st.drho, st.s, st.p, st.e, st.eps_p, st.w_p, self.s_u, r(s.hourglass),
                    self.hg_kappa, self.e_hg],
            outputs=[st.c, self.H, self.Q, self.hg_C, self.hg_q, self.f_av, sv.istate, sv.trip_ids],
            device=sv.device,
        )

    def forces(self):
        """The deformation pass, then the momentum pass."""
        sv = self.solver
        m, s, st, r = sv.model, sv.settings, sv.state, sv.real
        self.stress()
        wp.launch(
            self.k.momentum,
            dim=m.n,
            inputs=[self.X, self.u, st.v, m.mass, self.vol, *self.pair_args(), self.H, self.Q, self.hg_C,
                    self.hg_q, self.hg_kappa, m.is_total, m.material_id, m.materials, st.rho, st.c, self.f_av, r(m.h),
                    r(s.alpha), r(s.beta), r(s.epsilon), r(s.hourglass),
                    r(self.stretch_max if self.stretch_max is not None else 1.0e30),
                    r(s.cfl), r(s.force_cfl), sv.cond],
            outputs=[st.a, sv.dedt_visc, sv.dt_cand, self.e_hg, sv.istate],
            device=sv.device,
        )

    # ------------------------------------------------------------------ queries and restarts
    def pair_counts(self):
        """Reference neighbours per particle (numpy, shape (n,))."""
        return self.counts.numpy()

    def checkpoint_arrays(self):
        out = {k: getattr(self, k).numpy() for k in self.STATE}
        out["reference_updates"] = np.asarray(self.reference_updates, dtype=np.int64)
        return out

    def restore_arrays(self, arrays):
        for k in self.STATE:
            getattr(self, k).assign(arrays[k])
        self.reference_updates = int(arrays["reference_updates"])
        self.build_pairs()
