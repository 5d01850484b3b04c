"""``mdfilm run``: bad configs and arguments (exit 2, one line, nothing written), a good run
(exit 0, the run directory), a failure during the run (exit 1, the last good state kept),
and the term decisions (contact off builds no neighbour list; the log says why)."""
from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from mdfilm.cli.main import cli
from mdfilm.config import parse_config
from mdfilm.io.runfiles import read_force_csv

from run_configs import (LC, SHARED, finished_run, run_cli, small_config, tiny_config, to_toml,
                         write_config)

CFG = tiny_config()


def _snapshot(d: Path) -> dict:
    """Names, sizes and contents of everything in a directory (to prove it untouched)."""
    if not d.exists():
        return {}
    return {str(p.relative_to(d)): (p.read_bytes() if p.is_file() else None)
            for p in sorted(d.rglob("*"))}


def _mod(path: str, value) -> dict:
    d = tiny_config()
    t, k = path.split(".")
    d[t][k] = value
    return d


def _drop(path: str) -> dict:
    d = tiny_config()
    t, k = path.split(".")
    del d[t][k]
    return d


def _stable_dt_limit() -> float:
    return 2.0 / parse_config(CFG).omega_max


# (id, config: dict | bytes | "dir" | None (no file), extra args, text the message must name)
BAD_CONFIGS = [
    ("missing-key", _drop("film.radius"), [], "film.radius"),
    ("missing-table-key", _drop("indenter.depth"), [], "indenter.depth"),
    ("unknown-key", {**_mod("film.radiuss", 0.01)}, [], "film.radiuss"),
    ("unknown-table", {**tiny_config(), "filmm": {"radius": 0.01}}, [], "filmm"),
    ("table-as-value", {**tiny_config(), "run": 3}, [], "run"),
    ("wrong-type-string", _mod("film.thickness", "2e-6"), [], "film.thickness"),
    ("wrong-type-bool", _mod("liquid.density", True), [], "liquid.density"),
    ("negative", _mod("liquid.density", -1000.0), [], "liquid.density"),
    ("zero", _mod("film.youngs_modulus", 0.0), [], "film.youngs_modulus"),
    ("nan", _mod("liquid.surface_tension", math.nan), [], "liquid.surface_tension"),
    ("inf", _mod("indenter.depth", math.inf), [], "indenter.depth"),
    ("domain-too-small", _mod("domain.half_width", CFG["film"]["radius"] + LC), [],
     "domain.half_width"),
    ("lattice-too-coarse", _mod("domain.spacing", LC / 1.5), [], "domain.spacing"),
    ("depth-beyond-domain", _mod("indenter.depth", 0.1), [], "indenter.depth"),
    ("bad-choice", _mod("protocol.mode", "fast"), [], "protocol.mode"),
    ("float-for-int", _mod("protocol.n_depths", 7.5), [], "protocol.n_depths"),
    ("contact-cutoff", {**tiny_config(physics={"contact_cutoff": 2.0})}, [],
     "physics.contact_cutoff"),
    ("zero-cadence", {**tiny_config(output={"trajectory_every": 0})}, [],
     "output.trajectory_every"),
    ("negative-seed", {**tiny_config(integrator={"seed": -1})}, [], "integrator.seed"),
    ("dt-far-above-limit", {**tiny_config(integrator={"dt": 1.0})}, [], "integrator.dt"),
    # below the config's estimate (lattice terms only) but above the scene's own limit, which
    # includes the indenter's stiffness: refused by the run before it starts
    ("dt-above-scene-limit", {**tiny_config(integrator={"dt": 0.999 * _stable_dt_limit()})},
     [], "integrator.dt"),
    ("not-toml", b"[film]\nradius = = 3\n", [], "config.toml"),
    ("empty-file", b"", [], "config.toml"),
    ("not-utf8", b"[film]\nradius = 0.01 # \xff\xfe\n", [], "config.toml"),
    ("unreadable-file", "dir", [], "config.toml"),
    ("nonexistent-config", None, [], "config.toml"),
    ("threads-negative", tiny_config(), ["--threads", "-1"], "--threads"),
    ("threads-not-int", tiny_config(), ["--threads", "two"], "--threads"),
    ("threads-too-many", tiny_config(), ["--threads", "100000"], "--threads"),
    ("unknown-option", tiny_config(), ["--fast"], "--fast"),
    ("resume-and-overwrite", tiny_config(), ["--resume", "--overwrite"], "--resume"),
    ("resume-nothing", tiny_config(), ["--resume"], "--resume"),
]


