"""Periodic triangular lattice: positions and topology as plain NumPy arrays.

Geometry
--------
Rows run along x with spacing ``a``; successive rows are ``sqrt(3)/2 a`` apart and odd rows are
shifted by ``a/2``. The box is periodic in x and y (z is free):

* ``nx = round(2 half_width / a)`` columns, so ``Lx = nx a``;
* ``ny`` rows, ``ny`` even (a triangular lattice is periodic in y only over a multiple of
  ``sqrt(3) a``, i.e. two rows), chosen so that ``Ly = ny sqrt(3)/2 a`` is the periodic length
  nearest to ``Lx``: the domain is *nearly* square, and :attr:`Lattice.box` reports the actual
  one.

The lattice is centred so that one particle (:attr:`Lattice.centre_index`) sits at the origin:
the indenter's axis (x = y = 0) passes through a particle, and the sheet disc is centred on it.
Particles are numbered row by row from the lower-left corner (``index = row * nx + column``).
Coordinates run over ``[-Lx/2, Lx/2) x [-Ly/2, Ly/2)``.

Topology (all ``int64``)
------------------------
``bonds (nb, 2)``
    every nearest-neighbour pair once (3 per particle); ``bond_is_sheet`` marks those whose two
    ends are sheet (they include the sheet's own perimeter); the rest are liquid springs.
``triangles (nt, 3)``
    every elementary triangle once (2 per particle), listed counter-clockwise seen from +z in
    the flat state (so the signed projected area is positive); ``triangle_is_sheet`` marks the
    all-sheet ones.
``hinges (nh, 4)``
    ``(i, j, k, l)`` for each edge ``j-k`` shared by two *sheet* triangles ``(i, j, k)`` and
    ``(l, k, j)``, both counter-clockwise, so their normals agree in the flat state.
``edge_ring (ne,)``
    sheet particles that have at least one liquid neighbour: the sheet's perimeter.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .units import SQRT3


@dataclass(frozen=True)
class Lattice:
    """A periodic triangular lattice in reduced units (lengths in ``a``).

    Attributes
    ----------
    positions : (N, 3) float64
        Flat-state positions, reduced units.
    box : (2,) float64
        Periodic lengths ``(Lx, Ly)`` in reduced units.
    is_sheet : (N,) bool
        True for particles within the film radius of the centre.
    bonds, bond_is_sheet, triangles, triangle_is_sheet, hinges, edge_ring
        See the module docstring.
    nx, ny : int
        Columns and rows.
    """

    positions: np.ndarray
    box: np.ndarray
    is_sheet: np.ndarray
    bonds: np.ndarray
    bond_is_sheet: np.ndarray
    triangles: np.ndarray
    triangle_is_sheet: np.ndarray
    hinges: np.ndarray
    edge_ring: np.ndarray
    nx: int
    ny: int
    film_radius: float = field(default=0.0)

    @property
    def n(self) -> int:
        return self.positions.shape[0]

    @property
    def centre_index(self) -> int:
        """Index of the particle at the origin (on the indenter's axis)."""
        return (self.ny // 2) * self.nx + self.nx // 2

    @property
    def n_sheet(self) -> int:
        return int(self.is_sheet.sum())

    @property
    def sheet_bonds(self) -> np.ndarray:
        return self.bonds[self.bond_is_sheet]

    @property
    def liquid_bonds(self) -> np.ndarray:
        return self.bonds[~self.bond_is_sheet]

    @property
    def sheet_triangles(self) -> np.ndarray:
        return self.triangles[self.triangle_is_sheet]

    @property
    def area_per_particle(self) -> float:
        """Reference (flat) area per particle, ``sqrt(3)/2`` in units of ``a^2``."""
        return SQRT3 / 2.0


def rows_for_width(nx: int) -> int:
    """Even row count whose periodic height ``ny sqrt(3)/2`` is nearest to ``nx``."""
    m = max(1, int(round(nx / SQRT3)))  # Ly = m * sqrt(3)
    return 2 * m


def build_lattice(nx: int, ny: int | None = None, film_radius: float = 0.0) -> Lattice:
    """Build the periodic lattice and its topology.

    Parameters
    ----------
    nx : int
        Number of columns (``Lx = nx`` in units of ``a``); at least 4.
    ny : int, optional
        Number of rows, even; default :func:`rows_for_width`.
    film_radius : float
        Radius of the sheet disc in units of ``a``; particles with ``x^2 + y^2 <= R^2`` (plus a
        1e-9 tolerance so lattice points on the circle count in) are sheet.
    """
    if ny is None:
        ny = rows_for_width(nx)
    if nx < 4 or ny < 4 or ny % 2:
        raise ValueError(f"lattice needs nx >= 4 and an even ny >= 4, got nx={nx}, ny={ny}")
    h = SQRT3 / 2.0
    # Row j in [-ny/2, ny/2), column i in [-nx/2, nx/2); row 0, column 0 at the origin.
    jj, ii = np.meshgrid(np.arange(ny) - ny // 2, np.arange(nx) - nx // 2, indexing="ij")
    jj = jj.ravel()
    ii = ii.ravel()
    x = ii + 0.5 * (jj % 2)
    y = jj * h
    # Wrap x into [-Lx/2, Lx/2) (the half shift can push the last column out).
    x = (x + nx / 2.0) % nx - nx / 2.0
    pos = np.zeros((nx * ny, 3))
    pos[:, 0] = x
    pos[:, 1] = y

    def index(col, row):
        # col, row are raw lattice indices (row-major: row * nx + col), periodic
        return (row % ny) * nx + (col % nx)

    rows = np.arange(ny)
    cols = np.arange(nx)
    R, C = np.meshgrid(rows, cols, indexing="ij")
    R = R.ravel()
    C = C.ravel()
    me = index(C, R)
    odd = (R + (ny // 2)) % 2  # parity of the physical row number jj
    # Neighbours: right; up-right and up-left depend on the row parity (odd rows shifted +1/2).
    right = index(C + 1, R)
    up_right = index(C + odd, R + 1)
    up_left = index(C + odd - 1, R + 1)
    bonds = np.concatenate(
        [np.stack([me, right], 1), np.stack([me, up_right], 1), np.stack([me, up_left], 1)]
    ).astype(np.int64)
    # Triangles: "up" (me, right, up_right) and "down" (me, up_right, up_left), both CCW.
    tri_up = np.stack([me, right, up_right], 1)
    tri_down = np.stack([me, up_right, up_left], 1)
    triangles = np.concatenate([tri_up, tri_down]).astype(np.int64)

    d2 = pos[:, 0] ** 2 + pos[:, 1] ** 2
    is_sheet = d2 <= film_radius**2 + 1e-9
    bond_is_sheet = is_sheet[bonds[:, 0]] & is_sheet[bonds[:, 1]]
    triangle_is_sheet = is_sheet[triangles].all(axis=1)
    hinges = _hinges(triangles, triangle_is_sheet)
    liquid_neighbour = np.zeros(nx * ny, dtype=bool)
    b = bonds
    mixed = is_sheet[b[:, 0]] != is_sheet[b[:, 1]]
    liquid_neighbour[b[mixed].ravel()] = True
    edge_ring = np.flatnonzero(is_sheet & liquid_neighbour).astype(np.int64)
    return Lattice(
        positions=pos,
        box=np.array([float(nx), float(ny) * h]),
        is_sheet=is_sheet,
        bonds=bonds,
        bond_is_sheet=bond_is_sheet,
        triangles=triangles,
        triangle_is_sheet=triangle_is_sheet,
        hinges=hinges,
        edge_ring=edge_ring,
        nx=nx,
        ny=ny,
        film_radius=float(film_radius),
    )


def _hinges(triangles: np.ndarray, triangle_is_sheet: np.ndarray) -> np.ndarray:
    """Pairs of sheet triangles sharing an edge, as ``(i, j, k, l)`` (see module docstring)."""
    tris = triangles[triangle_is_sheet]
    if len(tris) == 0:
        return np.zeros((0, 4), dtype=np.int64)
    # For each directed edge (u -> v) of a CCW triangle, the opposite vertex. The neighbour
    # across that edge traverses it as (v -> u).
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    starts = np.concatenate([a, b, c])
    ends = np.concatenate([b, c, a])
    opp = np.concatenate([c, a, b])
    n = int(triangles.max()) + 1
    key = starts * n + ends
    order = np.argsort(key)
    skey = key[order]
    rev = ends * n + starts
    pos_ = np.searchsorted(skey, rev)
    pos_ = np.minimum(pos_, len(skey) - 1)
    found = skey[pos_] == rev
    # keep each shared edge once: the direction with start < end
    keep = found & (starts < ends)
    j = starts[keep]
    k = ends[keep]
    i = opp[keep]
    l = opp[order[pos_[keep]]]
    # triangle (i, j, k) is CCW with edge j->k; the other triangle has edge k->j and vertex l,
    # i.e. it is (l, k, j) read CCW.
    return np.stack([i, j, k, l], 1).astype(np.int64)


def lattice_for_domain(half_width: float, spacing: float, film_radius: float) -> Lattice:
    """Lattice from SI sizes: ``half_width`` and ``film_radius`` in m, ``spacing`` ``a`` in m."""
    nx = int(round(2.0 * half_width / spacing))
    nx += nx % 2  # even, so the origin is a column and the box is symmetric about it
    return build_lattice(nx, None, film_radius / spacing)
