"""What the paper's lattice model gets wrong by construction, measured on the model itself.

Liquid shear
------------
The bath is a network of zero-rest-length springs, ``U = (k/2) sum |x_j - x_i|^2`` with
``k = gamma / sqrt(3)`` (:mod:`mdfilm.forces.liquid_springs`). For any *conformal* change of
the network (a uniform dilation, a rotation) that energy is ``gamma`` times the area, as for a
liquid. But a shear costs energy too: per unit reference area ``U = (gamma/2) tr(F^T F)``
against the liquid's ``gamma sqrt(det F^T F)``, so the network has a shear modulus ``gamma``.
A retracting film edge shears the bath around it (radial stretch, hoop compression), so the
network pulls the edge in harder than a liquid does: a liquid pulls a hole of radius ``W`` open
with ``2 pi gamma W`` whatever its history; the network's pull *grows* as the edge retracts.

:func:`edge_pull` measures that on the model itself, on the lattice or on any other mesh
(:class:`mdfilm.mesh.Mesh`, e.g. the graded one of :mod:`mdfilm.meshing`): it holds the film as
a rigid disc shrunk uniformly to ``(1 - x)`` of its size (edge radius ``W = (1 - x) R``), lets
every liquid particle relax in the plane (the problem is quadratic, so one sparse solve per
``x``), and returns the pull ``-dU/dW`` (central differences of the network's energy) against
the liquid's ``2 pi gamma W`` and the paper's geometric model's constant ``2 pi gamma R``. The
springs are those of :class:`mdfilm.forces.liquid_springs.LiquidSprings`: ``k = gamma/sqrt 3``
on the lattice, the cotangent weight ``k_b = gamma (cot alpha + cot beta)/2`` of each liquid bond
on any other mesh (the Dirichlet energy ``(gamma/2) int |grad X|^2``, equal to the paper's
springs on the lattice); on the lattice the numbers are those of the constant ``k`` bit for bit.

For a circular hole in a disc of liquid of radius ``L`` held at its rim, the harmonic map gives
the continuum prediction ``pull = 2 pi gamma R [1 + x (L^2 + R^2)/(L^2 - R^2)]``
(:func:`edge_pull_annulus`), which is the same as ``2 pi gamma R [1 + x + 2x/((L/R)^2 - 1)]``
(``(L^2 + R^2)/(L^2 - R^2) = 1 + 2 R^2/(L^2 - R^2)``): the excess over ``2 pi gamma R`` is ``x``
for an infinite bath and larger in a small box. The periodic box of a run is not a held rim;
``edge_pull(..., rim=L)`` holds every liquid particle at ``r >= L`` instead, the formula's own
boundary. The rim the mesh realises is the polygon of the first held particles, at or beyond
``L``: :attr:`EdgePull.bath_radius` is its equal-area radius (``sqrt(box area / pi)`` without a
rim), the ``L`` to put in the formula.

On a mesh whose film edge is a polygon of mesh edges (the graded mesh) the unretracted pull is,
exactly, ``2 pi gamma R + 2 gamma C / R`` with ``C = sum (cot theta / 4) |e|^2`` over the edge's
chords ``e`` (``theta`` the angle opposite the chord in its liquid triangle) and ``R`` the
polygon's equal-area radius: the cotangent springs' energy is the liquid's area at the identity
(whose pull is ``2 pi gamma R``) less the liquid triangles' shares of the chords, which are
sheet bonds, not liquid springs. That offset, ``C / (pi R^2) ~ h / (2 sqrt3 R)`` for
near-equilateral edge triangles of size ``h``, shrinks with ``(1 - x)`` as the edge retracts and
is first order in the mesh size.

``liquid="area"`` measures the same on the area liquid (:mod:`mdfilm.forces.area_liquid`): its
energy is not quadratic, so each retraction is a minimisation over the free particles' xy
(L-BFGS from the springs' harmonic map), and the pull is the generalised force on the disc,
``-dU/dW = (1/R) sum_sheet f_i . (X_i - c)`` (exact at a minimum: the free particles' forces
vanish there, so no finite difference is needed). Its area part pulls with exactly
``(1 - x) 2 gamma A_hole / R`` whatever the mesh and however the free particles sit (a flat
mesh's area does not depend on them), ``A_hole`` the area of the hole in the liquid's triangles:
``2 pi gamma W`` where ``R`` is the hole's equal-area radius, as on the graded mesh. With the
sheet edge's share ``-beta |r_01|^2`` (the springs' chords) that is the springs' unretracted
pull times ``(1 - x)``; what remains is the shape regulariser's ``~kappa x`` (on a non-uniform
mesh relative to each triangle's reference shape).

All lengths in ``a`` and forces in ``gamma a`` (reduced units, :mod:`mdfilm.units`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..units import SQRT3


@dataclass
class EdgePull:
    """The network's pull on a uniformly retracted film edge (reduced units)."""

    retraction: np.ndarray  #: x = 1 - W/R, (n,)
    pull: np.ndarray  #: -dU/dW (gamma a), (n,)
    radius: float  #: R: the radius of the film's area, sqrt(A_film / pi) (a)
    box: tuple  #: periodic box (Lx, Ly) (a)
    #: L: the equal-area radius of the film and the liquid left free (a); see :func:`edge_pull`
    bath_radius: float = float("nan")
    rim: float | None = None  #: the held rim's radius (a), None for the periodic box

    @property
    def over_paper(self) -> np.ndarray:
        """pull / (2 pi gamma R): the geometric model's edge pull is 2 pi gamma R."""
        return self.pull / (2.0 * np.pi * self.radius)

    @property
    def over_liquid(self) -> np.ndarray:
        """pull / (2 pi gamma W): what a real liquid pulls a hole of radius W with."""
        return self.pull / (2.0 * np.pi * self.radius * (1.0 - self.retraction))