def _write_case(tmp: Path, cfg) -> Path:
    path = tmp / "config.toml"
    if cfg is None:
        return path
    if cfg == "dir":
        path.mkdir()
        return path
    path.write_bytes(cfg if isinstance(cfg, bytes) else to_toml(cfg).encode())
    return path


def _check_one_line(result, needle: str, warnings: bool = False) -> str:
    """Exactly one ``mdfilm: error:`` line on stderr naming ``needle`` (after the config's
    ``warning:`` lines when ``warnings``: a run that started has printed them)."""
    err = result.stderr
    lines = err.splitlines()
    if warnings:
        lines = [ln for ln in lines if not ln.startswith("warning: ")]
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}:\n{err}"
    line = lines[0]
    assert line.startswith("mdfilm: error: "), line
    assert needle in line, f"{needle!r} not named in: {line}"
    assert "Traceback" not in err
    return line


@pytest.mark.parametrize("case_id,cfg,args,needle", BAD_CONFIGS,
                         ids=[c[0] for c in BAD_CONFIGS])
def test_bad_config_or_argument(tmp_path, case_id, cfg, args, needle):
    path = _write_case(tmp_path, cfg)
    out = tmp_path / "out"
    before = _snapshot(tmp_path)
    res = CliRunner().invoke(cli, ["run", str(path), "--out", str(out), *args])
    assert res.exit_code == 2, (res.exit_code, res.stderr, res.stdout, res.exception)
    _check_one_line(res, needle)
    assert not out.exists()
    assert not (tmp_path / "config_run").exists()  # nor the default run directory
    assert _snapshot(tmp_path) == before


def test_missing_config_argument():
    res = CliRunner().invoke(cli, ["run"])
    assert res.exit_code == 2
    _check_one_line(res, "CONFIG")


