"""Graded periodic triangulations of the indentation domain (pure geometry).

The uniform lattice of :mod:`mdfilm.lattice` spends as many nodes far out in the bath as under the
probe. :func:`graded_periodic_mesh` builds instead a triangulation whose element size (edge
length) ``h(r)`` grows with the distance ``r`` from the probe axis (x = y = 0), stays constant
through the annulus where the sheet's edge retracts, and is uniform again far out in the bath.
It is pure geometry: NumPy arrays in, NumPy arrays out, lengths in whatever unit the caller uses
(one unit for every length argument).

Domain and conventions
----------------------
* The box is the periodic square ``[-L/2, L/2)^2`` with ``L = 2 half_width`` (periodic in x and
  y, like the lattice; z is free), so minimum-image kernels apply as on the lattice.
* The triangulation is one of the **torus**: every physical node appears once, with coordinates
  in ``[-L/2, L/2)``; a triangle that crosses the border references the nodes where they are
  stored and gets its geometry by minimum image. Every edge is shared by exactly two triangles,
  ``V - E + F = 0``, and the triangles' areas (minimum image) add up to ``L^2``.
* Triangles are listed counter-clockwise seen from +z (positive signed area by minimum image),
  each starting at its smallest node index, rows sorted: the output is canonical.
* The triangulation is **Delaunay on the torus** (empty circumcircles among all periodic images),
  so every edge has ``cot(alpha) + cot(beta) >= 0`` (to rounding): the liquid's cotangent
  springs are never negative.
* Node 0 is at the origin (the indenter's axis passes through a node, as on the lattice).
* The film edge ``r = R`` is a mesh curve: a ring of nodes lies exactly on the circle and the
  chords between consecutive ones are mesh edges, so ``r <= R (1 + 1e-9)`` (see
  :func:`sheet_mask`) splits the nodes cleanly and the sheet's boundary is a polygon of mesh
  edges (:func:`film_edge_loop` lists it in order).

Size field
----------
:func:`graded_size_field` returns ``h(r)``: ``min_spacing`` up to ``core_radius``, then growing
linearly with slope ``growth - 1`` (``h(r) = min_spacing + (growth-1) (r - core_radius)``: the
size grows by the factor ``growth`` over a distance of one element), capped at ``film_spacing``
inside the film and ``spacing`` in the bath. Inside the optional ``edge_band = (r_in, r_out)``
(around ``R``) the size is the constant ``edge_spacing``; around the band the size grades towards
it with the same slope (from both sides), and beyond it grows again towards ``spacing``. In
general ``h`` is the largest function with slope at most ``growth - 1`` lying below the
piecewise-constant caps (core / film / band / bath), with the band then set to ``edge_spacing``
exactly; an ``edge_spacing`` larger than the grading allows at ``r_in`` (only if given
explicitly) therefore makes a step at the band's edges.

Construction
------------
1. **Rings.** Concentric rings of nodes at radii ``r_k``, one radial step ``sqrt(3)/2 h(r)``
   apart (rows of equilateral triangles), placed by inverting ``s(r) = int dr / (sqrt(3)/2 h)``
   so that ``r = R`` is exactly a ring; ring ``k`` carries ``n_k = round(2 pi r_k / h(r_k))``
   nodes, each ring rotated by half a step against the previous one. Where ``h`` grows linearly,
   ``n_k`` is nearly constant (a log-polar grid of nearly equilateral triangles); inside the
   edge band ``n_k`` is held constant, so the band has no ring-count defects and its edges stay
   within about +-12 % of ``edge_spacing`` (the tangential spacing follows ``r``). A band wider
   than the radius ratio ``r_out / r_in = 1.25`` is split into the fewest groups of equal ratio,
   each with its own count, and the junctions between groups carry the usual defects.
   The rings stop a couple of elements after the size has reached ``spacing`` for good (the
   *seam* radius).
2. **Lattice.** Outside the seam: the periodic triangular lattice of :mod:`mdfilm.lattice` at
   spacing ``h(seam)`` (``= spacing`` unless the box is too small for the grading to finish),
   scaled to the square box (rows stretched by ``< 1 %`` so that an even number fits ``L``),
   with the nodes within ``0.7 h`` of the seam ring removed. The lattice makes the periodic
   border exact and free of degenerate (cocircular) configurations.
3. **Periodic Delaunay.** The nodes are triangulated on the torus by triangulating them together
   with copies of a border strip on each side (a 3x3 tiling of a margin; Shewchuk's Triangle,
   exact predicates), keeping each torus triangle once (the copy whose smallest-index node is
   the original one) and checking that every kept circumcircle lies within the tiled region
   (else the margin is doubled). This is a genuine Delaunay triangulation of the torus.
4. **Seam smoothing.** Three Laplacian sweeps (neighbours from a first periodic Delaunay) move
   the nodes within a couple of elements of the seam, never the film edge or the band; the
   final periodic Delaunay follows. The seam's smallest angle rises from about 28 to 33-35
   degrees and its longest edges from about 1.7 h to 1.4-1.55 h.

Edge lengths: where consecutive rings carry the same node count (the log-polar grading, the
band) the triangles are nearly equilateral; where the counts differ (constant-size stretches of
rings) the nodes of the two rings drift in and out of alignment, and where they line up the
cell is a ``sqrt(3)/2 h x h`` rectangle cut by a ``1.32 h`` diagonal: edges span about
``[0.87, 1.33] h`` there (no choice of ring spacing brings that spread inside +-15 %, since an
aligned cell with both sides >= 0.85 h has a diagonal >= 1.2 h). The lattice's edges are exact
up to the stretch of its rows (0.3 % in the reference case of the tests).

Randomness: none; the output depends only on the arguments.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

SQRT3_2 = math.sqrt(3.0) / 2.0

#: largest radius ratio over which the ring node count is held constant inside the edge band
#: (the tangential spacing then stays within sqrt(1.25) ~ +-12 % of edge_spacing)
_BAND_RATIO = 1.25
#: seam: lattice nodes closer than this many lattice spacings to the last ring are removed
_SEAM_GAP = 0.7
#: seam: the rings stop this many elements after the size has reached ``spacing`` for good
_SEAM_AFTER_FLAT = 2.0
#: seam smoothing: sweeps, relaxation factor, half-width of the smoothed zone (elements)
_SMOOTH_SWEEPS = 3
_SMOOTH_OMEGA = 0.8
_SMOOTH_HALF_WIDTH = 2.0
#: the rings end at least this many elements (plus the seam gap) inside the box border
_BORDER_RESERVE = 1.5
#: relative tolerance of the film-edge circle (nodes on it are sheet)
FILM_EDGE_RTOL = 1e-9


# ----------------------------------------------------------------------------------------------
# size field
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SizeField:
    """Target edge length ``h(r)`` as a function of the distance ``r`` from the origin.

    Call it on an array of radii. Built by :func:`graded_size_field` (which documents the
    fields and resolves the defaults); ``edge_band`` is ``None`` for no band (then
    ``edge_spacing`` is NaN).
    """

    film_radius: float
    min_spacing: float
    spacing: float
    growth: float
    core_radius: float
    film_spacing: float
    edge_band: tuple[float, float] | None
    edge_spacing: float

    def _caps(self):
        """(start, end, size) of the piecewise-constant caps: core, film, band, bath."""
        R = self.film_radius
        r_in, r_out = self.edge_band if self.edge_band is not None else (R, R)
        caps = [(0.0, self.core_radius, self.min_spacing),
                (self.core_radius, r_in, self.film_spacing),
                (r_out, math.inf, self.spacing)]
        if self.edge_band is not None:
            caps.append((r_in, r_out, self.edge_spacing))
        return caps

    def __call__(self, r) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        k = self.growth - 1.0
        h = np.full(r.shape, np.inf)
        for a, b, size in self._caps():
            dist = np.maximum(a - r, 0.0) + np.maximum(r - b, 0.0)
            h = np.minimum(h, size + k * dist)
        if self.edge_band is not None:
            r_in, r_out = self.edge_band
            h = np.where((r >= r_in) & (r <= r_out), self.edge_spacing, h)
        return h

    def flat_radius(self) -> float:
        """Radius beyond which ``h`` is constant (``spacing``; ``min_spacing`` if growth is 1)."""
        k = self.growth - 1.0
        if k == 0.0:
            # no growth: the size is the smallest cap everywhere, i.e. flat from the start
            return max(self.film_radius, self.edge_band[1] if self.edge_band else 0.0)
        r = 0.0
        for a, b, size in self._caps():
            if size < self.spacing:
                r = max(r, b + (self.spacing - size) / k)
        return max(r, self.film_radius)


def graded_size_field(film_radius, min_spacing, spacing, *, growth=1.2, edge_band=None,
                      edge_spacing=None, film_spacing=None, core_radius=None) -> SizeField:
    """The target edge length ``h(r)`` of :func:`graded_periodic_mesh` (same arguments).

    Parameters
    ----------
    film_radius : float
        ``R``, the film's radius.
    min_spacing : float
        Size at ``r <= core_radius`` (under the probe).
    spacing : float
        Size far out in the bath (the cap outside the film).
    growth : float
        ``>= 1``; the size grows linearly with slope ``growth - 1`` (by the factor ``growth``
        over one element). ``growth = 1`` gives ``min_spacing`` everywhere.
    edge_band : (r_in, r_out), optional
        Annulus ``core_radius <= r_in <= R <= r_out`` held at the constant ``edge_spacing``.
    edge_spacing : float, optional
        Size in the band; default the size the grading reaches at ``r_in``, capped at
        ``film_spacing``. Only with ``edge_band``.
    film_spacing : float, optional
        Cap inside the film; default ``spacing``.
    core_radius : float, optional
        Radius of the uniform core; default ``3 min_spacing``.
    """
    film_radius = float(film_radius)
    min_spacing = float(min_spacing)
    spacing = float(spacing)
    growth = float(growth)
    film_spacing = spacing if film_spacing is None else float(film_spacing)
    core_radius = 3.0 * min_spacing if core_radius is None else float(core_radius)
    if not (min_spacing > 0.0 and spacing >= min_spacing and film_spacing >= min_spacing):
        raise ValueError("need 0 < min_spacing <= film_spacing and min_spacing <= spacing, got "
                         f"{min_spacing}, {film_spacing}, {spacing}")
    if not growth >= 1.0:
        raise ValueError(f"growth must be >= 1, got {growth}")
    if not 0.0 <= core_radius < film_radius:
        raise ValueError(f"need 0 <= core_radius < film_radius, got {core_radius}, {film_radius}")
    if edge_band is not None:
        r_in, r_out = float(edge_band[0]), float(edge_band[1])
        if not core_radius <= r_in <= film_radius <= r_out:
            raise ValueError(f"need core_radius <= r_in <= film_radius <= r_out, got "
                             f"{core_radius}, {r_in}, {film_radius}, {r_out}")
        edge_band = (r_in, r_out)
        if edge_spacing is None:
            edge_spacing = min(min_spacing + (growth - 1.0) * (r_in - core_radius), film_spacing)
        edge_spacing = float(edge_spacing)
        if not edge_spacing > 0.0:
            raise ValueError(f"edge_spacing must be > 0, got {edge_spacing}")
    elif edge_spacing is not None:
        raise ValueError("edge_spacing given without an edge_band")
    else:
        edge_spacing = float("nan")
    return SizeField(film_radius, min_spacing, spacing, growth, core_radius, film_spacing,
                     edge_band, edge_spacing)


# ----------------------------------------------------------------------------------------------
# rings
# ----------------------------------------------------------------------------------------------
def _ring_radii(field: SizeField, r_stop: float) -> np.ndarray:
    """Ring radii: 0 (the origin node), ..., R exactly, ..., r_stop exactly.

    Rings sit at equal steps of ``s(r) = int_0^r dr' / (sqrt(3)/2 h(r'))``, the step rescaled
    separately on ``[0, R]`` and ``[R, r_stop]`` so that both ends are rings.
    """
    R = field.film_radius
    # a grid that resolves both the constant-size stretches (linear part) and the small sizes
    # near the core (geometric part)
    r = np.unique(np.concatenate([
        np.linspace(0.0, r_stop, 20001),
        np.geomspace(0.05 * field.min_spacing, r_stop, 20001),
        [R, field.core_radius] + (list(field.edge_band) if field.edge_band else []),
    ]))
    r = r[r <= r_stop]
    f = 1.0 / (SQRT3_2 * field(r))
    s = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(r))])
    s_R = float(np.interp(R, r, s))
    n_in = max(1, int(round(s_R)))
    inner = np.interp(np.arange(n_in) * (s_R / n_in), s, r)
    n_out = max(1, int(round(s[-1] - s_R)))
    outer = np.interp(s_R + np.arange(1, n_out + 1) * ((s[-1] - s_R) / n_out), s, r)
    outer[-1] = r_stop
    return np.concatenate([inner, [R], outer])


def _ring_counts(field: SizeField, radii: np.ndarray) -> np.ndarray:
    h = field(radii)
    n = np.maximum(np.rint(2.0 * np.pi * radii / h), 3).astype(np.int64)
    if field.edge_band is not None:
        r_in, r_out = field.edge_band
        band = (radii >= r_in) & (radii <= r_out)
        # one count per group of rings; the fewest groups of equal radius ratio <= _BAND_RATIO
        span = math.log(r_out / r_in) if r_in > 0.0 else math.inf
        groups = max(1, math.ceil(span / math.log(_BAND_RATIO) - 1e-9))
        if math.isfinite(span):
            g = np.minimum(np.floor(np.log(radii[band] / r_in) / span * groups), groups - 1)
            r_mid = r_in * np.exp((g + 0.5) * span / groups)  # each group's geometric middle
            n[band] = np.maximum(np.rint(2.0 * np.pi * r_mid / field.edge_spacing), 3)
    n[0] = 1
    return n


def _ring_nodes(field: SizeField, radii: np.ndarray) -> np.ndarray:
    """(N, 2) ring nodes, ring by ring outwards, each ring half a step off the previous one."""
    n = _ring_counts(field, radii)
    phase = np.cumsum(np.pi / n)
    ring = np.repeat(np.arange(len(radii)), n)
    start = np.cumsum(n) - n
    j = np.arange(ring.size) - start[ring]
    theta = phase[ring] + 2.0 * np.pi * j / n[ring]
    rr = radii[ring]
    xy = np.stack([rr * np.cos(theta), rr * np.sin(theta)], 1)
    xy[0] = 0.0
    return xy


def _lattice_nodes(L: float, a: float) -> np.ndarray:
    """The periodic triangular lattice of :mod:`mdfilm.lattice` scaled onto the square box."""
    from .lattice import build_lattice, rows_for_width

    nx = max(4, int(round(L / a)))
    ny = max(4, rows_for_width(nx))
    lat = build_lattice(nx, ny)
    return lat.positions[:, :2] * np.array([L / nx, L / (ny * SQRT3_2)])


# ----------------------------------------------------------------------------------------------
# periodic Delaunay
# ----------------------------------------------------------------------------------------------
def _min_image(d: np.ndarray, box: np.ndarray) -> np.ndarray:
    return d - box * np.rint(d / box)


def _wrap(xy: np.ndarray, box: np.ndarray) -> np.ndarray:
    x = np.mod(xy + box / 2.0, box) - box / 2.0
    return np.where(x >= box / 2.0, x - box, x)


def periodic_delaunay(xy, box, margin=None) -> np.ndarray:
    """Delaunay triangulation of points on the periodic box (a torus).

    Parameters
    ----------
    xy : (N, 2) float
        Points in ``[-Lx/2, Lx/2) x [-Ly/2, Ly/2)``, no two coincident (also modulo the box).
    box : (2,) float
        Periodic lengths ``(Lx, Ly)``.
    margin : float, optional
        Width of the border strip copied on each side; default six times the mean point
        spacing ``sqrt(Lx Ly / N)``. Doubled automatically until every kept triangle's
        circumcircle lies inside the tiled region.

    Returns
    -------
    (F, 3) int64
        Triangles (indices into ``xy``), counter-clockwise by minimum image, canonical order
        (each row starts at its smallest index, rows sorted).

    Raises
    ------
    RuntimeError
        If the result is not a triangulation of the torus (an edge not shared by exactly two
        triangles), which only exactly cocircular point sets straddling the border can cause.
    """
    return _canonical(_torus_delaunay(np.asarray(xy, dtype=float),
                                      np.asarray(box, dtype=float), margin))


def _torus_delaunay(xy, box, margin):
    import triangle

    n = xy.shape[0]
    if margin is None:
        margin = 6.0 * math.sqrt(box[0] * box[1] / n)
    margin = float(min(margin, 0.5 * box.min()))
    while True:
        pts, src, copy = [xy], [np.arange(n)], [np.zeros(n, dtype=bool)]
        for sx in (-1, 0, 1):
            for sy in (-1, 0, 1):
                if sx == 0 and sy == 0:
                    continue
                c = xy + np.array([sx * box[0], sy * box[1]])
                keep = np.all(np.abs(c) <= box / 2.0 + margin, axis=1)
                pts.append(c[keep])
                src.append(np.flatnonzero(keep))
                copy.append(np.ones(int(keep.sum()), dtype=bool))
        pts = np.concatenate(pts)
        src = np.concatenate(src)
        copy = np.concatenate(copy)
        t = np.asarray(triangle.delaunay(pts), dtype=np.int64)
        # each torus triangle once: the copy whose smallest-index node is the original node
        lead = t[np.arange(len(t)), np.argmin(src[t], axis=1)]
        t = t[~copy[lead]]
        # a kept triangle is Delaunay on the torus if its circumdisk lies in the tiled region
        centre, radius = _circumcircles(pts[t])
        if np.all(np.abs(centre) + radius[:, None] <= box / 2.0 + margin):
            break
        if margin >= 0.5 * box.min():
            raise RuntimeError("periodic Delaunay: circumcircles wider than half the box")
        margin = min(2.0 * margin, 0.5 * box.min())
    tri = src[t]
    _check_torus(tri)
    return tri


def _circumcircles(p: np.ndarray):
    a = p[:, 1] - p[:, 0]
    b = p[:, 2] - p[:, 0]
    d = 2.0 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    a2 = (a * a).sum(1)
    b2 = (b * b).sum(1)
    u = np.stack([b[:, 1] * a2 - a[:, 1] * b2, a[:, 0] * b2 - b[:, 0] * a2], 1) / d[:, None]
    return p[:, 0] + u, np.hypot(u[:, 0], u[:, 1])


def _directed_edges(tri: np.ndarray):
    u = tri.ravel()
    v = tri[:, [1, 2, 0]].ravel()
    return u, v


def _check_torus(tri: np.ndarray) -> None:
    """Every directed edge once, and its reverse once: a closed oriented 2-manifold."""
    u, v = _directed_edges(tri)
    n = int(tri.max()) + 1
    fwd = np.sort(u * n + v)
    rev = np.sort(v * n + u)
    if np.any(fwd[1:] == fwd[:-1]) or not np.array_equal(fwd, rev):
        raise RuntimeError("periodic Delaunay: not a triangulation of the torus (degenerate "
                           "cocircular points across the border?)")


def _canonical(tri: np.ndarray) -> np.ndarray:
    first = np.argmin(tri, axis=1)
    rows = np.arange(len(tri))[:, None]
    tri = tri[rows, (first[:, None] + np.arange(3)) % 3]
    return np.ascontiguousarray(tri[np.lexsort(tri.T[::-1])], dtype=np.int64)


# ----------------------------------------------------------------------------------------------
# the mesh
# ----------------------------------------------------------------------------------------------
class PeriodicMesh(NamedTuple):
    """A triangulation of the periodic square box; unpacks as ``xy, triangles, box``.

    Attributes
    ----------
    xy : (N, 2) float64
        Node positions in ``[-L/2, L/2)^2``, the caller's length unit; node 0 at the origin.
    triangles : (F, 3) int64
        Counter-clockwise (minimum image) node triples, canonical order; ``F = 2 N``.
    box : (2,) float64
        ``(L, L)``, ``L = 2 half_width``.
    """

    xy: np.ndarray
    triangles: np.ndarray
    box: np.ndarray


def graded_periodic_mesh(half_width, film_radius, min_spacing, spacing, *, growth=1.2,
                         edge_band=None, edge_spacing=None, film_spacing=None,
                         core_radius=None) -> PeriodicMesh:
    """A graded Delaunay triangulation of the periodic box around a film of radius ``R``.

    Parameters
    ----------
    half_width : float
        Half the box side: the box is ``[-half_width, half_width)^2``, periodic.
    film_radius : float
        ``R``; the circle ``r = R`` is a ring of nodes joined by mesh edges.
    min_spacing, spacing, growth, edge_band, edge_spacing, film_spacing, core_radius
        The size field, see :func:`graded_size_field`.

    Returns
    -------
    PeriodicMesh
        ``(xy, triangles, box)``, see :class:`PeriodicMesh` and the module docstring. Sheet
        nodes: :func:`sheet_mask`; the film edge polygon: :func:`film_edge_loop`.

    Raises
    ------
    ValueError
        Inconsistent sizes (see :func:`graded_size_field`), or a box too small: the rings
        must end beyond ``R`` (and the band) and about two elements inside the border.
    """
    field = graded_size_field(film_radius, min_spacing, spacing, growth=growth,
                              edge_band=edge_band, edge_spacing=edge_spacing,
                              film_spacing=film_spacing, core_radius=core_radius)
    L = 2.0 * float(half_width)
    box = np.array([L, L])
    R = field.film_radius
    r_outer = max(R, field.edge_band[1] if field.edge_band else R)
    # where the rings stop: a couple of elements after the size is flat, and far enough from
    # the border for the seam and its smoothing zone to fit
    h_flat = min(field.spacing, float(field(L / 2.0)))
    r_seam = min(field.flat_radius() + _SEAM_AFTER_FLAT * h_flat,
                 L / 2.0 - (_BORDER_RESERVE + _SEAM_GAP) * h_flat)
    if r_seam < r_outer + SQRT3_2 * float(field(r_outer)):
        what = f"the edge band (to r = {r_outer:g})" if field.edge_band else f"R = {R:g}"
        raise ValueError(f"half_width {half_width:g} too small: the rings must end at least "
                         f"{_BORDER_RESERVE + _SEAM_GAP:g} elements ({h_flat:g}) inside the "
                         f"border and one ring beyond {what}")
    radii = _ring_radii(field, r_seam)
    rings = _ring_nodes(field, radii)
    a = float(field(r_seam))
    lat = _lattice_nodes(L, a)
    lat = lat[np.hypot(lat[:, 0], lat[:, 1]) >= r_seam + _SEAM_GAP * a]
    xy = np.concatenate([rings, lat])

    # seam smoothing: Laplacian sweeps on the nodes near the seam, never near the film edge
    r = np.hypot(xy[:, 0], xy[:, 1])
    lo = max(r_seam - _SMOOTH_HALF_WIDTH * a, r_outer + 1.5 * a)
    zone = np.flatnonzero((r > lo) & (r < r_seam + (_SEAM_GAP + _SMOOTH_HALF_WIDTH) * a))
    margin = 6.0 * field.spacing
    if zone.size:
        edges = mesh_edges(_torus_delaunay(xy, box, margin))
        xy = xy.copy()
        for _ in range(_SMOOTH_SWEEPS):
            xy[zone] += _SMOOTH_OMEGA * _neighbour_mean_offset(xy, edges, box)[zone]
        xy = _wrap(xy, box)
    tri = periodic_delaunay(xy, box, margin)
    _check_film_edge(xy, tri, R)
    return PeriodicMesh(xy, tri, box)


def _neighbour_mean_offset(xy, e, box):
    """Mean of (neighbour - node) by minimum image, per node; ``e`` the (E, 2) edges."""
    d = _min_image(xy[e[:, 1]] - xy[e[:, 0]], box)
    n = xy.shape[0]
    deg = np.bincount(e.ravel(), minlength=n).astype(float)
    out = np.empty_like(xy)
    for k in range(2):
        out[:, k] = (np.bincount(e[:, 0], weights=d[:, k], minlength=n)
                     - np.bincount(e[:, 1], weights=d[:, k], minlength=n))
    return out / deg[:, None]


# ----------------------------------------------------------------------------------------------
# helpers for callers and tests
# ----------------------------------------------------------------------------------------------
def sheet_mask(xy, film_radius, rtol=FILM_EDGE_RTOL) -> np.ndarray:
    """(N,) bool: nodes with ``r <= R (1 + rtol)`` (the film edge ring included)."""
    xy = np.asarray(xy, dtype=float)
    return np.hypot(xy[:, 0], xy[:, 1]) <= film_radius * (1.0 + rtol)


def film_edge_loop(xy, film_radius, rtol=FILM_EDGE_RTOL) -> np.ndarray:
    """(M,) int64: the nodes with ``|r - R| < rtol R``, counter-clockwise by angle."""
    xy = np.asarray(xy, dtype=float)
    on = np.flatnonzero(np.abs(np.hypot(xy[:, 0], xy[:, 1]) - film_radius)
                        < rtol * film_radius)
    return on[np.argsort(np.arctan2(xy[on, 1], xy[on, 0]), kind="stable")].astype(np.int64)


def _check_film_edge(xy, tri, R):
    loop = film_edge_loop(xy, R)
    e = mesh_edges(tri)
    n = xy.shape[0]
    have = np.isin(np.minimum(loop, np.roll(loop, -1)) * n + np.maximum(loop, np.roll(loop, -1)),
                   e[:, 0] * n + e[:, 1])
    if loop.size < 3 or not have.all():
        raise RuntimeError(f"film edge r = {R} is not a polygon of mesh edges "
                           f"({int((~have).sum())} of {loop.size} chords missing)")


def mesh_edges(triangles) -> np.ndarray:
    """(E, 2) int64: each undirected edge once, ``i < j``, sorted."""
    t = np.asarray(triangles, dtype=np.int64)
    u, v = _directed_edges(t)
    n = int(t.max()) + 1 if t.size else 0
    key, _, _ = _group(np.minimum(u, v) * n + np.maximum(u, v))
    return np.stack([key // n, key % n], 1)


def _group(key: np.ndarray):
    """``np.unique(key, return_inverse=True, return_counts=True)`` by one argsort."""
    order = np.argsort(key, kind="stable")
    k = key[order]
    first = np.concatenate([[True], k[1:] != k[:-1]]) if k.size else np.zeros(0, dtype=bool)
    uniq = k[first]
    inv = np.empty(key.shape, dtype=np.int64)
    inv[order] = np.cumsum(first) - 1
    counts = np.diff(np.concatenate([np.flatnonzero(first), [k.size]]))
    return uniq, inv, counts


def mesh_quality(xy, triangles, box) -> dict:
    """Quality figures of a periodic triangulation (geometry by minimum image).

    Returns a dict with ``n_nodes``, ``n_edges``, ``n_triangles``, ``euler_characteristic``
    (``V - E + F``, 0 on the torus), ``manifold`` (every edge in exactly two triangles, once in
    each direction), ``min_signed_area``, ``total_area``, ``min_angle_deg``, ``max_angle_deg``,
    ``min_edge``, ``max_edge``, ``min_cot_sum`` (smallest ``cot alpha + cot beta`` over the edges,
    the two angles opposite the edge; a boundary edge counts its one angle) and
    ``n_negative_cot`` (edges with ``cot alpha + cot beta < 0``).
    """
    xy = np.asarray(xy, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    box = np.asarray(box, dtype=float)
    n = xy.shape[0]
    # local corner positions of each triangle by minimum image from its first node
    P = np.zeros((len(t), 3, 2))
    P[:, 1] = _min_image(xy[t[:, 1]] - xy[t[:, 0]], box)
    P[:, 2] = _min_image(xy[t[:, 2]] - xy[t[:, 0]], box)
    a = P[:, [1, 2, 0]] - P  # corner k -> k+1
    b = P[:, [2, 0, 1]] - P  # corner k -> k+2
    dot = (a * b).sum(2)
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    angle = np.degrees(np.arctan2(np.abs(cross), dot))
    cot = dot / cross
    area = 0.5 * cross[:, 0]
    # corner k is opposite the edge (k+1, k+2)
    u = t[:, [1, 2, 0]].ravel()
    v = t[:, [2, 0, 1]].ravel()
    key = np.minimum(u, v) * n + np.maximum(u, v)
    uniq, inv, count = _group(key)
    cot_sum = np.bincount(inv, weights=cot.ravel(), minlength=len(uniq))
    forward = np.bincount(inv, weights=(u < v).astype(float), minlength=len(uniq))
    ev = _min_image(xy[uniq % n] - xy[uniq // n], box)
    length = np.hypot(ev[:, 0], ev[:, 1])
    return {
        "n_nodes": int(n),
        "n_edges": int(len(uniq)),
        "n_triangles": int(len(t)),
        "euler_characteristic": int(n - len(uniq) + len(t)),
        "manifold": bool(np.all(count == 2) and np.all(forward == 1)),
        "min_signed_area": float(area.min()),
        "total_area": float(area.sum()),
        "min_angle_deg": float(angle.min()),
        "max_angle_deg": float(angle.max()),
        "min_edge": float(length.min()),
        "max_edge": float(length.max()),
        "min_cot_sum": float(cot_sum.min()),
        "n_negative_cot": int(np.count_nonzero(cot_sum < 0.0)),
    }
