"""Tables of the geometric model with a spherical probe of finite radius against the point
probe (docs/THEORY_FINITE_PROBE.md), from :func:`mdfilm.theory.solve_profile_sphere`.

    python scripts/finite_probe_table.py            # the tables (~10 s on an idle core)
    python scripts/finite_probe_table.py --branch   # also where each branch ends (minutes)

Prints Markdown: F_probe / F_point and the contact angle on the grid delta / l_curv x
rho / l_curv of the docs; the coefficients of a quadratic fit F/F_point - 1 = a1 x + a2 x^2
(x = rho / l_curv) at each depth beside the derived a1 = F_point'(delta) (sec(alpha) - 1) /
F_point; the small-slope series; and, with --branch, the deepest depth solved by continuation
(steps of 0.125 l_curv) and the radius of the sheet's neck there.
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from mdfilm import theory as th

DEPTHS = (0.3, 1.0, 1.37, 2.0, 2.5)
RADII = (0.016, 0.05, 0.17, 0.33, 0.5)


def _row(cells) -> str:
    return "| " + " | ".join(cells) + " |"


def _point_slope(d: float) -> float:
    h = 1e-4 * d
    return (th.solve_profile(d + h).force - th.solve_profile(d - h).force) / (2 * h)


def grid():
    """{(delta, rho): (SphereProfile, point GeometricProfile)} over DEPTHS x RADII."""
    out = {}
    for d in DEPTHS:
        p = th.solve_profile(d)
        for rho in RADII:
            out[d, rho] = (th.solve_profile_sphere(d, rho), p)
    return out


def ratio_table(g) -> list[str]:
    lines = [_row(["delta / l_curv"] + [f"rho = {r:g}" for r in RADII]),
             _row(["---"] * (len(RADII) + 1))]
    for d in DEPTHS:
        lines.append(_row([f"{d:g}"] + [f"{g[d, r][0].force / g[d, r][1].force:.4f}"
                                        for r in RADII]))
    return lines


def angle_table(g) -> list[str]:
    lines = [_row(["delta / l_curv", "point alpha"] + [f"rho = {r:g}" for r in RADII]),
             _row(["---"] * (len(RADII) + 2))]
    for d in DEPTHS:
        p = g[d, RADII[0]][1]
        lines.append(_row([f"{d:g}", f"{math.degrees(p.alpha):.1f}"]
                          + [f"{math.degrees(g[d, r][0].contact_angle):.1f}" for r in RADII]))
    return lines


def fit_table(g) -> list[str]:
    x = np.asarray(RADII)
    lines = [_row(["delta / l_curv", "a1 (fit)", "a2 (fit)", "a1 derived",
                   "max abs residual"]), _row(["---"] * 5)]
    for d in DEPTHS:
        y = np.array([g[d, r][0].force / g[d, r][1].force - 1 for r in RADII])
        A = np.stack([x, x * x], axis=1)
        (a1, a2), *_ = np.linalg.lstsq(A, y, rcond=None)
        p = g[d, RADII[0]][1]
        a1_der = _point_slope(d) * (1 / math.cos(p.alpha) - 1) / p.force
        resid = float(np.max(np.abs(A @ [a1, a2] - y)))
        lines.append(_row([f"{d:g}", f"{a1:.3f}", f"{a2:.3f}", f"{a1_der:.3f}",
                           f"{resid:.1e}"]))
    return lines


def small_slope_lines() -> list[str]:
    c3 = th.AIRY_C3
    lines = [_row(["delta / l_curv", "rho / l_curv", "F/F_point - 1", "series",
                   "relative gap"]), _row(["---"] * 5)]
    for d in (0.003, 0.03):
        p = th.solve_profile(d)
        for rho in (0.2, 1.0):
            y = rho * d
            got = th.solve_profile_sphere(d, rho).force / p.force - 1
            ser = c3**2 / 2 * y + c3**4 / 2 * y * y
            lines.append(_row([f"{d:g}", f"{rho:g}", f"{got:.6e}", f"{ser:.6e}",
                               f"{got / ser - 1:.1e}"]))
    return lines


def branch_lines(radii=(1e-3, 0.016, 0.05, 0.17, 0.33, 0.5, 0.7, 1.0)) -> list[str]:
    lines = [_row(["rho / l_curv", "deepest delta solved", "F there", "beta (deg)",
                   "neck radius / rho"]), _row(["---"] * 5)]
    for rho in radii:
        res = []
        for d in np.arange(0.25, 12.01, 0.125):
            try:
                res += th._sphere_branch([float(d)], rho, prev=res[-2:])
            except RuntimeError:
                break
        p = res[-1]
        neck = float(np.min(p.r[33:]))
        lines.append(_row([f"{rho:g}", f"{p.delta:g}", f"{p.force:.4f}",
                           f"{math.degrees(p.contact_angle):.1f}", f"{neck / rho:.3f}"]))
    return lines


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--branch", action="store_true",
                    help="also follow each branch in depth to its end (slow)")
    a = ap.parse_args(argv)
    g = grid()
    out = ["F_probe / F_point (geometric model, same depth of the probe's lowest point):", ""]
    out += ratio_table(g)
    out += ["", "Contact angle beta (deg; > 90: the sheet wraps past the sphere's equator):", ""]
    out += angle_table(g)
    out += ["", "Quadratic fit F/F_point - 1 = a1 x + a2 x^2, x = rho / l_curv, over the five "
            "radii; a1 derived = F_point'(delta) (sec(alpha) - 1) / F_point:", ""]
    out += fit_table(g)
    out += ["", "Small slopes: F/F_point - 1 against (c3^2/2) y + (c3^4/2) y^2, "
            "y = rho delta / l_curv^2:", ""]
    out += small_slope_lines()
    if a.branch:
        out += ["", "End of the solution branch (continuation in steps of 0.125 l_curv):", ""]
        out += branch_lines()
    print("\n".join(out))


if __name__ == "__main__":
    main()
