"""Characterisation: the regime analysis, the geometric-model solver, the sweep's loading and
running, the force figure and the theory table give the outputs recorded from the code before
their long functions were split up (issue #15), on fixed inputs.

The cases, their serialisation and the comparison are in ``tests/refactor_golden.py``; the
recorded outputs in ``tests/data/refactor_golden.json``. The comparison is of behaviour, not of
the processor (issue #20): integers, strings, shapes exactly, floats within a tolerance stated
and derived per quantity in that module (1e-12 relative by default) -- a refactoring that keeps
the behaviour passes on any machine, one that changes a value by 1e-9 does not (below). A
deliberate behaviour change regenerates the file (see the module) and says so in its commit.
"""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

import refactor_golden as rg

GOLDEN = json.loads((Path(__file__).parent / "data" / "refactor_golden.json").read_text())
CASES = sorted(k for k in GOLDEN if rg.ALT not in k)


@pytest.fixture(scope="module")
def current():
    return rg.compute()


def test_same_cases(current):
    assert sorted(current) == sorted(GOLDEN)


@pytest.mark.parametrize("case", CASES)
def test_unchanged(case, current):
    assert case in current, case
    diff = rg.compare_case(GOLDEN, current, case)
    assert not diff, "\n".join(diff)


# ---------------------------------------------------------------------------------------------
# The comparison itself: it catches a change of 1e-9 and forgives the last bit
# ---------------------------------------------------------------------------------------------

def _get(x, path):
    for k in path:
        x = x[k]
    return x


def _with(case: str, path: list, fn) -> dict:
    """A copy of the recorded ``case`` with the value at ``path`` replaced by ``fn(value)``."""
    rec = copy.deepcopy(GOLDEN[case])
    parent = _get(rec, path[:-1])
    parent[path[-1]] = fn(parent[path[-1]])
    return rec


def _one_ulp(v: float) -> float:
    return float(np.nextafter(v, math.inf))


#: (case, path to a recorded float, what it is, the value it is relative to): one value of each
#: kind of rule (tolerance 1e-12 or 1e-10 relative), among them the issue's examples (zeta[2] of
#: r_eval; a figure line's x data; the profile at fixed radii). A spread is a difference of
#: fits: its noise, and so the change that must fail, is relative to the value it is the
#: spread of.
VALUES = [
    ("analyze_force_curve/full", ["ok", "regimes", "III", "value"], "fitted prefactor", None),
    ("analyze_force_curve/full", ["ok", "curve", "force", "values", 17], "array element", None),
    ("analyze_force_curve/full", ["ok", "curve", "p", "values", 40], "local exponent", None),
    ("analyze_force_curve/full", ["ok", "regimes", "II", "window_spread"], "spread",
     ["ok", "regimes", "II", "value"]),
    ("analyze_force_curve/from_scales", ["ok", "curve", "pe", "sum"], "sum of a sampled array",
     None),
    ("solve_profile/r_eval", ["ok", "zeta", 2], "geometric model", None),
    ("solve_profile/r_eval_deep", ["ok", "zeta", "values", 30], "geometric model, array", None),
    ("solve_profile/delta=1", ["ok", "force"], "geometric model, force", None),
    ("force_plot/scales_only", ["figure", "axes", 0, "lines", 0, "x", "values", 5],
     "figure line x", None),
    ("force_plot/full", ["figure", "axes", 2, "lines", 9, "y", "values", 20],
     "figure, linear axis", None),
    ("choose_window/range_II", ["ok", 1, "rms_deviation"], "window deviation", None),
]


@pytest.mark.parametrize("case, path, what, of", VALUES, ids=[v[2] for v in VALUES])
def test_golden_compare_catches_1e9_and_forgives_an_ulp(case, path, what, of):
    v = _get(GOLDEN[case], path)
    assert isinstance(v, float) and v != 0.0, (case, path, v)
    ref = abs(v) if of is None else abs(_get(GOLDEN[case], of))
    assert not rg.compare(GOLDEN[case], copy.deepcopy(GOLDEN[case]), case)
    moved = rg.compare(GOLDEN[case], _with(case, path, lambda x: x + 1e-9 * ref), case)
    assert moved, f"{what}: a change of 1e-9 relative passed"
    assert len(moved) == 1 and "recorded" in moved[0], moved
    assert not rg.compare(GOLDEN[case], _with(case, path, _one_ulp), case), \
        f"{what}: one ulp failed"
    assert not rg.compare(GOLDEN[case], _with(case, path, lambda x: -_one_ulp(-x)), case)


