"""Where a solver step's time goes, what it moves, and what it holds: the measurements of `sph-warp bench`.

    prof = stage_times(solver, steps=5)        # {stage: seconds per step}: each kernel, the grid build
    floor = traffic_floor(solver)              # bytes a step must move at least (every array argument once)
    bw = copy_bandwidth(device)                # bytes/s of a device-to-device copy (read + write)
    mem = device_bytes(sim)                    # bytes of the scene's device arrays

Stage times come from running steps from the host with a synchronisation around every launch (and around the
hash-grid build, which is not a launch): each stage's wall time is its own, the sum is a little above the step
time of graph-captured stepping (the synchronisations), and the stepping's results are those of ordinary steps.

The traffic floor counts, for every launch of one step, the bytes of every array passed to it, each once (the
kernel reads or writes it at least once if it touches it), plus the grid build's reads of the positions and its
writes of two int32 arrays a particle. It ignores what neighbour gathers re-read: a kernel that hits its caches
perfectly moves this much. Its time at the copy bandwidth is the roofline floor of the step; `bench` reports the
step time over that floor (1 = at the roofline).
"""

import contextlib
import time

import numpy as np
import warp as wp

__all__ = ["kernel_name", "LaunchLog", "stage_times", "traffic_floor", "copy_bandwidth", "device_bytes"]


def _arrays(args):
    for a in args:
        if isinstance(a, wp.array):
            yield a


def kernel_name(kernel):
    """A kernel's short name, its factory's subject before it: 'updated_lagrangian.momentum', 'core.integrate'."""
    key = getattr(kernel, "key", str(kernel))
    if "__locals__" in key:
        factory, name = key.split("__locals__", 1)
        subject = factory.strip("_").removeprefix("make_").removesuffix("_kernels")
        return f"{subject}.{name.strip('_')}"
    return key


class LaunchLog:
    """Context manager that records every `wp.launch` and `wp.launch_tiled` made inside it: (kernel key, dim, bytes
    of its array arguments, seconds). With `timed`, each launch is synchronised before and after, so its seconds
    are its own."""

    def __init__(self, device, timed=False):
        self.device = wp.get_device(device)
        self.timed = timed
        self.records = []
        self._saved = None

    def _logged(self, launch_fn):
        log = self

        def launch(kernel, dim=None, inputs=(), outputs=(), *args, **kwargs):
            arrays = {a.ptr: a for a in _arrays(list(inputs) + list(outputs)) if a.ptr is not None}
            nbytes = sum(int(a.capacity) for a in arrays.values())
            t0 = None
            if log.timed:
                wp.synchronize_device(log.device)
                t0 = time.perf_counter()
            if args:  # (wp.launch's further positional arguments)
                out = launch_fn(kernel, dim, inputs, outputs, *args, **kwargs)
            else:  # (launch_tiled takes its dim by keyword only)
                out = launch_fn(kernel, dim=dim, inputs=inputs, outputs=outputs, **kwargs)
            dt = 0.0
            if log.timed:
                wp.synchronize_device(log.device)
                dt = time.perf_counter() - t0
            log.records.append((kernel_name(kernel), dim, nbytes, dt))
            return out

        return launch

    def __enter__(self):
        # (launch_tiled launches through Warp's own launch, not wp.launch: each is logged once)
        self._saved = (wp.launch, wp.launch_tiled)
        wp.launch = self._logged(self._saved[0])
        wp.launch_tiled = self._logged(self._saved[1])
        return self

    def __exit__(self, *exc):
        wp.launch, wp.launch_tiled = self._saved
        return False


@contextlib.contextmanager
def _timed_grid(solver, times):
    """Time the solver's hash-grid builds (not a launch) into times['grid build']."""
    build = solver._build_grid

    def timed():
        wp.synchronize_device(solver.device)
        t0 = time.perf_counter()
        build()
        wp.synchronize_device(solver.device)
        if solver.needs_grid:  # (a scene whose pairs all come from the Verlet list builds no grid)
            times["grid build"] = times.get("grid build", 0.0) + time.perf_counter() - t0

    solver._build_grid = timed
    try:
        yield
    finally:
        solver._build_grid = build


