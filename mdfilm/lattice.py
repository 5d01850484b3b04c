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

from dataclasses import dataclass

import numpy as np

from .mesh import Mesh, hinges_of, lattice_reference, topology
from .units import SQRT3


@dataclass(frozen=True)
class Lattice(Mesh):
    """The periodic triangular lattice: a uniform :class:`~mdfilm.mesh.Mesh` (lengths in
    ``a``) whose reference geometry holds the equilateral constants exactly.

    Attributes (besides :class:`~mdfilm.mesh.Mesh`'s)
    ----------
    nx, ny : int
        Columns and rows.
    """

    nx: int = 0
    ny: int = 0

    @property
    def centre_index(self) -> int:
        """Index of the particle at the origin (on the indenter's axis)."""
        return (self.ny // 2) * self.nx + self.nx // 2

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
    topo = topology(pos, triangles, bonds, is_sheet)
    return Lattice(
        positions=pos,
        box=np.array([float(nx), float(ny) * h]),
        is_sheet=is_sheet,
        bonds=bonds,
        triangles=triangles,
        film_radius=float(film_radius),
        kind="lattice",
        uniform=True,
        nx=nx,
        ny=ny,
        **topo,
        **lattice_reference(nx * ny, bonds, triangles, topo["hinges"]),
    )


#: kept for callers of the old name
_hinges = hinges_of


def lattice_for_domain(half_width: float, spacing: float, film_radius: float) -> Lattice:
    """Lattice from SI sizes: ``half_width`` and ``film_radius`` in m, ``spacing`` ``a`` in m."""
    nx = int(round(2.0 * half_width / spacing))
    nx += nx % 2  # even, so the origin is a column and the box is symmetric about it
    return build_lattice(nx, None, film_radius / spacing)
