"""Kill a run with SIGKILL, check what it left, resume it: the result must be the
uninterrupted run's, bit for bit (force.csv bytes, every trajectory array).

Bitwise is right here and only here: both runs are this interpreter's subprocesses on this
machine, with the same build and numba cache, so any difference is the code's (tests that
compare with outputs recorded elsewhere use tolerances: tests/refactor_golden.py)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from run_configs import mdfilm_cmd, run_cli, tiny_config, write_config

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="needs SIGKILL")

N_RECORDS = 12
KILL_AFTER = 3  # records in the checkpoint


def _checkpoint_records(path) -> int:
    try:
        with h5py.File(path, "r") as f:
            return int(f.attrs["n_records"])
    except (OSError, KeyError):  # not there yet (it is moved into place atomically)
        return -1


def _datasets(path) -> dict:
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and (name.startswith(("particles/",
                                                                   "observables/",
                                                                   "mdfilm/"))):
                out[name] = obj[...]
        f.visititems(visit)
    return out


def test_kill_and_resume_is_bit_identical(tmp_path):
    cfg = write_config(tmp_path / "config.toml", tiny_config(
        n_depths=N_RECORDS, output={"checkpoint_every": 1e-3, "trajectory_every": 2}))
    ref, out = tmp_path / "ref", tmp_path / "out"
    # the uninterrupted reference, in the background meanwhile
    reference = subprocess.Popen(mdfilm_cmd("run", cfg, "--out", ref, "--quiet"),
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    victim = subprocess.Popen(mdfilm_cmd("run", cfg, "--out", out, "--quiet"),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    try:
        while _checkpoint_records(out / "checkpoint.h5") < KILL_AFTER:
            assert victim.poll() is None, "the run ended before it could be killed"
            assert time.monotonic() - t0 < 300, "no checkpoint after 300 s"
            time.sleep(0.02)
        os.kill(victim.pid, signal.SIGKILL)
        victim.wait(timeout=60)
    finally:
        if victim.poll() is None:  # pragma: no cover - a failed assertion above
            victim.kill()
            victim.wait()
    assert victim.returncode == -signal.SIGKILL

    # what a killed run leaves: partial results (readable) and its checkpoint, no final names
    names = sorted(p.name for p in out.iterdir())
    assert "force.csv" not in names and "trajectory.h5" not in names, names
    assert {"checkpoint.h5", "force.csv.partial", "run.log", "trajectory.h5.partial"} <= \
        set(names)
    n_ck = _checkpoint_records(out / "checkpoint.h5")
    assert KILL_AFTER <= n_ck < N_RECORDS
    with h5py.File(out / "trajectory.h5.partial", "r", swmr=True) as f:
        pos = f["particles/trajectory/position/value"]
        depth = f["mdfilm/force_curve/depth"][...]
        assert pos.shape[1:] == (1840, 3) and pos.shape[0] >= (n_ck + 1) // 2
        assert len(depth) >= n_ck and np.all(np.isfinite(pos[pos.shape[0] - 1]))
        assert np.all(np.diff(depth) > 0)
    lines = (out / "force.csv.partial").read_text().splitlines()
    assert lines[0].startswith("step,time,depth,force,") and len(lines) >= n_ck + 1

    # resume, and compare with the uninterrupted run
    proc = run_cli("run", cfg, "--out", out, "--resume", "--quiet")
    assert proc.returncode == 0, proc.stderr
    # the killed run's lock record was stale (its pid is dead): taken over, and said so
    assert "took over the stale lock of pid" in proc.stderr, proc.stderr
    assert reference.wait(timeout=600) == 0, reference.stderr.read()
    names = sorted(p.name for p in out.iterdir())
    assert names == [".mdfilm.lock", "checkpoint.h5", "force.csv", "run.log",
                     "trajectory.h5"], names
    assert (out / "force.csv").read_bytes() == (ref / "force.csv").read_bytes()
    a, b = _datasets(out / "trajectory.h5"), _datasets(ref / "trajectory.h5")
    assert sorted(a) == sorted(b)
    n_frames = len([k for k in range(N_RECORDS) if k % 2 == 0 or k == N_RECORDS - 1])
    assert a["particles/trajectory/position/value"].shape == (n_frames, 1840, 3)
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f"), k
    log = (out / "run.log").read_text()
    assert "resuming" in log and f"done: {N_RECORDS} records" in log
    # resuming a finished run does nothing
    proc = run_cli("run", cfg, "--out", out, "--resume")
    assert proc.returncode == 0 and "already finished" in proc.stdout
