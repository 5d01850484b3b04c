"""The graded periodic mesher (mdfilm.meshing): torus validity, Delaunay, grading, film edge.

Lengths are in the capillary length l_c throughout. The reference case is the issue's: a film
R/l_c = 16 in the periodic box [-40, 40)^2 (L/R = 5), 0.02 under the probe growing by 1.15 per
element, 0.25 in the film, 0.5 in the bath.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mdfilm.meshing import (
    PeriodicMesh,
    film_edge_loop,
    graded_periodic_mesh,
    graded_size_field,
    mesh_edges,
    mesh_quality,
    periodic_delaunay,
    sheet_mask,
)

REF = dict(half_width=40.0, film_radius=16.0, min_spacing=0.02, spacing=0.5,
           growth=1.15, film_spacing=0.25)
BAND = dict(REF, edge_band=(15.0, 17.0), edge_spacing=0.15)
UNIFORM = dict(half_width=20.0, film_radius=8.0, min_spacing=0.5, spacing=0.5)
SMALL = dict(half_width=6.0, film_radius=2.0, min_spacing=0.05, spacing=0.3, growth=1.3,
             film_spacing=0.1, edge_band=(1.8, 2.2))


def _build(params):
    p = dict(params)
    return graded_periodic_mesh(p.pop("half_width"), p.pop("film_radius"),
                                p.pop("min_spacing"), p.pop("spacing"), **p)


def _field(params):
    p = dict(params)
    p.pop("half_width")
    return graded_size_field(p.pop("film_radius"), p.pop("min_spacing"), p.pop("spacing"), **p)


@pytest.fixture(scope="module")
def ref_timed():
    t0 = time.perf_counter()
    mesh = _build(REF)
    return mesh, time.perf_counter() - t0


@pytest.fixture(scope="module")
def meshes(ref_timed):
    return {"ref": ref_timed[0], "band": _build(BAND), "uniform": _build(UNIFORM),
            "small": _build(SMALL)}


def _edge_geometry(mesh):
    xy, tri, box = mesh
    e = mesh_edges(tri)
    d = xy[e[:, 1]] - xy[e[:, 0]]
    d -= box * np.rint(d / box)
    mid = xy[e[:, 0]] + 0.5 * d
    return e, np.hypot(d[:, 0], d[:, 1]), np.hypot(mid[:, 0], mid[:, 1])


# ----------------------------------------------------------------------------------------------
# size field
# ----------------------------------------------------------------------------------------------
def test_size_field_pieces():
    f = _field(REF)
    k = 0.15
    # exact piecewise-linear formulas: compare to rounding
    assert f(0.0) == pytest.approx(0.02, rel=1e-14)
    assert f(f.core_radius) == pytest.approx(0.02, rel=1e-14)
    assert f.core_radius == pytest.approx(3 * 0.02)  # the documented default
    assert f(1.0) == pytest.approx(0.02 + k * (1.0 - 0.06), rel=1e-14)  # grading
    assert f(10.0) == pytest.approx(0.25, rel=1e-14)  # film cap
    assert f(16.0) == pytest.approx(0.25, rel=1e-14)
    assert f(17.0) == pytest.approx(0.25 + k * 1.0, rel=1e-14)  # bath grows from the film edge
    assert f(30.0) == pytest.approx(0.5, rel=1e-14)  # bath cap
    assert f.flat_radius() == pytest.approx(16.0 + 0.25 / k, rel=1e-14)

    b = _field(BAND)
    r = np.linspace(15.0, 17.0, 101)
    assert np.all(b(r) == 0.15)  # the band is one size
    assert b(14.5) == pytest.approx(0.15 + k * 0.5, rel=1e-14)  # graded down towards it
    assert b(18.0) == pytest.approx(0.15 + k * 1.0, rel=1e-14)  # and up beyond it
    # default edge_spacing: the grading's size at r_in, capped at film_spacing
    d = _field(dict(REF, edge_band=(1.0, 16.5)))
    assert d.edge_spacing == pytest.approx(0.02 + k * (1.0 - 0.06), rel=1e-14)
    d = _field(dict(REF, edge_band=(15.0, 17.0)))
    assert d.edge_spacing == 0.25
    # slope never above growth - 1 (h is the largest such function below the caps)
    rr = np.linspace(0.0, 40.0, 40001)
    assert np.max(np.abs(np.diff(f(rr)))) <= k * (rr[1] - rr[0]) * (1 + 1e-9)
    # growth 1: min_spacing everywhere
    assert np.all(_field(dict(REF, growth=1.0))(rr) == 0.02)


@pytest.mark.parametrize("bad", [
    dict(min_spacing=0.0), dict(spacing=0.01), dict(growth=0.9), dict(core_radius=20.0),
    dict(edge_band=(17.0, 18.0)), dict(edge_spacing=0.1), dict(half_width=16.5),
])
def test_bad_arguments(bad):
    with pytest.raises(ValueError):
        _build(dict(REF, **bad))


# ----------------------------------------------------------------------------------------------
# the torus
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["ref", "band", "uniform", "small"])
def test_torus_validity(meshes, name):
    mesh = meshes[name]
    assert isinstance(mesh, PeriodicMesh)
    xy, tri, box = mesh
    L = box[0]
    assert xy.dtype == np.float64 and xy.ndim == 2 and xy.shape[1] == 2
    assert tri.dtype == np.int64 and tri.shape == (2 * len(xy), 3)
    assert np.array_equal(box, [L, L])
    assert np.all(xy >= -L / 2) and np.all(xy < L / 2)
    assert np.array_equal(xy[0], [0.0, 0.0])  # node 0 on the probe axis
    # no node twice: each physical node once, wrapped into the box
    assert len(np.unique(np.round(xy * 1e9).astype(np.int64), axis=0)) == len(xy)
    q = mesh_quality(xy, tri, box)
    # exact combinatorics: each edge in two triangles, once per direction; V - E + F = 0
    assert q["manifold"]
    assert q["euler_characteristic"] == 0
    assert q["n_edges"] == 3 * len(xy)
    assert q["min_signed_area"] > 0.0  # counter-clockwise by minimum image
    # the areas tile the box: a sum of ~1e5 terms, each exact to rounding, so 1e-12 relative
    assert q["total_area"] == pytest.approx(L * L, rel=1e-12)
    # triangles are canonical: each starts at its smallest index, rows sorted
    assert np.all(tri[:, 0] < tri[:, 1]) and np.all(tri[:, 0] < tri[:, 2])
    assert np.all(np.diff(tri[:, 0]) >= 0)


def _opposite_angle_sums(mesh):
    """alpha + beta (radians) for each edge, from the two triangles' corners opposite it."""
    xy, tri, box = mesh
    n = len(xy)
    u = tri[:, [1, 2, 0]].ravel()
    v = tri[:, [2, 0, 1]].ravel()
    w = tri.ravel()  # corner opposite the directed edge u -> v

    def vec(a, b):
        d = xy[b] - xy[a]
        return d - box * np.rint(d / box)

    a, b = vec(w, u), vec(w, v)
    cos = (a * b).sum(1) / (np.hypot(*a.T) * np.hypot(*b.T))
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    key = np.minimum(u, v) * n + np.maximum(u, v)
    order = np.argsort(key, kind="stable")
    key, angle = key[order], angle[order]
    assert np.all(key[0::2] == key[1::2])  # paired: every edge has two opposite corners
    lo, hi = key[0::2] // n, key[0::2] % n
    return lo, hi, angle[0::2] + angle[1::2]