def edge_pull_annulus(x, R: float, L: float):
    """Continuum pull of a harmonic (zero-rest-length) sheet on a hole of radius R retracted
    uniformly by ``x R``, the sheet held at radius L: ``2 pi R [1 + x (L^2+R^2)/(L^2-R^2)]``."""
    x = np.asarray(x, float)
    return 2.0 * np.pi * R * (1.0 + x * (L * L + R * R) / (L * L - R * R))


def edge_pull(mesh, retractions=(0.0, 0.05, 0.1, 0.2, 0.3), h: float = 1e-3,
              liquid: str = "springs", regularization: float | None = None,
              weighting: str = "springs_match", gtol: float = 1e-9,
              rim: float | None = None) -> EdgePull:
    """Measure the liquid's pull on the film edge at each retraction ``x`` (see the module
    docstring).

    Parameters
    ----------
    mesh : mdfilm.mesh.Mesh
        The lattice (:class:`mdfilm.lattice.Lattice`) or any other mesh (the graded one of
        :mod:`mdfilm.meshing`). Its sheet particles are the rigid film; every bond with a
        liquid end is a spring of stiffness ``k_b = gamma/sqrt 3`` on the lattice (``uniform``)
        and the cotangent weight ``gamma (cot alpha + cot beta)/2`` (``mesh.bond_cot``) on any
        other mesh, as :class:`mdfilm.forces.liquid_springs.LiquidSprings` builds them.
    retractions : sequence of float
        ``x = 1 - W/R`` values in [0, 0.9].
    h : float
        Step of the central difference in ``x`` (springs).
    liquid : "springs" | "area"
        The liquid model (``[liquid] model``); the springs are the default.
    regularization, weighting :
        The area liquid's ``kappa`` (default: its config default) and triangle weighting
        (:meth:`mdfilm.forces.area_liquid.AreaLiquid.triangle_weights`; on a non-uniform mesh
        the regulariser is relative to each triangle's reference shape).
    gtol : float
        Area liquid: the minimiser's tolerance on the largest free-particle force (gamma a).
    rim : float, optional
        Hold every liquid particle at ``r >= rim (1 - 1e-9)`` from the film's centre at its
        reference position: the held rim of the continuum formula
        (:func:`edge_pull_annulus`). Default: nothing held (the periodic box).

    Returns
    -------
    EdgePull
        ``radius`` is ``R = sqrt(A_film / pi)``: on the lattice ``A_film`` is
        ``N_sheet sqrt(3)/2`` (each sheet particle's area, as always); on any other mesh it is
        the area of the sheet triangles (the polygon the film's edge ring bounds; the graded
        mesh's ring lies on the circle ``film_radius``, so ``R`` is that radius to
        ``O(h^2/R^2)``). ``bath_radius`` is ``L``, the equal-area radius of everything not
        held: ``sqrt(box area / pi)`` without a rim, else ``sqrt(A / pi)`` with ``A`` the area
        of the triangles with a vertex the rim does not hold.
    """
    if liquid not in ("springs", "area"):
        raise ValueError(f"liquid {liquid!r}: expected 'springs' or 'area'")
    X = np.asarray(mesh.positions, float)[:, :2]
    box = np.asarray(mesh.box, float)
    n = len(X)
    sheet = np.asarray(mesh.is_sheet, bool)
    uniform = bool(getattr(mesh, "uniform", False))
    centre = X[mesh.centre_index]
    held = sheet.copy()
    if rim is not None:
        r2 = ((X - centre) ** 2).sum(axis=1)
        held |= r2 >= (float(rim) * (1.0 - 1e-9)) ** 2
    free = np.flatnonzero(~held)
    fixed = np.flatnonzero(held)
    if len(free) == 0:
        raise ValueError(f"edge_pull: rim = {rim}: no liquid particle is free")
    is_liquid = ~np.asarray(mesh.bond_is_sheet, bool)
    all_bonds = np.asarray(mesh.bonds, np.int64)
    # every bond with a liquid end, less those the rim holds at both ends (a constant)
    keep = is_liquid & ~(held[all_bonds[:, 0]] & held[all_bonds[:, 1]])
    bonds = all_bonds[keep]
    # relative stiffness k_b / (gamma/sqrt3): None (all 1) on the lattice, so that its
    # numbers are those of the constant k bit for bit
    w = None if uniform else SQRT3 * np.asarray(mesh.bond_cot, float)[keep]
    d = X[bonds[:, 1]] - X[bonds[:, 0]]
    d -= box * np.round(d / box)  # reference bond vectors (minimum image)
    nb = len(bonds)
    rows = np.repeat(np.arange(nb), 2)
    cols = bonds.reshape(-1)
    vals = np.tile([-1.0, 1.0], nb)
    D = sp.csr_matrix((vals, (rows, cols)), shape=(nb, n))  # (D u)_b = u_j - u_i
    Df, Dc = D[:, free].tocsc(), D[:, fixed].tocsc()
    weigh = (lambda r: r) if w is None else (lambda r: w * r)
    normal = Df.T @ Df if w is None else Df.T @ sp.diags(w) @ Df
    lu = spla.splu(normal.tocsc())
    k = 1.0 / SQRT3
    # the film shrunk to (1 - x) about its centre: u = -x (X - centre) on the sheet, 0 on the rim
    scale = np.where(sheet[fixed], 1.0, 0.0)[:, None] * (X[fixed] - centre)

    def energy(x: float) -> float:
        u_c = -x * scale
        e = 0.0
        for c in range(2):
            r = d[:, c] + Dc @ u_c[:, c]
            u_f = -lu.solve(Df.T @ weigh(r))  # the free particles' minimiser (normal equations)
            s = r + Df @ u_f
            e += float(np.dot(s, weigh(s)))
        return 0.5 * k * e

    def harmonic(x: float) -> np.ndarray:
        # the springs' minimiser: all positions (N, 2) for retraction x
        out = X.copy()
        u_c = -x * scale
        out[fixed] += u_c
        for c in range(2):
            r = Dc @ u_c[:, c]
            out[free, c] += -lu.solve(Df.T @ weigh(r))
        return out

    if uniform:
        A_film = sheet.sum() * mesh.area_per_particle
    else:
        A_film = float(np.asarray(mesh.triangle_area)[np.asarray(mesh.triangle_is_sheet)].sum())
    R = float(np.sqrt(A_film / np.pi))
    if rim is None:
        A_bath = float(box[0] * box[1])
    else:
        on_rim = held & ~sheet
        inside = ~on_rim[np.asarray(mesh.triangles)].all(axis=1)
        A_bath = float(np.asarray(mesh.triangle_area, float)[inside].sum())
    xs = np.asarray(retractions, float)
    if liquid == "springs":
        pull = np.array([(energy(x + h) - energy(x - h)) / (2 * h) / R for x in xs])
    else:
        pull = np.array([_area_pull(mesh, harmonic(x), x, free, np.flatnonzero(sheet), centre,
                                    R, regularization, weighting, gtol) for x in xs])
    return EdgePull(retraction=xs, pull=pull, radius=R, box=(float(box[0]), float(box[1])),
                    bath_radius=float(np.sqrt(A_bath / np.pi)),
                    rim=None if rim is None else float(rim))


