"""Where does the area liquid's extra edge pull come from when the film edge retracts?

docs/REGIME_IV.md ("Both (must-show 4)"): with the tension-field sheet and the area liquid the
edge tension rises from 1.01-1.03 gamma to 1.06 gamma and 1.17 gamma once the curved film has
retracted by more than 0.25 R. Two suspects in :mod:`mdfilm.forces.area_liquid`: the shape
regulariser (``kappa``, resists the liquid mesh's shear, which grows with the retraction) and
the weighting of the mixed (two-sheet-vertex) triangles, ``gamma [A_T - (sqrt3/12) |r_01|^2]``,
exact under a *uniform* scaling of the sheet but not when the edge is compressed only along
the hoop, as a tension-field film's edge is (no compression stiffness: it shortens in the
hoop direction and keeps its radial lengths).

The experiment, on a flat lattice (the film a rigid disc of radius R, the liquid relaxed in the
plane, as :func:`mdfilm.analysis.model_limits.edge_pull`), for two ways of retracting the edge
to W = (1 - x) R:

* ``uniform``: the whole disc scaled by (1 - x) (edge_pull's map);
* ``hoop``: the outer 3 a of the disc shifted inwards by x R (radial lengths kept, the hoop
  compressed by W/R at the edge), the inside scaled to fit;

and four liquids: the exact liquid (``w = 1`` on every triangle with a liquid vertex, no edge
term, kappa = 0: gamma times the liquid's area, whatever the mesh), the springs-matched
weighting with kappa = 0, the same with kappa = 0.01 (the default) and 0.03. Reported: the
pull ``-dU/dW`` (the generalised force on the disc's map, exact at the liquid's minimum)
relative to the exact liquid's at the same x and map. Reduced units (a, gamma).

Usage: ``NUMBA_NUM_THREADS=1 python scripts/edge_weighting_experiment.py [--R 12] [--x 0 0.1
0.2 0.3 0.4 0.5]``
"""
from __future__ import annotations

import argparse
import json

import numpy as np
from scipy.optimize import minimize

from mdfilm.forces import AreaLiquid
from mdfilm.lattice import lattice_for_domain

RIM = 3.0  #: width (a) of the edge band that the "hoop" map shifts rigidly


def _map(X, centre, R, x, kind):
    """(positions (n, 2), d positions / dx (n, 2)) of the sheet under retraction ``x``."""
    d = X - centre
    r = np.linalg.norm(d, axis=1)
    e = d / np.maximum(r, 1e-300)[:, None]
    if kind == "uniform":
        return centre + (1 - x) * d, -d
    inner = r < R - RIM
    s = (R - RIM - x * R) / (R - RIM)  # scale of the inside, continuous at R - RIM
    new_r = np.where(inner, s * r, r - x * R)
    dr = np.where(inner, -R * r / (R - RIM), -R)
    return centre + new_r[:, None] * e, dr[:, None] * e


def _pull(lat, term, x, kind, gtol=1e-9):
    """-dU/dW of ``term`` with the sheet mapped to retraction ``x`` and the liquid relaxed."""
    X = np.asarray(lat.positions, float)[:, :2]
    sheet = np.asarray(lat.is_sheet, bool)
    free, fixed = np.flatnonzero(~sheet), np.flatnonzero(sheet)
    centre = X[lat.centre_index]
    R = float(np.sqrt(sheet.sum() * lat.area_per_particle / np.pi))
    pos = np.zeros((lat.n, 3))
    pos[:, :2] = X
    pos[fixed, :2], dX = _map(X[fixed], centre, R, x, kind)
    # liquid start: the area-preserving radial map r -> sqrt(r^2 - (R^2 - W^2)) (no flips)
    d = X[free] - centre
    r = np.linalg.norm(d, axis=1)
    W = (1 - x) * R
    pos[free, :2] = centre + d * (np.sqrt(np.maximum(r * r - (R * R - W * W), 0.0)) / r)[:, None]
    box = np.asarray(lat.box, float)
    fbuf, ebuf = np.zeros((1, lat.n, 3)), np.zeros(1)

    def fun(q):
        pos[free, :2] = q.reshape(-1, 2)
        fbuf[:] = 0.0
        return term.compute(pos, box, fbuf, ebuf), -fbuf[0, free, :2].ravel()

    if term.kappa > 0:
        res = minimize(fun, pos[free, :2].ravel(), jac=True, method="L-BFGS-B",
                       options={"maxiter": 50000, "maxcor": 30, "gtol": gtol, "ftol": 1e-15})
        fun(res.x)
        fmax = float(np.abs(fbuf[0, free, :2]).max())
        if fmax > 1e4 * gtol:  # as edge_pull: the energy's rounding stops L-BFGS near 1e-7
            raise RuntimeError(f"x = {x} ({kind}): minimiser stopped at max force {fmax:.2e}")
    else:
        fun(pos[free, :2].ravel())  # kappa = 0: the flat area has no in-plane stiffness
    return float(-np.sum(fbuf[0, fixed, :2] * dX)) / R, R


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--R", type=float, default=12.0, help="film radius (a)")
    ap.add_argument("--x", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    lat = lattice_for_domain(2.5 * a.R, 1.0, a.R)
    tris, w, beta = AreaLiquid.triangle_weights(lat)
    liquids = {"exact": AreaLiquid(tris, np.ones(len(tris)), np.zeros(len(tris)), 0.0),
               "springs_match k=0": AreaLiquid(tris, w, beta, 0.0),
               "springs_match k=0.01": AreaLiquid(tris, w, beta, 0.01),
               "springs_match k=0.03": AreaLiquid(tris, w, beta, 0.03)}
    out = {"R": None, "n": lat.n, "x": a.x}
    for kind in ("uniform", "hoop"):
        exact = []
        for name, term in liquids.items():
            vals = [_pull(lat, term, x, kind) for x in a.x]
            out["R"] = vals[0][1]
            p = np.array([v[0] for v in vals])
            if name == "exact":
                exact = p
                out[f"{kind}: exact pull / 2 pi W"] = list(p / (2 * np.pi * out["R"]
                                                             * (1 - np.array(a.x))))
            else:
                out[f"{kind}: {name} / exact"] = list(p / exact)
            print(kind, name, np.round(p / (exact if name != "exact" else 1.0), 4), flush=True)
    print(json.dumps(out, indent=1))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
