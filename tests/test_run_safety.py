"""A run directory is never lost or misread: the lock, the memory budget, the integer ranges,
and the one-line answers to the small mishaps (issue 14)."""
from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from click.testing import CliRunner

from mdfilm.cli.main import cli
from mdfilm.io.lock import OWNER
from run_configs import (finished_run, h5_datasets, mdfilm_cmd, run_cli, small_config,
                         tiny_config, write_config)

posix = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals and rlimits")


def _one_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if not ln.startswith("warning: ")]
    assert len(lines) == 1, text
    assert lines[0].startswith("mdfilm: error: "), text
    return lines[0]


def _wait_for(pred, proc, what, limit=300.0):
    t0 = time.monotonic()
    while not pred():
        assert proc.poll() is None, f"the run ended before {what}"
        assert time.monotonic() - t0 < limit, f"no {what} after {limit} s"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A finished run directory of the tiny scene (shared: copy it before changing it)."""
    _, out, proc = finished_run(tmp_path_factory.getbasetemp())
    assert proc.returncode == 0, proc.stderr
    return out


# ---------------------------------------------------------------------------------------------
# The lock
# ---------------------------------------------------------------------------------------------

@posix
def test_a_live_run_directory_is_refused_and_the_live_run_is_untouched(tmp_path):
    """While a run writes DIR, a second run, --overwrite and --resume into DIR exit 2 naming
    the owner; the live run then finishes with the result an undisturbed run gives (bit for
    bit: both are subprocesses on this machine, one build)."""
    d = tiny_config(n_depths=24, protocol={"relax_ftol": 1e-4})
    cfg = write_config(tmp_path / "c.toml", d)
    ref, out = tmp_path / "ref", tmp_path / "out"
    reference = subprocess.Popen(mdfilm_cmd("run", cfg, "--out", ref, "--quiet"),
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    live = subprocess.Popen(mdfilm_cmd("run", cfg, "--out", out, "--quiet"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: (out / "force.csv.partial").exists(), live, "a force.csv.partial")
        owner = json.loads((out / OWNER).read_text())
        assert owner["pid"] == live.pid and owner["host"] == socket.gethostname()
        intruders = [subprocess.Popen(mdfilm_cmd("run", cfg, "--out", out, *extra),
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                     for extra in (("--overwrite",), ("--resume",), ())]
        answers = []
        for p in intruders:
            p.stderr_text = p.communicate(timeout=300)[1]
            answers.append(p)
        still_running = live.poll() is None
        assert live.wait(timeout=600) == 0, live.stderr.read()
        assert reference.wait(timeout=600) == 0, reference.stderr.read()
    finally:
        if live.poll() is None:  # pragma: no cover - a failed assertion above
            live.kill()
            live.wait()
    assert still_running, "the live run ended before the intruders were refused: inconclusive"
    for proc in answers:
        assert proc.returncode == 2, proc.stderr_text
        line = _one_line(proc.stderr_text)
        assert "in use by another mdfilm run" in line and f"pid {live.pid}" in line, line
        assert f"host {socket.gethostname()}" in line and "since" in line, line
    assert (out / "force.csv").read_bytes() == (ref / "force.csv").read_bytes()
    a, b = h5_datasets(out / "trajectory.h5"), h5_datasets(ref / "trajectory.h5")
    assert sorted(a) == sorted(b)
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f"), k
    assert not (out / OWNER).exists()  # released at the end


def _stale(out, pid, host=None):
    (out / OWNER).write_text(json.dumps({"pid": pid, "host": host or socket.gethostname(),
                                         "since": "2026-01-01T00:00:00Z",
                                         "command": "mdfilm run"}))


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_stale_lock_of_a_dead_process_is_reported_and_taken_over(tmp_path):
    cfg = write_config(tmp_path / "c.toml", small_config())
    out = tmp_path / "out"
    out.mkdir()
    pid = _dead_pid()
    _stale(out, pid)
    res = CliRunner().invoke(cli, ["run", str(cfg), "--out", str(out), "--overwrite", "-q"])
    assert res.exit_code == 0, res.output
    assert f"took over the stale lock of pid {pid}" in res.stderr
    assert "dead" in res.stderr
    assert f"stale lock of pid {pid}" in (out / "run.log").read_text()


@pytest.mark.parametrize("where", ["alive here", "another host"])
def test_stale_lock_that_cannot_be_proven_stale_is_refused_with_how_to_clear_it(tmp_path,
                                                                                 where):
    cfg = write_config(tmp_path / "c.toml", small_config())
    out = tmp_path / "out"
    out.mkdir()
    if where == "alive here":
        _stale(out, os.getpid())  # a live pid that holds no OS lock on the directory
    else:
        _stale(out, 12345, host="some-other-node")
    before = sorted(p.name for p in out.iterdir())
    res = CliRunner().invoke(cli, ["run", str(cfg), "--out", str(out), "--overwrite"])
    assert res.exit_code == 2
    line = _one_line(res.stderr)
    assert "stale lock" in line and f"delete {out / OWNER}" in line, line
    assert sorted(p.name for p in out.iterdir()) == before  # nothing broken, nothing written


def test_analyze_says_when_a_live_run_is_writing_the_directory(tmp_path, done):
    d = tmp_path / "live"
    shutil.copytree(done, d)
    _stale(d, os.getpid())  # as a live run's lock record reads
    res = CliRunner().invoke(cli, ["analyze", str(d), "--no-pictures", "-q"])
    assert res.exit_code == 0, res.output
    assert f"is being written by a live run (pid {os.getpid()}" in res.stderr


# ---------------------------------------------------------------------------------------------
# The memory budget and the integer ranges: refused before anything is allocated
# ---------------------------------------------------------------------------------------------

#: Runs ``mdfilm ARGS`` and, at exit, writes the process's peak resident memory since its
#: exec (VmHWM) to the file named first. (``getrusage``/``wait4``'s ru_maxrss of a child
#: counts the memory of the process it was forked from, the test runner, hundreds of MB.)
_PEAK_WRAPPER = """
import atexit, sys
def _peak(path=sys.argv[1]):
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            open(path, "w").write(str(int(line.split()[1]) * 1024))
atexit.register(_peak)
from mdfilm.cli.main import main
main(sys.argv[2:])
"""


def _refused_child(tmp_path, args, address_space: int | None = None):
    """Run ``mdfilm ARGS``; return (exit code, stderr, peak RSS in bytes of that child)."""
    if not os.path.exists("/proc/self/status"):
        pytest.skip("needs /proc/self/status (Linux) to measure the peak RSS")

    def limit():
        if address_space:
            resource.setrlimit(resource.RLIMIT_AS, (address_space, address_space))

    peak = tmp_path / "peak_rss"
    p = subprocess.run([sys.executable, "-c", _PEAK_WRAPPER, str(peak), *map(str, args)],
                       capture_output=True, text=True, preexec_fn=limit, timeout=600)
    return p.returncode, p.stderr, int(peak.read_text())


@posix
def test_a_lattice_above_the_memory_budget_exits_2_before_allocating(tmp_path):
    # 5.3e6 particles (~4 GB at the engine's 800 B per particle) under `ulimit -v` 3 GB
    d = tiny_config()
    d["domain"]["spacing"] /= 54
    cfg = write_config(tmp_path / "big.toml", d)
    code, err, rss = _refused_child(tmp_path, ["run", cfg, "--out", tmp_path / "o"],
                                    address_space=3 * 10**9)
    assert code == 2, err
    line = _one_line(err)
    assert "domain.spacing" in line and "domain.half_width" in line, line
    assert "particles needs ~" in line and "GB" in line and "ulimit -v" in line, line
    assert rss < 200e6, rss
    assert not (tmp_path / "o").exists()


@posix
def test_a_huge_n_depths_exits_2_before_allocating(tmp_path):
    d = tiny_config()
    d["protocol"]["n_depths"] = 99999999999999999
    cfg = write_config(tmp_path / "nd.toml", d)
    code, err, rss = _refused_child(tmp_path, ["run", cfg, "--out", tmp_path / "o"])
    assert code == 2, err
    line = _one_line(err)
    assert "protocol.n_depths = 99999999999999999" in line and "too large" in line, line
    assert rss < 200e6, rss


@posix
def test_records_beyond_the_memory_budget_name_n_depths(tmp_path):
    d = tiny_config()
    d["protocol"]["n_depths"] = 1_000_000  # allowed, but ~1 GB of records: not in 0.5 GB
    cfg = write_config(tmp_path / "nd.toml", d)
    probe = subprocess.run([sys.executable, "-c", "import psutil, mdfilm.run;"
                            "print(psutil.Process().memory_info().vms)"],
                           capture_output=True, text=True, check=True)
    vms = int(probe.stdout)
    code, err, rss = _refused_child(tmp_path, ["run", cfg, "--out", tmp_path / "o"],
                                    address_space=vms + 5 * 10**8)
    assert code == 2, err
    line = _one_line(err)
    assert line.startswith("mdfilm: error: protocol.n_depths:") and "records need" in line
    assert rss < 200e6, rss


@pytest.mark.parametrize("key,value", [("protocol.n_depths", 10**7), ("integrator.seed", 2**64),
                                       ("run.threads", 10**6),
                                       ("output.trajectory_every", 10**7)])
def test_integer_keys_are_range_checked(tmp_path, key, value):
    d = tiny_config()
    t, k = key.split(".")
    d.setdefault(t, {})[k] = value
    cfg = write_config(tmp_path / "c.toml", d)
    res = CliRunner().invoke(cli, ["run", str(cfg), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    line = _one_line(res.stderr)
    assert f"{key} = {value}" in line and "too large" in line and "<=" in line, line


def test_budget_uses_the_smallest_limit():
    from mdfilm.io.resources import MemoryLimit, budget_problem

    lim = MemoryLimit(1e9, {"available (OS)": 8e9, "cgroup memory.max": 1e9})
    msg = budget_problem(2_000_000, 10, (1000, 2000), limit=lim)
    assert msg.startswith("domain.spacing / domain.half_width:") and "cgroup memory.max" in msg
    assert budget_problem(100_000, 10, (250, 400), limit=lim) is None


# ---------------------------------------------------------------------------------------------
# The small mishaps: one line, the right exit status
# ---------------------------------------------------------------------------------------------

def test_analyze_a_force_csv_cut_mid_row(tmp_path, done):
    d = tmp_path / "cut"
    shutil.copytree(done, d)
    text = (d / "force.csv").read_text()
    (d / "force.csv").write_text(text[:-40])
    res = CliRunner().invoke(cli, ["analyze", str(d), "--no-pictures", "-q"])
    assert res.exit_code == 2, res.output
    line = _one_line(res.stderr)
    assert "force.csv: line" in line and "cut mid-row" in line, line


def test_analyze_a_killed_run_says_so(tmp_path, done):
    d = tmp_path / "killed"
    shutil.copytree(done, d)
    text = (d / "force.csv").read_text()
    (d / "force.csv").unlink()
    (d / "force.csv.partial").write_text(text[:-40])  # killed while writing a row
    (d / "trajectory.h5").rename(d / "trajectory.h5.partial")
    res = CliRunner().invoke(cli, ["analyze", str(d), "--no-pictures", "-q"])
    assert res.exit_code == 0, res.output
    assert "holds an unfinished run" in res.stderr and "--resume" in res.stderr


@pytest.mark.parametrize("where", ["under a file", "virtual fs"])
def test_unwritable_out(tmp_path, done, where):
    bad = tmp_path / "a_file" / "x" if where == "under a file" else "/proc/mdfilm_test/x"
    (tmp_path / "a_file").write_text("")
    res = CliRunner().invoke(cli, ["analyze", str(done), "--out", str(bad), "-q"])
    assert res.exit_code == 2, res.output
    assert f"--out {bad}: cannot write there" in _one_line(res.stderr)
    cfg = write_config(tmp_path / "c.toml", small_config())
    res = CliRunner().invoke(cli, ["run", str(cfg), "--out", str(bad)])
    assert res.exit_code == 2, res.output
    assert f"--out {bad}: cannot create the directory" in _one_line(res.stderr)


def test_duplicate_key_is_named(tmp_path):
    text = write_config(tmp_path / "ok.toml", small_config()).read_text()
    p = tmp_path / "dup.toml"
    p.write_text(text.replace("[film]\n", "[film]\nthickness = 1e-6\n", 1))
    res = CliRunner().invoke(cli, ["run", str(p)])
    assert res.exit_code == 2
    line = _one_line(res.stderr)
    assert "film.thickness is set twice (lines" in line, line


def test_byte_order_mark_is_accepted(tmp_path):
    ok = write_config(tmp_path / "ok.toml", small_config())
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + ok.read_bytes())
    from mdfilm.config import load_config

    assert load_config(bom).to_dict() == load_config(ok).to_dict()


def test_ctrl_c_before_the_first_checkpoint_does_not_advise_resume(tmp_path, monkeypatch):
    from mdfilm.simulation import Simulation

    def interrupted(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(Simulation, "relax_flat", interrupted)
    cfg = write_config(tmp_path / "c.toml", small_config(output={"checkpoint_every": 3600.0}))
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["run", str(cfg), "--out", str(out), "-q"])
    assert res.exit_code == 130
    line = _one_line(res.stderr)
    assert "nothing to resume" in line and "--resume" not in line, line
    assert not (out / "checkpoint.h5").exists()
    # and indeed --resume would refuse; starting again (--overwrite) is what works
    res = CliRunner().invoke(cli, ["run", str(cfg), "--out", str(out), "--resume"])
    assert res.exit_code == 2 and "no checkpoint.h5" in res.stderr


@posix
def test_sigterm_exits_143_and_the_run_resumes(tmp_path):
    cfg = write_config(tmp_path / "c.toml", tiny_config(n_depths=12,
                                                         output={"checkpoint_every": 1e-3}))
    out = tmp_path / "out"
    p = subprocess.Popen(mdfilm_cmd("run", cfg, "--out", out, "--quiet"),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: (out / "checkpoint.h5").exists(), p, "a checkpoint")
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:  # pragma: no cover
            p.kill()
            p.wait()
    assert p.returncode == 143, err
    line = _one_line(err)
    assert "terminated (SIGTERM)" in line and "continue with --resume" in line, line
    assert run_cli("run", cfg, "--out", out, "--resume", "--quiet").returncode == 0


def test_readme_documents_exit_codes_and_outputs():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text()
    for code in ("130", "143"):
        assert code in readme
    assert "docs/OUTPUTS.md" in readme and "mdanalysis_universe" in readme
    outputs = (root / "docs" / "OUTPUTS.md").read_text()
    for name in ("trajectory.h5", "force.csv", "run.log", "checkpoint.h5", "diagnostic.h5",
                 "run.lock", "summary.json", "frames.extxyz", "series.pvd"):
        assert name in outputs, name


def test_a_stop_request_is_honoured_even_if_its_exception_was_swallowed(tmp_path):
    """A SIGTERM handler's KeyboardInterrupt can be lost inside a finaliser ("Exception
    ignored in ..."); the run then stops at its next record on the flag the handler set."""
    import mdfilm.run as mr
    from run_configs import tiny_config, write_config

    cfg = write_config(tmp_path / "c.toml", tiny_config(n_depths=8))

    def log(line):
        if "record" in line and mr._STOP[0] is None:
            mr.request_stop(15)  # as the handler does, without raising

    with pytest.raises(mr.RunInterrupted):
        mr.run(cfg, out=tmp_path / "run", log=log)
    assert not (tmp_path / "run" / "force.csv").exists()  # not finished
    mr._STOP[0] = None


def test_a_sigterm_swallowed_by_a_finaliser_prints_no_traceback():
    # the handler's KeyboardInterrupt raised inside a weakref callback reaches
    # sys.unraisablehook ("Exception ignored in ...", seen once in CI); after our signal it is
    # not printed, anything else still is
    import types

    from mdfilm.cli.run_cmd import quiet_unraisable

    seen = []
    got = []
    hook = quiet_unraisable(got, seen.append)
    ki = types.SimpleNamespace(exc_value=KeyboardInterrupt("signal 15"))
    other = types.SimpleNamespace(exc_value=ValueError("a real bug"))
    hook(ki)  # before any signal: not ours, shown
    got.append(15)
    hook(ki)  # ours: swallowed
    hook(other)  # anything else: shown
    assert seen == [ki, other]
