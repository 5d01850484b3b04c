"""The wall-time estimate (mdfilm/io/walltime.py, docs/WALLTIME.md): the model's constants are
the fit's (docs/walltime_fit.json, docs/accuracy_cost.csv), the model and the revision compute
what they say from synthetic inputs, the iteration timing leaves the run's state alone, and a
tiny run's run.log revises the estimate after every record. No timed assertion."""
from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from mdfilm.io import walltime as wt

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))


def test_constants_are_the_fit():
    """The module's constants are docs/walltime_fit.json's, rounded to 4 significant digits
    in the source (so the relative tolerance 1e-3); F_INIT is what tolerance_f_init derives from
    docs/accuracy_cost.csv."""
    th = json.loads((ROOT / "docs" / "walltime_fit.json").read_text())["theta"]
    names = {("lattice", "springs"): "lat_spr", ("lattice", "area"): "lat_area",
             ("tension_field", "springs"): "tf_spr", ("tension_field", "area"): "tf_area"}
    for key, short in names.items():
        lnA, lnd, p = wt.MODEL[key]
        for got, want in ((lnA, th["lnA_" + short]), (lnd, th["lnd_" + short]),
                          (p, th["p_" + short])):
            assert got == pytest.approx(want, rel=1e-3, abs=1e-3)
    for got, want in ((wt.ALPHA, th["alpha"]), (wt.LN_FIRST, th["ln_first"]),
                      (wt.LN_FLAT, th["ln_flat"])):
        assert got == pytest.approx(want, rel=1e-3)
    f_init = wt.tolerance_f_init(ROOT / "docs" / "accuracy_cost.csv")
    assert wt.F_INIT == pytest.approx(f_init, rel=1e-3)


def test_tolerance_factor():
    """T(FTOL_REF) = 1; a tighter tolerance costs more, logarithmically: each decade adds
    the same ln(10) / ln(F_INIT/FTOL_REF)."""
    assert wt.tolerance_factor(wt.FTOL_REF) == pytest.approx(1.0, rel=1e-12)
    t = [wt.tolerance_factor(10.0 ** -k) for k in (3, 4, 5, 6)]
    step = math.log(10.0) / math.log(wt.F_INIT / wt.FTOL_REF)
    assert np.diff(t) == pytest.approx(np.full(3, step), rel=1e-12)


def test_fire_evaluations_model():
    """Synthetic inputs: the flat start, the first-depth factor, the growth with depth, the
    (l_c/a)^alpha scaling and the tolerance factor, each exactly as the formula says."""
    d = np.array([0.25, 0.5, 1.0, 2.0])
    lnA, lnd, p = wt.MODEL[("lattice", "springs")]
    flat, n = wt.fire_evaluations(d, 4.0, 1e-3)
    base = math.exp(lnA) * 4.0 ** wt.ALPHA
    want = base * (1.0 + (d / math.exp(lnd)) ** p)
    want[0] *= math.exp(wt.LN_FIRST)
    assert n == pytest.approx(want, rel=1e-12)
    assert flat == pytest.approx(base * math.exp(wt.LN_FLAT), rel=1e-12)
    assert np.all(np.diff(n[1:]) > 0)  # deeper costs more
    _, n8 = wt.fire_evaluations(d, 8.0, 1e-3)
    assert n8 / n == pytest.approx(np.full(4, 2.0 ** wt.ALPHA), rel=1e-12)
    _, n5 = wt.fire_evaluations(d, 4.0, 1e-5)
    assert n5 / n == pytest.approx(np.full(4, wt.tolerance_factor(1e-5)), rel=1e-12)
    # an unloading leg (the same depths back) is modelled like the loading one
    _, nu = wt.fire_evaluations(np.r_[d, d[::-1][1:]], 4.0, 1e-3)
    assert nu[4:] == pytest.approx(n[:3][::-1] / np.r_[1, 1, math.exp(wt.LN_FIRST)],
                                   rel=1e-12)
    # the area liquid is another fitted combination
    _, na = wt.fire_evaluations(d, 4.0, 1e-3, "lattice", "area")
    assert not np.allclose(na, n)


