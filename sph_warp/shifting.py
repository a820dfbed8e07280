"""Host side of particle shifting (kernels/shifting.py): which particles are shifted, the stage's launch and what a
restart needs."""

import numpy as np
import warp as wp

from .kernels import materials as KM

__all__ = ["ParticleShifting"]


class ParticleShifting:
    """Shifting of the fluid particles of a scene ([particle_shifting]).

    After the force stages of a step, `forces()` writes each fluid particle's concentration gradient (its normal
    part removed at a free surface) to `shift` [1/m]; the next step's drift moves the particle by
    -A h |v| dt shift (A = particle_shifting.coefficient). Fluid particles: updated-Lagrangian, of a material with
    shear modulus 0, neither fixed nor clamped by a [[constraints]] region (fluid[i] = 1).
    """

    NAME = "particle_shifting"

    def __init__(self, solver, settings):
        self.solver = solver
        m = solver.model
        self.k = solver.kernels.shifting
        mats = m.materials.numpy()
        mid = m.material_id.numpy()
        kind = m.is_total.numpy()
        updated = kind == 0 if len(kind) == m.n else np.full(m.n, bool(kind[0] == 0))
        fluid = updated & (mats[mid, KM.SHEAR] == 0.0) & (m.constraint_id.numpy() < 0)
        self.R = float(settings["anti_clumping"])
        self.div_surface = float(settings["surface_divergence"])
        with wp.ScopedDevice(solver.device):
            self.fluid = wp.array(fluid.astype(np.int32), dtype=wp.int32)
            self.shift = wp.zeros(m.n, dtype=solver.core.vec3)
        self.ah = solver.real(float(settings["coefficient"]) * m.h)  # A h [m] of D = A h |v| dt

    def forces(self):
        """The concentration gradient at the current positions (the grid, and the list where the scene keeps one,
        built on them)."""
        sv = self.solver
        m, st, r = sv.model, sv.state, sv.real
        wp.launch(self.k.shift_gradient, dim=m.n,
                  inputs=[sv.grid_id, *sv.updated._pairs(), st.x, m.mass, st.rho, m.is_total, m.group, self.fluid,
                          r(m.h), r(m.spacing), r(self.R), r(self.div_surface), sv.cond],
                  outputs=[self.shift], device=sv.device)

    def checkpoint_arrays(self):
        return {"shift": self.shift.numpy()}

    def restore_arrays(self, arrays):
        """The shift of a checkpoint that has one (a run without shifting has none: the restart's force stages
        compute it from the restored positions)."""
        if "shift" in arrays:
            self.shift.assign(arrays["shift"])