def _area_pull(mesh, start, x, free, sheet, centre, R, regularization, weighting,
               gtol) -> float:
    """The area liquid's pull at retraction x: minimise over the free particles' xy from
    ``start`` (N, 2), then ``(1/R) sum_sheet f_i . (X_i - c)`` (``sheet`` the sheet
    particles' indices; any held rim particle is neither free nor summed)."""
    from scipy.optimize import minimize

    from ..forces.area_liquid import DEFAULT_REGULARIZATION, AreaLiquid

    kappa = DEFAULT_REGULARIZATION if regularization is None else float(regularization)
    term = AreaLiquid.from_lattice(mesh, kappa, weighting)
    box = np.asarray(mesh.box, float)
    n = len(start)
    pos = np.zeros((n, 3))
    pos[:, :2] = start
    fbuf = np.zeros((1, n, 3))
    ebuf = np.zeros(1)

    def fun(q):
        pos[free, :2] = q.reshape(-1, 2)
        fbuf[:] = 0.0
        e = term.compute(pos, box, fbuf, ebuf)
        return e, -fbuf[0, free, :2].ravel()

    res = minimize(fun, start[free].ravel(), jac=True, method="L-BFGS-B",
                   options={"maxiter": 50000, "maxcor": 30, "gtol": gtol, "ftol": 1e-15})
    fun(res.x)
    fmax = float(np.abs(fbuf[0, free, :2]).max())
    if fmax > 1e4 * gtol:  # the energy's rounding (~1e-16 |U|) stops L-BFGS near 1e-7
        raise RuntimeError(f"edge_pull(area): x = {x}: minimiser stopped at max force "
                           f"{fmax:.2e} ({res.message})")
    X0 = np.asarray(mesh.positions, float)[sheet, :2] - centre
    return float(np.sum(fbuf[0, sheet, :2] * X0)) / R


def perimeter_chord_share(mesh) -> float:
    """``C = sum (cot theta / 4) |e|^2`` over the film edge's chords (``a^2``), ``theta`` the
    reference angle opposite each chord in its liquid triangle (the triangles with exactly two
    sheet vertices): the liquid-side shares of the cotangent Dirichlet energy that the springs
    leave out, the chords being sheet bonds. The springs' unretracted pull is
    ``2 pi gamma R + 2 gamma C / R`` (docs/VALIDATION.md, "Edge pull on graded meshes")."""
    liq = ~mesh.triangle_is_sheet
    tri, cot = mesh.triangles[liq], mesh.triangle_cot[liq]
    two = mesh.is_sheet[tri].sum(axis=1) == 2
    tri, cot = tri[two], cot[two]
    q = np.argmin(mesh.is_sheet[tri], axis=1)  # the liquid vertex
    rows = np.arange(len(tri))
    i, j = tri[rows, (q + 1) % 3], tri[rows, (q + 2) % 3]
    e = mesh.positions[j, :2] - mesh.positions[i, :2]
    e -= mesh.box * np.round(e / mesh.box)
    return float(np.sum(cot[rows, q] / 4.0 * (e * e).sum(axis=1)))