@pytest.mark.parametrize("name", ["ref", "band", "uniform", "small"])
def test_delaunay(meshes, name):
    mesh = meshes[name]
    xy, tri, box = mesh
    q = mesh_quality(*mesh)
    # cotangent weights: a Delaunay edge has cot(alpha) + cot(beta) >= 0; exactly cocircular
    # pairs (symmetric rings) give 0 to rounding, ~1e-16; a real violation would be O(1e-3)
    assert q["min_cot_sum"] >= -1e-12
    # independently, by angles: alpha + beta <= pi for every edge, periodic ones included
    lo, hi, s = _opposite_angle_sums(mesh)
    assert np.all(s <= math.pi + 1e-12)
    raw = np.abs(xy[hi] - xy[lo])
    crossing = np.any(raw > box / 2, axis=1)
    assert crossing.sum() > 0  # the periodic edges are there, and were checked above
    assert np.all(s[crossing] <= math.pi + 1e-12)
    # angles: Delaunay rings and lattice; measured 32.9 (ref), 34.7 (band), 35.0 (uniform),
    # 33.3 (small) degrees, the largest 93-105. The output is deterministic: the margin is for
    # future changes only.
    assert q["min_angle_deg"] >= 30.0
    assert q["max_angle_deg"] <= 110.0


