"""Device code of sph_warp: Warp kernels and functions only (installed as `sph_warp.kernels`).

Each module builds its kernels through a factory that takes the compile-time choices of a scene (dimension,
precision, smoothing kernel, physics switches), so one generic kernel serves every specialisation and a
scene compiles only the terms it uses.

- smoothing:  smoothing kernels W and dW/dr (cubic spline, Wendland C2, quartic), 1D/2D/3D
- tensor:     symmetric-tensor helpers
- materials:  material-table layout, equations of state, J2 radial return
- solid:      the elastic-plastic SPH step (strain rate, stress, momentum, time step, integration)
- neighbours: neighbour lists and SPH interpolation to points
- voxels:     3D Haar approximation, brightness windows, connected-component labelling
- operators:  gradient operators of Matsubara et al. (SPH1, SPH2, MPS, MLS, kernel-gradient corrected)
- render:     particle-to-grid splat, volume ray caster, slices
"""

import warp as wp

__all__ = ["forward_module"]


def forward_module(name):
    """The Warp module `name`, set to build forward kernels only: nothing in sph_warp is differentiated, and
    the adjoint kernels would about double every compile (the CPU test suite's first run, each new scene)."""
    module = wp.get_module(name)
    module.options["enable_backward"] = False
    return module
