"""Characterisation: the regime analysis, the geometric-model solver, the sweep's loading and
running, the force figure and the theory table give exactly the outputs recorded from the code
before their long functions were split up (issue #15), on fixed inputs.

The cases and their serialisation are in ``tests/refactor_golden.py``; the recorded outputs in
``tests/data/refactor_golden.json`` (written by that module from the pre-refactoring checkout).
Equality is exact: every case is deterministic (no random numbers, no clocks, no core count),
so a refactoring that keeps the behaviour keeps every float to the last bit. A deliberate
behaviour change regenerates the file (see the module) and says so in its commit.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

import refactor_golden

GOLDEN = json.loads((Path(__file__).parent / "data" / "refactor_golden.json").read_text())


@pytest.fixture(scope="module")
def current():
    return refactor_golden.compute()


def _differences(a, b, where="", out=None, limit=10):
    """Paths at which two JSON values differ (the first ``limit``)."""
    out = [] if out is None else out
    if len(out) >= limit:
        return out
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}/{k}: only in {'recorded' if k in a else 'current'}")
            else:
                _differences(a[k], b[k], f"{where}/{k}", out, limit)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            _differences(x, y, f"{where}[{i}]", out, limit)
    elif a != b:
        out.append(f"{where}: recorded {str(a)[:200]!r}, now {str(b)[:200]!r}")
    return out


def test_same_cases(current):
    assert sorted(current) == sorted(GOLDEN)


@pytest.mark.parametrize("case", sorted(GOLDEN))
def test_unchanged(case, current):
    assert case in current, case
    diff = _differences(GOLDEN[case], current[case])
    assert not diff, "\n".join(diff)
