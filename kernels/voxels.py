"""Voxel-volume kernels: 3D Haar wavelet approximation, brightness windows, connected-component labelling.

Volumes are dense 3D arrays indexed [z, y, x] (slice, row, column), C order; flat index p = (z ny + y) nx + x.

Haar approximation (Lu et al. eq (29), the Haar scaling function phi_{j,k}(t) = 2^(-j/2) phi(2^(-j) t - k)):
one level applies the orthonormal Haar low-pass filter [1/sqrt 2, 1/sqrt 2] with step 2 along each reduced axis,

    A[k, j, i] = s * sum_{a, b, c in {0, 1}} V[2k + a, 2j + b, 2i + c],     s = 2^(-m/2),

m the number of reduced axes (3: the 2x2x2 block sum times 2^(-3/2)). The kernel takes the factor s as an argument,
so the same code gives the orthonormal coefficients (s = 2^(-m/2)) or the block mean (s = 2^(-m)). An axis can be
left unreduced (factor 1 along it), which serves anisotropic voxels (e.g. thick slices: reduce x and y only).

Odd sizes: an axis of n samples gives ceil(n / 2) coefficients and the missing sample of the last pair is the edge
sample repeated (edge padding), i.e. the last coefficient is 2 V[n-1] / sqrt 2. For the Haar filter this is exactly
what PyWavelets does in both mode 'symmetric' (half-sample symmetric extension: V[n] = V[n-1]) and mode
'periodization' (odd lengths are first padded by repeating the last sample), so `pywt.dwtn(V, 'haar', mode)['aaa']`
and, level by level, the approximation of `pywt.wavedecn(V, 'haar', mode, level=L)` equal this kernel applied L
times (mode 'zero' would differ on odd sizes: it pads with 0).

Connected components (after the label-equivalence method of Kalentev et al., "Connected component labeling on a
2D grid using CUDA", J. Parallel Distrib. Comput. 71 (2011) 615-620, extended to 3D): every voxel of class >= 0
starts with its own flat index as label; each iteration (1) `ccl_scan` takes the minimum label over the voxel and
its same-class neighbours (6 faces or 26 faces/edges/corners, fixed at compile time) and lowers the label of its
current root to it (atomic min), (2) `ccl_analyse` replaces each label by its root by pointer jumping. A label never
increases and always names a voxel of the same component with a smaller or equal index, so the iteration ends
(the host stops when `changed` stays 0) with every voxel labelled by the smallest flat index of its component. It
needs no ordering between threads, so it is the same on the CPU and on CUDA. Voxels of class < 0 get label -1.

This file imports nothing but Warp and the standard library.
"""

from types import SimpleNamespace

import warp as wp

__all__ = ["make_haar_kernels", "make_window_kernels", "make_ccl_kernels"]


def make_haar_kernels(real, module):
    """Kernel `haar_approximation(src, fz, fy, fx, scale, dst)`: one Haar approximation level.

    src (nz, ny, nx) and dst (ceil(nz / fz), ceil(ny / fy), ceil(nx / fx)) of scalar type `real`; fz, fy, fx
    are 2 (reduce the axis) or 1 (keep it); `scale` multiplies the block sum (see the module docstring)."""

    @wp.kernel(module=module)
    def haar_approximation(
        src: wp.array3d(dtype=real),
        fz: int,
        fy: int,
        fx: int,
        scale: real,
        # outputs
        dst: wp.array3d(dtype=real),
    ):
        k, j, i = wp.tid()
        nz = src.shape[0]
        ny = src.shape[1]
        nx = src.shape[2]
        acc = real(0.0)
        for a in range(fz):
            z = wp.min(k * fz + a, nz - 1)  # edge padding of odd sizes
            for b in range(fy):
                y = wp.min(j * fy + b, ny - 1)
                for c in range(fx):
                    x = wp.min(i * fx + c, nx - 1)
                    acc += src[z, y, x]
        dst[k, j, i] = scale * acc

    return SimpleNamespace(
        haar_approximation=haar_approximation,
    )


