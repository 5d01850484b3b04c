"""scripts/solver_scaling.py (issue #13's measuring tool), imported by path: the solvers on the
same scene, one row per solver and depth, the comparison against FIRE in the summary."""
from __future__ import annotations

import csv
import json

import pytest

from script_import import load_script

scaling = load_script("solver_scaling")


def test_scene_family_is_the_r8_film():
    # R/l_c = 8, probe of radius l_c, gamma/Y as asked: the scenes the tables are about
    d = scaling.scene_config(3.0, gY=1e-4)
    lc = (0.072 / (1000.0 * 9.81)) ** 0.5
    assert d["film"]["radius"] == pytest.approx(8 * lc)
    assert d["indenter"]["radius"] == pytest.approx(lc)
    assert d["domain"]["spacing"] == pytest.approx(lc / 3.0)
    Y = d["film"]["youngs_modulus"] * d["film"]["thickness"]
    assert 0.072 / Y == pytest.approx(1e-4)


def test_two_solvers_one_run_files_and_summary(tmp_path):
    # the smallest scene, two depths, FIRE and the Jacobi-preconditioned Newton: every file
    # written, one CSV row per solver and depth, the same depths, forces within 0.5 % at these
    # unwrinkled depths (the solvers' shared tolerances allow ~1e-5), the ratios consistent
    out = tmp_path / "sc"
    assert scaling.main(["--lca", "2", "--dmin", "0.3", "--dmax", "0.5", "--n-depths", "2",
                         "--solvers", "fire", "newton-jacobi", "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "solver_scaling.csv")))
    assert [r["solver"] for r in rows] == ["fire", "fire", "newton-jacobi", "newton-jacobi"]
    assert all(float(r["energy"]) != 0.0 for r in rows)
    (res,) = json.loads((out / "solver_scaling.json").read_text())
    f, j = res["runs"]["fire"], res["runs"]["newton-jacobi"]
    assert f["depth"] == j["depth"]
    s = res["summary"]
    assert s["newton-jacobi"]["max_rel_force_diff"] < 5e-3
    assert s["newton-jacobi"]["evals_ratio"] == pytest.approx(
        sum(f["n_iter"]) / sum(j["n_iter"]))
    md = (out / "solver_scaling.md").read_text()
    assert "| newton-jacobi |" in md and "| fire |" in md
