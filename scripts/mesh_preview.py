"""Preview of the graded periodic mesh (:func:`mdfilm.meshing.graded_periodic_mesh`).

Builds the reference case of the graded-mesh issue (lengths in the capillary length l_c): a
film of radius R = 16 in the periodic box [-40, 40)^2 (L/R = 5), 0.02 under the probe growing
by 1.15 per element, 0.25 in the film, 0.5 in the bath; prints the node count, build time and
quality figures, and saves a PNG with three views: the whole box, the film edge, the probe core.
Sheet triangles (all three nodes at r <= R) are drawn blue, liquid ones grey.

    .venv/bin/python scripts/mesh_preview.py [--out docs/mesh_graded_preview.png]
        [--half-width 40] [--radius 16] [--min-spacing 0.02] [--film-spacing 0.25]
        [--spacing 0.5] [--growth 1.15] [--edge-band R_IN R_OUT] [--edge-spacing H]
"""
from __future__ import annotations

import argparse
import io
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from PIL import Image  # noqa: E402  (matplotlib's own dependency)

from mdfilm.meshing import graded_periodic_mesh, mesh_quality, sheet_mask  # noqa: E402


def _draw(ax, xy, tri, box, is_sheet_tri, window, lw):
    # triangles that cross the periodic border are drawn at their minimum-image place: shift
    # the 2nd and 3rd corners next to the 1st
    p = xy[tri]
    d = p - p[:, :1]
    p = p[:, :1] + d - box * np.rint(d / box)
    x0, x1, y0, y1 = window
    inside = ((p[..., 0].max(1) >= x0) & (p[..., 0].min(1) <= x1)
              & (p[..., 1].max(1) >= y0) & (p[..., 1].min(1) <= y1))
    for mask, colour in ((inside & ~is_sheet_tri, "0.35"), (inside & is_sheet_tri, "tab:blue")):
        q = p[mask]
        segs = np.concatenate([q[:, [0, 1]], q[:, [1, 2]], q[:, [2, 0]]])
        ax.add_collection(LineCollection(segs, colors=colour, linewidths=lw))
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/mesh_graded_preview.png")
    ap.add_argument("--half-width", type=float, default=40.0)
    ap.add_argument("--radius", type=float, default=16.0)
    ap.add_argument("--min-spacing", type=float, default=0.02)
    ap.add_argument("--film-spacing", type=float, default=0.25)
    ap.add_argument("--spacing", type=float, default=0.5)
    ap.add_argument("--growth", type=float, default=1.15)
    ap.add_argument("--edge-band", type=float, nargs=2, default=None)
    ap.add_argument("--edge-spacing", type=float, default=None)
    a = ap.parse_args(argv)

    t0 = time.perf_counter()
    mesh = graded_periodic_mesh(a.half_width, a.radius, a.min_spacing, a.spacing,
                                growth=a.growth, film_spacing=a.film_spacing,
                                edge_band=a.edge_band, edge_spacing=a.edge_spacing)
    build = time.perf_counter() - t0
    xy, tri, box = mesh
    q = mesh_quality(xy, tri, box)
    print(f"build {build:.2f} s")
    for k, v in q.items():
        print(f"  {k:22s} {v}")

    sheet_tri = sheet_mask(xy, a.radius)[tri].all(axis=1)
    R, hw = a.radius, a.half_width
    fig, axes = plt.subplots(1, 3, figsize=(18, 6.4))
    views = [
        ("whole box", (-hw, hw, -hw, hw), 0.08),
        ("film edge", (R - 2.5, R + 2.5, -2.5, 2.5), 0.4),
        ("probe core", (-0.6, 0.6, -0.6, 0.6), 0.4),
    ]
    for ax, (title, window, lw) in zip(axes, views):
        _draw(ax, xy, tri, box, sheet_tri, window, lw)
        ax.set_title(title)
    axes[0].add_patch(plt.Rectangle((R - 2.5, -2.5), 5, 5, fill=False, color="r", lw=1.5))
    fig.suptitle(f"graded periodic mesh: R = {R:g}, L = {2 * hw:g}, h = {a.min_spacing:g} -> "
                 f"{a.film_spacing:g} (film) / {a.spacing:g} (bath), growth {a.growth:g}; "
                 f"{q['n_nodes']} nodes, min angle {q['min_angle_deg']:.1f} deg, "
                 f"built in {build:.1f} s")
    fig.tight_layout()
    # the whole-box view is ~1e5 hairlines: a 128-colour palette keeps the PNG small
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    Image.open(buf).convert("RGB").quantize(colors=128).save(a.out, optimize=True)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
