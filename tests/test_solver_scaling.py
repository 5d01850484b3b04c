"""scripts/solver_scaling.py (the solvers' measuring tool), run as a script: the solvers on the
same scene, one row per solver and depth, the comparison against FIRE in the summary. (Its
scenes come from mdfilm.scenes.Groups, tested in tests/test_term_interface.py.)"""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_two_solvers_one_run_files_and_summary(tmp_path):
    # the smallest scene, two depths, FIRE and the Jacobi-preconditioned Newton: every file
    # written, one CSV row per solver and depth, the same depths, forces within 0.5 % at these
    # unwrinkled depths (the solvers' shared tolerances allow ~1e-5), the ratios consistent
    out = tmp_path / "sc"
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "solver_scaling.py"),
                          "--lca", "2", "--dmin", "0.3", "--dmax", "0.5", "--n-depths", "2",
                          "--solvers", "fire", "newton-jacobi", "--out", str(out)],
                         cwd=ROOT, capture_output=True, text=True, timeout=1800)
    assert run.returncode == 0, run.stderr[-2000:]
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
