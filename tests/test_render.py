"""The volume renderer (sph_warp.render, sph_warp.movie): splat, ray caster, isosurfaces, slices, movies, CLI.

Small sizes: every test runs in seconds on the CPU backend (most of the time is compiling the kernels once).
"""

import argparse
import json
import os

import h5py
import numpy as np
import pytest
import warp as wp

from sph_warp import parse_case
from sph_warp.errors import InputError
from sph_warp.neighbours import interpolate
from sph_warp.kernels.render import BIG, BRICK, DEN_EPS_F16
from sph_warp.render import Camera, TransferFunction, VolumeRenderer, colorbar_width, png_bytes, save_mesh

R = 0.01  # sphere radius [m]


def lattice_sphere(radius, dx, center=(0.0, 0.0, 0.0)):
    g = np.arange(-radius, radius + 1e-12, dx)
    p = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    return p[np.linalg.norm(p, axis=1) <= radius] + np.asarray(center)


def impact_parameters(cam, width, height, center=(0.0, 0.0, 0.0)):
    """Distance [m] from `center` to the ray of every pixel."""
    d = cam.rays(width, height)
    w = np.asarray(center) - cam.eye
    return np.linalg.norm(w[None, None, :] - (d @ w)[..., None] * d, axis=-1)


def distance_volume(res, center=(0.0, 0.0, 0.0), device="cpu", precision="f32"):
    """A renderer holding v = R - |y - center| (a sphere of radius R where v > 0), coverage 1 everywhere."""
    c = np.asarray(center, dtype=np.float64)
    r = VolumeRenderer(c - 1.3 * R, c + 1.3 * R, resolution=res, device=device, precision=precision)
    r.load_volume(R - np.linalg.norm(r.node_positions() - c, axis=-1))
    return r


# ---------------------------------------------------------------------------------------------------- splat
@pytest.mark.parametrize("dim,h_over_dx,res,real", [(3, 1.3, 20, "f32"), (3, 3.0, 44, "f64"), (2, 1.3, 60, "f32")],
                         ids=["3d", "3d-long-h-f64", "2d"])
def test_splat_is_the_shepard_sph_interpolation(device, dim, h_over_dx, res, real):
    """Every node holds sum V f W / sum V W and sum V W of the particles, as the tested gather interpolation
    (sph_warp.neighbours.interpolate, fp64) gives them at the node positions; constants are reproduced.
    With h = 3 dx_p on a grid of 2 nodes per dx_p the support (12 nodes) reaches 3 macro cells (the value
    ranges are dilated); the 2D grid is one layer of nodes."""
    dx = 1.0e-3
    h = h_over_dx * dx
    p = lattice_sphere(4.0e-3, dx, center=(0.2e-3, -0.1e-3, 0.3e-3))
    if dim == 2:
        p = np.unique(p * [1.0, 1.0, 0.0], axis=0)
    f = 1.0e8 * (1.0 + 2.0 * p[:, 0] / R - p[:, 2 if dim == 3 else 1] / R)  # a linear field [Pa]
    vol = np.full(len(p), dx**dim)
    r = VolumeRenderer.around(p, h=h, resolution=res, device=device, dim=dim)
    assert r.dx < h  # several nodes per smoothing length
    assert (r.dims[2] == 1) == (dim == 2)
    npr, vec, sca = (np.float64, wp.vec3d, wp.float64) if real == "f64" else (np.float32, wp.vec3, wp.float32)
    xa = wp.array(p.astype(npr), dtype=vec, device=device)
    va = wp.array(vol.astype(npr), dtype=sca, device=device)
    r.splat(xa, wp.array(f.astype(npr), dtype=sca, device=device), va, h)
    ref, wsum = interpolate(p, vol, f, r.node_positions().reshape(-1, 3), h, dim=dim, device=device)
    cov = r.coverage().reshape(-1)
    val = r.values().reshape(-1)
    # fp32 sums of n terms with partial sums <= max S1 (~1): |error| <= n 2^-24 max S1 in any summation order;
    # n <= the lattice points within 2h of a node (a ball of radius 2h + half the lattice cell's diagonal); plus
    # each term's own fp32 rounding (W evaluated in fp32 to a few ulps, the product, the cast): 5 more ulps
    terms = (4.0 / 3.0 if dim == 3 else 1.0) * np.pi * (2.0 * h_over_dx + np.sqrt(dim) / 2.0) ** dim
    eps = (terms + 5.0) * 2.0**-24
    np.testing.assert_allclose(cov, wsum, rtol=0, atol=eps * wsum.max())
    reached = wsum > 1e-3
    assert reached.sum() > 1000 and (~reached).sum() > 1000
    # S0 = sum w f errs by <= eps S1 max|f| and S1 by <= eps S1: S0/S1 by <= 2 eps max|f|
    assert np.abs(val[reached] - ref[reached]).max() < 2.0 * eps * np.abs(f).max()
    assert np.all(val[wsum == 0.0] == 0.0) and np.all(cov[wsum == 0.0] == 0.0)
    lo, hi = r.value_range()  # macro-cell bounds hold every node value (S0 / S1 to its rounding, as below)
    slack = 2.0 * eps * max(abs(lo), abs(hi))
    assert lo - slack <= val[reached].min() and hi + slack >= val[reached].max()
    # Shepard normalisation reproduces a constant wherever a particle reaches
    r.splat(xa, wp.full(len(p), 3.5e7, dtype=sca, device=device), va, h)
    v = r.values().reshape(-1)
    assert np.abs(v[cov > 1e-6] / 3.5e7 - 1.0).max() < 2.0 * eps  # the same fp32 bound on S0 and S1, relative


