"""Tiny, fast scenes for the stability tests, built as config dicts (SI) by dimensionless
groups: l_c/a, R/l_c, gamma/Y, epsilon, depth/l_curv, indenter radius/a."""
from __future__ import annotations

import numpy as np

from mdfilm.config import parse_config

GAMMA, RHO, G = 0.072, 1000.0, 9.81
LC = float(np.sqrt(GAMMA / (RHO * G)))


def tiny(lc_over_a=2.5, R_over_lc=4.0, gamma_over_Y=1e-3, eps=1e-5, depth_over_lcurv=0.5,
         indenter_over_a=2.0, margin_lc=2.5, **tables):
    """A parsed Config; extra keyword tables (e.g. ``protocol={...}``) are merged in."""
    a = LC / lc_over_a
    R = R_over_lc * LC
    Y = GAMMA / gamma_over_Y
    nu = 1.0 / 3.0
    # B = Y t^2 / (12 (1 - nu^2)) = eps gamma^2 / (rho g)  ->  t, then E = Y / t
    B = eps * GAMMA**2 / (RHO * G)
    t = float(np.sqrt(12 * (1 - nu**2) * B / Y))
    lcurv = LC ** (2 / 3) * R ** (1 / 3)
    d = {
        "film": {"radius": R, "thickness": t, "youngs_modulus": Y / t, "poisson_ratio": nu},
        "liquid": {"surface_tension": GAMMA, "density": RHO, "gravity": G},
        "domain": {"half_width": R + margin_lc * LC, "spacing": a},
        "indenter": {"radius": indenter_over_a * a, "depth": depth_over_lcurv * lcurv},
        "protocol": {"n_depths": 6},
    }
    for k, v in tables.items():
        d.setdefault(k, {}).update(v)
    return parse_config(d)
