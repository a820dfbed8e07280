"""Reproduce the residual pressure of a two-material body after an impact (open question of issue 5).

A 3D ball (radius 11 mm, 1 mm voxels): a 3 mm shell of the head cases' bone around a core of their brain, at
30 m/s onto a rigid wall. Prints the volume-weighted mean pressure of each material per frame. Measured on the
CPU (2026-12-12): after the rebound the core stays at about +240 kPa and the shell at -210 kPa from 0.4 to 1.2 ms,
while a free elastic shell around a fluid core should relax to zero.

    PYTHONPATH=. python3 tools/residual_ball.py [--device cpu] [--out DIR] [--end-time 1.2e-3] [--form volume]
"""

import argparse
import os
import tempfile

import h5py
import numpy as np


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", default=None)
    p.add_argument("--end-time", type=float, default=1.2e-3)
    p.add_argument("--form", default="mass", choices=("mass", "volume"), help="simulation.sph_form")
    a = p.parse_args()
    import warp as wp

    wp.config.quiet = True
    from sph_warp import parse_case
    from sph_warp.simulation import Simulation

    out = a.out or tempfile.mkdtemp(prefix="residual_ball_")
    os.makedirs(out, exist_ok=True)
    n, dx = 24, 1.0e-3
    c = (np.arange(n) - (n - 1) / 2) * dx
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    r = np.sqrt(x**2 + y**2 + z**2)
    vol = np.where(r < 11e-3, 1000.0, -1000.0)
    vol = np.where(r < 8e-3, 35.0, vol).astype(np.float32)
    npy = os.path.join(out, "ball.npy")
    np.save(npy, vol)
    text = f"""
[simulation]
dimension = 3
end_time = {a.end_time}
output_interval = 1.0e-4
cfl = 0.3
precision = "f32"
sph_form = "{a.form}"
[artificial_viscosity]
alpha = 0.5
beta = 1.0
[materials.bone]
density = 2100.0
youngs_modulus = 10.0e9
poisson_ratio = 0.22
[materials.brain]
density = 1040.0
shear_modulus = 7.0e3
eos = {{ type = "linear", bulk_modulus = 2.19e9 }}
[[bodies]]
name = "ball"
shape = {{ type = "voxels", path = "{npy}", spacing = [{dx}, {dx}, {dx}], origin = [{c[0]}, {c[0]}, {c[0] + 0.0125}], labels = {{ core = [0.0, 50.0], shell = [500.0, 2000.0] }}, materials = {{ core = "brain", shell = "bone" }} }}
velocity = [0.0, 0.0, -30.0]
[[walls]]
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
"""
    sim = Simulation(parse_case(text, os.path.join(out, "ball.toml")), device=a.device)
    res = sim.run(out_dir=out, quiet=True)
    with h5py.File(res.path) as f:
        mid = f["particles/material_id"][:]
        names = [str(s) for s in f["particles"].attrs["material_names"]]
        m = f["particles/mass"][:]
        force = f["walls/force"][:]
        print(f"{len(m)} particles; t [ms], wall force [N], sum p V [J], mean pressure per material [kPa]")
        for k in sorted(f["frames"].keys()):
            g = f["frames/" + k]
            t, pr, v = g.attrs["time"], g["pressure"][:], m / g["rho"][:]
            fw = np.linalg.norm(force[np.argmin(abs(force[:, 0] - t)), 1:4])
            means = "  ".join(f"{nm} {np.sum(pr[mid == q] * v[mid == q]) / np.sum(v[mid == q]) / 1e3:8.1f}"
                              for q, nm in enumerate(names) if np.any(mid == q))
            print(f"{t * 1e3:6.3f}  {fw:9.1f}  {np.sum(pr * v):9.4f}  {means}")


if __name__ == "__main__":
    main()
