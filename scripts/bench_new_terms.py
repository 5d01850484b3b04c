"""Cost of the continuum-limit terms (issue 12) against the terms they replace.

Per-call time of ``area_liquid`` vs ``liquid_springs`` and ``tension_field`` vs ``stretch``
(scatter kernels, energy + forces, no virial) on the same lattice, and the full force
evaluation ``System.compute`` of the default model (stretch and springs fused into the stencil
kernel of :mod:`mdfilm.forces._stencil`) against the same with the new models (which go
through the scatter path). One process, one thread, the variants alternated round by round;
medians and minima reported. On a loaded machine (other processes taking the core in time
slices) a sample is either undisturbed or several times too long, so the minimum is the better
estimate of the undisturbed cost; only the ratios mean anything.

Usage: ``NUMBA_NUM_THREADS=1 python scripts/bench_new_terms.py [--sizes 1e4 1e5] [--rounds 15]``
"""
from __future__ import annotations

import argparse
import json
import time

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


def _time(fn, reps):
    t = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t) / reps


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", type=float, default=[1e4, 1e5])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    out = {}
    for n in a.sizes:
        lat, pos = _scene(n)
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
        calls = {
            "stretch": lambda: st.compute(pos, lat.box, fbuf, ebuf),
            "tension_field": lambda: tf.compute(pos, lat.box, fbuf, ebuf),
            "liquid_springs": lambda: ls.compute(pos, lat.box, fbuf, ebuf),
            "area_liquid": lambda: al.compute(pos, lat.box, fbuf, ebuf),
            "compute_default": lambda: default.compute(pos, f),
            "compute_new": lambda: new.compute(pos, f),
        }
        for fn in calls.values():  # compile and warm
            fn()
        reps = max(1, int(2e4 / lat.n))
        times = {k: [] for k in calls}
        for _ in range(a.rounds):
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
        out[str(lat.n)] = res
        print(json.dumps(res, indent=1), flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