def test_f16_grid_holds_the_sums_to_half_precision_rounding(device):
    """The f16 grid stores (sum V W (f - f0)/scale, sum V W) with (f0, f0 + scale) the bounds of the values, each sum
    rounded to float16 (unit roundoff u = 2^-11) at every one of its K atomic adds. For K non-negative terms
    rounded to nearest in any order, |error| <= gamma_K S + a with gamma_K = K u / (1 - K u) (plus each term's
    float32 rounding, 6 ulps) and a = K 2^-25 (half the spacing of float16's subnormals, below 2^-14, where the
    rounding is absolute: the support's tails). With 0 <= S0' <= S1, S0'/S1 then errs by <= 2 (gamma S1 + a) /
    ((1 - gamma) S1 - a), the decoded value by that times scale plus float32 rounding. K is counted node by node
    (the particles within 2h). The grid counts S1 <= 2^-14 as empty (DEN_EPS_F16): at every node it shows the
    bound stays below about 4 K u of the range. A node one particle reaches holds its float32 weight rounded once
    to float16, bit for bit; a constant field decodes exactly. The field has a large offset (1e8 Pa +- 60 %) that
    plain float16 sums of f V W could not resolve."""
    dx = 1.0e-3
    h = 1.3 * dx
    p = lattice_sphere(4.0e-3, dx, center=(0.2e-3, -0.1e-3, 0.3e-3))
    f = 1.0e8 * (1.0 + 0.4 * p[:, 0] / R - 0.2 * p[:, 2] / R)
    vol = np.full(len(p), dx**3)
    xa = wp.array(p.astype(np.float32), dtype=wp.vec3, device=device)
    va = wp.array(vol.astype(np.float32), dtype=wp.float32, device=device)
    fa = wp.array(f.astype(np.float32), dtype=wp.float32, device=device)
    r16 = VolumeRenderer.around(p, h=h, resolution=22, device=device, precision="f16")
    r32 = VolumeRenderer.around(p, h=h, resolution=22, device=device)
    r16.splat(xa, fa, va, h)
    r32.splat(xa, fa, va, h)
    assert r16.sums.numpy().dtype == np.float16 and r16.sums.numpy().nbytes * 2 == r32.sums.numpy().nbytes
    f0, f1 = r16.encoding_bounds.numpy()
    assert f0 == f.astype(np.float32).min() and f1 == f.astype(np.float32).max()
    nodes = r16.node_positions().reshape(-1, 3)
    K = (np.linalg.norm(nodes[:, None, :] - p[None, :, :], axis=-1) < 2.0 * h).sum(axis=1)
    ref, wsum = interpolate(p, vol, f, nodes, h, dim=3, device=device)
    cov = r16.coverage().reshape(-1)
    val = r16.values().reshape(-1)
    u = 2.0**-11
    gamma = K * u / (1.0 - K * u) + 6.0 * 2.0**-24
    a = K * 2.0**-25
    assert np.all(np.abs(cov - wsum) <= gamma * wsum + a)
    reached = wsum > 1e-3
    assert reached.sum() > 1000 and (K[reached] == 1).sum() > 50
    scale = float(f1) - float(f0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = 2.0 * (gamma * wsum + a) / ((1.0 - gamma) * wsum - a)
    bound = ratio * scale + 4.0 * 2.0**-24 * (abs(float(f0)) + scale)
    shown = cov > DEN_EPS_F16  # every node the f16 grid counts as covered, the support's tails included
    assert shown.sum() > reached.sum()
    assert np.all(np.abs(val[shown] - ref[shown]) <= bound[shown])
    assert np.all(bound[shown] <= 4.0 * K[shown] * u * (1.0 + 0.01 * K[shown]) * scale)  # the documented ~4 K u
    assert np.all(val[~shown] == 0.0) and np.all(cov[wsum == 0.0] == 0.0)
    single = K == 1
    np.testing.assert_array_equal(r16.sums.numpy()[..., 1].reshape(-1)[single],
                                  r32.sums.numpy()[..., 1].reshape(-1)[single].astype(np.float16))
    print(f"f16 grid: value error max {np.abs(val - ref)[shown].max() / scale:.2e} of the range (bound at the "
          f"worst node {bound[shown].max() / scale:.2e}), K up to {K.max()}")
    r16.splat(xa, wp.full(len(p), 3.5e7, dtype=wp.float32, device=device), va, h)
    v = r16.values().reshape(-1)
    assert np.all(v[r16.coverage().reshape(-1) > DEN_EPS_F16] == np.float32(3.5e7))


def test_f16_grid_of_isolated_particles_is_each_weight_rounded_once(device):
    """Particles farther than 4h apart (jittered, so their support rows start at every alignment of the 4-node
    groups): every node gets one particle's weight or nothing, so its f16 S1 is the f32 grid's S1 rounded to
    float16, bit for bit (a lost, doubled or misplaced lane of a 16-byte add would show), and its value errs by
    at most two float16 roundings of S0'/S1 <= 1 (2^-10 (1 + 2^-10)) of the range, where S1 is a normal float16
    (>= 2^-14), plus the float32 decoding."""
    h = 1.0e-3
    rng = np.random.default_rng(3)
    g = np.arange(4) * 5.0 * h
    p = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    p = p + rng.uniform(-0.4 * h, 0.4 * h, p.shape)  # neighbours stay >= 4.2 h apart
    f = 2.0e5 + 1.0e5 * rng.standard_normal(len(p))
    args = (wp.array(p.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(f.astype(np.float32), dtype=wp.float32, device=device),
            wp.full(len(p), 0.9 * h**3, dtype=wp.float32, device=device), h)
    r16 = VolumeRenderer.around(p, h=h, resolution=47, device=device, precision="f16")
    r32 = VolumeRenderer.around(p, h=h, resolution=47, device=device)
    assert 2.0 < h / r16.dx < 3.0  # rows of up to ~10 nodes
    r16.splat(*args)
    r32.splat(*args)
    nodes = r16.node_positions().reshape(-1, 3)
    near = np.linalg.norm(nodes[:, None, :] - p[None, :, :], axis=-1) < 2.0 * h
    assert near.sum(axis=1).max() == 1
    s16, s32 = r16.sums.numpy().reshape(-1, 2), r32.sums.numpy().reshape(-1, 2)
    np.testing.assert_array_equal(s16[:, 1], s32[:, 1].astype(np.float16))
    normal = s32[:, 1] >= 2.0**-14
    assert normal.sum() > 5000
    f0, f1 = (float(b) for b in r16.encoding_bounds.numpy())
    fj = f.astype(np.float32)[near.argmax(axis=1)]
    err = np.abs(r16.values().reshape(-1) - fj)[normal]
    assert err.max() <= 2.0**-10 * (1.0 + 2.0**-10) * (f1 - f0) + 4.0 * 2.0**-24 * (abs(f0) + (f1 - f0))


@pytest.mark.parametrize("precision", ["f32", "f16"])
def test_a_splat_after_other_splats_equals_a_splat_on_a_fresh_grid(device, precision):
    """Splatting body A (with a non-finite value and a particle outside the box), then body B, leaves the grid
    of a fresh renderer that splatted B only; so does a splat after a loaded volume. The non-finite value
    reaches exactly the nodes within its particle's support. (On a GPU the atomics add in another order: f32
    sums agree to 1e-6 of the largest, f16 ones node by node to twice the bound of
    test_f16_grid_holds_the_sums..., K being the particles within 2h of the node.)"""
    dx = 1.0e-3
    h = 1.3 * dx
    a = lattice_sphere(3.0e-3, dx, center=(-2.0e-3, 0.0, 0.0))
    b = lattice_sphere(2.5e-3, dx, center=(3.0e-3, 1.0e-3, -1.0e-3))
    lo, hi = np.array([-6e-3, -5e-3, -5e-3]), np.array([14e-3, 5e-3, 5e-3])

    def arrays(p, f):
        return (wp.array(p.astype(np.float32), dtype=wp.vec3, device=device),
                wp.array(np.asarray(f, dtype=np.float32), dtype=wp.float32, device=device),
                wp.full(len(p), dx**3, dtype=wp.float32, device=device))

    fa = 1.0 + a[:, 1] / R
    # a lone particle with a broken value writes NaN into its nodes: they must be cleared as well; and one
    # outside the box, within reach of its face
    a = np.vstack([a, [[12.0e-3, 0.0, 0.0]], [[-6.5e-3, 0.0, 0.0]]])
    fa = np.append(fa, [np.nan, 2.0])
    fb = 3.0 - b[:, 0] / R
    used = VolumeRenderer(lo, hi, resolution=41, device=device, precision=precision)
    fresh = VolumeRenderer(lo, hi, resolution=41, device=device, precision=precision)
    used.splat(*arrays(a, fa), h)
    near = np.linalg.norm(used.node_positions() - [12.0e-3, 0.0, 0.0], axis=-1) < 2.0 * h * (1.0 - 1e-5)
    np.testing.assert_array_equal(np.isnan(used.sums.numpy()).any(axis=-1), near)
    used.splat(*arrays(b, fb), h)
    fresh.splat(*arrays(b, fb), h)
    got, want = used.sums.numpy(), fresh.sums.numpy()
    assert np.count_nonzero(want[..., 1]) > 1000 and np.count_nonzero(want[..., 1] == 0.0) > 1000
    if wp.get_device(device).is_cpu:
        np.testing.assert_array_equal(got, want)
    elif precision == "f32":  # float atomics add in any order on a GPU
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6 * np.abs(want).max())
        np.testing.assert_array_equal(got == 0.0, want == 0.0)
    else:  # two orders of K float16 adds each: within twice the bound of test_f16_grid_holds_the_sums...
        K = (np.linalg.norm(used.node_positions()[..., None, :] - b, axis=-1) < 2.0 * h).sum(axis=-1)[..., None]
        gamma = K * 2.0**-11 / (1.0 - K * 2.0**-11) + 6.0 * 2.0**-24
        assert np.all(np.abs(got.astype(np.float64) - want) <= 2.0 * (gamma * np.abs(want) + K * 2.0**-25))
        np.testing.assert_array_equal(got == 0.0, want == 0.0)
    assert used.value_range() == fresh.value_range()
    used.load_volume(np.full(used.shape, 7.0), coverage=np.full(used.shape, 1e-9))  # below DEN_EPS everywhere
    used.splat(*arrays(b, fb), h)
    np.testing.assert_array_equal(used.sums.numpy() == 0.0, want == 0.0)


# ---------------------------------------------------------------------------------------------------- ray caster
@pytest.mark.parametrize("precision", ["f32", "f16"])
def test_uniform_sphere_renders_its_optical_depth(device, precision):
    """A sphere of radius R and uniform extinction kappa [1/m] renders to alpha = 1 - exp(-kappa 2 sqrt(R^2 - b^2))
    (b: the ray's distance from the centre) at two step sizes.

    The sphere is v = R - r on the grid (dx = R / 12.3) with opacity 1 for v > 0: the 0.5 opacity edge of the
    table sits exactly at v = 0, the table's ramp is w = 2R/255 wide, and trilinear interpolation of the
    concave v moves the surface inwards by at most dx^2 / (4R) (the interpolation error bound dx^2/8 times
    |laplacian r| = 2/R). So the rendered sphere lies between spheres of radius R -/+ delta,
    delta = dx^2/(4R) + w, and midpoint sampling at spacing dt adds less than dt to any chord. With the uint8
    quantisation of alpha (q = 0.5/255 / (1 - alpha) in optical depth) every pixel must satisfy
        kappa (L(R - delta) - dt) - q <= tau <= kappa (L(R + delta) + dt) + q,   L(s) = 2 sqrt(s^2 - b^2).
    Away from the silhouette the error must stay below kappa (dt + 2 delta) + q, and its mean (sampling
    errors cancel; absorption is per unit length) below kappa (dx^2 / (2R) + dt / 10). An f16 grid stores each
    loaded v relative to its range to 2^-12 of it (one rounding, coverage 1 exact): the surface moves by at most
    that much more (|grad v| = 1), added to delta and to the mean's bound."""
    r = distance_volume(33, device=device, precision=precision)
    dx = r.dx
    kappa = 0.75 / R  # optical depth 1.5 through the centre
    T = 256
    opacity = np.zeros(T)
    opacity[T // 2:] = 1.0
    tf = TransferFunction("grey", -R, R, opacity=opacity, extinction=kappa, size=T)
    cam = Camera.orbit((0.0, 0.0, 0.0), 37.0, 23.0, 4.0 * R, fov=35.0)
    W = H = 40
    b = impact_parameters(cam, W, H)

    def chord(s):
        return 2.0 * np.sqrt(np.clip(s * s - b * b, 0.0, None))

    lo_v, hi_v = (float(b) for b in r.encoding_bounds.numpy())
    stored = 2.0**-12 * (hi_v - lo_v) if precision == "f16" else 0.0
    delta = dx * dx / (4.0 * R) + 2.0 * R / (T - 1) + stored
    inner = b < R - 2.0 * dx
    assert inner.sum() > 400 and (b > R + dx).sum() > 200
    for step in (0.5, 0.25):
        dt = step * dx
        img = r.render(cam, tf, W, H, shading=False, step=step, termination=1.0).numpy()
        alpha = img[..., 3] / 255.0
        tau = -np.log(1.0 - alpha)
        q = (0.5 / 255.0) / (1.0 - alpha)
        assert np.all(tau <= kappa * (chord(R + delta) + dt) + q)
        assert np.all(tau >= kappa * (chord(R - delta) - dt) - q)
        err = tau - kappa * chord(R)
        assert np.abs(err[inner]).max() <= kappa * (dt + 2.0 * delta) + q[inner].max()
        assert abs(err[inner].mean()) <= kappa * (dx * dx / (2.0 * R) + 0.1 * dt + 2.0 * stored)
        assert np.all(img[b > R + delta + dx][..., :3] == 0)  # black background, nothing outside
        print(f"step {step}: max |tau - tau_exact| = {np.abs(err).max():.4f} (inner {np.abs(err[inner]).max():.4f}, "
              f"mean {err[inner].mean():+.4f}; kappa dt = {kappa * dt:.4f})")


def test_early_termination_changes_the_image_by_less_than_its_threshold(device):
    """Stopping a ray at opacity t leaves out at most (1 - t) of every channel (sample colours lie in [0, 1])."""
    r = distance_volume(25, device=device)
    tf = TransferFunction("viridis", -R, R, opacity=[(-R, 0.0), (0.0, 0.2), (R, 1.0)], extinction=8.0 / R)
    cam = Camera.orbit((0.0, 0.0, 0.0), -50.0, 35.0, 4.0 * R, fov=35.0)
    full = r.render(cam, tf, 32, 32, shading=True, termination=1.0).numpy().astype(int)
    assert (full[..., 3] > 0.95 * 255).sum() > 50  # many rays would terminate
    for t in (0.9, 0.98):
        cut = r.render(cam, tf, 32, 32, shading=True, termination=t).numpy().astype(int)
        diff = np.abs(cut - full).max()
        assert 0 < diff <= (1.0 - t) * 255 + 1, diff
        assert np.all(cut[..., 3] <= full[..., 3])
        print(f"termination {t}: max change {diff} of 255 (bound {(1 - t) * 255 + 1:.1f})")


_PROBES = {}


def _gradient_probe():
    """A kernel returning (S0, S1) and their gradients from `sample_cell` and `sample_grad` at given points."""
    if not _PROBES:
        from sph_warp.kernels.render import _make_sampling

        module = wp.get_module("test_render_gradient_probe")
        f = _make_sampling(module)

        @wp.kernel(module=module)
        def probe(sums: wp.array3d(dtype=wp.vec2f), g: wp.array(dtype=wp.vec3), dims: wp.vec3i,
                  out: wp.array2d(dtype=wp.vec2f)):
            i = wp.tid()
            v, gx, gy, gz = f.sample_cell(sums, g[i], dims)
            w, hx, hy, hz = f.sample_grad(sums, g[i], dims)
            out[i, 0] = v
            out[i, 1] = gx
            out[i, 2] = gy
            out[i, 3] = gz
            out[i, 4] = w
            out[i, 5] = hx
            out[i, 6] = hy
            out[i, 7] = hz

        _PROBES["probe"] = probe
    return _PROBES["probe"]


def test_both_gradients_are_exact_for_linear_sums_inside_on_faces_and_at_corners(device):
    """S0 and S1 linear in the grid coordinates: `sample_cell` (the trilinear cell's gradient) and `sample_grad`
    (central differences) return the exact value and gradient everywhere in the box, on its faces and at its
    corners included (a clamped cell of one node would lose the component across the face)."""
    dims = (6, 5, 4)  # x, y, z nodes
    k, j, i = np.meshgrid(np.arange(dims[2]), np.arange(dims[1]), np.arange(dims[0]), indexing="ij")
    a0, a1 = np.array([0.3, -0.5, 0.8]), np.array([0.02, 0.05, -0.03])
    s0 = 1.0 + a0[0] * i + a0[1] * j + a0[2] * k
    s1 = 0.6 + a1[0] * i + a1[1] * j + a1[2] * k
    sums = wp.array(np.stack([s0, s1], axis=-1).astype(np.float32), dtype=wp.vec2f, device=device)
    hi = np.array(dims, dtype=float) - 1.0
    rng = np.random.default_rng(3)
    inside = rng.random((40, 3)) * hi
    faces = rng.random((30, 3)) * hi
    faces[np.arange(30), np.arange(30) % 3] = np.where(np.arange(30) % 2, hi[np.arange(30) % 3], 0.0)
    corners = np.array([[x, y, z] for x in (0.0, hi[0]) for y in (0.0, hi[1]) for z in (0.0, hi[2])])
    g = np.vstack([inside, faces, corners])
    out = wp.zeros((len(g), 8), dtype=wp.vec2f, device=device)
    wp.launch(_gradient_probe(), dim=len(g), inputs=[sums, wp.array(g.astype(np.float32), dtype=wp.vec3, device=device),
                                                      wp.vec3i(*dims)], outputs=[out], device=device)
    got = out.numpy()
    want_v = np.stack([1.0 + g @ a0, 0.6 + g @ a1], axis=-1)
    for base, name in ((0, "cell"), (4, "central")):
        np.testing.assert_allclose(got[:, base], want_v, rtol=0, atol=1e-5, err_msg=name)
        for axis in range(3):
            np.testing.assert_allclose(got[:, base + 1 + axis], np.broadcast_to([a0[axis], a1[axis]], (len(g), 2)),
                                       rtol=0, atol=1e-5, err_msg=f"{name} d/d{'xyz'[axis]}")


@pytest.mark.parametrize("mode", ["cell", "central"])
def test_shading_normal_is_the_exact_gradient_of_a_linear_field(device, mode):
    """For f = a.y (coverage 1, opacity a linear ramp) the extinction density's gradient is along a everywhere,
    and both gradient modes are exact for linear fields: with a purely diffuse light (ka, kd, ks = 0.2, 0.8, 0)
    every shaded sample is its flat colour times ka + kd |a.d| / |a| for its ray d, so each pixel of the shaded
    image is that factor times the flat pixel, to uint8 rounding."""
    a = np.array([0.3, -0.5, 0.8])
    c = np.zeros(3)
    r = VolumeRenderer(c - R, c + R, resolution=17, device=device)
    r.load_volume(r.node_positions() @ a)
    vmax = 1.1 * R * np.abs(a).sum()  # every value inside the ramp: d(opacity)/df > 0 at every sample
    tf = TransferFunction("viridis", -vmax, vmax, opacity=np.linspace(0.0, 1.0, 256), extinction=40.0 / R)
    cam = Camera.orbit(c, 25.0, 35.0, 3.0 * R, fov=60.0)
    W, H = 32, 24
    light = (0.2, 0.8, 0.0, 1.0)
    flat = r.render(cam, tf, W, H, shading=False, termination=1.0).numpy().astype(float)
    lit = r.render(cam, tf, W, H, shading=mode, termination=1.0, light=light).numpy().astype(float)
    factor = 0.2 + 0.8 * np.abs(cam.rays(W, H) @ a) / np.linalg.norm(a)
    shows = flat[..., 3] > 20
    assert shows.sum() > 200 and np.ptp(factor[shows]) > 0.1  # many pixels, and the factor varies over them
    # |round(S C) - S round(C)| <= (1 + S) / 2 <= 1; on a GPU the two separately compiled kernels may contract
    # the sample positions differently (see the skipping test): one more uint8 step
    slack = 0 if wp.get_device(device).is_cpu else 1
    assert np.abs(lit[..., 3] - flat[..., 3]).max() <= slack  # shading changes colours, not opacity
    err = np.abs(lit[..., :3] - factor[..., None] * flat[..., :3])
    assert err.max() <= 1.0 + slack + 1e-9, err.max()
    print(f"{mode}: max |shaded - factor * flat| = {err.max():.3f} of 255 over {shows.sum()} pixels")


@pytest.mark.parametrize("reach", [3.5, 7.9, 11.5], ids=["r1", "r2", "r3"])
def test_macro_cells_bound_every_value_their_samples_can_read(device, reach):
    """Empty-space skipping is exact only if each macro cell's [min, max] holds the value of every particle that
    writes a node the cell's samples read ([mB, mB + B] per axis), and a cell marked empty (max < min) reads only
    zero nodes. Checked particle by particle for support radii of 3.5, 7.9 and 11.5 nodes (dilation by 1, 2 and 3
    cells: the fused range, the box filter and the separable one), on a grid of 41 x 31 x 23 nodes (along x one
    more sort cell than macro cells, along y and z not), with particles outside the box within reach and beyond,
    particles on sort-cell faces and a non-finite value (which must span (-BIG, BIG))."""
    rng = np.random.default_rng(7)
    hi = np.array([1.0, 0.75, 0.55])
    r = VolumeRenderer(np.zeros(3), hi, resolution=41, device=device)
    assert r.dims == (41, 31, 23)
    h = reach * r.dx / 2.0
    pts = np.vstack([rng.uniform(-0.3, 0.5, size=(300, 3)) * hi,  # inside, outside within reach and beyond
                     rng.uniform(1.6, 2.0, size=(20, 3)) * hi,  # far outside: touch nothing
                     np.stack(np.meshgrid(*[np.arange(-2, 12, 4) * r.dx] * 3, indexing="ij"), -1).reshape(-1, 3)])
    vals = rng.uniform(-1.0, 1.0, size=len(pts))
    vals[5] = np.nan
    r.splat(wp.array(pts.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(vals.astype(np.float32), dtype=wp.float32, device=device),
            wp.full(len(pts), 1.0e-9, dtype=wp.float32, device=device), h)
    mn, mx = r.macro_min.numpy(), r.macro_max.numpy()
    dims, md, B = np.array(r.dims), np.array(r.mdims), BRICK
    g = (pts.astype(np.float32) - r.lo) / r.dx
    rho = reach * (1.0 + 1.0e-6)
    checked = 0
    for gp, v in zip(g, vals.astype(np.float32)):
        n0 = np.maximum(np.ceil(gp - rho), 0).astype(int)
        n1 = np.minimum(np.floor(gp + rho), dims - 1).astype(int)
        if np.any(n1 < n0):
            continue  # reaches no node
        m0 = np.maximum(-(-n0 // B) - 1, 0)  # cells whose node range [mB, mB + B] meets [n0, n1]
        m1 = np.minimum(n1 // B, md - 1)
        lo_v = mn[m0[2]:m1[2] + 1, m0[1]:m1[1] + 1, m0[0]:m1[0] + 1]
        hi_v = mx[m0[2]:m1[2] + 1, m0[1]:m1[1] + 1, m0[0]:m1[0] + 1]
        if np.isfinite(v):
            assert lo_v.max() <= v <= hi_v.min()
        else:
            assert lo_v.max() <= -BIG and hi_v.min() >= BIG
        checked += 1
    assert checked > 150  # not vacuous
    s = r.sums.numpy()
    written = (s != 0.0).any(axis=-1) | np.isnan(s).any(axis=-1)
    empty = np.argwhere(mx < mn)
    assert len(empty) > 0
    for c, b, a in empty:
        assert not written[c * B:c * B + B + 1, b * B:b * B + B + 1, a * B:a * B + B + 1].any()


def test_empty_space_skipping_is_exact(device):
    """Skipping macro cells whose value range has zero opacity gives the same bytes as marching through them
    (the samples keep their places on the ray; a skipped cell contributes exactly zero opacity)."""
    dx = 1.0e-3
    p = lattice_sphere(5.0e-3, dx)
    f = p[:, 0] / 5.0e-3  # -1 .. 1
    r = VolumeRenderer.around(p, h=1.3 * dx, resolution=40, margin=0.5, device=device)
    xa = wp.array(p.astype(np.float32), dtype=wp.vec3, device=device)
    r.splat(xa, wp.array(f.astype(np.float32), dtype=wp.float32, device=device),
            wp.full(len(p), dx**3, dtype=wp.float32, device=device), 1.3 * dx)
    tf = TransferFunction("coolwarm", -1.0, 1.0, opacity=[(-1.0, 0.0), (0.2, 0.0), (0.5, 0.8), (1.0, 0.3)])
    cam = Camera.orbit(r.center, 20.0, 30.0, 0.03)
    a = r.render(cam, tf, 40, 32, shading=False).numpy()
    visible = r.visible.numpy()
    assert 0 < visible.sum() < 0.5 * visible.size  # the body's cold half and the empty margin are skipped
    b = r.render(cam, tf, 40, 32, shading=False, skip_empty=False).numpy()
    assert a[..., 3].max() > 100
    if wp.get_device(device).is_cpu:
        np.testing.assert_array_equal(a, b)
    else:  # two separately compiled kernels: the GPU compiler may contract the sample positions differently
        assert np.abs(a.astype(int) - b).max() <= 1


# ---------------------------------------------------------------------------------------------------- isosurface
def edge_counts(tri):
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    _, undirected = np.unique(np.sort(e, axis=1), axis=0, return_counts=True)
    _, directed = np.unique(e, axis=0, return_counts=True)
    return undirected, directed


@pytest.mark.parametrize("precision", ["f32", "f16"])
def test_isosurface_of_a_sphere_is_closed_accurate_and_outward(device, tmp_path, precision):
    """(f16: the node values, loaded relative to their range, err by <= 2^-12 of it, 1e-3 R: far below the 2 %
    the issue asks for.)"""
    c = np.array([1.0e-3, -0.5e-3, 0.7e-3])
    r = distance_volume(25, center=c, device=device, precision=precision)
    mesh = r.isosurface(0.0)
    tri = mesh.triangles
    undirected, directed = edge_counts(tri)
    assert len(tri) > 1000
    assert undirected.min() == 2 and undirected.max() == 2  # closed: every edge shared by two triangles
    assert directed.max() == 1  # consistently wound: each edge runs once each way
    area_err = mesh.area() / (4.0 * np.pi * R**2) - 1.0
    vol_err = mesh.volume() / (4.0 / 3.0 * np.pi * R**3) - 1.0
    assert abs(area_err) < 0.02 and abs(vol_err) < 0.02
    assert np.all(np.einsum("ij,ij->i", mesh.normals, mesh.vertices - c) > 0.0)
    centroids = mesh.vertices[tri].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", mesh.face_normals(), centroids - c) > 0.0)
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, rtol=1e-5)
    print(f"isosurface: {len(tri)} triangles, area error {area_err:+.4%}, volume error {vol_err:+.4%}")
    # the complement's surface: same triangles, normals out of the region v < 0 (towards the centre)
    below = r.isosurface(0.0, inside="below")
    assert np.all(np.einsum("ij,ij->i", below.normals, below.vertices - c) < 0.0)
    assert below.volume() < 0.0
    # binary STL round trip (no dependency)
    save_mesh(tmp_path / "sphere.stl", mesh)
    raw = (tmp_path / "sphere.stl").read_bytes()
    n = int(np.frombuffer(raw[80:84], dtype="<u4")[0])
    rec = np.frombuffer(raw[84:], dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    assert n == len(tri) == len(rec)
    np.testing.assert_allclose(rec["v"], mesh.vertices[tri], rtol=0, atol=1e-9)
    pv = pytest.importorskip("pyvista")
    save_mesh(tmp_path / "sphere.vtp", mesh)
    back = pv.read(tmp_path / "sphere.vtp")
    assert back.n_points == len(mesh.vertices) and back.n_cells == len(tri)


def test_free_surface_isosurface_of_splatted_particles_is_closed(device):
    """The coverage 1/2 level of a splatted ball (its free surface) is closed with outward normals, and a
    stress-like level set inside is clipped to the body and stays closed."""
    dx = 1.0e-3
    p = lattice_sphere(4.0e-3, dx)
    r = VolumeRenderer.around(p, h=1.3 * dx, resolution=24, device=device)
    xa = wp.array(p.astype(np.float32), dtype=wp.vec3, device=device)
    f = (p[:, 0] + 4.0e-3) * 1.0e11  # 0 .. 8e8 Pa, above 5e8 Pa on the +x side
    r.splat(xa, wp.array(f.astype(np.float32), dtype=wp.float32, device=device),
            wp.full(len(p), dx**3, dtype=wp.float32, device=device), 1.3 * dx)
    for mesh in (r.isosurface(0.5, field="coverage"), r.isosurface(5.0e8)):
        undirected, directed = edge_counts(mesh.triangles)
        assert len(mesh.triangles) > 100 and undirected.min() == 2 and undirected.max() == 2 and directed.max() == 1
        assert mesh.volume() > 0.0
    surface = r.isosurface(0.5, field="coverage")
    assert np.all(np.einsum("ij,ij->i", surface.normals, surface.vertices) > 0.0)
    # the free surface lies within h of the lattice ball's nominal surface (radius 4 mm + dx/2)
    rad = np.linalg.norm(surface.vertices, axis=1)
    assert np.abs(rad - 4.5e-3).max() < 1.3 * dx


# ---------------------------------------------------------------------------------------------------- slices
@pytest.mark.parametrize("precision", ["f32", "f16"])
def test_slice_shows_the_transfer_function_colours(device, precision):
    """(f16: a loaded value errs by <= 2^-12 of the range, 0.06 of the 256 table entries: still within one
    colour level.)"""
    r = VolumeRenderer((-R, -R, -R), (R, R, R), resolution=21, device=device, precision=precision)
    x = r.node_positions()[..., 0]
    r.load_volume(x)
    tf = TransferFunction("viridis", -R, R, label="x [m]")
    img = r.slice("z", 0.0, tf, colorbar=False)
    assert img.shape == (21, 21, 3)  # one pixel per node, y up
    expected = np.round(tf.rgba(x[10])[..., :3] * 255.0)[::-1]
    assert np.abs(img.astype(int) - expected).max() <= 1
    with_bar = r.slice("y", 0.0, tf)
    assert with_bar.shape == (21, 21 + colorbar_width(21, "x [m]"), 3)
    with pytest.raises(ValueError):
        r.slice("z", 2.0 * R, tf)
    # opacity control points live in field units: a range change re-tabulates them
    # (the table has 256 entries: the tent's apex is cut by at most one entry spacing over its width)
    w = 0.05 * R
    tf.set_isosurface(0.25 * R, width=w)
    assert tf.rgba(0.25 * R)[3] >= 1.0 - (2.0 * R / 255) / w and tf.rgba(0.0)[3] == 0.0
    tf.set_range(-2.0 * R, 2.0 * R)
    assert tf.rgba(0.25 * R)[3] >= 1.0 - (4.0 * R / 255) / w and tf.rgba(0.35 * R)[3] == 0.0


# ---------------------------------------------------------------------------------------------------- movies
DT = 2.0**-26  # exact in binary: frames land on steps 8, 16, 24
BALL = f"""
[simulation]
dimension = 3
end_time = {24 * DT!r}
output_interval = {8 * DT!r}
energy_interval = {8 * DT!r}
time_step = {DT!r}

[materials.aluminium]
density = 2700.0
shear_modulus = 26.0e9
eos = {{ type = "linear", bulk_modulus = 68.0e9 }}
yield_stress = 0.3e9
hardening_modulus = 0.5e9

[[bodies]]
name = "ball"
material = "aluminium"
shape = {{ type = "sphere", center = [0.0, 0.0, 0.0016], radius = 1.5e-3 }}
spacing = 0.5e-3
velocity = [0.0, 0.0, -150.0]

[[walls]]
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
"""


def test_movie_frames_and_stored_frames_render_alike(device, tmp_path, monkeypatch):
    """A run with a MovieObserver writes an mp4 that reads back with one frame per rendered step and the
    frame size; every stored frame renders (render_result, `sph-warp render`) to the live image of its step."""
    cv2 = pytest.importorskip("cv2")
    import sph_warp.movie as movie_module
    from sph_warp.movie import MovieObserver, render_result
    from sph_warp.render_cli import add_render_command, add_run_arguments, cmd_render, make_observers
    from sph_warp.simulation import Simulation

    view = dict(resolution=20, width=48, height=40)
    sim = Simulation(parse_case(BALL, "ball.toml"), device=device)
    movie = MovieObserver(str(tmp_path / "ball.mp4"), field="von_mises", every=8, keep_frames=True, **view)
    side = MovieObserver(str(tmp_path / "side.mp4"), field="pressure", every=8, keep_frames=True, width=40, height=32,
                         camera=(60.0, 10.0, None), shading="central", bounds="fixed")
    with movie, side:
        result = sim.run(out_dir=str(tmp_path), quiet=True, observers=[movie, side])
    assert movie.steps == [0, 8, 16, 24]
    w, h = movie.frame_size
    assert h == 40 and w == 48 + colorbar_width(40, "von_mises [Pa]")
    cap = cv2.VideoCapture(str(tmp_path / "ball.mp4"))
    frames = []
    while True:
        ok, fr = cap.read()
        if not ok:
            break
        frames.append(fr)
    assert len(frames) == 4 and all(fr.shape == (h, w, 3) for fr in frames)
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 4
    with h5py.File(result.path) as f:
        steps = [int(f["frames"][k].attrs["step"]) for k in sorted(f["frames"])]
    assert steps == movie.steps
    assert movie.images[-1].std() > 5.0  # not a blank frame
    def same_image(a, b):
        if wp.get_device(device).is_cpu:
            np.testing.assert_array_equal(a, b)
        else:  # float atomics may reorder the splat's sums on a GPU: one uint8 level in rare pixels
            d = np.abs(a.astype(int) - b)
            assert d.max() <= 1 and (d > 0).mean() < 0.01

    for i, live in enumerate(movie.images):
        same_image(render_result(result.path, i, "von_mises", device=device, **view), live)
    ids = render_result(result.path, 3, "material_id", device=device, **view)  # int32 field
    assert ids.shape[0] == 40 and ids[:, :48].std() > 5.0
    # sph-warp render: same image as render_result, written as PNG
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    add_render_command(sub)
    out = tmp_path / "last.png"
    args = parser.parse_args(["render", result.path, "--frame", "3", "--out", str(out), "--resolution", "20",
                              "--image-size", "48x40", "--device", device])
    assert cmd_render(args) == 0
    same_image(cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB), movie.images[3])
    # --grid-precision f16 reaches the grid: the render CLI's VolumeRenderer holds float16 sums, and its image is
    # render_result's with precision="f16" (on the CPU, where the sums are reproducible, not the f32 one)
    grids = []

    class Recording(movie_module.VolumeRenderer):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            grids.append(self)

    monkeypatch.setattr(movie_module, "VolumeRenderer", Recording)
    out16 = tmp_path / "last16.png"
    args = parser.parse_args(["render", result.path, "--frame", "3", "--out", str(out16), "--resolution", "20",
                              "--image-size", "48x40", "--device", device, "--grid-precision", "f16"])
    assert cmd_render(args) == 0
    assert len(grids) == 1 and grids[0].sums.dtype == wp.vec2h
    grid_dims = grids[0].dims
    img16 = cv2.cvtColor(cv2.imread(str(out16)), cv2.COLOR_BGR2RGB)
    same_image(img16, render_result(result.path, 3, "von_mises", device=device, precision="f16", **view))
    if wp.get_device(device).is_cpu:
        assert not np.array_equal(img16, movie.images[3])
    assert "frames" in movie.summary() and movie.cost()[0] > 0.0
    # the run stored each movie's view: render_result(view=...) and `render --view` need no view options
    with h5py.File(result.path) as f:
        assert set(json.loads(f.attrs["views"])) == {"ball.mp4", "side.mp4"}
    for name, mv in (("ball.mp4", movie), ("side.mp4", side)):
        for i, live in enumerate(mv.images):
            same_image(render_result(result.path, i, view=name, device=device), live)
    with pytest.raises(InputError, match="holds 2 stored views"):
        render_result(result.path, 3, view=True)
    args = parser.parse_args(["render", result.path, "--frame", "3", "--out", str(out), "--view",
                              str(tmp_path / "ball.mp4"), "--device", device])  # (a movie's path names it too)
    assert cmd_render(args) == 0
    same_image(cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB), movie.images[3])
    for extra, kw in ((["--no-shading"], dict(shading="none")), (["--field", "rho"], dict(field="rho"))):
        args = parser.parse_args(["render", result.path, "--frame", "2", "--out", str(out), "--view", "side.mp4",
                                  *extra, "--device", device])
        assert cmd_render(args) == 0
        img = cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB)
        same_image(img, render_result(result.path, 2, view="side.mp4", device=device, **kw))
        assert img.shape == side.images[2].shape and not np.array_equal(img, side.images[2])
    grids.clear()  # an option given beside --view overrides the stored one
    args = parser.parse_args(["render", result.path, "--frame", "3", "--out", str(out16), "--view", "ball.mp4",
                              "--grid-precision", "f16", "--device", device])
    assert cmd_render(args) == 0
    assert len(grids) == 1 and grids[0].sums.dtype == wp.vec2h and grids[0].dims == grid_dims
    same_image(cv2.cvtColor(cv2.imread(str(out16)), cv2.COLOR_BGR2RGB), img16)
    with pytest.raises(InputError, match="no stored view 'other.mp4'"):
        render_result(result.path, 3, view="other.mp4")
    # bad input: InputError naming the file and the key
    (tmp_path / "junk.h5").write_text("not hdf5")
    bad = [([str(tmp_path / "missing.h5")], "no such file"),
           ([str(tmp_path / "junk.h5")], "not a readable HDF5"),
           ([result.path, "--frame", "9"], "no frame 9"),
           ([result.path, "--field", "temperature"], "unknown field"),
           ([result.path, "--camera", "30"], "comma-separated"),
           ([result.path, "--image-size", "big"], "WIDTHxHEIGHT")]
    for extra, message in bad:
        a = parser.parse_args(["render", *extra, "--out", str(tmp_path / "x.png"), "--device", device])
        with pytest.raises(InputError, match=message):
            cmd_render(a)
    with pytest.raises(InputError) as e:
        render_result(result.path, 7)
    assert e.value.path == result.path and e.value.key == "frames/000007"
    assert not (tmp_path / "x.png").exists()
    # sph-warp run --movie ...: the observers the CLI builds
    run = argparse.ArgumentParser()
    run.add_argument("case")
    add_run_arguments(run)
    obs = make_observers(run.parse_args(["c.toml", "--movie", str(tmp_path / "m.mp4"), "--field", "pressure",
                                         "--every", "5", "--camera", "10,20,0.02"]), sim)
    assert len(obs) == 1 and obs[0].every_steps == 5 and obs[0].settings.field == "pressure"
    assert obs[0].settings.precision == "f32"
    grids.clear()
    with make_observers(run.parse_args(["c.toml", "--movie", str(tmp_path / "m16.mp4"), "--grid-precision", "f16"]),
                        sim)[0] as obs16:
        obs16(sim)  # one frame of the finished run
    assert len(grids) == 1 and grids[0].sums.dtype == wp.vec2h and obs16.frame_size is not None
    assert make_observers(run.parse_args(["c.toml"]), sim) == []
    with pytest.raises(InputError, match="unknown field"):
        make_observers(run.parse_args(["c.toml", "--movie", "m.mp4", "--field", "stress"]), sim)
    # bad stored views: InputError naming the file and the key, no image written
    bad_out = tmp_path / "never.png"
    for views, key in (("not json", "views"), ("{}", "views"),
                       (json.dumps({"ball.mp4": {"camera": {"eye": [0, 0, 0]}}}), "views/ball.mp4"),
                       (json.dumps({"ball.mp4": {"vrange": [2.0, 1.0]}}), "views/ball.mp4"),
                       (json.dumps({"ball.mp4": {"field": "stress"}}), "views/ball.mp4")):
        with h5py.File(result.path, "r+") as f:
            f.attrs["views"] = views
        args = parser.parse_args(["render", result.path, "--out", str(bad_out), "--view", "ball.mp4",
                                  "--device", device])
        with pytest.raises(InputError) as e:
            cmd_render(args)
        assert e.value.path == result.path and e.value.key == key, (views, e.value)
        assert not bad_out.exists()


def test_frame_settings_record_round_trip():
    """A view goes into JSON and back (what Simulation.run stores for each movie); a record that is not one gets
    an InputError naming where it came from."""
    from sph_warp.movie import FrameSettings

    cam = Camera.look_at((1.0, -2.0, 0.5), (0.0, 0.1, 0.0), fov=35.0)
    for s in (FrameSettings(), FrameSettings(field="pressure", camera=cam, vrange=(-1e5, 2e5), precision="f16",
                                             bounds=((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)), shading="central",
                                             opacity=np.linspace(0.0, 1.0, 256), cmap="inferno", extinction=40.0),
              FrameSettings(camera=(10.0, 20.0, None), resolution=64, width=32, height=24)):
        back = FrameSettings.from_record(json.loads(json.dumps(s.to_record())))
        for f in ("field", "resolution", "width", "height", "vrange", "precision", "bounds", "shading",
                  "background", "step", "termination"):
            assert getattr(back, f) == getattr(s, f), f
        if isinstance(s.camera, Camera):
            np.testing.assert_array_equal(back.camera.eye, cam.eye)
            np.testing.assert_array_equal(back.camera.target, cam.target)
            assert back.camera.fov == cam.fov
        else:
            assert back.camera == s.camera
    assert FrameSettings(opacity=lambda v: v).to_record() is None
    for bad in ({"zoom": 2}, {"precision": "f8"}, [1, 2]):
        with pytest.raises(InputError) as e:
            FrameSettings.from_record(bad, "r.h5", "views/m.mp4")
        assert e.value.path == "r.h5" and e.value.key == "views/m.mp4"


def test_png_encoder_round_trip():
    cv2 = pytest.importorskip("cv2")
    img = (np.arange(5 * 7 * 4) % 251).astype(np.uint8).reshape(5, 7, 4)
    back = cv2.imdecode(np.frombuffer(png_bytes(img), np.uint8), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(cv2.cvtColor(back, cv2.COLOR_BGRA2RGBA), img)


def test_core_imports_without_optional_packages():
    """sph_warp.render and sph_warp.movie import neither opencv nor pyvista at module level."""
    import subprocess
    import sys

    code = ("import sys; sys.modules['cv2'] = None; sys.modules['pyvista'] = None; "
            "import sph_warp.render, sph_warp.movie, sph_warp.render_cli, sph_warp.render_bench; print('ok')")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root,
                         env=dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))))
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


