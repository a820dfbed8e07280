"""Neighbour search on the host side: a `wp.HashGrid` sized to the points, and neighbour lists.

The solver queries its grid inside the kernels, or (simulation.neighbours = "list") keeps a Verlet list on the
device (`VerletList`, which bins the particles itself in its builds: `CellList`); the rest of this module serves
the derivative operators, the renderer and the tests, which need explicit lists.
"""

import math

import numpy as np
import warp as wp

from .kernels.neighbours import SCAN_TILE, make_interpolation_kernels, make_neighbour_kernels
from .kernels import forward_module
from .devices import resolve_device
from .kernels.smoothing import SUPPORT_FACTOR

__all__ = ["grid_for_points", "NeighbourList", "CellList", "VerletList", "neighbour_counts", "neighbour_list",
           "interpolate"]

_CACHE = {}


def _kernels(real):
    key = ("nbr", real.__name__)
    if key not in _CACHE:
        _CACHE[key] = make_neighbour_kernels(real, forward_module(f"sph_warp_neighbours_{real.__name__}"))
    return _CACHE[key]


def grid_for_points(x, cell, dim, device, real, max_cells=None):
    """A HashGrid whose cells (width `cell` [m]) cover the bounding box of x, built on x.

    The grid's hashing is periodic: sizing it to the box keeps far points from aliasing into near cells."""
    xn = x.numpy() if isinstance(x, wp.array) else np.asarray(x)
    lo, hi = xn.min(axis=0), xn.max(axis=0)
    dims = [max(1, int(math.ceil((hi[k] - lo[k]) / cell)) + 1) if k < dim else 1 for k in range(3)]
    cap = max_cells or max(4 * len(xn), 32**3)
    total = dims[0] * dims[1] * dims[2]
    if total > cap:
        f = (cap / total) ** (1.0 / dim)
        dims = [max(1, int(d * f)) if k < dim else 1 for k, d in enumerate(dims)]
    grid = wp.HashGrid(*dims, device=device, dtype=real)
    xa = x if isinstance(x, wp.array) else wp.array(xn, dtype=wp.types.vector(3, dtype=real), device=device)
    grid.build(xa, cell)
    return grid, xa


class NeighbourList:
    """Neighbours of every point within `radius` (self excluded), as CSR: indices[offsets[i]:offsets[i+1]]."""

    def __init__(self, offsets, indices, counts):
        self.offsets = offsets
        self.indices = indices
        self.counts = counts

    def of(self, i):
        return self.indices[self.offsets[i]:self.offsets[i + 1]]


def neighbour_counts(x, radius, dim=3, device=None, precision="f64"):
    """Number of neighbours of each of the points x (n, 3) [m] within radius [m] (numpy int32, shape (n,)), without
    the list (which overflows int32 offsets past about 2e9 pairs: 2.7e7 particles at 78 neighbours)."""
    device = resolve_device(device)
    real = wp.float64 if precision == "f64" else wp.float32
    k = _kernels(real)
    grid, xa = grid_for_points(x, radius, dim, device, real)
    counts = wp.zeros(xa.shape[0], dtype=wp.int32, device=device)
    wp.launch(k.count_neighbours, dim=xa.shape[0], inputs=[grid.id, xa, real(radius)], outputs=[counts], device=device)
    return counts.numpy()


def neighbour_list(x, radius, dim=3, device=None, precision="f64"):
    """NeighbourList of points x (n, 3) [m] within radius [m]."""
    device = resolve_device(device)
    real = wp.float64 if precision == "f64" else wp.float32
    k = _kernels(real)
    grid, xa = grid_for_points(x, radius, dim, device, real)
    n = xa.shape[0]
    counts = wp.zeros(n, dtype=wp.int32, device=device)
    wp.launch(k.count_neighbours, dim=n, inputs=[grid.id, xa, real(radius)], outputs=[counts], device=device)
    c = counts.numpy()
    offsets = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(c, out=offsets[1:])
    nbr = wp.zeros(max(int(offsets[-1]), 1), dtype=wp.int32, device=device)
    wp.launch(k.fill_neighbours, dim=n, inputs=[grid.id, xa, real(radius), wp.array(offsets[:-1], dtype=wp.int32, device=device)],
              outputs=[nbr], device=device)
    return NeighbourList(offsets, nbr.numpy()[: offsets[-1]], c)


