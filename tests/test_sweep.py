"""``mdfilm sweep``: sweep files, a Dask-distributed sweep with its table and plots, resuming
after an interruption, failures and their retry."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from mdfilm import sweep as sw
from mdfilm.io import runfiles as rf

ROOT = Path(__file__).resolve().parents[1]

#: A tiny scene: l_c/a = 2.5, R = 4 l_c = 10 a (the validator's minimum), 1,020 particles,
#: indenter 2 a, 6 depths from 0.1 mm so that regime III's window has 4 points; two trajectory
#: frames (the first and the last record) keep the per-frame analysis short.
BASE = """
[base.film]
radius = 10.0e-3
thickness = 20e-6
youngs_modulus = 3.6e6
[base.liquid]
surface_tension = 0.072
density = 1174.3
[base.domain]
half_width = 15.1e-3
spacing = 1.0e-3
[base.indenter]
radius = 2.0e-3
depth = 3.0e-3
[base.protocol]
n_depths = 6
min_depth = 1.0e-4
relax_ftol = 1.0e-4
[base.output]
trajectory_every = 5
"""


def write_sweep(tmp_path: Path, body: str, base: str = BASE, name="s.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(body) + base)
    return p


# ---------------------------------------------------------------------------------------------
# Sweep files
# ---------------------------------------------------------------------------------------------

def test_grid_and_scene_list(tmp_path):
    p = write_sweep(tmp_path, """
        [sweep]
        out = "out"
        [overrides]
        "protocol.n_depths" = 5
        [grid]
        "film.thickness" = [15e-6, 25e-6]
        [grid.indenter]
        depth = [2.5e-3, 3.0e-3]
        [[scene]]
        name = "stiff"
        "film.youngs_modulus" = 7.2e6
        [[scene]]
        "liquid.density" = 1200.0
        """)
    s = sw.load_sweep(p)
    assert len(s.scenes) == 8
    names = [c.name for c in s.scenes]
    assert names[0] == "stiff_thickness=1.5e-05_depth=0.0025"
    assert "density=1200_thickness=2.5e-05_depth=0.003" in names
    assert len(set(names)) == 8
    c = s.scenes[0].config
    assert c.film.youngs_modulus == 7.2e6 and c.protocol.n_depths == 5
    assert s.out == tmp_path / "out"
    assert s.swept_keys[:2] == ["film.thickness", "indenter.depth"]


def test_base_path(tmp_path):
    (tmp_path / "base.toml").write_text(BASE.replace("[base.", "["))
    p = tmp_path / "s.toml"
    p.write_text('[sweep]\nbase = "base.toml"\n[grid]\n"film.radius" = [10e-3]\n')
    s = sw.load_sweep(p)
    assert [c.name for c in s.scenes] == ["radius=0.01"]
    assert s.out == tmp_path / "s_sweep"


@pytest.mark.parametrize("body, words", [
    ('[grid]\n"film.thicknes" = [1e-5]\n', ["film.thicknes", "did you mean", "film.thickness"]),
    ('[grid]\n"film.thickness" = []\n', ["film.thickness", "non-empty array"]),
    ('[grid]\n"film.thickness" = [-1e-5]\n', ["thickness=-1e-05", "film.thickness",
                                              "positive length"]),
    ('[grid]\n"indenter.depth" = [1.0]\n', ["depth=1", "indenter.depth"]),
    ('[sweep]\nworkers = -1\n', ["sweep.workers", "integer"]),
    ('[sweep]\nwokers = 2\n', ["sweep.wokers", "unknown"]),
    ('[grids]\n"film.radius" = [1]\n', ["grids", "unknown"]),
    ('[[scene]]\nname = "a"\n[[scene]]\nname = "a"\n', ["'a'", "twice"]),
    ('[[scene]]\nname = "a/b"\n', ["scene[0].name"]),
    ('[grid]\n"film.radius" = [10e-3]\n[[scene]]\n"film.radius" = 1.0\n',
     ["film.radius", "also a [grid] key"]),
    ('[sweep]\nbase = "x.toml"\n', ["either", "not both"]),
])
def test_bad_sweep_files(tmp_path, body, words):
    p = write_sweep(tmp_path, body)
    with pytest.raises(sw.SweepError) as e:
        sw.load_sweep(p)
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_cli_bad_sweep_exit_2(tmp_path):
    p = write_sweep(tmp_path, '[grid]\n"film.thickness" = [-1e-5]\n')
    res = subprocess.run([sys.executable, "-m", "mdfilm", "sweep", str(p)],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "film.thickness" in lines[0], res.stderr
    assert not (tmp_path / "s_sweep").exists()


def test_scene_names_are_filesystem_safe():
    assert sw.scene_name({"film.thickness": 2.13e-7, "film.radius": 0.011}) == \
        "thickness=2.13e-07_radius=0.011"
    assert sw.scene_name({"physics.gravity": "linear"}) == "gravity=linear"
    assert sw.scene_name({"film.radius": 1.0, "indenter.radius": 2.0}) == \
        "film.radius=1_indenter.radius=2"
    assert sw.scene_name({}) == "base"
    assert "/" not in sw.scene_name({"run.preset": "a/b c"})


# ---------------------------------------------------------------------------------------------
# Failures (in-process, with a fake run: fast)
# ---------------------------------------------------------------------------------------------

def _fake_run(fail_names):
    from mdfilm import run as api

    def fake(cfg, out=None, overwrite=False, resume=False, **kw):
        out = Path(out)
        if out.name in fail_names:
            raise api.RunFailed(f"the run stopped: injected failure in {out.name}", out)
        out.mkdir(parents=True, exist_ok=True)
        d = np.geomspace(1e-4, cfg.indenter.depth, 6)
        with open(out / rf.FORCE_CSV, "w") as f:
            f.write("step,time,depth,force,phase\n")
            for k, x in enumerate(d):
                f.write(f"{k},{k},{x!r},{0.8 * x!r},load\n")
        (out / rf.TRAJECTORY).write_bytes(b"")

        class R:
            n_records = len(d)
        return R()
    return fake


def test_failures_are_reported_and_retried_only_on_request(tmp_path, monkeypatch):
    from mdfilm import run as api

    p = write_sweep(tmp_path, """
        [sweep]
        analyze = false
        [grid]
        "film.thickness" = [15e-6, 25e-6]
        """)
    bad = "thickness=2.5e-05"
    monkeypatch.setattr(api, "run", _fake_run({bad}))
    res = sw.run_sweep(p, workers=0, plots=False)
    assert set(res.failed) == {bad} and "injected failure" in res.failed[bad]
    assert res.ran == ["thickness=1.5e-05", bad]
    man = json.loads((res.out / "sweep.json").read_text())
    assert man["scenes"][bad]["status"] == "failed"
    assert "injected failure" in man["scenes"][bad]["error"]
    assert man["scenes"]["thickness=1.5e-05"]["status"] == "done"
    table = (res.out / "sweep_table.csv").read_text().splitlines()
    assert len(table) == 3 and ",failed," in table[2]
    # again: the failed scene is reported, not retried
    res = sw.run_sweep(p, workers=0, plots=False)
    assert res.ran == [] and set(res.failed) == {bad}
    assert res.skipped == ["thickness=1.5e-05"]
    # the CLI: exit 1 with the list
    from click.testing import CliRunner

    from mdfilm.cli.sweep_cmd import sweep as sweep_cmd

    r = CliRunner().invoke(sweep_cmd, [str(p), "--workers", "0", "--quiet"])
    assert r.exit_code == 1
    assert bad in r.output and "injected failure" in r.output
    # retried on request (now succeeding)
    monkeypatch.setattr(api, "run", _fake_run(set()))
    res = sw.run_sweep(p, workers=0, retry_failed=True, plots=False)
    assert res.ran == [bad] and res.ok
    man = json.loads((res.out / "sweep.json").read_text())
    assert man["scenes"][bad]["status"] == "done" and man["scenes"][bad]["attempts"] == 2


# ---------------------------------------------------------------------------------------------
# A real sweep on a Dask cluster, interrupted and resumed
# ---------------------------------------------------------------------------------------------

def test_dask_sweep_table_plots_and_resume(tmp_path):
    distributed = pytest.importorskip("distributed")
    p = write_sweep(tmp_path, """
        [sweep]
        name = "tiny"
        threads = 1
        [grid]
        "film.thickness" = [15e-6, 25e-6]
        "indenter.depth" = [2.5e-3, 3.0e-3]
        """)
    t0 = time.perf_counter()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        res = sw.run_sweep(p, scheduler=cluster.scheduler_address)
        assert res.ok, res.failed
        assert len(res.ran) == 4 and res.skipped == []
        out = res.out
        man = json.loads((out / "sweep.json").read_text())
        assert all(e["status"] == "done" and e["analysis"] == "done"
                   for e in man["scenes"].values())
        # two workers ran them
        assert len({e["pid"] for e in man["scenes"].values()}) == 2
        # the table: one row per scene, the swept values, regime III measured and compared
        import csv

        rows = list(csv.DictReader(open(out / "sweep_table.csv")))
        assert len(rows) == 4
        assert {r["film.thickness"] for r in rows} == {"1.5e-05", "2.5e-05"}
        for r in rows:
            assert float(r["C_III"]) > 0 and float(r["C_III_pred"]) > 0
            assert 0.3 < float(r["C_III_ratio"]) < 3
            assert float(r["F_IV_pred"]) == pytest.approx(2 * np.pi * 10e-3 * 0.072)
        for q in sw.QUANTITIES:
            assert (out / f"sweep_{q}.png").stat().st_size > 1000
        # an interruption: one scene's run killed (its directory gone, marked running)
        victim = "thickness=2.5e-05_depth=0.0025"
        import shutil

        shutil.rmtree(out / victim)
        man["scenes"][victim]["status"] = "running"
        (out / "sweep.json").write_text(json.dumps(man))
        mtimes = {n: (out / n / rf.FORCE_CSV).stat().st_mtime_ns
                  for n in man["scenes"] if n != victim}
        res2 = sw.run_sweep(p, scheduler=cluster.scheduler_address)
        # a lost manifest: the finished runs are recognised by their stored configs
        (out / "sweep.json").rename(out / "sweep.json.old")
        res3 = sw.run_sweep(p, scheduler=cluster.scheduler_address, plots=False)
        assert res3.ok and res3.ran == [] and len(res3.skipped) == 4
        (out / "sweep.json.old").replace(out / "sweep.json")
    assert res2.ok and res2.ran == [victim]
    assert sorted(res2.skipped) == sorted(mtimes)
    for n, m in mtimes.items():
        assert (out / n / rf.FORCE_CSV).stat().st_mtime_ns == m, f"{n} ran again"
    man2 = json.loads((out / "sweep.json").read_text())
    assert all(e["status"] == "done" for e in man2["scenes"].values())
    assert man2["scenes"][victim]["attempts"] == 2
    assert sw.run_complete(out / victim)
    # budget: < 90 s on two idle cores (~31 s measured); not asserted, CI machines are shared
    print(f"dask sweep test: {time.perf_counter() - t0:.1f} s")
