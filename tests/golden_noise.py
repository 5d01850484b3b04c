"""How much of its tolerance the golden comparison uses when the math library changes: the
measurement behind the tolerances of ``tests/refactor_golden.py`` (not a test; run by hand).

Emulates another machine's libm and SIMD kernels: every result of a transcendental NumPy or
``math`` function (exp, log, sin, power, geomspace, ...; not sqrt, which IEEE 754 rounds
correctly everywhere) is moved by k ulps, k drawn uniformly from [-ULPS, ULPS] with a seeded
generator (exact zeros and non-finite values are left alone, as every libm returns them
exactly), then computes the golden cases and compares them with the recorded file::

    python tests/golden_noise.py SEED ULPS [tests/data/refactor_golden.json]

It prints, per rule, the largest |difference| / tolerance (< 1 passes) and every case that
fails. Measured when the file was recorded (10 seeds at 2 ulps, 2 at 4, 1 at 8): at most 0.11,
0.21 and 0.32, no failure.
"""
from __future__ import annotations

import collections
import json
import math
import sys
from pathlib import Path

import numpy as np

_NP = ["exp", "log", "log10", "log2", "sin", "cos", "tan", "arctan", "arctan2", "power",
       "expm1", "log1p", "cbrt", "hypot", "sinh", "cosh", "tanh", "arcsin", "arccos",
       "geomspace", "logspace"]
_MATH = ["exp", "log", "log10", "log2", "sin", "cos", "tan", "atan", "atan2", "pow", "expm1",
         "log1p", "hypot", "sinh", "cosh", "tanh", "asin", "acos", "cbrt", "gamma", "lgamma"]


def emulate(seed: int, ulps: int) -> None:
    rng = np.random.default_rng(seed)

    def bump(r):
        if isinstance(r, np.ndarray) and r.dtype == np.float64:
            k = rng.integers(-ulps, ulps + 1, size=r.shape)
            moved = np.where(np.isfinite(r) & (r != 0), r + k * np.spacing(np.abs(r)), r)
            return moved[()] if r.ndim == 0 else moved
        if isinstance(r, float) and math.isfinite(r) and r != 0.0:
            return r + int(rng.integers(-ulps, ulps + 1)) * math.ulp(r)
        return r

    class Moved:  # a ufunc whose results are moved; its methods (outer, reduce, ...) are not
        def __init__(self, f):
            self._f = f

        def __call__(self, *a, **kw):
            return self._f(*a, **kw) if "out" in kw else bump(self._f(*a, **kw))

        def __getattr__(self, k):
            return getattr(self._f, k)

    for name in _NP:
        setattr(np, name, Moved(getattr(np, name)))
    for name in _MATH:
        if hasattr(math, name):
            f = getattr(math, name)
            setattr(math, name, lambda *a, _f=f: bump(_f(*a)))


def main(argv: list[str]) -> int:
    seed, ulps = int(argv[0]), int(argv[1])
    path = Path(argv[2]) if len(argv) > 2 else Path(__file__).parent / "data" / \
        "refactor_golden.json"
    sys.path.insert(0, str(Path(__file__).parent))
    import refactor_golden as rg

    golden = json.loads(path.read_text())
    emulate(seed, ulps)
    current = rg.compute()
    worst: dict = collections.defaultdict(float)
    trial: dict = {}
    close = rg._close

    def spy(a, b, tol, floor):
        lim = tol.rtol * max(abs(a), abs(b)) + max(floor, tol.atol, rg.TINY)
        trial[tol.why or "default"] = max(trial.get(tol.why or "default", 0.0), abs(a - b) / lim)
        return close(a, b, tol, floor)

    rg._close = spy
    failed = 0
    for case in sorted(k for k in golden if rg.ALT not in k):
        for rec in [case] + [k for k in golden if k.startswith(case + rg.ALT)]:
            trial.clear()
            diff = rg.compare(golden[rec], current[case], case)
            if not diff:
                for k, v in trial.items():
                    worst[k] = max(worst[k], v)
                break
        else:
            failed += 1
            print(f"FAILS {case}:", *diff[:3], sep="\n    ")
    for k, v in sorted(worst.items(), key=lambda kv: -kv[1]):
        print(f"{v:9.2e}  {k}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
