"""Watchdog, checkpoint/restart, signals, damaged files (issue 6)."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from conftest import DEVICES
from sph_warp import parse_case
from sph_warp.cli import main
from sph_warp.movie import FrameSettings
from sph_warp.simulation import Simulation

DEV = DEVICES[0]  # the CPU, unless the run is restricted to a GPU (SPH_WARP_TEST_DEVICES)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# a plastic disc hitting a wall: walls, plasticity, viscosity, the wall impulse all take part
IMPACT = """
[simulation]
dimension = 2
end_time = {end}
output_interval = 2.0e-6
energy_interval = 5.0e-7
precision = "{precision}"

[materials.al]
density = 2700.0
shear_modulus = 26.0e9
eos = {{ type = "linear", bulk_modulus = 68.0e9 }}
yield_stress = 0.3e9
hardening_modulus = 0.5e9

[[bodies]]
name = "disc"
material = "al"
shape = {{ type = "circle", center = [0.0, 2.1e-3], radius = 2.0e-3 }}
spacing = 0.25e-3
velocity = [20.0, -200.0]

[[walls]]
point = [0.0, 0.0]
normal = [0.0, 1.0]
friction = 0.2
"""


def impact(end=8.0e-6, precision="f64"):
    return parse_case(IMPACT.format(end=end, precision=precision), "impact.toml")


def final_frame(path):
    with h5py.File(path) as f:
        last = f["frames"][sorted(f["frames"])[-1]]
        return {k: last[k][:] for k in last}, last.attrs["time"], f["energy"][:]


def test_restart_reproduces_uninterrupted_run(tmp_path, device):
    """Run to 8 us with checkpoints every 2 us; separately run to 4 us, restart from its checkpoint and go to
    8 us. CPU fp64: identical bits. CUDA fp32: within 1e-5 relative."""
    precision = "f64" if device == "cpu" else "f32"
    full = Simulation(impact(8.0e-6, precision), device=device).run(str(tmp_path / "full"), quiet=True,
                                                                   checkpoint_every=2.0e-6)
    class Movie:  # an observer that stores its view, as MovieObserver does
        every_steps = None

        def __call__(self, sim):
            pass

        def view_record(self):
            return "first.mp4", FrameSettings(field="pressure").to_record()

    half = Simulation(impact(4.0e-6, precision), device=device).run(str(tmp_path / "split"), quiet=True,
                                                                   checkpoint_every=2.0e-6, observers=[Movie()])
    assert half.checkpoint and os.path.exists(half.checkpoint)
    with h5py.File(half.checkpoint) as f:
        assert f.attrs["time"] == pytest.approx(4.0e-6, rel=1e-12)
    resumed = Simulation(impact(8.0e-6, precision), device=device).run(str(tmp_path / "split"), quiet=True,
                                                                      restart=half.checkpoint)
    a, ta, ea = final_frame(full.path)
    b, tb, eb = final_frame(resumed.path)
    assert ta == tb == pytest.approx(8.0e-6)
    assert resumed.frames == full.frames == 5
    assert ea.shape == eb.shape
    for k in a:
        if device == "cpu":
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        else:
            scale = np.max(np.abs(a[k])) + 1e-30
            assert np.max(np.abs(a[k] - b[k])) <= 1e-5 * scale, k
    if device == "cpu":
        np.testing.assert_array_equal(ea, eb)
    # the run did something worth reproducing: plastic flow and a wall force
    assert a["plastic_strain"].max() > 0.01
    with h5py.File(resumed.path) as f:
        assert f.attrs["status"] == "done"
        assert json.loads(f.attrs["views"])["first.mp4"]["field"] == "pressure"  # kept for the frames before
        assert np.abs(f["walls/force"][:, 2]).max() > 0.0


def test_restart_resumes_a_result_of_an_older_version(tmp_path):
    """A result whose /energy lacks a column of this version (damping_work, added on 2026-12-22) resumes: the rows
    are taken by column name and the missing column reads zero, so the resumed energy equals an uninterrupted run's.
    Its checkpoint's neighbour list is in the 1D layout of before 2026-12-24 (pair k of particle i at k n + i), which
    the restart reads as the same rows: the final frame is the uninterrupted run's, bit for bit."""
    full = Simulation(impact(8.0e-6), device="cpu").run(str(tmp_path / "full"), quiet=True)
    half = Simulation(impact(4.0e-6), device="cpu").run(str(tmp_path / "split"), quiet=True,
                                                        checkpoint_every=2.0e-6)
    with h5py.File(half.path, "a") as f:
        cols = [str(c) for c in f["energy"].attrs["columns"]]
        k = cols.index("damping_work")
        old = np.delete(f["energy"][:], k, axis=1)
        del f["energy"]
        e = f.create_dataset("energy", data=old, maxshape=(None, old.shape[1]))
        e.attrs["columns"] = cols[:k] + cols[k + 1:]
    with h5py.File(half.checkpoint, "a") as f:
        rows = f["verlet/nbr"][()]
        assert rows.ndim == 2 and rows.shape[1] == f["state/x"].shape[0]  # (width, n)
        del f["verlet/nbr"]
        f.create_dataset("verlet/nbr", data=rows.reshape(-1))
    resumed = Simulation(impact(8.0e-6), device="cpu").run(str(tmp_path / "split"), quiet=True,
                                                          restart=half.checkpoint)
    np.testing.assert_array_equal(final_frame(full.path)[2], final_frame(resumed.path)[2])
    for k in ("x", "v", "pressure"):
        np.testing.assert_array_equal(final_frame(full.path)[0][k], final_frame(resumed.path)[0][k], err_msg=k)
    with h5py.File(resumed.path) as f:  # a unit for every column (the impact is 2D: J/m)
        units = dict(zip(f["energy"].attrs["columns"], f["energy"].attrs["units"]))
        assert len(units) == len(f["energy"].attrs["units"])
        assert (units["time"], units["damping_work"], units["momentum_z"], units["step"]) == ("s", "J/m", "kg m/s", "1")


