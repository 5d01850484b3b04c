"""Graded mesh against the uniform lattice where both run (issue 24, must-show 4).

Two scenes (``--scene``):

* ``R4springs`` (default): the quickstart's film (R/l_c = 4, gamma/Y = 1e-3, eps = 8e-4),
  tension-field sheet and the springs liquid (cotangent form on the graded mesh, the paper's
  springs on the lattice), probe radius 0.5 l_c, domain R + 4 l_c, depths 0.3, 0.6, 1.0
  l_curv; unit-mass FIRE at relax_ftol 1e-4. Cases: the uniform lattice at l_c/a = 4 and 6
  (the lattice's own trend); graded meshes (bath l_c/2) at two resolutions, the second with
  every size halved (film l_c/4 -> l_c/8, probe l_c/8 -> l_c/16): mesh convergence.
  Results in docs/graded_vs_uniform.json.
* ``R8area``: the issue's scene, the regime-IV study's R8 film (R/l_c = 8, gamma/Y = 1e-3,
  eps = 8e-4, domain R + 3 l_c) with tension-field + area, probe 0.67 l_c, five depths 0.3
  -> 1.4 l_curv; FIRE with frozen masses (``preconditioner = "frozen"``) at the default
  tolerances. Cases: lattice l_c/a = 3, 6 and 12; graded (bath l_c/2, film l_c/4, probe l_c/8,
  growth 1.2) and the same halved (growth 1.1). Results in
  docs/graded_vs_uniform_R8area.json.

``--solver newton`` relaxes with the truncated-Newton solver instead (``solver = "newton"``,
AMG-preconditioned, ``max_move`` probe radii per probe move, default 2; unit-mass FIRE as its
fallback); its records go to the scene's file with ``_newton`` before the suffix.

Each run's forces, node count, force evaluations and wall time go to the scene's JSON file
(``--out`` to change it); ``--report`` prints the table from it. Runs one case per call
with ``--case NAME`` (so two can run side by side), or all in turn.

    python scripts/graded_vs_uniform.py --case lattice4 --case graded1
    python scripts/graded_vs_uniform.py --scene R8area --case lattice3 --case graded1
    python scripts/graded_vs_uniform.py --scene R8area --report
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from mdfilm.scenes import Groups  # noqa: E402

GAMMA, RHO, G = 0.072, 1000.0, 9.81
LC = math.sqrt(GAMMA / (RHO * G))


@dataclass(frozen=True)
class SceneSpec:
    """One comparison scene: the film (R/l_c, tension-field sheet, ``liquid`` model), the
    probe (``probe_lc`` l_c), the bath (``margin_lc`` l_c beyond R), the depths (l_curv,
    geometric from the first to the last), the solver settings, and its cases."""
    R_lc: float
    liquid: str
    probe_lc: float
    margin_lc: float
    depths: tuple
    protocol: dict
    cases: dict
    out: str
    eps: float = 8e-4

    @property
    def R(self) -> float:
        return self.R_lc * LC

    @property
    def lcurv(self) -> float:
        return LC ** (2.0 / 3.0) * self.R ** (1.0 / 3.0)


#: the graded cases of both scenes: bath l_c/2, film l_c/4, probe l_c/8, growth 1.2; and every
#: size halved (growth 1.1)
GRADED = {"graded1": {"mesh": "graded", "spacing": LC / 2, "film_spacing": LC / 4,
                      "min_spacing": LC / 8, "grading": 1.2},
          "graded2": {"mesh": "graded", "spacing": LC / 4, "film_spacing": LC / 8,
                      "min_spacing": LC / 16, "grading": 1.1}}

SCENES = {
    "R4springs": SceneSpec(
        R_lc=4.0, liquid="springs", probe_lc=0.5, margin_lc=4.0, depths=(0.3, 0.6, 1.0),
        protocol={"relax_ftol": 1e-4, "archimedes_tol": 1e-3, "relax_max_iter": 400000},
        cases={"lattice4": {"mesh": "lattice", "spacing": LC / 4},
               "lattice6": {"mesh": "lattice", "spacing": LC / 6},
               **GRADED},
        out="docs/graded_vs_uniform.json",
        # the quickstart's film, t = 8 um: eps = Y t^2 rho g / (12 (1 - nu^2) gamma^2)
        eps=(GAMMA / 1e-3) * 8.0e-6 ** 2 * RHO * G / (12.0 * (1.0 - 1.0 / 9.0) * GAMMA ** 2)),
    "R8area": SceneSpec(
        R_lc=8.0, liquid="area", probe_lc=2.0 / 3.0, margin_lc=3.0,
        depths=tuple(np.geomspace(0.3, 1.4, 5)),
        protocol={"preconditioner": "frozen", "relax_max_iter": 400000},
        cases={"lattice3": {"mesh": "lattice", "spacing": LC / 3},
               "lattice6": {"mesh": "lattice", "spacing": LC / 6},
               "lattice12": {"mesh": "lattice", "spacing": LC / 12},
               **GRADED},
        out="docs/graded_vs_uniform_R8area.json"),
}
GAMMA_OVER_Y = 1e-3


#: ``--solver newton``: the protocol keys that replace the scene's solver settings
NEWTON = {"solver": "newton", "preconditioner": "none", "relax_max_iter": 400000}


def config(spec: SceneSpec, case: str, protocol: dict | None = None,
           shape_regularization: float = 0.0) -> dict:
    """The case's SI config: the scene by its groups, the case's ``[domain]`` keys;
    ``protocol`` replaces the scene's solver settings; ``shape_regularization`` is
    ``[film] shape_regularization`` (written only when > 0)."""
    dom = dict(spec.cases[case])
    gr = Groups(spec.R_lc, LC / dom["spacing"], GAMMA_OVER_Y, spec.eps, spec.margin_lc,
                gamma=GAMMA, rho=RHO, g=G)
    return gr.config(indenter_radius=spec.probe_lc * LC, depth=spec.depths[-1] * spec.lcurv,
                     min_depth=spec.depths[0] * spec.lcurv, n_depths=len(spec.depths),
                     film={"model": "tension_field",
                           **({"shape_regularization": shape_regularization}
                              if shape_regularization > 0 else {})},
                     liquid={"model": spec.liquid},
                     domain=dom, protocol={"mode": "quasistatic",
                                           **(spec.protocol if protocol is None else protocol)},
                     run={"threads": 1})


def run_case(spec: SceneSpec, case: str, protocol: dict | None = None,
             shape_regularization: float = 0.0) -> dict:
    from mdfilm.config import parse_config
    from mdfilm.scene import Scene
    from mdfilm.simulation import Simulation

    cfg = parse_config(config(spec, case, protocol, shape_regularization))
    scene = Scene.from_config(cfg)
    # progress on stderr: the Newton moves and fallbacks, with the time of day
    sim = Simulation(scene, log=lambda m: print(time.strftime("%H:%M:%S"), case, m,
                                                file=sys.stderr, flush=True)
                     if m.startswith(("newton at", "fire fallback")) else None)
    t0 = time.perf_counter()

    def on_record(sim, r):  # each record's force on stderr: a stopped run keeps its depths
        print(time.strftime("%H:%M:%S"), case, f"record: depth {r.depth * u.length:.5g} m, "
              f"force {r.force * u.force:.6g} N, n_iter {r.n_iter}, converged {r.converged}",
              file=sys.stderr, flush=True)

    u = scene.units
    recs = sim.run(on_record=on_record)
    wall = time.perf_counter() - t0
    return {"case": case, "n": int(scene.mesh.n), "mesh": scene.mesh.kind,
            "depth_lcurv": [float(r.depth * u.length / spec.lcurv) for r in recs],
            # total energy (gamma a^2, this mesh's a): which of two states is lower
            "energy": [float(sum(r.energies.values())) for r in recs],
            "load": list(os.getloadavg()),
            "force_N": [float(r.force * u.force) for r in recs],
            "n_iter": [int(r.n_iter) for r in recs],
            "converged": [bool(r.converged) for r in recs],
            "archimedes": [float(r.archimedes) for r in recs], "wall_s": wall,
            "solver": cfg.protocol.solver, "max_move": cfg.protocol.max_move,
            "newton_preconditioner": cfg.protocol.newton_preconditioner,
            "shape_regularization": cfg.film.shape_regularization}


def report(spec: SceneSpec, path: Path) -> None:
    from mdfilm.theory import F_geo_finite_probe, scales

    data = json.loads(path.read_text())
    E, t = Groups(spec.R_lc, 1.0, GAMMA_OVER_Y, spec.eps).film
    s = scales(spec.R, t, E, 1 / 3, GAMMA, RHO, G)
    d = np.array(spec.depths) * spec.lcurv
    fgeo = F_geo_finite_probe(d, s, spec.probe_lc * LC)
    print(f"{'case':<10} {'N':>7} {'wall s':>8}  " + "  ".join(
        f"F/Fgeo,probe @{x:.3g}" for x in spec.depths))
    for case in spec.cases:
        r = data.get(case)
        if r is None:
            print(f"{case:<10} (not run)")
            continue
        ratio = np.array(r["force_N"]) / fgeo[:len(r["force_N"])]
        wall = "-" if r.get("wall_s") is None else f"{r['wall_s']:.0f}"
        print(f"{case:<10} {r['n']:>7} {wall:>8}  " + "  ".join(
            f"{v:>17.4f}" for v in ratio))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=list(SCENES), default="R4springs")
    ap.add_argument("--case", action="append")
    ap.add_argument("--out", type=Path, default=None, help="default: the scene's file")
    ap.add_argument("--report", action="store_true")
    ap.add_argument("--solver", choices=["scene", "newton"], default="scene",
                    help="the scene's own solver settings, or the Newton solver")
    ap.add_argument("--max-move", type=float, default=2.0,
                    help="--solver newton: [protocol] max_move (probe radii)")
    ap.add_argument("--newton-preconditioner", choices=["amg", "direct"], default="amg",
                    help="--solver newton: [protocol] newton_preconditioner; 'direct' writes "
                         "to the scene's file with _direct before the suffix")
    ap.add_argument("--shape-regularization", type=float, default=0.0,
                    help="[film] shape_regularization (default 0: none); > 0 writes to the "
                         "scene's file with _ks<value> before the suffix")
    a = ap.parse_args()
    if a.max_move != 2.0 and a.solver != "newton":
        raise SystemExit("--max-move: only with --solver newton")
    if a.newton_preconditioner != "amg" and a.solver != "newton":
        raise SystemExit("--newton-preconditioner: only with --solver newton")
    spec = SCENES[a.scene]
    protocol = None
    default_out = Path(spec.out)
    if a.solver == "newton":
        # the scene's tolerances stay; its solver settings are replaced
        protocol = {**spec.protocol, **NEWTON, "max_move": a.max_move,
                    "newton_preconditioner": a.newton_preconditioner}
        tag = "_newton" if a.newton_preconditioner == "amg" else "_direct"
        default_out = default_out.with_name(default_out.stem + tag + ".json")
    if a.shape_regularization > 0:
        default_out = default_out.with_name(f"{default_out.stem}_ks{a.shape_regularization:g}"
                                            ".json")
    a.out = a.out or default_out
    if a.report:
        report(spec, a.out)
        return
    for case in a.case or list(spec.cases):
        if case not in spec.cases:
            raise SystemExit(f"--case {case!r}: scene {a.scene} has {', '.join(spec.cases)}")
        r = run_case(spec, case, protocol, a.shape_regularization)
        data = json.loads(a.out.read_text()) if a.out.exists() else {}
        data[case] = r
        tmp = a.out.with_suffix(".json.partial")
        tmp.write_text(json.dumps(data, indent=1))
        tmp.replace(a.out)
        print(case, r["n"], [f"{f:.5g}" for f in r["force_N"]], f"{r['wall_s']:.0f} s",
              flush=True)


if __name__ == "__main__":
    main()