# ---------------------------------------------------------------------------------------------------- surface style
def _graded_sphere(res, device, value=0.5, center=(0.0, 0.0, 0.0)):
    """A renderer holding a uniform `value` with a coverage falling linearly from 1 to 0 across r = R (the
    Shepard sum of a body: 1/2 at its edge)."""
    c = np.asarray(center, dtype=np.float64)
    r = VolumeRenderer(c - 1.5 * R, c + 1.5 * R, resolution=res, device=device)
    dist = np.linalg.norm(r.node_positions() - c, axis=-1)
    cov = np.clip(0.5 + (R - dist) / (0.3 * R), 0.0, 1.0)
    r.load_volume(np.full(r.shape, value), cov)
    return r


def test_surface_style_draws_the_half_coverage_surface_in_the_field_colour(device):
    """The surface style shows the body where its Shepard sum is 1/2: every pixel whose ray passes the sphere's
    edge r = R closer than a voxel is opaque, every one that misses it by more than a voxel shows the background;
    unshaded, an opaque pixel has the transfer function's colour of the value (to the termination's 1 %)."""
    r = _graded_sphere(64, device)
    tf = TransferFunction("viridis", 0.0, 1.0, opacity=0.0)  # the table's opacity is ignored
    cam = Camera.orbit((0.0, 0.0, 0.0), 30.0, 20.0, 6.0 * R)
    img = r.render(cam, tf, 96, 96, shading=False, style="surface").numpy()
    b = impact_parameters(cam, 96, 96)
    alpha = img[..., 3]
    assert np.all(alpha[b < R - r.dx] >= 250)
    assert np.all(alpha[b > R + r.dx] == 0)
    want = np.round(tf.rgba(0.5)[:3] * 255.0)
    inner = img[b < 0.8 * R][:, :3].astype(float)
    assert np.abs(inner - want).max() <= 0.01 * 255.0 + 1.0
    # the volume style of the same grid with that transparent table shows nothing
    assert r.render(cam, tf, 96, 96, shading=False).numpy()[..., 3].max() == 0