def test_revision_quasistatic():
    """Synthetic history: the remaining time is (median measured/model over the last depths)
    x the model's evaluations left x the measured seconds per evaluation."""
    model = np.array([400.0, 100.0, 200.0, 400.0, 800.0])
    rev = wt.Revision(model, start=0)
    left, line = rev.record(1, 800, 8.0)   # the first depth alone: its own ratio (2)
    assert left == pytest.approx(2.0 * 1500.0 * 0.01, rel=1e-12)
    left, line = rev.record(2, 300, 3.0)   # then the first depth is left out: ratio 3
    assert left == pytest.approx(3.0 * 1400.0 * (11.0 / 1100.0), rel=1e-12)
    assert line.startswith("remaining ~") and "from 2 depths" in line
    assert "median 550 evals/depth" in line and "10 ms/eval" in line
    left, _ = rev.record(3, 400, 4.0)      # ratios 3, 2: median 2.5
    assert left == pytest.approx(2.5 * 1200.0 * (15.0 / 1500.0), rel=1e-12)
    rev.record(4, 800, 8.0)
    left, _ = rev.record(5, 1600, 16.0)
    assert left == 0.0


def test_revision_resumed_and_dynamic():
    """A resumed run's history starts at its checkpoint; the dynamic protocol counts the
    steps left down."""
    model = np.array([400.0, 100.0, 200.0, 400.0])
    rev = wt.Revision(model, start=2)
    left, _ = rev.record(3, 600, 6.0)      # ratio 3 against the model's 200 at record 3
    assert left == pytest.approx(3.0 * 400.0 * 0.01, rel=1e-12)
    dyn = wt.Revision(model, start=0, steps_left=1000.0)
    left, line = dyn.record(1, 100, 2.0)
    assert left == pytest.approx(900.0 * 0.02, rel=1e-12)
    assert "900 steps to go" in line and "20 ms/step" in line


def test_time_iteration_leaves_the_state():
    """The on-the-spot timing: positive costs, an iteration at least a force evaluation's
    worth (it contains one; half of it allowed for timing noise on a loaded machine), and the
    run's positions, forces and neighbour list untouched."""
    from run_configs import tiny_config

    from mdfilm.config import parse_config
    from mdfilm.scene import Scene
    from mdfilm.simulation import Simulation

    cfg = parse_config(tiny_config(depth_over_lcurv=1.2))  # 1.2 l_curv: contact on
    sim = Simulation(Scene.from_config(cfg))
    assert sim.system.has("contact")
    sim.system.compute()
    pos, force = sim.system.pos.copy(), sim.system.force.copy()
    nl = sim.system.term("contact").nlist
    builds = nl.n_builds
    t_force, t_iter = wt.time_iteration(sim, budget_s=0.1)
    assert 0 < t_force < math.inf and 0 < t_iter < math.inf
    assert t_iter > 0.5 * t_force
    assert np.array_equal(sim.system.pos, pos)
    assert nl.n_builds == builds
    sim.system.compute()
    assert np.array_equal(sim.system.force, force)


def test_run_log_revises_the_estimate(tmp_path):
    """A tiny run: the header's estimate is a positive time and states its ingredients; after
    every record one "remaining ~X" line, positive and finite, 0 after the last."""
    from run_configs import finished_run

    _, out, proc = finished_run(tmp_path)
    assert proc.returncode == 0, proc.stderr
    log = (out / "run.log").read_text()
    m = re.search(r"estimated wall time: ~([\d.]+) (s|min|h) \(([\d.e+-]+) ms per iteration x "
                  r"([\d.e+-]+) FIRE evaluations modelled for (\d+) depths", log)
    assert m, log
    assert float(m[1]) > 0 and float(m[3]) > 0 and float(m[4]) > 0
    records = re.findall(r"record (\d+)/(\d+) \[", log)
    remaining = re.findall(r"remaining ~([\d.]+) (s|min|h) \(from (\d+) depths: median "
                           r"([\d.e+-]+) evals/depth, ([\d.e+-]+) ms/eval", log)
    assert len(records) == int(m[5]) == len(remaining) > 2
    unit = {"s": 1.0, "min": 60.0, "h": 3600.0}
    secs = [float(v) * unit[u] for v, u, *_ in remaining]
    assert all(0 < s < math.inf for s in secs[:-1]) and secs[-1] == 0.0
    assert [int(r[2]) for r in remaining] == list(range(1, len(records) + 1))
    assert all(float(r[3]) > 0 and float(r[4]) > 0 for r in remaining)