def make_window_kernels(real, module):
    """Kernel `apply_windows(values, lo, hi, labels)`: labels[p] = w + 1 for the first window w with
    lo[w] <= values[p] < hi[w], else 0 (windows in the values' unit, e.g. HU)."""

    @wp.kernel(module=module)
    def apply_windows(
        values: wp.array(dtype=real),
        lo: wp.array(dtype=real),
        hi: wp.array(dtype=real),
        # outputs
        labels: wp.array(dtype=wp.int32),
    ):
        p = wp.tid()
        v = values[p]
        out = int(0)
        for w in range(lo.shape[0]):
            if out == 0:
                if v >= lo[w] and v < hi[w]:
                    out = w + 1
        labels[p] = out

    return SimpleNamespace(
        apply_windows=apply_windows,
    )


def make_ccl_kernels(connectivity, module):
    """Kernels of connected-component labelling on flat arrays of a (nz, ny, nx) grid (module docstring).

    `connectivity` is 6 (face neighbours) or 26 (faces, edges and corners), fixed at compile time.
    - ccl_init(cls, parent): parent[p] = p where cls[p] >= 0, else -1
    - ccl_scan(cls, nz, ny, nx, parent, changed): one min-label sweep; sets changed[0] = 1 if a root was lowered
    - ccl_analyse(parent): pointer jumping to the root
    - ccl_sizes(parent, count): count[root] += 1 for each labelled voxel
    - ccl_small(parent, count, min_size, flag): flag[p] = 1 where the voxel's component has fewer than
      min_size voxels, else 0
    """
    if connectivity not in (6, 26):
        raise ValueError(f"connectivity must be 6 or 26, got {connectivity}")
    faces_only = connectivity == 6

    @wp.kernel(module=module)
    def ccl_init(cls: wp.array(dtype=wp.int32), parent: wp.array(dtype=wp.int32)):
        p = wp.tid()
        if cls[p] >= 0:
            parent[p] = p
        else:
            parent[p] = -1

    @wp.kernel(module=module)
    def ccl_scan(
        cls: wp.array(dtype=wp.int32),
        nz: int,
        ny: int,
        nx: int,
        # outputs
        parent: wp.array(dtype=wp.int32),
        changed: wp.array(dtype=wp.int32),
    ):
        p = wp.tid()
        c = cls[p]
        if c < 0:
            return
        x = p % nx
        y = (p // nx) % ny
        z = p // (nx * ny)
        label = parent[p]
        m = label
        for dz in range(-1, 2):
            for dy in range(-1, 2):
                for dx in range(-1, 2):
                    order = wp.abs(dz) + wp.abs(dy) + wp.abs(dx)
                    use = order > 0
                    if wp.static(faces_only):
                        use = order == 1
                    zz = z + dz
                    yy = y + dy
                    xx = x + dx
                    if use and zz >= 0 and zz < nz and yy >= 0 and yy < ny and xx >= 0 and xx < nx:
                        q = (zz * ny + yy) * nx + xx
                        if cls[q] == c:
                            m = wp.min(m, parent[q])
        if m < label:
            wp.atomic_min(parent, label, m)
            changed[0] = 1

    @wp.kernel(module=module)
    def ccl_analyse(parent: wp.array(dtype=wp.int32)):
        p = wp.tid()
        label = parent[p]
        if label < 0:
            return
        root = parent[label]
        while root != label:
            label = root
            root = parent[label]
        parent[p] = label

    @wp.kernel(module=module)
    def ccl_sizes(parent: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32)):
        p = wp.tid()
        r = parent[p]
        if r >= 0:
            wp.atomic_add(count, r, 1)

    @wp.kernel(module=module)
    def ccl_small(
        parent: wp.array(dtype=wp.int32),
        count: wp.array(dtype=wp.int32),
        min_size: int,
        # outputs
        flag: wp.array(dtype=wp.int32),
    ):
        p = wp.tid()
        r = parent[p]
        f = int(0)
        if r >= 0:
            if count[r] < min_size:
                f = 1
        flag[p] = f

    return SimpleNamespace(
        ccl_init=ccl_init,
        ccl_scan=ccl_scan,
        ccl_analyse=ccl_analyse,
        ccl_sizes=ccl_sizes,
        ccl_small=ccl_small,
    )
