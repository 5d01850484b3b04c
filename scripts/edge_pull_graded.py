"""The liquid's pull on a retracted film edge on graded meshes (docs/VALIDATION.md, "Edge pull on
graded meshes"; issue 24, must-show 3), from :func:`mdfilm.analysis.model_limits.edge_pull`.

    python scripts/edge_pull_graded.py      # ~1-2 min on one core

The film is a rigid disc of radius R = 10 a shrunk to W = (1 - x) R; the liquid relaxes in the
plane. Meshes: :func:`mdfilm.meshing.graded_periodic_mesh` with the sizes of
``tests/test_edge_pull_graded.py`` (0.3 a in the edge band R - 2 < r < R + 1, 0.5 a in the
film, 1.0 a in the bath, growth 1.2). Prints Markdown:

* per L/R and x: the cotangent springs' pull over 2 pi gamma R [1 + x + 2x/((L/R)^2 - 1)] on a
  pinned ring (liquid held at r >= L, L the held polygon's equal-area radius, one mesh in the
  box [-52, 52)^2) and in a periodic box whose equal-area radius is L (one mesh per L/R;
  "refused" where the mesher cannot fit the edge band in the box), the same pinned pull with
  the chords' share 2 C (1 - x) / R removed, and the area liquid's pull over 2 pi gamma W on
  the pinned ring with kappa = 0.01 (the default) and kappa = 0;
* the mesh-convergence pair of the tests (box [-16, 16)^2, sizes halved).
"""
from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # a shared machine: one core

import math  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from mdfilm.analysis.model_limits import (edge_pull, edge_pull_annulus,  # noqa: E402
                                          perimeter_chord_share)
from mdfilm.mesh import Mesh, graded_disc_mesh  # noqa: E402

R = 10.0
SIZES = dict(min_spacing=0.3, film_spacing=0.5, spacing=1.0, edge_spacing=0.3)
GROWTH = 1.2
BAND = (R - 2.0, R + 1.0)
RIMS = (1.3, 1.5, 2.0, 3.0, 5.0)
XS = (0.05, 0.1, 0.2)
WIDE = 52.0  # half-width of the pinned-ring mesh's box: room for a rim at 5 R
PAIR = 16.0  # half-width of the convergence pair's box


def graded(half_width: float, refine: float = 1.0) -> Mesh:
    """The issue's graded mesh; ``refine`` scales every size and the grading slope."""
    return graded_disc_mesh(half_width, R, SIZES, growth=GROWTH, edge_band=BAND, refine=refine)


def chord_term(mesh: Mesh) -> float:
    """The liquid-side shares the springs leave out (:func:`perimeter_chord_share`)."""
    return perimeter_chord_share(mesh)


def over_formula(p) -> np.ndarray:
    return p.pull / edge_pull_annulus(p.retraction, p.radius, p.bath_radius)


def _row(cells) -> str:
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    t_all = time.perf_counter()
    t0 = time.perf_counter()
    wide = graded(WIDE)
    t_mesh = time.perf_counter() - t0
    C = chord_term(wide)
    print(f"pinned-ring mesh: box [-{WIDE:g}, {WIDE:g})^2, {wide.n} nodes "
          f"({int((~wide.is_sheet).sum())} liquid), built in {t_mesh:.1f} s; "
          f"chords' share C/(pi R^2) = {C / (math.pi * wide.film_radius ** 2):.4f} "
          f"(h/(2 sqrt3 R) = {SIZES['edge_spacing'] / (2 * math.sqrt(3) * R):.4f})\n")
    rows = []
    for rho in RIMS:
        t0 = time.perf_counter()
        pin = edge_pull(wide, XS, rim=rho * R)
        t_pin = time.perf_counter() - t0
        chords = 2.0 * C * (1.0 - pin.retraction) / pin.radius
        corrected = (pin.pull - chords) / edge_pull_annulus(pin.retraction, pin.radius,
                                                            pin.bath_radius)
        hw = rho * R * math.sqrt(math.pi) / 2.0  # box area = pi (rho R)^2
        try:
            t0 = time.perf_counter()
            box_mesh = graded(hw)
            per = over_formula(edge_pull(box_mesh, XS))
            per_note = f"{box_mesh.n} nodes, {time.perf_counter() - t0:.1f} s"
        except ValueError as err:  # the mesher refuses a box this small
            per = [None] * len(XS)
            per_note = f"refused: {err}"
        t0 = time.perf_counter()
        area = edge_pull(wide, XS, liquid="area", regularization=0.01, rim=rho * R)
        t_area = time.perf_counter() - t0
        area0 = edge_pull(wide, XS, liquid="area", regularization=0.0, rim=rho * R)
        print(f"L/R = {rho:g}: held ring at L_eff = {pin.bath_radius:.3f} "
              f"(springs {t_pin:.2f} s, area kappa = 0.01 {t_area:.1f} s); periodic box "
              f"half-width {hw:.3f}: {per_note}")
        for j, x in enumerate(XS):
            rows.append(_row([f"{rho:g}", f"{pin.bath_radius / pin.radius:.3f}", f"{x:g}",
                              f"{over_formula(pin)[j]:.4f}", f"{corrected[j]:.4f}",
                              "refused" if per[j] is None else f"{per[j]:.4f}",
                              f"{area.over_liquid[j]:.4f}", f"{area0.over_liquid[j]:.4f}"]))
    print()
    print(_row(["L/R (rim)", "L_eff/R (held ring)", "x", "springs, pinned / formula",
                "pinned, chords' share removed", "springs, periodic / formula",
                "area κ=0.01, pinned / 2πγW", "area κ=0 / 2πγW"]))
    print(_row(["---"] * 8))
    print("\n".join(rows))

    print("\nConvergence (box [-16, 16)^2, sizes and grading slope halved):\n")
    print(_row(["mesh", "nodes (liquid)", "C/(πR²)", "pinned 1.3 R: L_eff/R"]
               + [f"pinned / formula, x = {x:g}" for x in XS]
               + [f"periodic pull, x = {x:g}" for x in XS]))
    print(_row(["---"] * (4 + 2 * len(XS))))
    times = []
    for name, f in (("issue's sizes", 1.0), ("halved", 0.5)):
        t0 = time.perf_counter()
        m = graded(PAIR, f)
        pin, per = edge_pull(m, XS, rim=1.3 * R), edge_pull(m, XS)
        times.append(f"{name} {time.perf_counter() - t0:.1f} s")
        print(_row([name, f"{m.n} ({int((~m.is_sheet).sum())})",
                    f"{chord_term(m) / (math.pi * pin.radius ** 2):.4f}",
                    f"{pin.bath_radius / pin.radius:.3f}"]
                   + [f"{v:.4f}" for v in over_formula(pin)] + [f"{v:.3f}" for v in per.pull]))
    print(f"\nmesh and both pulls: {', '.join(times)}")
    up = os.popen("uptime").read().strip()
    print(f"total {time.perf_counter() - t_all:.0f} s; uptime: {up}")


if __name__ == "__main__":
    main()