def interpolate(x, vol, f, y, h, kind="cubic_spline", dim=3, shepard=True, device=None, precision="f64"):
    """SPH interpolation of particle values f at points y: sum_j V_j f_j W / (sum_j V_j W if shepard).

    x (n, 3) [m] particle positions, vol (n,) [m^d] volumes, f (n,), y (q, 3) [m], h [m].
    Returns (values (q,), kernel sums (q,))."""
    device = resolve_device(device)
    real = wp.float64 if precision == "f64" else wp.float32
    key = ("interp", kind, dim, real.__name__)
    if key not in _CACHE:
        _CACHE[key] = make_interpolation_kernels(kind, dim, real, forward_module(f"sph_warp_interp_{kind}_{dim}_{real.__name__}"))
    k = _CACHE[key]
    npr = np.float64 if precision == "f64" else np.float32
    grid, xa = grid_for_points(x, 2.0 * h, dim, device, real)
    vec3 = wp.types.vector(3, dtype=real)
    ya = wp.array(np.asarray(y, dtype=npr), dtype=vec3, device=device)
    out = wp.zeros(len(y), dtype=real, device=device)
    wsum = wp.zeros(len(y), dtype=real, device=device)
    wp.launch(k.interpolate, dim=len(y),
              inputs=[grid.id, xa, wp.array(np.asarray(vol, dtype=npr), dtype=real, device=device),
                      wp.array(np.asarray(f, dtype=npr), dtype=real, device=device), ya, real(h), int(shepard)],
              outputs=[out, wsum], device=device)
    return out.numpy(), wsum.numpy()


def device_free_bytes(device):
    """Free memory of a CUDA device [B], or None on the CPU (the host's memory is not checked). After a
    synchronisation: a memory pool returns what was freed to the device then (its release threshold is 0 unless
    set)."""
    import gc

    d = wp.get_device(device)
    if not d.is_cuda:
        return None
    gc.collect()  # an earlier simulation of this process (its solver is a reference cycle) frees its arrays
    wp.synchronize_device(d)
    return int(d.free_memory)


# pair rows (the Verlet list's, the total-Lagrangian stored pairs) are int32 arrays of shape (width, n): Warp keeps a
# 2D array's strides in int32 bytes (so n <= 2^29 particles: 4 n bytes from row k to row k + 1) and computes the
# offset of rows[k, i] in 64 bits, so the entries in all may pass 2^31; what bounds them is the device's memory
ROWS_MAX_PARTICLES = (2**31 - 1) // 4
ROWS_MEMORY_SHARE = 0.9  # of the device's free memory [-] the rows may take when they are (re)allocated


def rows_fit(device, n, width, held=0):
    """Whether pair rows of `width` int32 entries a particle for n particles reach every particle
    (ROWS_MAX_PARTICLES) and, on a GPU, fit its free memory with `held` bytes of rows about to be released."""
    if n > ROWS_MAX_PARTICLES:
        return False
    free = device_free_bytes(device)
    return free is None or 4 * width * n <= ROWS_MEMORY_SHARE * (free + held)


# the list's build cells a grid cell along an axis (pipeline.list_cells): powers of 2 alone nest exactly, since only
# for them floor(x m / cell) // m is always the grid cell floor(x / cell)
LIST_CELLS = (1, 2, 4)


