"""Force evaluations and wall time per depth against N (and Y/gamma), FIRE beside Newton.

Issue #13: both quasi-static solvers (``[protocol] solver = "fire"`` and ``"newton"``) on the
same scenes at the same tolerances (the defaults: largest force < 1e-5 gamma a and
|F - rho g V|/F < 1e-4), in one run, alternating per scene. The scene family is R8_g1e-3 of
the validation study (R/l_c = 8, gamma/Y = 1e-3, eps = 8e-4, domain R + 3 l_c, indenter of
radius l_c) from 0.3 to 2.5 l_curv; the lattice is refined through l_c/a (N ~ 560 (l_c/a)^2:
l_c/a = 2, 3, 6, 12 give ~2.2e3, 5.0e3, 2.0e4, 8.1e4 particles).

Counting: ``n_iter`` of a record is force evaluations for both solvers (FIRE: one per
iteration; Newton: every trial step plus 1 per forward-difference Hessian-vector product;
the analytic preconditioner costs none), summed over the unrecorded intermediate relaxations of long
depth steps. Wall time per depth is measured around each record (on a loaded machine only
the evaluation counts are comparable between runs).

    .venv/bin/python scripts/solver_scaling.py --lca 2 3            # small sizes (minutes)
    .venv/bin/python scripts/solver_scaling.py --lca 3 6 12         # the issue's sizes (hours)
    .venv/bin/python scripts/solver_scaling.py --lca 3 --gY 1e-3 1e-4 1e-5
    .venv/bin/python scripts/solver_scaling.py --solvers fire newton newton-jacobi \
        --lca 2 3 4.24 6 --dmin 0.3 --dmax 0.9 --n-depths 3     # N-scaling, shallow depths

Solvers (``--solvers``): ``fire``, ``newton`` (AMG-preconditioned), ``newton-jacobi``
(``[protocol] newton_preconditioner = "jacobi"``), ``sequenced`` (grid sequencing,
``levels = "auto"``; its coarse levels' evaluations are in ``coarse_evals``), ``fire-frozen``
(``preconditioner = "frozen"``).

Writes ``OUT/solver_scaling.csv`` (one row per solver and depth), ``OUT/solver_scaling.json``
(per scene and solver: totals, medians, force agreement) and ``OUT/solver_scaling.md``.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from mdfilm.config import parse_config  # noqa: E402
from mdfilm.scenes import Groups  # noqa: E402
from mdfilm.scene import Scene  # noqa: E402
from mdfilm.simulation import Simulation  # noqa: E402

G = 9.81


def scene_config(lca: float, gY: float = 1e-3, R_lc: float = 8.0, eps: float = 8e-4,
                 dmin: float = 0.3, dmax: float = 2.5, n_depths: int = 8,
                 gamma: float = 0.072, rho: float = 1000.0, margin: float = 3.0,
                 threads: int = 1) -> dict:
    """The R8_g1e-3 family at ``l_c/a = lca`` as a config dict (SI); depths in l_curv."""
    gr = Groups(R_lc, lca, gY, eps, margin, gamma=gamma, rho=rho, g=G)
    lcurv = gr.curvature_length
    return gr.config(indenter_radius=gr.capillary_length, depth=dmax * lcurv,
                     min_depth=dmin * lcurv, n_depths=n_depths,
                     protocol={"mode": "quasistatic"}, run={"threads": threads})


#: the solvers compared, as ``[protocol]`` settings
SOLVERS = {"fire": {"solver": "fire"},
           "newton": {"solver": "newton"},
           "newton-jacobi": {"solver": "newton", "newton_preconditioner": "jacobi"},
           "sequenced": {"solver": "sequenced"},
           "fire-frozen": {"solver": "fire", "preconditioner": "frozen"}}


def run_one(d: dict, solver: str, log=print) -> dict:
    d = {k: dict(v) for k, v in d.items()}
    d["protocol"].update(SOLVERS[solver])
    scene = Scene.from_config(parse_config(d))
    lines: list[str] = []
    sim = Simulation(scene, log=lines.append)
    walls: list[float] = []
    t_last = [time.perf_counter()]

    def on_record(_sim, rec):
        now = time.perf_counter()
        walls.append(now - t_last[0])
        t_last[0] = now
        log(f"  {solver:6s} N={sim.system.n} depth {rec.depth:8.4f} a  F = {rec.force:.6g}  "
            f"evaluations {rec.n_iter:7d}  {walls[-1]:7.2f} s")

    t0 = time.perf_counter()
    sim.relax_flat()
    t_flat = time.perf_counter() - t0
    flat_evals = int(sim.step)
    flat_coarse = int(getattr(sim.relaxer, "evaluations", 0))
    t_last[0] = time.perf_counter()
    recs = sim.run(on_record=on_record)
    return {"solver": solver, "n": int(sim.system.n), "depth": [r.depth for r in recs],
            "force": [r.force for r in recs], "n_iter": [int(r.n_iter) for r in recs],
            # total energy (gamma a^2): which of two solvers' different equilibria is lower
            "energy": [float(sum(r.energies.values())) for r in recs],
            "wall": walls, "converged": [bool(r.converged) for r in recs],
            "flat_wall": t_flat, "flat_evals": flat_evals, "flat_coarse_evals": flat_coarse,
            # sequenced: every coarser level's evaluations (flat start included), unweighted
            "coarse_evals": int(getattr(sim.relaxer, "evaluations", 0)),
            "coarse_n": [int(n) for n in _coarse_sizes(sim)],
            "fallbacks": sum("falling back" in m for m in lines),
            # the 1/5/15-minute load averages at the end: wall times are comparable only at
            # equal load (evaluation counts are not affected)
            "load": list(os.getloadavg()),
            "lcurv_a": scene.config.curvature_length / scene.units.length,
            "log": [m for m in lines if m.startswith(("newton", "fire fallback"))]}


def _coarse_sizes(sim) -> list:
    """Particle counts of a sequenced simulation's coarse levels, finest first."""
    out, r = [], sim.relaxer
    while hasattr(r, "coarse"):
        out.append(r.coarse.system.n)
        r = r.coarse.relaxer
    return out


