"""Where a float16 grid's image differs from the float32 one: the naive baseline's ball (render_bench.ball) at the
baseline's density of particles per node (10^6 on 512^3 scaled to the grid asked for), splatted with h = dx onto
an f32 and an f16 grid; the image of each shading and light against f32's, then node values and their
neighbour differences, f16 against f32.

    python3 tools/f16_image_error.py [--grid 128] [--image 256] [--device cpu]

Prints tables (RGBA levels of 255; node values as the field, here 1 - r/0.45 in [0, 1])."""
import argparse
import math

import numpy as np
import warp as wp

from sph_warp.render import Camera, VolumeRenderer
from sph_warp.render_bench import _baseline_tf, ball


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=128)
    ap.add_argument("--image", type=int, default=256)
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args()
    wp.config.quiet = True
    npart = int(round(1e6 * (a.grid / 512) ** 3))
    x, f = ball(npart)
    vol_each = 4.0 / 3.0 * math.pi * 0.45**3 / npart
    rs = {}
    for prec in ("f32", "f16"):
        r = VolumeRenderer((0, 0, 0), (1, 1, 1), resolution=a.grid, device=a.device, precision=prec)
        r.splat(wp.array(x, dtype=wp.vec3, device=a.device), wp.array(f, dtype=wp.float32, device=a.device),
                wp.full(npart, vol_each, dtype=wp.float32, device=a.device), r.dx)
        rs[prec] = r
    tf = _baseline_tf(rs["f32"].dx)
    cam = Camera.look_at((0.5, 0.5, -1.2), (0.5, 0.5, 0.0), up=(0.0, 1.0, 0.0),
                         fov=2.0 * math.degrees(math.atan(0.5)))
    print(f"{npart} particles on {a.grid}^3, h = dx, {a.image}^2 image, {a.device}")
    print("| shading | light (ambient, diffuse, specular, shininess) | max | mean | channels off by > 2 |")
    print("| --- | --- | --- | --- | --- |")
    for shading, light in (("none", None), ("cell", (0.3, 0.7, 0.3, 24.0)), ("cell", (0.3, 0.7, 0.0, 24.0)),
                           ("cell", (0.3, 0.0, 0.3, 24.0)), ("central", (0.3, 0.7, 0.3, 24.0))):
        kw = {} if light is None else {"light": light}
        im = {p: r.render(cam, tf, a.image, a.image, shading=shading, termination=0.98, **kw).numpy().astype(int)
              for p, r in rs.items()}
        d = np.abs(im["f32"] - im["f16"])
        print(f"| {shading} | {light or '-'} | {d.max()} | {d.mean():.3f} | {100.0 * (d > 2).mean():.2f} % |")
    s32 = rs["f32"].sums.numpy().astype(np.float64)
    s16 = rs["f16"].sums.numpy().astype(np.float64)
    lo, hi = (float(v) for v in rs["f16"].encoding_bounds.numpy())
    shown = s32[..., 1] > 1e-3
    with np.errstate(invalid="ignore", divide="ignore"):
        v32 = s32[..., 0] / s32[..., 1]
        v16 = lo + (hi - lo) * s16[..., 0] / s16[..., 1]
    q = (0.5, 0.99)
    print("\n| node quantity (S1 > 1e-3) | median | 99 % |")
    print("| --- | --- | --- |")
    print("| S1, f32 | %.3g | %.3g |" % tuple(np.quantile(s32[..., 1][shown], q)))
    print("| value error f16 - f32 | %.2e | %.2e |" % tuple(np.quantile(np.abs(v16 - v32)[shown], q)))
    both = shown[:, :, 1:] & shown[:, :, :-1]
    d32 = np.diff(v32, axis=2)[both]
    d16 = np.diff(v16, axis=2)[both]
    print("| neighbour difference of the value (x), f32 | %.2e | %.2e |" % tuple(np.quantile(np.abs(d32), q)))
    print("| its error in f16 | %.2e | %.2e |" % tuple(np.quantile(np.abs(d16 - d32), q)))


if __name__ == "__main__":
    main()