def test_surface_walls_are_drawn_from_the_particle_side_and_fade(device):
    """A wall below the sphere replaces the background where the rays meet it from its particle side, and
    only there: with its normal turned away from the camera it is not drawn. Far from the body it fades into
    the background."""
    r = _graded_sphere(48, device)
    tf = TransferFunction("viridis", 0.0, 1.0)
    bg = (0.1, 0.1, 0.1)
    cam = Camera.orbit((0.0, 0.0, 0.0), 0.0, 30.0, 6.0 * R)
    floor = [((0.0, 0.0, -1.2 * R), (0.0, 0.0, 1.0))]
    img = r.render(cam, tf, 64, 64, shading=True, style="surface", walls=floor, background=bg).numpy()
    d = cam.rays(64, 64)
    t = (-1.2 * R - cam.eye[2]) / d[..., 2]
    hit = cam.eye + t[..., None] * d
    near = (t > 0) & (np.linalg.norm(hit[..., :2], axis=-1) < 2.0 * R) & (impact_parameters(cam, 64, 64) > 1.2 * R)
    assert near.sum() > 10
    grey = img[near][:, :3].astype(float)
    assert np.all(grey.min(axis=1) > 0.1 * 255.0 + 20.0)  # lit grey checker squares, not the dark background
    flipped = [((0.0, 0.0, -1.2 * R), (0.0, 0.0, -1.0))]
    img2 = r.render(cam, tf, 64, 64, shading=True, style="surface", walls=flipped, background=bg).numpy()
    assert np.all(img2[near][:, :3] == round(0.1 * 255))
    far = (t > 0) & (np.linalg.norm(hit[..., :2], axis=-1) > 8.0 * r.hi[0])
    assert far.sum() > 10
    assert np.abs(img[far][:, :3].astype(float) - 0.1 * 255.0).max() <= 3.0


