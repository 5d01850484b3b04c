"""Cost of the continuum-limit terms (issue 12) against the terms they replace.

Per-call time of ``area_liquid`` vs ``liquid_springs`` and ``tension_field`` vs ``stretch``
(scatter kernels, energy + forces, no virial) on the same lattice, and the full force
evaluation ``System.compute`` of the default model (stretch and springs fused into the stencil
kernel of :mod:`mdfilm.forces._stencil`) against the same with the new models (which go
through the scatter path). One process, one thread, the variants alternated round by round;
medians and minima reported. On a loaded machine (other processes taking the core in time
slices) a sample is either undisturbed or several times too long, so the minimum is the better
estimate of the undisturbed cost; only the ratios mean anything.

``--old REV`` adds the two new terms as they were at git revision ``REV`` (their modules
loaded from ``git show``, compiled uncached) to the same interleaved rounds: before/after
ratios from one process.

Usage: ``NUMBA_NUM_THREADS=1 python scripts/bench_new_terms.py [--sizes 1e4 1e5] [--rounds 15]
[--old REV]``
"""
from __future__ import annotations

import argparse
import importlib
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mdfilm.forces import (AreaLiquid, Bending, GravityLinear, Indenter, LiquidSprings, Stretch,
                           TensionField)
from mdfilm.lattice import lattice_for_domain
from mdfilm.system import System


def _scene(n_target: float):
    hw = float(np.sqrt(n_target * np.sqrt(3) / 2) / 2)  # N ~ (2 hw)^2 * 2/sqrt3
    lat = lattice_for_domain(hw, 1.0, 0.6 * hw)
    rng = np.random.default_rng(0)
    pos = lat.positions.copy()
    pos[:, :2] *= 1.001  # taut sheet, as after the flat relaxation
    pos[:, 2] += 0.05 * rng.standard_normal(lat.n)
    return lat, pos


def _old_terms(rev: str):
    """(TensionField, AreaLiquid) classes from revision ``rev``: their modules (and
    ``_triangles.py``) copied out of git into a temporary directory, relative imports made
    absolute, numba's cache off (so the old machine code is compiled here)."""
    root = Path(__file__).resolve().parent.parent
    tmp = Path(tempfile.mkdtemp(prefix="bench_old_"))
    names = ("_triangles", "tension_field", "area_liquid")
    for name in names:
        src = subprocess.run(["git", "show", f"{rev}:mdfilm/forces/{name}.py"], cwd=root,
                             check=True, capture_output=True, text=True).stdout
        src = re.sub(r"from \._triangles import", "from old__triangles import", src)
        src = re.sub(r"from \.\.(\w+) import", r"from mdfilm.\1 import", src)
        src = re.sub(r"from \.(\w+) import", r"from mdfilm.forces.\1 import", src)
        (tmp / f"old_{name}.py").write_text(src.replace("cache=True", "cache=False"))
    sys.path.insert(0, str(tmp))
    mods = [importlib.import_module(f"old_{n}") for n in names[1:]]
    return mods[0].TensionField, mods[1].AreaLiquid


def _time(fn, reps):
    t = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t) / reps


def _paired(times, pairs):
    """{"<a>/<b> paired": (min of a / min of b, median over the rounds of a_k / b_k)}."""
    out = {}
    for label, (a, b) in pairs.items():
        ta, tb = np.asarray(times[a]), np.asarray(times[b])
        out[label + " paired (min, median)"] = (float(ta.min() / tb.min()),
                                               float(np.median(ta / tb)))
    return out


def _calls(lat, pos, old):
    """{name: zero-argument callable} of everything timed on one lattice."""
    Y = 1000.0
    st, tf = Stretch(lat.sheet_bonds, Y), TensionField.from_lattice(lat, Y)
    ls, al = LiquidSprings(lat.liquid_bonds), AreaLiquid.from_lattice(lat)
    rest = [Bending(lat.hinges, 1.0), GravityLinear(np.arange(lat.n), 0.1),
            Indenter(2.0, 1e4, depth=0.5)]
    default = System(pos, lat.box, [st, ls] + rest, threads=1, is_sheet=lat.is_sheet)
    new = System(pos, lat.box, [tf, al] + rest, threads=1, is_sheet=lat.is_sheet)
    fbuf = np.zeros((1, lat.n, 3))
    ebuf = np.zeros(1)
    f = np.zeros_like(pos)
    terms = {"stretch": st, "tension_field": tf, "liquid_springs": ls, "area_liquid": al}
    if old is not None:
        terms["tension_field_old"] = old[0].from_lattice(lat, Y)
        terms["area_liquid_old"] = old[1].from_lattice(lat)
    calls = {k: (lambda t=t: t.compute(pos, lat.box, fbuf, ebuf)) for k, t in terms.items()}
    calls["compute_default"] = lambda: default.compute(pos, f)
    calls["compute_new"] = lambda: new.compute(pos, f)
    return calls


def _bench_size(n, rounds, old):
    """The results for one lattice of ~``n`` particles (see the module docstring)."""
    lat, pos = _scene(n)
    calls = _calls(lat, pos, old)
    for fn in calls.values():  # compile and warm
        fn()
    reps = max(1, int(2e4 / lat.n))
    times = {k: [] for k in calls}
    for _ in range(rounds):
        for k, fn in calls.items():
            times[k].append(_time(fn, reps))
    med = {k: float(np.median(v)) for k, v in times.items()}
    low = {k: float(np.min(v)) for k, v in times.items()}
    res = {"n": lat.n, "n_sheet": lat.n_sheet, "median_s": med, "min_s": low,
           "min ratios": {
               "tension_field/stretch": low["tension_field"] / low["stretch"],
               "area_liquid/liquid_springs": low["area_liquid"] / low["liquid_springs"],
               "compute_new/compute_default": low["compute_new"] / low["compute_default"]},
           "tension_field/stretch": med["tension_field"] / med["stretch"],
           "area_liquid/liquid_springs": med["area_liquid"] / med["liquid_springs"],
           "tension_field/compute_default": med["tension_field"] / med["compute_default"],
           "area_liquid/compute_default": med["area_liquid"] / med["compute_default"],
           "compute_new/compute_default": med["compute_new"] / med["compute_default"]}
    pairs = {"tension_field/stretch": ("tension_field", "stretch"),
             "area_liquid/liquid_springs": ("area_liquid", "liquid_springs")}
    if old is not None:
        pairs.update({
            "tension_field_old/stretch": ("tension_field_old", "stretch"),
            "area_liquid_old/liquid_springs": ("area_liquid_old", "liquid_springs"),
            "tension_field/tension_field_old": ("tension_field", "tension_field_old"),
            "area_liquid/area_liquid_old": ("area_liquid", "area_liquid_old")})
    res.update(_paired(times, pairs))
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", type=float, default=[1e4, 1e5])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--json", default=None)
    ap.add_argument("--old", default=None, metavar="REV",
                    help="also time the two new terms as they were at this git revision")
    a = ap.parse_args(argv)
    old = None if a.old is None else _old_terms(a.old)
    out = {}
    for n in a.sizes:
        res = _bench_size(n, a.rounds, old)
        out[str(res["n"])] = res
        print(json.dumps(res, indent=1), flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
