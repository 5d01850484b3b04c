"""Split the area liquid's edge tension in a run's frames into its parts (read-only on the run).

The force budget's edge tension (:func:`mdfilm.analysis.budget.edge_pull`) is
``T = |(t_rho, t_z)| / (2 pi W)``: the liquid terms' total force on the sheet, radial and
vertical, per unit length of the circle of the edge ring's mean radius ``W``. For a run with
``liquid.model = "area"`` this script recomputes it per frame from the positions, with the
area liquid split into

* ``area``: ``gamma x`` the true area of every triangle with a liquid vertex (``w = 1``, no
  edge term, kappa = 0): an exact liquid, whose pull is gamma per unit length of the liquid's
  actual boundary;
* ``edge``: the mixed triangles' ``-(sqrt3/12) |r_01|^2`` (the springs-matched weighting);
* ``reg``: the shape regulariser (kappa of the run);

and reports ``T/gamma`` of each part and of the sum, with ``L/(2 pi W)``: the liquid boundary's
3-D length (the mixed triangles' sheet edges) over the circle's, ``planar/(2 pi W)``: what an
exact liquid lying flat would pull that boundary's horizontal projection with (the ragged,
crumpled edge's effect alone), and the frames' ``x = 1 - W/R``. Reduced units (a, gamma).

Usage: ``NUMBA_NUM_THREADS=1 python scripts/edge_tension_split.py RUN_DIR [--frames -3 -2 -1]``
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from mdfilm.analysis.budget import _rho, edge_pull
from mdfilm.analysis.reader import RunDir
from mdfilm.forces import AreaLiquid


def _forces(term, pos, box):
    fbuf, ebuf = np.zeros((1, len(pos), 3)), np.zeros(1)
    term.compute(pos, box, fbuf, ebuf)
    return fbuf[0]


def split_frame(lat, kappa, pos, box) -> dict:
    """The parts of the edge tension at reduced positions ``pos`` (N, 3)."""
    tris, w, beta = AreaLiquid.triangle_weights(lat)
    zero = np.zeros(len(tris))
    parts = {"area": AreaLiquid(tris, np.ones(len(tris)), zero, 0.0),
             "edge": AreaLiquid(tris, zero, beta, 0.0),
             "reg": AreaLiquid(tris, zero, zero, kappa)}
    sheet = np.asarray(lat.is_sheet, bool)
    rho, e_rho = _rho(pos, box)
    W = float(rho[lat.edge_ring].mean())
    out = {"W": W}
    total = np.zeros_like(pos)
    for name, term in parts.items():
        f = _forces(term, pos, box)
        total += f
        e = edge_pull(f, e_rho, sheet, W)
        out[name] = {"T": e["tension"], "t_rho": e["t_rho"] / (2 * np.pi * W),
                     "t_z": e["t_z"] / (2 * np.pi * W)}
    out["T"] = edge_pull(total, e_rho, sheet, W)["tension"]
    two = beta != 0  # the mixed triangles: their edge 0-1 is the liquid's boundary
    r01 = pos[tris[two, 1]] - pos[tris[two, 0]]
    r01[:, :2] -= box * np.round(r01[:, :2] / box)
    out["L_over_2piW"] = float(np.linalg.norm(r01, axis=1).sum() / (2 * np.pi * W))
    out["planar_over_2piW"] = _planar_pull(pos, box, tris[two]) / (2 * np.pi * W)
    return out


def _planar_pull(pos, box, edge_tris, sub=16) -> float:
    """What an exact flat liquid would pull the boundary's xy projection with (gamma = 1):
    the radial sum of a unit line tension normal to a closed plane curve is
    ``|sum over its segments of the integral of rho dtheta|`` (divergence theorem:
    ``div e_rho = 1/rho``), which is ``2 pi W`` for a circle of radius W. Segments are the
    mixed triangles' sheet edges 0-1, each split into ``sub`` pieces."""
    p0 = pos[edge_tris[:, 0], :2].copy()
    d = pos[edge_tris[:, 1], :2] - p0
    d -= box * np.round(d / box)
    p0 -= box * np.round(p0 / box)  # the axis is at the origin
    t = np.linspace(0.0, 1.0, sub + 1)
    pts = p0[:, None, :] + t[None, :, None] * d[:, None, :]  # (ne, sub + 1, 2)
    th = np.unwrap(np.arctan2(pts[..., 1], pts[..., 0]), axis=1)
    rho = np.hypot(pts[..., 0], pts[..., 1])
    return float(abs(np.sum(0.5 * (rho[:, 1:] + rho[:, :-1]) * np.diff(th, axis=1))))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--frames", type=int, nargs="+", default=None)
    a = ap.parse_args(argv)
    run = RunDir(a.run)
    scene = run.scene
    lat, a_len = scene.lattice, scene.units.length
    kappa = scene.config.liquid.area_regularization
    box = np.asarray(lat.box, float)
    sheet = np.asarray(lat.is_sheet, bool)
    R = float(np.sqrt(sheet.sum() * lat.area_per_particle / np.pi))
    frames = range(run.n_frames) if a.frames is None else a.frames
    for i in frames:
        fr = run.frame(i)
        res = split_frame(lat, kappa, np.asarray(fr.position, float) / a_len, box)
        res.update({"frame": fr.index, "depth_m": fr.depth, "x": 1 - res["W"] / R})
        print(json.dumps(res), flush=True)


if __name__ == "__main__":
    main()
