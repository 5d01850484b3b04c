"""Graded mesh against the uniform lattice where both run (issue 24, must-show 4, small scale).

One scene — the quickstart's film (R/l_c = 4, gamma/Y = 1e-3, eps = 8e-4), tension-field sheet
and the springs liquid (cotangent form on the graded mesh, the paper's springs on the
lattice), probe radius 0.5 l_c, domain R + 4 l_c — relaxed at three depths 0.3, 0.6, 1.0
l_curv on:

* the uniform lattice at l_c/a = 4 and 6 (the lattice's own trend);
* graded meshes (bath l_c/2) at two resolutions, the second with every size halved
  (film l_c/4 -> l_c/8, probe l_c/8 -> l_c/16): mesh convergence.

Each run's forces, node count, FIRE evaluations and wall time go to a JSON file (default
docs/graded_vs_uniform.json); ``--report`` prints the table from it. Runs one case per call
with ``--case NAME`` (so two can run side by side), or all in turn.

    python scripts/graded_vs_uniform.py --case lattice4 --case graded1
    python scripts/graded_vs_uniform.py --report
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

GAMMA, RHO, G = 0.072, 1000.0, 9.81
LC = math.sqrt(GAMMA / (RHO * G))
R = 4.0 * LC
LCURV = LC ** (2.0 / 3.0) * R ** (1.0 / 3.0)
DEPTHS = (0.3, 0.6, 1.0)  # l_curv

CASES = {
    "lattice4": {"mesh": "lattice", "spacing": LC / 4},
    "lattice6": {"mesh": "lattice", "spacing": LC / 6},
    "graded1": {"mesh": "graded", "spacing": LC / 2, "film_spacing": LC / 4,
                "min_spacing": LC / 8, "grading": 1.2},
    "graded2": {"mesh": "graded", "spacing": LC / 4, "film_spacing": LC / 8,
                "min_spacing": LC / 16, "grading": 1.1},
}


def config(case: str) -> dict:
    t = 8.0e-6
    dom = dict(CASES[case])
    dom["half_width"] = R + 4.0 * LC
    return {
        "film": {"radius": R, "thickness": t, "youngs_modulus": GAMMA / 1e-3 / t,
                 "model": "tension_field"},
        "liquid": {"surface_tension": GAMMA, "density": RHO},
        "domain": dom,
        "indenter": {"radius": 0.5 * LC, "depth": DEPTHS[-1] * LCURV},
        "protocol": {"mode": "quasistatic", "n_depths": len(DEPTHS),
                     "min_depth": DEPTHS[0] * LCURV, "relax_ftol": 1e-4,
                     "archimedes_tol": 1e-3, "relax_max_iter": 400000},
        "run": {"threads": 1},
    }


def run_case(case: str) -> dict:
    from mdfilm.config import parse_config
    from mdfilm.scene import Scene
    from mdfilm.simulation import Simulation

    cfg = parse_config(config(case))
    scene = Scene.from_config(cfg)
    sim = Simulation(scene)
    t0 = time.perf_counter()
    recs = sim.run()
    wall = time.perf_counter() - t0
    u = scene.units
    return {"case": case, "n": int(scene.mesh.n), "mesh": scene.mesh.kind,
            "depth_lcurv": [float(r.depth * u.length / LCURV) for r in recs],
            "force_N": [float(r.force * u.force) for r in recs],
            "n_iter": [int(r.n_iter) for r in recs],
            "converged": [bool(r.converged) for r in recs],
            "archimedes": [float(r.archimedes) for r in recs], "wall_s": wall}


def report(path: Path) -> None:
    from mdfilm.theory import F_geo_finite_probe, scales

    data = json.loads(path.read_text())
    s = scales(R, 8.0e-6, GAMMA / 1e-3 / 8.0e-6, 1 / 3, GAMMA, RHO, G)
    d = np.array(DEPTHS) * LCURV
    fgeo = F_geo_finite_probe(d, s, 0.5 * LC)
    print(f"{'case':<10} {'N':>7} {'wall s':>8}  " + "  ".join(
        f"F/Fgeo,probe @{x:g}" for x in DEPTHS))
    for case in CASES:
        r = data.get(case)
        if r is None:
            print(f"{case:<10} (not run)")
            continue
        ratio = np.array(r["force_N"]) / fgeo[:len(r["force_N"])]
        print(f"{case:<10} {r['n']:>7} {r['wall_s']:>8.0f}  " + "  ".join(
            f"{v:>17.4f}" for v in ratio))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", action="append", choices=list(CASES))
    ap.add_argument("--out", type=Path, default=Path("docs/graded_vs_uniform.json"))
    ap.add_argument("--report", action="store_true")
    a = ap.parse_args()
    if a.report:
        report(a.out)
        return
    for case in a.case or list(CASES):
        r = run_case(case)
        data = json.loads(a.out.read_text()) if a.out.exists() else {}
        data[case] = r
        tmp = a.out.with_suffix(".json.partial")
        tmp.write_text(json.dumps(data, indent=1))
        tmp.replace(a.out)
        print(case, r["n"], [f"{f:.5g}" for f in r["force_N"]], f"{r['wall_s']:.0f} s",
              flush=True)


if __name__ == "__main__":
    main()
