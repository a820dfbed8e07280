"""Compile the renderer's splat and grid modules for a CUDA arch without a GPU (NVRTC only): catches CUDA-only
compile errors (and differences between Warp versions) before a device lease: the splat, grid and ray-cast
modules for both grid precisions.

    PYTHONPATH=/path/to/other/warp:. python3 tools/aot_check.py [arch]
"""
import sys
import tempfile

import warp as wp

wp.config.quiet = True
wp.init()
from sph_warp import render  # noqa: E402

arch = int(sys.argv[1]) if len(sys.argv) > 1 else 90
out = tempfile.mkdtemp(prefix="aot_")
mods = [render._splat_kernels(kind, dim, real, prec).module for kind in ("cubic_spline", "wendland_c2")
        for dim in (3, 2) for real in (wp.float32, wp.float64) for prec in ("f32", "f16")]
for prec in ("f32", "f16"):
    mods.append(render._grid_kernels(prec).module)
    for shading in ("none", "cell", "central"):
        kernel = render._raycast_kernel(shading, True, prec)
        mods.append(kernel.module)
for m in mods:
    wp.compile_aot_module(m, arch=arch, use_ptx=False, module_dir=out)
    print("ok", m.name, flush=True)
print(f"warp {wp.__version__}: {len(mods)} modules compiled for sm_{arch} in {out}")