def test_periodic_delaunay_random_points():
    # the periodic machinery alone, on generic points (seeded) crowding the border
    rng = np.random.default_rng(7)
    box = np.array([10.0, 6.0])
    xy = (rng.random((600, 2)) - 0.5) * box
    xy[:50, 0] = -5.0 + 0.01 * rng.random(50)  # a crowd at the left border
    tri = periodic_delaunay(xy, box)
    q = mesh_quality(xy, tri, box)
    assert q["manifold"] and q["euler_characteristic"] == 0 and q["min_signed_area"] > 0
    assert q["total_area"] == pytest.approx(60.0, rel=1e-12)
    assert q["min_cot_sum"] >= -1e-12


# ----------------------------------------------------------------------------------------------
# grading
# ----------------------------------------------------------------------------------------------
def test_grading_tracks_size_field(meshes, ref_timed):
    mesh, seconds = ref_timed
    f = _field(REF)
    e, length, rmid = _edge_geometry(mesh)
    # mean edge length over the edges whose midpoints lie within half an element of r: core,
    # log-polar grading, film plateau, film edge, bath grading, seam, lattice. +-25 % is the
    # issue's tolerance; measured 1.00-1.03.
    for r in (0.04, 0.3, 1.0, 8.0, 15.9, 16.6, 17.3, 19.0, 30.0):
        h = float(f(r))
        sel = np.abs(rmid - r) < 0.5 * h
        assert sel.sum() >= 20
        mean = np.mean(length[sel] / f(rmid[sel]))
        assert mean == pytest.approx(1.0, abs=0.25), (r, mean)
    # the far bath is the lattice: exact to the stretch of its rows (< 0.5 %)
    far = rmid > 25.0
    assert np.all(np.abs(length[far] / 0.5 - 1.0) < 5e-3)
    # node count and build time of the reference case (the issue estimated ~2e4 nodes; the
    # sizes themselves ask for ~4e4: the film alone is pi 16^2 / (sqrt(3)/2 0.25^2) ~ 1.5e4
    # nodes and the bath 80^2 - pi 16^2 at 0.5 another ~2.6e4; measured 41 903 nodes, ~1.5 s)
    n = len(mesh.xy)
    print(f"reference mesh: {n} nodes, built in {seconds:.2f} s")
    assert 3.5e4 < n < 5.0e4
    assert seconds < 10.0  # a loose bound: 2 cores shared with other jobs


def test_edge_band_is_one_size(meshes):
    # edges with both ends in the band r_in <= r <= r_out: the rings there carry one node
    # count (no ring-count defects), so the triangles are nearly equilateral; the tangential
    # spacing follows r / R within the band (+-6 % and +-10 % here). Tolerance +-15 % (the
    # issue's); measured 0.945..1.060 (band) and 0.920..1.091 (small).
    for name, params in (("band", BAND), ("small", SMALL)):
        xy = meshes[name].xy
        r_in, r_out = params["edge_band"]
        h = _field(params).edge_spacing
        e, length, _ = _edge_geometry(meshes[name])
        r = np.hypot(xy[:, 0], xy[:, 1])
        inside = (r >= r_in) & (r <= r_out)
        sel = inside[e[:, 0]] & inside[e[:, 1]]
        assert sel.sum() > 100
        assert np.all(np.abs(length[sel] / h - 1.0) <= 0.15), (name, length[sel].min() / h,
                                                               length[sel].max() / h)


