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

:func:`edge_pull` measures that on the lattice itself: it holds the film as a rigid disc shrunk
uniformly to ``(1 - x)`` of its size (edge radius ``W = (1 - x) R``), lets every liquid particle
relax in the plane (the problem is quadratic, so one sparse solve per ``x``), and returns the
pull ``-dU/dW`` (central differences of the network's energy) against the liquid's
``2 pi gamma W`` and the paper's geometric model's constant ``2 pi gamma R``.

For a circular hole in a disc of liquid of radius ``L`` held at its rim, the harmonic map gives
the continuum prediction ``pull = 2 pi gamma R [1 + x (L^2 + R^2)/(L^2 - R^2)]``
(:func:`edge_pull_annulus`): the excess over ``2 pi gamma R`` is ``x`` for an infinite bath
and larger in a small box. The periodic box of a run is not a held rim, so the lattice number is
the one to quote.

``liquid="area"`` measures the same on the area liquid (:mod:`mdfilm.forces.area_liquid`): its
energy is not quadratic, so each retraction is a minimisation over the free particles' xy
(L-BFGS from the springs' harmonic map), and the pull is the generalised force on the disc,
``-dU/dW = (1/R) sum_sheet f_i . (X_i - c)`` (exact at a minimum: the free particles' forces
vanish there, so no finite difference is needed). Its area part pulls with exactly
``gamma x`` the liquid polygon's perimeter whatever the mesh; what remains is the shape
regulariser's ``~kappa x``.

All lengths in ``a`` and forces in ``gamma a`` (reduced units, :mod:`mdfilm.units`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

SQRT3 = float(np.sqrt(3.0))


@dataclass
class EdgePull:
    """The network's pull on a uniformly retracted film edge (reduced units)."""

    retraction: np.ndarray  #: x = 1 - W/R, (n,)
    pull: np.ndarray  #: -dU/dW (gamma a), (n,)
    radius: float  #: R: the radius of the film's area, sqrt(A_film / pi) (a)
    box: tuple  #: periodic box (Lx, Ly) (a)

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


def edge_pull(lattice, retractions=(0.0, 0.05, 0.1, 0.2, 0.3), h: float = 1e-3,
              liquid: str = "springs", regularization: float | None = None,
              weighting: str = "springs_match", gtol: float = 1e-9) -> EdgePull:
    """Measure the liquid's pull on the film edge at each retraction ``x`` (see the module
    docstring).

    Parameters
    ----------
    lattice : mdfilm.lattice.Lattice
        Its sheet particles are the rigid film; every bond with a liquid end is a spring.
    retractions : sequence of float
        ``x = 1 - W/R`` values in [0, 0.9].
    h : float
        Step of the central difference in ``x`` (springs).
    liquid : "springs" | "area"
        The liquid model (``[liquid] model``); the springs are the default.
    regularization, weighting :
        The area liquid's ``kappa`` (default: its config default) and triangle weighting
        (:meth:`mdfilm.forces.area_liquid.AreaLiquid.triangle_weights`).
    gtol : float
        Area liquid: the minimiser's tolerance on the largest free-particle force (gamma a).
    """
    if liquid not in ("springs", "area"):
        raise ValueError(f"liquid {liquid!r}: expected 'springs' or 'area'")
    X = np.asarray(lattice.positions, float)[:, :2]
    box = np.asarray(lattice.box, float)
    bonds = np.asarray(lattice.liquid_bonds, np.int64)
    n = len(X)
    sheet = np.asarray(lattice.is_sheet, bool)
    free = np.flatnonzero(~sheet)
    fixed = np.flatnonzero(sheet)
    d = X[bonds[:, 1]] - X[bonds[:, 0]]
    d -= box * np.round(d / box)  # reference bond vectors (minimum image)
    nb = len(bonds)
    rows = np.repeat(np.arange(nb), 2)
    cols = bonds.reshape(-1)
    vals = np.tile([-1.0, 1.0], nb)
    D = sp.csr_matrix((vals, (rows, cols)), shape=(nb, n))  # (D u)_b = u_j - u_i
    Df, Dc = D[:, free].tocsc(), D[:, fixed].tocsc()
    lu = spla.splu((Df.T @ Df).tocsc())
    k = 1.0 / SQRT3
    centre = X[lattice.centre_index]

    def energy(x: float) -> float:
        # film shrunk to (1 - x) about its centre: u = -x (X - centre) on the sheet
        u_c = -x * (X[fixed] - centre)
        e = 0.0
        for c in range(2):
            r = d[:, c] + Dc @ u_c[:, c]
            u_f = -lu.solve(Df.T @ r)  # the free particles' minimiser (normal equations)
            e += float(np.dot(r + Df @ u_f, r + Df @ u_f))
        return 0.5 * k * e

    def harmonic(x: float) -> np.ndarray:
        # the springs' minimiser: all positions (N, 2) for retraction x
        out = X.copy()
        u_c = -x * (X[fixed] - centre)
        out[fixed] += u_c
        for c in range(2):
            r = Dc @ u_c[:, c]
            out[free, c] += -lu.solve(Df.T @ r)
        return out

    R = float(np.sqrt(sheet.sum() * lattice.area_per_particle / np.pi))
    xs = np.asarray(retractions, float)
    if liquid == "springs":
        pull = np.array([(energy(x + h) - energy(x - h)) / (2 * h) / R for x in xs])
    else:
        pull = np.array([_area_pull(lattice, harmonic(x), x, free, fixed, centre, R,
                                    regularization, weighting, gtol) for x in xs])
    return EdgePull(retraction=xs, pull=pull, radius=R, box=(float(box[0]), float(box[1])))


def _area_pull(lattice, start, x, free, fixed, centre, R, regularization, weighting,
               gtol) -> float:
    """The area liquid's pull at retraction x: minimise over the free particles' xy from
    ``start`` (N, 2), then ``(1/R) sum_sheet f_i . (X_i - c)``."""
    from scipy.optimize import minimize

    from ..forces.area_liquid import DEFAULT_REGULARIZATION, AreaLiquid

    kappa = DEFAULT_REGULARIZATION if regularization is None else float(regularization)
    term = AreaLiquid.from_lattice(lattice, kappa, weighting)
    box = np.asarray(lattice.box, float)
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
    X0 = np.asarray(lattice.positions, float)[fixed, :2] - centre
    return float(np.sum(fbuf[0, fixed, :2] * X0)) / R