def test_view_looks_across_the_impact_and_slices_face_the_camera():
    """Without a camera a frame looks across the impact: a body falling onto a floor from the front, a head
    moving along +y from the +x side with the motion to the right; the slice style's plane is the one facing the
    camera. Walls and the impact direction come from the case text a result file stores."""
    from sph_warp.movie import FieldRenderer, FrameSettings, case_info, impact_view

    text = """
[materials.m]
density = 1000.0
[[bodies]]
velocity = [0.0, 30.0, 0.0]
[[walls]]
point = [0.0, 0.1, 0.0]
normal = [0.0, -2.0, 0.0]
"""
    info = case_info(text=text)
    assert np.allclose(info["impact"], [0.0, 1.0, 0.0]) and np.allclose(info["walls"][0][1], [0.0, -1.0, 0.0])
    assert impact_view((0.0, 0.0, -1.0)) == (-90.0, 12.0)
    x0 = lattice_sphere(0.01, 2.0e-3)
    fr = FieldRenderer(FrameSettings(style="slice"), 3, 2.6e-3, "cubic_spline", x0, info, "cpu")
    fwd, right, up = fr.camera.basis()
    assert np.allclose(right, [0.0, 1.0, 0.0], atol=1e-9) and up[2] > 0.9
    assert fr.slice_axis() == "x"
    assert case_info(text="[[walls]]\npoint = 1\n")["walls"] == []  # unreadable walls are not drawn


