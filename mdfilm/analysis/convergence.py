"""Convergence and excess bookkeeping of a study's measured series: a value at a depth by
log interpolation, the a -> 0 extrapolation by several forms with their spread, and where the
deep force's excess over the geometric model is carried (the regime IV study,
``scripts/regime4_study.py``, docs/REGIME_IV.md)."""
from __future__ import annotations

import math

import numpy as np


def ratio_at(x, y, x0):
    """``y`` at ``x0`` by linear interpolation in (ln x, y); None outside the data (5 % slack)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0)
    x, y = x[ok], y[ok]
    if len(x) < 2 or not (x.min() / 1.05 <= x0 <= x.max() * 1.05):
        return None
    o = np.argsort(x)
    return float(np.interp(math.log(x0), np.log(x[o]), y[o]))


def extrapolate(h, y, forms=("linear", "quadratic", "power")) -> dict:
    """a -> 0 of ``y(h)`` (``h`` = a/l_c) by least squares of ``y0 + c h^p``.

    ``linear`` p = 1 and ``quadratic`` p = 2 (each with its 1-sigma ``y0`` uncertainty from
    the fit's covariance when there are more points than parameters); ``power``: p free
    (needs >= 3 points; with exactly 3 it interpolates). ``form_spread`` is half the range of
    the forms' ``y0``: the uncertainty from the choice of form.
    """
    h, y = np.asarray(h, float), np.asarray(y, float)
    ok = np.isfinite(h) & np.isfinite(y)
    h, y = h[ok], y[ok]
    out = {"h": h.tolist(), "y": y.tolist(), "fits": {}}
    for form in forms:
        if form in ("linear", "quadratic"):
            p = 1.0 if form == "linear" else 2.0
            if len(h) < 2:
                continue
            A = np.stack([np.ones_like(h), h ** p], axis=1)
            coef, *_ = np.linalg.lstsq(A, y, rcond=None)
            dof = len(h) - 2
            err = None
            if dof > 0:
                r = y - A @ coef
                s2 = float(r @ r) / dof
                cov = s2 * np.linalg.inv(A.T @ A)
                err = float(math.sqrt(cov[0, 0]))
            out["fits"][form] = {"y0": float(coef[0]), "c": float(coef[1]), "p": p,
                                 "y0_err": err, "dof": dof}
        elif form == "power" and len(h) >= 3:
            best = None
            for p in np.linspace(0.5, 3.0, 251):
                A = np.stack([np.ones_like(h), h ** p], axis=1)
                coef, *_ = np.linalg.lstsq(A, y, rcond=None)
                r = y - A @ coef
                ss = float(r @ r)
                if best is None or ss < best[0] - 1e-15:
                    best = (ss, p, coef)
            ss, p, coef = best
            out["fits"]["power"] = {"y0": float(coef[0]), "c": float(coef[1]), "p": float(p),
                                    "y0_err": None, "dof": len(h) - 3}
    y0s = [f["y0"] for f in out["fits"].values()]
    if y0s:
        best = out["fits"].get("linear") or next(iter(out["fits"].values()))
        out["y0"] = best["y0"]
        out["fit_err"] = best["y0_err"]
        out["form_spread"] = 0.5 * (max(y0s) - min(y0s))
    return out


def excess_split(F, F_geo, edge_sheet, edge_liquid, edge_gravity, edge_residual,
                 model_vertical) -> dict:
    """Where the excess ``F - F_geo`` is carried, at the circle just inside the film's edge.

    The simulation: F = F (sheet + liquid + gravity + residual) across that circle (fractions
    of F from the force budget). The model: F_geo = P_model + G_model with P_model = 2 pi gamma
    R sin(psi(W)) its surface pull at the edge (``model_vertical``, N) and G_model = F_geo -
    P_model the buoyancy inside. So the excess splits exactly into the surface pull's excess,
    F (sheet + liquid) - P_model, the buoyancy's excess, F gravity - G_model, and the residual.
    """
    pull = F * (edge_sheet + edge_liquid)
    return {"excess": F - F_geo, "pull": pull - model_vertical,
            "pull_sheet": F * edge_sheet, "pull_liquid": F * edge_liquid,
            "gravity": F * edge_gravity - (F_geo - model_vertical),
            "residual": F * edge_residual}