def test_bad_config_in_a_real_process(tmp_path):
    """Through the installed entry point: exit 2, one line, no traceback, nothing created
    (the default run directory next to the config included)."""
    path = write_config(tmp_path / "film.toml", _mod("liquid.density", -1.0))
    proc = run_cli("run", path, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "liquid.density" in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["film.toml"]


def test_existing_output_directory(tmp_path):
    path = write_config(tmp_path / "config.toml", tiny_config())
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    before = _snapshot(out)
    res = CliRunner().invoke(cli, ["run", str(path), "--out", str(out)])
    assert res.exit_code == 2
    _check_one_line(res, "--overwrite")
    assert _snapshot(out) == before


def test_resume_with_nothing_to_resume_leaves_directory_alone(tmp_path):
    path = write_config(tmp_path / "config.toml", tiny_config())
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    before = _snapshot(out)
    res = CliRunner().invoke(cli, ["run", str(path), "--out", str(out), "--resume"])
    assert res.exit_code == 2
    _check_one_line(res, "--resume")
    assert _snapshot(out) == before


# ---------------------------------------------------------------------------------------------
# A good run (shared with test_h5md.py: a subprocess, the tiny scene, a frame every 3 records)
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    cfg, out, proc = finished_run(tmp_path_factory.getbasetemp())
    assert proc.returncode == 0, proc.stderr + proc.stdout
    return cfg, out, proc


def test_good_run(good_run):
    cfg, out, proc = good_run
    # (.mdfilm.lock: the run directory's OS lock file, empty, kept: mdfilm.io.lock)
    assert sorted(p.name for p in out.iterdir()) == [".mdfilm.lock", "checkpoint.h5",
                                                     "force.csv", "run.log", "trajectory.h5"]
    # --quiet: nothing on stdout; only the config's warnings on stderr
    assert proc.stdout == ""
    assert all(ln.startswith("warning: ") for ln in proc.stderr.splitlines())
    c = read_force_csv(out / "force.csv")
    header = (out / "force.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["step", "time", "depth", "force"]
    e_cols = [h for h in header if h.startswith("e_")]
    assert e_cols == ["e_stretch", "e_bending", "e_liquid_springs", "e_tilted_gravity",
                      "e_indenter"]
    assert header[4 + len(e_cols):] == ["volume", "edge_radius", "archimedes", "fmax",
                                        "converged", "n_iter", "phase"]
    assert len(c["depth"]) == tiny_config()["protocol"]["n_depths"]
    d, f = c["depth"], c["force"]
    assert np.all(np.diff(d) > 0)
    assert np.all(np.diff(f) > 0) and f[0] > 0
    assert d[-1] == pytest.approx(tiny_config()["indenter"]["depth"], rel=1e-12)
    # SI magnitudes: mN forces for a cm film (below the plateau 2 pi R gamma), J energies
    R, gamma = tiny_config()["film"]["radius"], tiny_config()["liquid"]["surface_tension"]
    assert 0 < f[-1] < 2 * math.pi * R * gamma
    for col in e_cols:
        assert np.all(np.isfinite(c[col]))
    assert np.all(c["e_liquid_springs"] > 0) and np.all(c["e_stretch"] > 0)
    assert c["e_stretch"][-1] > 2 * c["e_stretch"][0]  # the sheet is stretched by the probe
    # the lifted volume is the weight the indenter carries: V rho g ~ F
    rho_g = tiny_config()["liquid"]["density"] * 9.81
    assert np.allclose(c["volume"] * rho_g, f, rtol=0.05)
    assert np.all(c["volume"] > 0) and np.all(np.diff(c["volume"]) > 0)
    # the film's edge is pulled in as it is indented
    assert np.all(np.abs(c["edge_radius"] - R) < 0.1 * R)
    assert c["edge_radius"][-1] < c["edge_radius"][0]
    assert np.all(c["converged"] == 1) and np.all(c["phase"] == "load")
    assert np.all(np.diff(c["step"]) > 0) and np.array_equal(c["time"], c["step"])


def test_log_lists_terms_and_header(good_run):
    _, out, _ = good_run
    log = (out / "run.log").read_text()
    for text in ("numba threading layer", "threads:", "l_c =", "l_curv =", "delta_**",
                 "box: Lx x Ly", "requested 2 half_width", "particles: 1840 (367 sheet",
                 "memory:", "estimated wall time", "stability limit", "done: 8 records"):
        assert text in log, text
    assert "ON  stretch" in log and "the film's in-plane elasticity" in log
    assert "ON  tilted_gravity" in log and "large slopes" in log
    assert "off contact" in log and "self-contact cannot happen" in log
    assert "off gravity_linear" in log
    assert "warning: film.radius" in log  # the config's warnings are logged too


def test_overwrite_replaces_only_run_files(good_run, tmp_path):
    _, out, _ = good_run
    d = tmp_path / "out"
    shutil.copytree(out, d)
    (d / "notes.txt").write_text("mine")
    (d / "force.csv.partial").write_text("stale")
    (d / "analysis").mkdir()
    (d / "analysis" / "summary.json").write_text("{}")  # the old run's analysis
    cfg = write_config(tmp_path / "small.toml", small_config())
    res = CliRunner().invoke(cli, ["run", str(cfg), "--out", str(d), "--overwrite", "-q"])
    assert res.exit_code == 0, res.stderr
    assert (d / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in d.iterdir()) == [".mdfilm.lock", "checkpoint.h5",
                                                   "force.csv", "notes.txt", "run.log",
                                                   "trajectory.h5"]
    assert len(read_force_csv(d / "force.csv")["depth"]) == 4
    assert "--overwrite: removed" in (d / "run.log").read_text()


def test_resume_with_changed_config(good_run, tmp_path):
    cfg, out, _ = good_run
    d = tmp_path / "out"
    shutil.copytree(out, d)
    before = _snapshot(d)
    changed = tiny_config(**SHARED)
    changed["film"]["thickness"] = 3e-6
    path = write_config(tmp_path / "changed.toml", changed)
    res = CliRunner().invoke(cli, ["run", str(path), "--out", str(d), "--resume"])
    assert res.exit_code == 2
    line = _check_one_line(res, "film.thickness")
    assert "checkpoint" in line
    assert _snapshot(d) == before


def test_resume_finished_run(good_run, tmp_path):
    cfg, out, _ = good_run
    d = tmp_path / "out"
    shutil.copytree(out, d)
    before = _snapshot(d)
    res = CliRunner().invoke(cli, ["run", str(cfg), "--out", str(d), "--resume"])
    assert res.exit_code == 0, res.stderr
    assert "already finished" in res.stdout
    assert _snapshot(d) == before


# ---------------------------------------------------------------------------------------------
# A failure during the run: exit 1, one line, the last good state kept, and resumable
# ---------------------------------------------------------------------------------------------

def test_failure_during_run_keeps_last_good_state(tmp_path, monkeypatch):
    from mdfilm.simulation import Simulation, StopRun

    cfg = write_config(tmp_path / "small.toml", small_config(n_depths=5))
    out = tmp_path / "out"
    original = Simulation.guard

    def guard(self, rec):
        original(self, rec)
        if len(self.records) == 3:  # the 4th record
            raise StopRun("injected failure for the test")

    monkeypatch.setattr(Simulation, "guard", guard)
    res = CliRunner().invoke(cli, ["run", str(cfg), "--out", str(out), "-q"])
    assert res.exit_code == 1, (res.stderr, res.exception)
    line = _check_one_line(res, "injected failure for the test", warnings=True)
    assert "checkpoint.h5" in line and "run.log" in line
    names = sorted(p.name for p in out.iterdir())
    assert names == [".mdfilm.lock", "checkpoint.h5", "diagnostic.h5", "force.csv.partial",
                     "run.log", "trajectory.h5.partial"]
    log = (out / "run.log").read_text()
    assert "Traceback (most recent call last)" in log and "StopRun" in log
    with h5py.File(out / "checkpoint.h5", "r") as f:
        assert int(f.attrs["n_records"]) == 3
    with h5py.File(out / "diagnostic.h5", "r") as f:
        assert "injected failure" in f.attrs["message"]
        assert f["position_m"].shape == (1840, 3)
    # continuing from the last good state gives the uninterrupted run's result, bit for bit
    # (the reference runs in this process too: same compiled kernels)
    monkeypatch.setattr(Simulation, "guard", original)
    res = CliRunner().invoke(cli, ["run", str(cfg), "--out", str(out), "--resume", "-q"])
    assert res.exit_code == 0, res.stderr
    ref = tmp_path / "ref"
    res = CliRunner().invoke(cli, ["run", str(cfg), "--out", str(ref), "-q"])
    assert res.exit_code == 0, res.stderr
    assert (out / "force.csv").read_bytes() == (ref / "force.csv").read_bytes()
    with h5py.File(out / "trajectory.h5", "r") as a, h5py.File(ref / "trajectory.h5", "r") as b:
        key = "particles/trajectory/position/value"
        assert np.array_equal(a[key][...], b[key][...])


# ---------------------------------------------------------------------------------------------
# Simulate only what the scene calls for: contact off builds no neighbour list
# ---------------------------------------------------------------------------------------------

def test_contact_off_builds_no_neighbour_list(tmp_path, monkeypatch):
    import mdfilm.neighbors as nb
    import mdfilm.run as mr
    from mdfilm.scene import Scene
    from mdfilm.simulation import Simulation

    builds = []
    original = nb.NeighborList.build

    def build(self, pos):
        builds.append(len(pos))
        return original(self, pos)

    monkeypatch.setattr(nb.NeighborList, "build", build)

    # the patch sees a contact term's list being built
    on = parse_config(tiny_config(physics={"contact": "on"}))
    sim_on = Simulation(Scene.from_config(on))
    assert sim_on.system.has("contact")
    sim_on.system.compute()
    assert builds, "NeighborList.build was not intercepted"
    builds.clear()

    lines = []
    cfg = parse_config(small_config(physics={"contact": "off"}))
    res = mr.run(cfg, out=tmp_path / "out", log=lines.append)
    assert builds == []
    assert "contact" not in [t.name for t in Simulation(res.scene).system.terms]
    assert "contact" not in res.energies and "stretch" in res.energies
    assert any("off contact" in ln and "[physics] contact = 'off'" in ln for ln in lines)
    assert any(ln.startswith("warning: ") for ln in lines)
    # the API's result: SI arrays and the final state
    assert res.depth.shape == res.force.shape == (4,)
    assert res.final_positions.shape == (1840, 3) and res.sheet.sum() == 367
    assert np.all(np.diff(res.force) > 0)
    back = mr.load_result(res.out_dir)
    for k in ("depth", "force", "volume", "edge_radius", "step", "time"):
        assert np.array_equal(getattr(back, k), getattr(res, k)), k
    # the trajectory stores nm (x 1e9); read back / 1e9: within 1 ulp of the metres
    assert np.all(np.abs(back.final_positions - res.final_positions)
                  <= np.spacing(np.abs(res.final_positions)))
    assert back.config == cfg
    assert os.path.isfile(res.out_dir / "trajectory.h5")