def test_render_cli_style_and_slice_options(tmp_path):
    """--slice implies the slice style and takes AXIS[,POS]; a bad axis or --slice beside another style exits 2."""
    from sph_warp.render_cli import parse_slice, _settings

    assert parse_slice("y") == ("y", None) and parse_slice("z,0.002") == ("z", 0.002)
    with pytest.raises(InputError, match="--slice"):
        parse_slice("w")
    ns = argparse.Namespace(field=None, resolution=None, image_size=None, camera=None, range=None, bounds=None,
                            shading=None, no_shading=False, grid_precision=None, style=None, slice="x,0.01")
    assert _settings(ns)["style"] == "slice" and _settings(ns)["slice"] == ("x", 0.01)
    ns.style = "volume"
    with pytest.raises(InputError, match="cannot go with"):
        _settings(ns)
    ns.slice, ns.style = None, None
    assert _settings(ns)["style"] == "surface"


def test_bodies_option_draws_only_the_named_bodies():
    """A view of some bodies splats only their particles: with two spheres side by side and the view of one, the
    image is opaque where that sphere projects and empty where the other would; the camera and the box are fitted
    to the drawn body. An unknown body name is an input error that lists the bodies."""
    from sph_warp.movie import FieldRenderer, FrameSettings, body_selection

    dx, h = 1.0e-3, 1.3e-3
    a = lattice_sphere(4.0e-3, dx, center=(-6.0e-3, 0.0, 0.0))
    b = lattice_sphere(4.0e-3, dx, center=(6.0e-3, 0.0, 0.0))
    x = np.concatenate([a, b])
    body_id = np.r_[np.zeros(len(a), np.int32), np.ones(len(b), np.int32)]
    sel = body_selection(("a",), body_id, ["a", "b"])
    assert np.array_equal(sel, np.arange(len(a)))
    with pytest.raises(InputError, match="the bodies are a, b"):
        body_selection(("c",), body_id, ["a", "b"])
    fr = FieldRenderer(FrameSettings(field="pressure", vrange=(0.0, 1.0), width=64, height=48, shading="none",
                                     camera=(-90.0, 0.0, 0.05)), 3, h, "cubic_spline", x, None, "cpu", sel)
    vec3 = wp.types.vector(3, dtype=wp.float64)
    fr.update(wp.array(x, dtype=vec3, device="cpu"), wp.array(np.full(len(x), 0.5), dtype=wp.float64, device="cpu"),
              wp.array(np.full(len(x), dx**3), dtype=wp.float64, device="cpu"))
    img = fr.renderer.render(fr.camera, fr.tf, 64, 48, shading=False, style="surface").numpy()
    assert np.allclose(fr.camera.target, [-6.0e-3, 0.0, 0.0], atol=0.6e-3)  # fitted to body a
    ba = impact_parameters(fr.camera, 64, 48, center=(-6.0e-3, 0.0, 0.0))
    bb = impact_parameters(fr.camera, 64, 48, center=(6.0e-3, 0.0, 0.0))
    assert img[..., 3][ba < 3.0e-3].min() >= 250
    assert img[..., 3][bb < 3.0e-3].max() == 0