class CellList:
    """The Verlet list's particles binned by cell (kernels/neighbours.py `make_verlet_kernels`): cells of width
    `cell` [m] on the solver's periodic grid of `dims` cells, hashed as Warp's HashGrid hashes them; `ids` holds
    the particle ids by cell (ascending within a cell, as HashGrid's stable sort leaves them), cell c's from
    start[c] to start[c + 1], and `xc` their positions [m] in the same order (the fill's candidates, read without
    an indirection, and the list's build positions). So a list filled from it lists the grid's pairs in the grid's
    order.

    With pipeline.list_cells = m > 1 the cells are m to an axis of each grid cell (cells of 2h / m), numbered
    grid cell by grid cell: the ids are then the grid's order refined within each grid cell, so the pair passes,
    which take their particles in this order, keep the grid order's locality, while a build's sweep scans fewer
    candidates (0.53 of them with cells of h, counted in BENCHMARKS.md). Their m^d times the grid's cells (4 B a
    cell) are not in the list's memory estimate (pipeline `_list_fits`): m is a bench knob, 1 in the solver.

    Built by kernels alone (zero, count, prefix sum in tiles, scatter, order within a cell): no sort and no
    allocation, so that a build can sit in a conditional node of the step's CUDA graph, which HashGrid's radix
    sort cannot; every launch is also gated on the device (cond[0], flag[gate]) like the list's own. The order
    within a cell is a rank: each particle counts the smaller ids binned in its cell (a thread a particle), so a
    cell of k particles costs k loads a thread; thousands in one cell (a collapse onto a point) make a build slow
    where a radix sort would not be, though no longer by one thread sorting them all."""

    BLOCK = 256  # threads of a scan block

    def __init__(self, solver):
        self.solver = solver
        self.k = solver.kernels.verlet
        self.n = solver.model.n
        npr = np.float32 if solver.real is wp.float32 else np.float64
        m = int(solver.pipeline.list_cells)
        if m not in LIST_CELLS:
            raise ValueError(f"pipeline.list_cells = {m}: 1, 2 or 4 build cells a grid cell along an axis")
        self.nest = (m, m, m if solver.model.dim == 3 else 1)  # build cells per grid cell along each axis
        # 1 / cell [1/m], rounded as HashGrid rounds it (times m: a power of 2 nests the cells exactly)
        self.inv = solver.real(float(npr(1.0) / npr(solver.cell) * npr(m)))
        with wp.ScopedDevice(solver.device):
            self.ids = wp.array(np.arange(max(self.n, 1), dtype=np.int32))  # (a valid order before any build)
            self.binned = wp.zeros(max(self.n, 1), dtype=wp.int32)  # the ids by cell before their order
            self.xc = wp.zeros(max(self.n, 1), dtype=solver.k.vec3)  # the positions at the build, in ids' order
            self.ones = wp.ones(3, dtype=wp.int32)  # cond and flag of a build that is not gated
        self.resize(solver.grid_dims)

    def resize(self, dims):
        """Cells of a grid of dims = (nx, ny, nz) grid cells (each nested ones to an axis); the scan's levels: the
        tiles' totals, then theirs."""
        if self.nest[0] > 1 and self.solver.model.dim == 2 and int(dims[2]) != 1:  # (the nested numbering has
            raise ValueError(f"a 2D model's nested cells are one layer deep, not {int(dims[2])}")  # no z in 2D)
        dims = [int(d) * m for d, m in zip(dims, self.nest)]
        cells = dims[0] * dims[1] * dims[2]
        if cells + 1 > 2**31 - 1:  # (cell indices and the scan's values are int32; the grid's own cap keeps
            raise ValueError(     # list_cells = 1 under it)
                f"{cells} build cells ({dims}) pass int32: set pipeline.list_cells = 1 for this model")
        self.dims = wp.vec3i(*dims)
        self.cells = cells
        with wp.ScopedDevice(self.solver.device):
            self.start = wp.zeros(cells + 1, dtype=wp.int32)
            self.levels = [self.start]
            while self.levels[-1].shape[0] > SCAN_TILE:
                self.levels.append(wp.zeros((self.levels[-1].shape[0] + SCAN_TILE - 1) // SCAN_TILE,
                                            dtype=wp.int32))
            self._total = wp.zeros(1, dtype=wp.int32)  # the last level's total (not read)

    def build(self, x, cond=None, flag=None, gate=0):
        """Bin the positions x [m] (gated on cond[0] and flag[gate]; without them, always)."""
        k, dev, n = self.k, self.solver.device, self.n
        cond = self.ones if cond is None else cond
        flag = self.ones if flag is None else flag
        g = [int(gate), cond, flag]
        wp.launch(k.cells_zero, dim=self.cells + 1, inputs=[self.start, *g], device=dev)
        wp.launch(k.cells_count, dim=n, inputs=[x, self.inv, self.dims, *g], outputs=[self.start], device=dev)
        for lv, a in enumerate(self.levels):
            sums = self.levels[lv + 1] if lv + 1 < len(self.levels) else self._total
            wp.launch_tiled(k.scan_tiles, dim=[(a.shape[0] + SCAN_TILE - 1) // SCAN_TILE], inputs=[a, *g],
                            outputs=[sums], block_dim=self.BLOCK, device=dev)
        for lv in range(len(self.levels) - 2, -1, -1):
            a = self.levels[lv]
            wp.launch(k.scan_add, dim=a.shape[0], inputs=[a, *g, self.levels[lv + 1]], device=dev)
        wp.launch(k.cells_scatter, dim=n, inputs=[x, self.inv, self.dims, *g], outputs=[self.start, self.binned],
                  device=dev)
        wp.launch(k.cells_order, dim=n, inputs=[x, self.inv, self.dims, *g, self.start, self.binned],
                  outputs=[self.ids, self.xc], device=dev)

    def args(self):
        """The fill's and the count's arguments: 1 / cell [1/m], dims, start, ids, xc [m]."""
        return [self.inv, self.dims, self.start, self.ids, self.xc]


class VerletList:
    """The solver's Verlet list (kernels/neighbours.py `make_verlet_kernels`): the pairs of the updated-Lagrangian
    sums within R_list = (1 + skin) 2h [m], in rows of `width` pairs a particle stored by column (`counts` [n],
    `nbr` [width, n]), rebuilt on the device (`CellList`, then the fill) in a step where, in some bond group, a
    particle has moved more than skin x 2h / 2 since the last build both by itself and relative to the group's
    reference particle (kernels/neighbours.py `verlet_decide`: a body flying as a whole rebuilds for its
    deformation only); the force passes keep the pairs within 2h. Its width starts at
    1.25 x the widest row of the first count plus 8; a step that finds a row full lists the pairs within 2h alone
    (exact for that step) and asks the host (REQUEST.NEIGHBOUR_LIST), which widens it before the next (`grow`);
    `maintain` widens it ahead, when the widest row fills 85 % of it."""

    NAME = "verlet"
    HEADROOM = 1.25
    SLACK = 8  # pairs a particle of room beyond the headroom (a small body compresses as a whole)
    FULL = 0.85

    def __init__(self, solver, skin):
        self.solver = solver
        self.k = solver.kernels.verlet
        n = solver.model.n
        self.n = n
        self.support = SUPPORT_FACTOR * solver.model.h
        self.skin = float(skin)
        self.radius = self.support * (1.0 + self.skin)
        self.half_skin2 = (0.5 * self.skin * self.support) ** 2
        self._real = solver.real
        # the bond groups whose motion verlet_check measures apart (the list holds pairs of one group only where
        # the scene has contact between groups), each with a reference particle (`_choose_refs`)
        self.groups = (max(solver.model.body_groups, default=0) + 1) if solver.pipeline.contact else 1
        with wp.ScopedDevice(solver.device):
            self.counts = wp.zeros(n, dtype=wp.int32)
            self.flag = wp.array([1, 0, 0], dtype=wp.int32)  # [build in this step, builds so far, list full]
            self.nbr = wp.zeros((1, 1), dtype=wp.int32)
            self.ref = wp.zeros(self.groups, dtype=wp.int32)
            self.ref_b = wp.zeros(self.groups, dtype=solver.k.vec3)
            self.moved = wp.zeros(2 * self.groups, dtype=wp.int32)
        self.width = 0
        self.grown = 0  # times the host widened the list after a step found it full
        self.force_every = 0  # > 0: also a build every that many steps (the bench's rebuild rate)
        self.cells = CellList(solver)
        # a build's launches in a conditional node of the step's graph (wp.capture_if on flag[0]): a step that does
        # not rebuild launches none of them; False (also where the device's graphs cannot branch, CUDA before
        # 12.4): every step launches them and they return at once. Stepped from the host on a GPU (no graph), the
        # launches are gated in their kernels all the same: a branch there would wait for the device every step
        self.conditional = solver.device.is_cpu or wp.is_conditional_graph_supported()

    @property
    def builds(self):
        """Builds of the list so far (the first included)."""
        return int(self.flag.numpy()[1])

    @property
    def pairs(self):
        """Pairs held (or, after `allocate`, counted)."""
        return int(self.counts.numpy().astype(np.int64).sum())

    @property
    def widest(self):
        """The most pairs a particle holds (or, after `allocate`, has)."""
        return int(self.counts.numpy().max()) if self.n else 0

    @property
    def capacity(self):
        """Room for pairs, all particles together."""
        return self.width * self.n

    def invalidate(self):
        """Rebuild in the next step (a restart, a new allocation)."""
        f = self.flag.numpy()
        f[0] = 1
        self.flag.assign(f)

    def _width(self, widest):
        return int(math.ceil(self.HEADROOM * widest)) + self.SLACK

    def _fits(self, width):
        """Whether rows of `width` pairs fit (`rows_fit`), the present rows released."""
        return rows_fit(self.solver.device, self.n, width, held=4 * self.nbr.size)

    def _allocate(self, widest, width=None):
        width = self._width(widest) if width is None else int(width)
        if not self._fits(width):
            from .errors import InputError

            raise InputError(self.solver.settings.case_path,
                             f"the neighbour list would need rows of {width} pairs for {self.n} particles "
                             f"({4 * width * self.n / 1e9:.1f} GB), more than the device's free memory holds: "
                             f"set simulation.neighbours = \"grid\" for a model this large",
                             key="simulation.neighbours")
        self.width = width
        self.nbr = wp.empty((1, 1), dtype=wp.int32, device=self.solver.device)  # the old rows released first
        self.nbr = wp.zeros((max(width, 1), max(self.n, 1)), dtype=wp.int32, device=self.solver.device)
        self.solver.graph = None  # the graph holds the old array
        self.invalidate()

    def _count(self):
        """counts = the pairs of each particle within R_list at the current positions; the rows no longer match
        them, so the next step rebuilds the list before its passes read it."""
        sv = self.solver
        m = sv.model
        self.cells.build(sv.state.x)
        ones = self.cells.ones
        # width 0, not gated (gate 0 of the always-set `ones`), count_only: nothing but counts is written
        wp.launch(self.k.verlet_fill, dim=self.n,
                  inputs=[self._real(self.radius), *self.cells.args(), m.is_total, m.group, 0, 0, ones, ones, 1],
                  outputs=[self.nbr, self.counts, sv.istate, sv.trip_ids], device=sv.device)
        self.invalidate()

    def _choose_refs(self):
        """Each group's reference particle: its updated-Lagrangian particle nearest the group's centroid at the
        current positions (at the start of a run), so that a body moving or turning as a whole measures its motion
        from near its centre (verlet_decide). Any particle would keep the list exact; this one rebuilds least."""
        m = self.solver.model
        x = self.solver.state.x.numpy()
        # (the particles the check measures: kernels/neighbours.py `centre`)
        ul = m.is_total.numpy() == 0 if self.solver.pipeline.mixed else np.ones(self.n, dtype=bool)
        g = m.group.numpy() if self.groups > 1 else np.zeros(self.n, dtype=np.int32)
        ref = np.zeros(self.groups, dtype=np.int32)
        for k in range(self.groups):
            idx = np.flatnonzero(ul & (g == k))
            if idx.size:
                xs = x[idx].astype(np.float64)
                ref[k] = idx[np.argmin(((xs - xs.mean(axis=0)) ** 2).sum(axis=1))]
        self.ref.assign(ref)

    def allocate(self):
        """Count the pairs at the current positions and size the list; a build follows in the next step."""
        self._choose_refs()
        self._count()
        self._allocate(self.widest)

    def update(self):
        """The step's launches: check, and where needed rebuild (see the class)."""
        sv = self.solver
        if self.force_every > 0:
            wp.launch(self.k.verlet_force, dim=1, inputs=[sv.istate, int(self.force_every), sv.cond, self.flag],
                      device=sv.device)
        wp.launch(self.k.verlet_check, dim=self.n,
                  inputs=[sv.state.x, self.cells.ids, self.cells.xc, self.ref, self.ref_b, sv.model.group,
                          self._real(self.half_skin2), sv.model.is_total, sv.cond, self.flag],
                  outputs=[self.moved], device=sv.device)
        wp.launch(self.k.verlet_decide, dim=1, inputs=[self.groups, sv.cond, self.flag], outputs=[self.moved],
                  device=sv.device)
        if self.conditional and (sv.device.is_cpu or sv.device.is_capturing):
            wp.capture_if(self.flag, on_true=self._build, x=sv.state.x)
        else:
            self._build(sv.state.x)

    def _build(self, x):
        """Bin, fill and close a build at positions x where flag[0] asks for one, and the build at 2h alone
        where a row was full."""
        sv = self.solver
        m = sv.model
        self.cells.build(x, sv.cond, self.flag, 0)
        wp.launch(self.k.verlet_ref, dim=self.groups, inputs=[x, self.ref, 0, sv.cond, self.flag],
                  outputs=[self.ref_b], device=sv.device)
        for gate, radius in ((0, self.radius), (2, self.support)):
            wp.launch(self.k.verlet_fill, dim=self.n,
                      inputs=[self._real(radius), *self.cells.args(), m.is_total, m.group, self.width, gate,
                              sv.cond, self.flag, 0],
                      outputs=[self.nbr, self.counts, sv.istate, sv.trip_ids], device=sv.device)
            wp.launch(self.k.verlet_done, dim=1, inputs=[gate, sv.cond, self.flag], outputs=[sv.istate],
                      device=sv.device)

    def grow(self):
        """After REQUEST.NEIGHBOUR_LIST: rows wide enough for the pairs within R_list at the current positions,
        with headroom (counted here: the last fill was the one at 2h). False, with the width left as it is, where
        such rows would not fit (`_fits`): the solver then stops the run (TRIP.NEIGHBOUR_LIST) after the step that
        listed the pairs within 2h alone, whose state is exact."""
        self._count()
        widest = self.widest
        if not self._fits(self._width(widest)):
            return False
        self.grown += 1
        self._allocate(widest)
        return True

    def maintain(self):
        """Widen ahead of a full row (between advances), where the wider rows fit (`_fits`)."""
        widest = self.widest
        if widest > self.FULL * self.width and self._fits(self._width(widest)):
            self._allocate(widest)

    # the arrays of a checkpoint; "nbr" has the run's width, so its shape is not checked against this run's
    CHECKPOINT = ("x_b", "flag", "counts", "nbr")

    def checkpoint_arrays(self):
        """The list as it is (rows, room, build positions, flags): a restart continues with the same list."""
        return {"x_b": self.positions_at_build(), "flag": self.flag.numpy(), "counts": self.counts.numpy(),
                "nbr": self.nbr.numpy(), "ref": self.ref.numpy()}

    def positions_at_build(self):
        """The particles' positions [m] at the last build, in the particles' order (NumPy, shape (n, 3))."""
        xc = self.cells.xc.numpy()[:self.n]
        x_b = np.empty_like(xc)
        x_b[self.cells.ids.numpy()[:self.n]] = xc
        return x_b

    def restore_arrays(self, arrays):
        """Continue with the checkpointed list (and the passes' particle order binned again at its build
        positions); a checkpoint without one (written before the list existed, or by a run with neighbours =
        "grid") gets a list built at its current positions in the next step."""
        if not all(k in arrays for k in self.CHECKPOINT):
            self.allocate()
            return
        nbr = arrays["nbr"]
        if nbr.ndim == 1:  # written before the rows were a 2D array: the same entries, k n + i
            nbr = nbr.reshape(-1, max(self.n, 1))
        self._allocate(0, width=int(nbr.shape[0]))
        self.nbr.assign(nbr)
        self.counts.assign(arrays["counts"])
        self.flag.assign(arrays["flag"])
        # the passes' particle order and the build positions, binned again as the last build left them
        self.cells.build(wp.array(arrays["x_b"], dtype=self.solver.k.vec3, device=self.solver.device))
        if "ref" in arrays and arrays["ref"].shape == (self.groups,):
            self.ref.assign(arrays["ref"])
        else:  # a checkpoint written before the reference particles: chosen at its positions (a restart does not
            self._choose_refs()  # initialize)
        self.ref_b.assign(np.asarray(arrays["x_b"])[self.ref.numpy()])