def _replace_number(text: str, old: str, new: str) -> str:
    assert text.count(old) >= 1, old
    return text.replace(old, new, 1)


def test_golden_compare_numbers_in_text():
    # full precision (CSV): like floats; printed to 4 digits: one unit in the last digit
    case = "run_sweep/first"
    csv = GOLDEN[case]["csv"]
    tok = "0.0025000126954092036"  # l_c of the first scene, repr
    assert tok in csv
    x = float(tok)
    for new, ok in ((repr(x * (1 + 1e-9)), False), (repr(_one_ulp(x)), True)):
        rec = _with(case, ["csv"], lambda t, n=new: _replace_number(t, tok, n))
        assert (not rg.compare(GOLDEN[case], rec, case)) == ok, new
    case = "theory_table/examples/quickstart.toml"
    table = GOLDEN[case]["ok"]
    assert "0.002709 m" in table
    for new, ok in (("0.002710 m", True), ("0.002711 m", False), ("0.002709 mm", False)):
        rec = _with(case, ["ok"], lambda t, n=new: _replace_number(t, "0.002709 m", n))
        assert (not rg.compare(GOLDEN[case], rec, case)) == ok, new
    # counts are integers: exactly
    assert rg._text_differs("77 point(s)", "78 point(s)", rg.Tol(rg.RTOL))
    assert rg._text_differs("0.0001", "0.0002", rg.Tol(rg.RTOL))  # 1 digit: exactly
    assert not rg._text_differs("0.0001", "9.999e-05", rg.Tol(rg.RTOL))  # rounding straddle


def test_golden_compare_exact_parts_and_looser_rules_still_catch_changes():
    # integers, booleans, shapes: exactly
    case = "analyze_force_curve/full"
    assert rg.compare(GOLDEN[case], _with(case, ["ok", "regimes", "III", "n_points"],
                                          lambda n: n + 1), case)
    assert rg.compare(GOLDEN[case], _with(case, ["ok", "regimes", "III", "exponent_ok"],
                                          lambda b: not b), case)
    assert rg.compare(GOLDEN[case], _with(case, ["ok", "curve", "depth", "shape"],
                                          lambda s: [s[0] + 1]), case)
    # the collapse fit (MINPACK's tolerance, 1e-6): 1e-5 fails, 1e-7 passes
    case = "fit_delta_star/upper"
    for f, ok in ((1e-5, False), (1e-7, True)):
        rec = _with(case, ["ok", "value"], lambda v, f=f: v * (1 + f))
        assert (not rg.compare(GOLDEN[case], rec, case)) == ok, f
    # the solver's step points: their range is compared
    case = "solve_profile/delta=1"
    assert rg.compare(GOLDEN[case], _with(case, ["ok", "zeta", "min"],
                                          lambda v: v * (1 + 1e-9)), case)
    # rounding-decided windows: their structure is compared
    case = "analyze_force_curve/linear"
    rec = _with(case, ["ok", "regimes"], lambda d: {k: v for k, v in d.items() if k != "IV"})
    assert rg.compare(GOLDEN[case], rec, case)


def test_knife_edge_cases_match_either_side():
    for case in rg.KNIFE_EDGES:
        alt = [k for k in GOLDEN if k.startswith(case + rg.ALT)]
        assert len(alt) == 1, case
        # the two sides really differ (else the knife edge would be a fiction) ...
        assert rg.compare(GOLDEN[case], GOLDEN[alt[0]], case)
        # ... and each is accepted as the current output, but not a mixture of them
        for side in (case, alt[0]):
            assert not rg.compare_case(GOLDEN, {case: GOLDEN[side]}, case)
    case = "choose_window/open"
    mixed = copy.deepcopy(GOLDEN[case])
    mixed["ok"][1]["size"] = GOLDEN[case + rg.ALT + rg.KNIFE_EDGES[case]]["ok"][1]["size"]
    assert rg.compare_case(GOLDEN, {case: mixed}, case)