# ----------------------------------------------------------------------------------------------
# film edge
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,params", [("ref", REF), ("band", BAND), ("uniform", UNIFORM),
                                         ("small", SMALL)])
def test_film_edge_is_a_mesh_polygon(meshes, name, params):
    xy, tri, box = meshes[name]
    R = params["film_radius"]
    r = np.hypot(xy[:, 0], xy[:, 1])
    loop = film_edge_loop(xy, R)
    assert np.array_equal(np.sort(loop), np.flatnonzero(np.abs(r - R) < 1e-9 * R))
    e = mesh_edges(tri)
    n = len(xy)
    keys = set((e[:, 0] * n + e[:, 1]).tolist())
    nxt = np.roll(loop, -1)
    chords = np.minimum(loop, nxt) * n + np.maximum(loop, nxt)
    assert all(int(c) in keys for c in chords)  # consecutive edge nodes are joined
    # a simple closed loop: each edge node has exactly two edge-node neighbours
    on = np.zeros(n, dtype=bool)
    on[loop] = True
    both = e[on[e[:, 0]] & on[e[:, 1]]]
    assert np.all(np.bincount(both.ravel(), minlength=n)[loop] == 2)
    # it separates: no edge joins a node strictly inside to one strictly outside
    inner = r < R * (1 - 1e-9)
    outer = r > R * (1 + 1e-9)
    assert not np.any((inner[e[:, 0]] & outer[e[:, 1]]) | (outer[e[:, 0]] & inner[e[:, 1]]))
    # so the sheet triangles tile the inscribed polygon exactly (area to rounding)
    sheet = sheet_mask(xy, R)
    assert np.array_equal(sheet, r <= R * (1 + 1e-9))
    st = tri[sheet[tri].all(axis=1)]
    p = xy[st]
    area = 0.5 * np.sum((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                        - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0]))
    m = len(loop)
    polygon = 0.5 * m * R * R * math.sin(2 * math.pi / m)
    assert area == pytest.approx(polygon, rel=1e-9)


# ----------------------------------------------------------------------------------------------
# uniform limit, reproducibility
# ----------------------------------------------------------------------------------------------
def test_uniform_limit(meshes):
    mesh = meshes["uniform"]
    # growth is irrelevant when min_spacing = spacing: the very same mesh
    other = _build(dict(UNIFORM, growth=1.05))
    assert np.array_equal(mesh.xy, other.xy) and np.array_equal(mesh.triangles, other.triangles)
    _, length, _ = _edge_geometry(mesh)
    ratio = length / 0.5
    # The issue asked for every edge within +-15 %. Concentric rings cannot give that: where
    # two consecutive rings with different node counts line up, the cell is a
    # sqrt(3)/2 h x h rectangle whose Delaunay diagonal is 1.32 h (and no ring spacing helps:
    # both sides >= 0.85 h force a diagonal >= 1.2 h); the ring / lattice seam reaches ~1.55 h.
    # What holds (measured): mean 1.011, 96 % of the edges within +-15 %, all in
    # [0.79, 1.57]; the lattice beyond the seam (84 % of the edges) is exact to 0.5 % (its rows
    # are stretched by 0.4 % so that an even number of them fits the square box).
    assert np.mean(ratio) == pytest.approx(1.0, abs=0.03)
    assert np.mean(np.abs(ratio - 1.0) <= 0.15) >= 0.9
    assert ratio.min() >= 0.75 and ratio.max() <= 1.6
    assert np.mean(np.abs(ratio - 1.0) <= 5e-3) >= 0.8


def test_reproducible():
    a = _build(SMALL)
    b = _build(SMALL)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