def _host_steps(solver, steps):
    """`steps` steps from the host, one at a time (no CUDA graph), as Solver._run_steps does without one; the
    device's stepping control is armed for them (target time far ahead, a step budget of `steps`), so every
    kernel does its work; raises RuntimeError if the device stopped stepping (a watchdog trip)."""
    step0 = solver.arm(1.0e30, steps)
    solver.cond.fill_(1)
    for _ in range(steps):
        solver._step_body()
    if solver.step - step0 != steps:
        raise RuntimeError(f"the device took {solver.step - step0} of {steps} steps (trip: {solver.trip()})")


def stage_times(solver, steps=5):
    """{stage: seconds per step} over `steps` host-driven steps: one entry per kernel (summed over its launches
    in a step) and 'grid build'. The solver must be initialised; it advances by `steps` steps."""
    times = {}
    with _timed_grid(solver, times), LaunchLog(solver.device, timed=True) as log:
        _host_steps(solver, steps)
    for key, _, _, dt in log.records:
        times[key] = times.get(key, 0.0) + dt
    return {k: v / steps for k, v in times.items()}


def traffic_floor(solver):
    """Bytes one step moves at least: every array argument of every launch once, and the grid build's reads of
    the positions and writes of two int32 arrays a particle (see the module docstring). Advances one step."""
    with LaunchLog(solver.device) as log:
        _host_steps(solver, 1)
    total = sum(r[2] for r in log.records)
    if solver.needs_grid:
        x = solver.state.x
        total += int(x.capacity) + 2 * 4 * solver.model.n
    return total


def copy_bandwidth(device, nbytes=None, repeats=10):
    """Bytes per second (read plus write) of a device-to-device copy of `nbytes` (default 512 MiB on a GPU,
    64 MiB on the CPU): the card's practical memory bandwidth."""
    device = wp.get_device(device)
    nbytes = nbytes or (512 << 20 if device.is_cuda else 64 << 20)
    n = nbytes // 4
    with wp.ScopedDevice(device):
        a = wp.zeros(n, dtype=wp.float32)
        b = wp.empty(n, dtype=wp.float32)
        wp.copy(b, a)
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        for _ in range(repeats):
            wp.copy(b, a)
        wp.synchronize_device(device)
        dt = (time.perf_counter() - t0) / repeats
    return 2.0 * n * 4 / dt


def device_bytes(sim):
    """Bytes of the device arrays a Simulation holds (model, state, solver and its stages; each array once),
    and, on a GPU, the memory pool's high-water mark where Warp reports one. Returns (arrays, pool or None)."""
    seen = {}

    def visit(obj, depth=0):
        if depth > 2 or obj is None:
            return
        items = vars(obj).values() if hasattr(obj, "__dict__") else (obj if isinstance(obj, (list, tuple)) else ())
        for v in items:
            if isinstance(v, wp.array):
                if v.ptr is not None and v.device == wp.get_device(sim.device):
                    seen[v.ptr] = max(seen.get(v.ptr, 0), int(v.capacity))
            elif isinstance(v, (list, tuple)) or (hasattr(v, "__dict__") and type(v).__module__.startswith("sph_warp")):
                visit(v, depth + 1)

    for part in (sim.model, sim.state, sim.solver):
        visit(part)
    pool = None
    dev = wp.get_device(sim.device)
    if dev.is_cuda and hasattr(wp, "get_mempool_used_mem_high"):
        with contextlib.suppress(Exception):
            pool = int(wp.get_mempool_used_mem_high(dev))
    return int(np.sum(list(seen.values()))) if seen else 0, pool