def _wait_for_frames(index, n, proc, timeout=90.0):
    """Wait until the result index lists n frames (the index is replaced atomically: reading it is safe)."""
    t0 = time.time()
    while time.time() - t0 < timeout:
        if proc.poll() is not None:
            raise AssertionError("the run ended before it could be killed")
        if os.path.exists(index):
            try:
                with h5py.File(index, "r") as f:
                    if len(f["frames"]) >= n:
                        return
            except (OSError, KeyError):
                pass
        time.sleep(0.05)
    raise AssertionError("no frames appeared")


def _start_long_run(tmp_path):
    case = tmp_path / "long.toml"
    case.write_text(IMPACT.format(end=2.0e-3, precision="f64").replace("output_interval = 2.0e-6", "output_interval = 1.0e-6"))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "sph_warp", "run", str(case), "--device", DEV, "--out", str(out),
                             "--quiet", "--checkpoint-every", "2.0e-6"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return case, out, proc


def test_sigkill_leaves_readable_result(tmp_path):
    case, out, proc = _start_long_run(tmp_path)
    _wait_for_frames(out / "long.h5", 4, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    with h5py.File(out / "long.h5") as f:
        assert f.attrs["status"] == "running"  # it never got to say otherwise
        names = sorted(f["frames"])
        assert len(names) >= 4
        n = f.attrs["num_particles"]
        for name in names:
            g = f["frames"][name]
            assert g["x"].shape == (n, 3) and np.all(np.isfinite(g["pressure"][:]))
        assert f["energy"].shape[0] >= 1
    # and it restarts from its last checkpoint
    assert main(["run", str(case), "--device", DEV, "--out", str(out), "--quiet", "--end-time", "1.2e-5",
                 "--restart", str(out / "long.checkpoint.h5")]) == 0


def test_sigint_stops_cleanly_with_checkpoint(tmp_path):
    case, out, proc = _start_long_run(tmp_path)
    _wait_for_frames(out / "long.h5", 3, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "--restart" in err and "Traceback" not in err
    ck = out / "long.checkpoint.h5"
    with h5py.File(ck) as c, h5py.File(out / "long.h5") as f:
        assert f.attrs["status"] == "interrupted"
        t_ck = c.attrs["time"]
        last_frame = max(f["frames"][k].attrs["time"] for k in f["frames"])
        assert t_ck >= last_frame
    # resume from the interrupt to a nearby end and compare with an uninterrupted run to the same end
    end = max(1.2e-5, float(np.ceil(t_ck / 2.0e-6) * 2.0e-6) + 4.0e-6)
    assert main(["run", str(case), "--device", DEV, "--out", str(out), "--quiet", "--end-time", str(end),
                 "--restart", str(ck)]) == 0
    ref = tmp_path / "ref"
    assert main(["run", str(case), "--device", DEV, "--out", str(ref), "--quiet", "--end-time", str(end),
                 "--checkpoint-every", "2.0e-6"]) == 0
    a, ta, _ = final_frame(out / "long.h5")
    b, tb, _ = final_frame(ref / "long.h5")
    assert ta == tb
    for k in a:
        if DEV == "cpu":
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        else:
            assert np.max(np.abs(a[k] - b[k])) <= 1e-5 * (np.max(np.abs(a[k])) + 1e-30), k


BLOWUP = """
[simulation]
dimension = 2
end_time = 2.0e-5
output_interval = 2.0e-6
cfl = {cfl}
precision = "f64"
density_ratio_range = {ratio}
{extra}

[artificial_viscosity]
alpha = {alpha}
beta = {alpha}

[materials.al]
density = 2700.0
shear_modulus = 26.0e9
eos = {{ type = "linear", bulk_modulus = 68.0e9 }}

[[bodies]]
name = "disc"
material = "al"
shape = {{ type = "circle", center = [0.0, 1.1e-3], radius = 1.0e-3 }}
spacing = 0.2e-3
velocity = [0.0, -{v}]

[[walls]]
point = [0.0, 0.0]
normal = [0.0, 1.0]
"""


@pytest.mark.parametrize("label,params,reason", [
    # a fixed time step four times the CFL limit (c dt / h = 4.6): the leap-frog diverges
    ("time step too large", dict(cfl=0.3, ratio="[0.01, 100.0]", alpha=0.0, v=500.0, extra="time_step = 2.0e-7"), None),
    ("density range", dict(cfl=0.3, ratio="[0.98, 1.02]", alpha=1.0, v=500.0, extra=""), "density ratio"),
    ("domain", dict(cfl=0.3, ratio="[0.2, 5.0]", alpha=1.0, v=500.0,
                    extra="domain = { min = [-1.2e-3, -1.0e-3], max = [1.2e-3, 3.0e-3] }"), "left the domain"),
])
def test_watchdog_stops_with_diagnosis(label, params, reason, tmp_path, capsys):
    p = tmp_path / "blowup.toml"
    p.write_text(BLOWUP.format(**params))
    code = main(["run", str(p), "--device", DEV, "--out", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "unstable" in err and "Try:" in err and "Traceback" not in err
    if reason:
        assert reason in err
    with h5py.File(tmp_path / "blowup.h5") as f:
        assert f.attrs["status"] == "unstable"
        d = f["diagnosis"].attrs
        assert d["step"] > 0 and d["time"] > 0.0 and len(d["particles"]) >= 1
        assert "advice" in d
        frames = [f["frames"][k] for k in sorted(f["frames"])]
        assert len(frames) >= 1
        last = frames[-1]
        assert np.all(np.isfinite(last["x"][:])) and np.all(np.isfinite(last["pressure"][:]))
        assert last.attrs["time"] <= d["time"]


def test_damaged_checkpoint_and_result_give_clear_errors(tmp_path, capsys):
    case = tmp_path / "impact.toml"
    case.write_text(IMPACT.format(end=2.0e-6, precision="f64"))
    out = tmp_path / "out"
    assert main(["run", str(case), "--device", DEV, "--out", str(out), "--quiet", "--checkpoint-every", "1.0e-6"]) == 0
    ck = out / "impact.checkpoint.h5"
    data = ck.read_bytes()
    bad = tmp_path / "truncated.h5"
    bad.write_bytes(data[: len(data) // 2])
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(b"not an hdf5 file at all" * 100)
    capsys.readouterr()
    for broken in (bad, garbage, tmp_path / "missing.h5"):
        code = main(["run", str(case), "--device", DEV, "--out", str(out), "--quiet", "--restart", str(broken)])
        err = capsys.readouterr().err
        assert code == 2 and str(broken) in err and "Traceback" not in err, err
    # a checkpoint of another case (different particle count)
    other = tmp_path / "other.toml"
    other.write_text(IMPACT.format(end=2.0e-6, precision="f64").replace("radius = 2.0e-3", "radius = 1.5e-3"))
    code = main(["run", str(other), "--device", DEV, "--out", str(tmp_path / "o2"), "--quiet", "--restart", str(ck)])
    err = capsys.readouterr().err
    assert code == 2 and "num_particles" in err
    # a damaged result index when continuing
    (out / "impact.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 64)
    code = main(["run", str(case), "--device", DEV, "--out", str(out), "--quiet", "--end-time", "4.0e-6",
                 "--restart", str(ck)])
    err = capsys.readouterr().err
    assert code == 2 and "impact.h5" in err, err
