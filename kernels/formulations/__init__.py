"""Force stages of the SPH formulations, over the shared core of kernels/core.py.

- updated_lagrangian: neighbours and gradients in the current configuration, hypoelastic stress rate
  (Libersky & Petschek; Lu et al., Lu et al.); solids at extreme deformation and fluids.
- total_lagrangian:   a fixed pair list and corrected kernel gradients in the reference configuration, stress
  from the deformation gradient (Vignjevic et al. 2006; Ganzenmueller 2015); solids that stay coherent.

Each module imports nothing but Warp (and this package's siblings).
"""