def summarise(runs: dict) -> dict:
    """Per solver: totals, medians, fallbacks, load; per solver other than FIRE, against FIRE:
    the largest relative force difference and the ratios of evaluations and wall time."""
    out = {}
    for s, r in runs.items():
        out[s] = {"n": r["n"], "evals_total": int(sum(r["n_iter"])),
                  "evals_median": float(np.median(r["n_iter"])),
                  "wall_total": float(sum(r["wall"])), "fallbacks": r["fallbacks"],
                  "flat_evals": r.get("flat_evals"), "flat_wall": r.get("flat_wall"),
                  "coarse_evals": r.get("coarse_evals"), "coarse_n": r.get("coarse_n"),
                  "all_converged": all(r["converged"]), "load": r.get("load")}
    if "fire" in runs:
        f = np.array(runs["fire"]["force"])
        for s in runs:
            if s == "fire":
                continue
            n = np.array(runs[s]["force"])
            out[s]["max_rel_force_diff"] = float(np.max(np.abs(n / f - 1.0)))
            out[s]["evals_ratio"] = out["fire"]["evals_total"] / max(out[s]["evals_total"], 1)
            out[s]["wall_ratio"] = out["fire"]["wall_total"] / max(out[s]["wall_total"], 1e-9)
    return out


def markdown(results: list) -> str:
    """One row per scene and solver, then each solver's growth of the median evaluations per
    depth against the first scene."""
    rows = ["| l_c/a | gamma/Y | N | solver | evals/depth (median) | evals total | wall [s] | "
            "FIRE/solver evals | FIRE/solver wall | max abs(dF/F) vs FIRE | fallbacks | "
            "load (1 min) |", "|" + "---|" * 12]
    nan = float("nan")
    for r in results:
        for s, v in r["summary"].items():
            rows.append(f"| {r['lca']:g} | {r['gY']:g} | {v['n']} | {s} | "
                        f"{v['evals_median']:.0f} | {v['evals_total']} | "
                        f"{v['wall_total']:.1f} | {v.get('evals_ratio', nan):.2f} | "
                        f"{v.get('wall_ratio', nan):.2f} | "
                        f"{v.get('max_rel_force_diff', nan):.2e} | {v['fallbacks']} | "
                        f"{(v.get('load') or [nan])[0]:.1f} |")
    base = results[0]["summary"] if results else {}
    rows.append("")
    rows.append("Growth of the median evaluations per depth against the first row: " + ", ".join(
        f"N={next(iter(r['summary'].values()))['n']}: "
        + " / ".join(f"{s} x{v['evals_median'] / base[s]['evals_median']:.2f}"
                     for s, v in r["summary"].items() if s in base)
        for r in results))
    return "\n".join(rows) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--lca", type=float, nargs="+", default=[2.0, 3.0],
                    help="l_c/a values (lattice refinement)")
    ap.add_argument("--gY", type=float, nargs="+", default=[1e-3], help="gamma/Y values")
    ap.add_argument("--n-depths", type=int, default=8)
    ap.add_argument("--dmin", type=float, default=0.3, help="first depth [l_curv]")
    ap.add_argument("--dmax", type=float, default=2.5, help="last depth [l_curv]")
    ap.add_argument("--solvers", nargs="+", default=["fire", "newton"],
                    choices=list(SOLVERS))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default="runs/solver_scaling")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    rows = []
    for gY in a.gY:
        for lca in a.lca:
            d = scene_config(lca, gY=gY, dmin=a.dmin, dmax=a.dmax, n_depths=a.n_depths,
                             threads=a.threads)
            print(f"scene l_c/a = {lca:g}, gamma/Y = {gY:g}", flush=True)
            runs = {}
            results.append({"lca": lca, "gY": gY, "summary": {}, "runs": runs})
            for s in a.solvers:
                runs[s] = r = run_one(d, s, log=lambda m: print(m, flush=True))
                for k in range(len(r["depth"])):
                    rows.append({"lca": lca, "gY": gY, "n": r["n"], "solver": s,
                                 "depth_a": r["depth"][k], "depth_lcurv": r["depth"][k] /
                                 r["lcurv_a"], "force": r["force"][k],
                                 "n_iter": r["n_iter"][k], "wall_s": r["wall"][k],
                                 "energy": r["energy"][k],
                                 "converged": r["converged"][k]})
                results[-1]["summary"] = summarise(runs)
                # written after every solver's run: a long run keeps what it has measured
                write(out, rows, results)
    return 0


def write(out: Path, rows: list, results: list) -> None:
    """The CSV, JSON and markdown files of what has been measured so far."""
    with open(out / "solver_scaling.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / "solver_scaling.json").write_text(json.dumps(results, indent=1))
    md = markdown(results)
    (out / "solver_scaling.md").write_text(
        "# Quasi-static solvers: force evaluations and wall time per depth\n\n"
        "Written by `scripts/solver_scaling.py` (the solvers on the same scenes and "
        "tolerances, one run). Evaluations count every force evaluation (Newton: "
        "1 per forward-difference Hessian-vector product).\n\n" + md)
    print(md, flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
