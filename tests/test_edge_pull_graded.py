"""The liquid's pull on a retracted film edge on graded meshes (issue 24, must-show 3):
mdfilm.analysis.model_limits.edge_pull with the cotangent springs and the area liquid.

The film is a rigid disc of radius R = 10 shrunk to W = (1 - x) R; the liquid relaxes in the
plane. The continuum prediction for a spring (harmonic) liquid held at a rim r = L is
2 pi gamma R [1 + x + 2x/((L/R)^2 - 1)] (edge_pull_annulus); a true liquid pulls with
2 pi gamma W. Lengths in a, forces in gamma a. The meshes are those of the issue: fine at the
edge (0.3 in the band R - 2 < r < R + 1), 0.5 in the film, 1.0 far out in the bath, growth 1.2
(0.3 at the probe axis, irrelevant to a rigid film).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mdfilm.analysis.model_limits import edge_pull, edge_pull_annulus, perimeter_chord_share
from mdfilm.lattice import lattice_for_domain
from mdfilm.mesh import Mesh, graded_disc_mesh
from mdfilm.units import SQRT3

R = 10.0
#: the issue's sizes; ``refine`` scales every size and the grading slope growth - 1, so that
#: refine = 0.5 is the same size field halved everywhere
SIZES = dict(min_spacing=0.3, film_spacing=0.5, spacing=1.0, edge_spacing=0.3)
GROWTH = 1.2
BAND = (R - 2.0, R + 1.0)
RIMS = (1.3, 1.5, 2.0, 3.0, 5.0)  # L / R of the pinned ring
XS = (0.05, 0.1, 0.2)
TOL = 0.02  # the tolerance


def graded(half_width: float, refine: float = 1.0) -> Mesh:
    """The issue's graded mesh; ``refine`` scales every size and the grading slope."""
    return graded_disc_mesh(half_width, R, SIZES, growth=GROWTH, edge_band=BAND, refine=refine)


def chord_term(mesh: Mesh) -> float:
    """The liquid-side shares the springs leave out (:func:`perimeter_chord_share`)."""
    return perimeter_chord_share(mesh)


@pytest.fixture(scope="module")
def wide():
    """Box [-52, 52)^2 (16,126 nodes, 13,413 of them liquid): room for a rim at 5 R."""
    return graded(52.0)


@pytest.fixture(scope="module")
def pair():
    """The issue's mesh and the same size field halved, in the box [-16, 16)^2 (5,002 and
    19,365 nodes; 2,289 and 8,937 liquid: the sheet's are held and cost only the meshing)."""
    return graded(16.0), graded(16.0, 0.5)


# ------------------------------------------------------------------ the lattice is unchanged
def _edge_pull_e6b0510(lattice, xs, h=1e-3, liquid="springs", regularization=None, gtol=1e-9):
    """edge_pull(lattice, ...) as it was at commit e6b0510 (before the general mesh), verbatim
    but for the unused options: the reference the lattice's numbers must keep."""
    from scipy.optimize import minimize

    from mdfilm.forces.area_liquid import DEFAULT_REGULARIZATION, AreaLiquid

    X = np.asarray(lattice.positions, float)[:, :2]
    box = np.asarray(lattice.box, float)
    bonds = np.asarray(lattice.liquid_bonds, np.int64)
    n = len(X)
    sheet = np.asarray(lattice.is_sheet, bool)
    free, fixed = np.flatnonzero(~sheet), np.flatnonzero(sheet)
    d = X[bonds[:, 1]] - X[bonds[:, 0]]
    d -= box * np.round(d / box)
    nb = len(bonds)
    D = sp.csr_matrix((np.tile([-1.0, 1.0], nb), (np.repeat(np.arange(nb), 2),
                                                   bonds.reshape(-1))), shape=(nb, n))
    Df, Dc = D[:, free].tocsc(), D[:, fixed].tocsc()
    lu = spla.splu((Df.T @ Df).tocsc())
    k = 1.0 / SQRT3
    centre = X[lattice.centre_index]

    def energy(x):
        u_c = -x * (X[fixed] - centre)
        e = 0.0
        for c in range(2):
            r = d[:, c] + Dc @ u_c[:, c]
            u_f = -lu.solve(Df.T @ r)
            e += float(np.dot(r + Df @ u_f, r + Df @ u_f))
        return 0.5 * k * e

    def harmonic(x):
        out = X.copy()
        u_c = -x * (X[fixed] - centre)
        out[fixed] += u_c
        for c in range(2):
            out[free, c] += -lu.solve(Df.T @ (Dc @ u_c[:, c]))
        return out

    Rf = float(np.sqrt(sheet.sum() * lattice.area_per_particle / np.pi))
    if liquid == "springs":
        return np.array([(energy(x + h) - energy(x - h)) / (2 * h) / Rf for x in xs])
    kappa = DEFAULT_REGULARIZATION if regularization is None else float(regularization)
    term = AreaLiquid.from_lattice(lattice, kappa, "springs_match")
    out = []
    for x in xs:
        start = harmonic(x)
        pos = np.zeros((n, 3))
        pos[:, :2] = start
        fbuf, ebuf = np.zeros((1, n, 3)), np.zeros(1)

        def fun(q):
            pos[free, :2] = q.reshape(-1, 2)
            fbuf[:] = 0.0
            e = term.compute(pos, box, fbuf, ebuf)
            return e, -fbuf[0, free, :2].ravel()

        res = minimize(fun, start[free].ravel(), jac=True, method="L-BFGS-B",
                       options={"maxiter": 50000, "maxcor": 30, "gtol": gtol, "ftol": 1e-15})
        fun(res.x)
        out.append(float(np.sum(fbuf[0, fixed, :2] * (X[fixed] - centre))) / Rf)
    return np.array(out)


def test_lattice_numbers_are_unchanged():
    # on the lattice (uniform) edge_pull keeps the constant k = 1/sqrt3 and its R: the numbers
    # of the code before the general mesh, to 1e-12 (the bound; they agree bit for bit
    # since the lattice takes the same arithmetic path). R = 5 a in a 20 a box (480 particles).
    lat = lattice_for_domain(10.0, 1.0, 5.0)
    xs = (0.0, 0.1, 0.3)
    new = edge_pull(lat, xs)
    np.testing.assert_allclose(new.pull, _edge_pull_e6b0510(lat, xs), rtol=1e-12, atol=0)
    assert new.radius == pytest.approx(np.sqrt(lat.n_sheet * np.sqrt(3) / 2 / np.pi), rel=1e-15)
    assert new.bath_radius == pytest.approx(np.sqrt(lat.box[0] * lat.box[1] / np.pi), rel=1e-15)
    for kappa, x in ((0.0, (0.0, 0.2)), (None, (0.2,))):
        new = edge_pull(lat, x, liquid="area", regularization=kappa)
        np.testing.assert_allclose(new.pull, _edge_pull_e6b0510(lat, x, liquid="area",
                                                                regularization=kappa),
                                   rtol=1e-12, atol=0)


# ------------------------------------------------------------------ exact at x = 0
def test_unretracted_pull_is_the_hole_plus_the_chords_share(pair):
    # With the cotangent weights the identity is the liquid's minimiser and its energy the
    # liquid's area, less the chords' (sheet bonds') liquid-side shares C: the pull at x = 0 is
    # exactly 2 pi R + 2 C / R (R the polygon's equal-area radius), for the springs with or
    # without a rim and for the area liquid (springs_match: its flat forces are the springs').
    # Tolerance 1e-9: rounding of the sparse solves and of the central difference (measured
    # 3e-14). A constant k = 1/sqrt3 on the same mesh misses it by 0.8 % (checked: > 1e-3).
    mesh = pair[0]
    C = chord_term(mesh)
    p = edge_pull(mesh, (0.0,))
    want = 2 * np.pi * p.radius + 2 * C / p.radius
    assert p.radius == pytest.approx(R, rel=1e-4)  # the edge ring lies on r = R
    assert C / (np.pi * p.radius**2) == pytest.approx(0.3 / (2 * SQRT3 * R), rel=0.1)
    assert p.pull[0] == pytest.approx(want, rel=1e-9)
    assert edge_pull(mesh, (0.0,), rim=1.3 * R).pull[0] == pytest.approx(want, rel=1e-9)
    for kappa in (0.0, 0.01):
        area = edge_pull(mesh, (0.0,), liquid="area", regularization=kappa)
        assert area.pull[0] == pytest.approx(want, rel=1e-9)
    flat = dataclasses.replace(mesh, bond_cot=np.full(len(mesh.bonds), 1.0 / SQRT3))
    assert abs(edge_pull(flat, (0.0,)).pull[0] / want - 1) > 1e-3


# ------------------------------------------------------------------ (a) the pinned ring
def test_springs_follow_the_annulus_on_a_pinned_ring(wide):
    # Every liquid node at r >= rim held: the formula's boundary. L is the equal-area radius
    # of the free region's outer polygon (bath_radius: the first held ring, at or beyond the
    # rim, within one element of it). Tolerance 2 % (the issue's). Expected error: the
    # chords' share C/(pi R^2) = 0.9 % at x = 0 (exact, see above; it falls as (1 - x) against
    # the growing formula) and the held polygon's jaggedness in the uniform far field (h = 1);
    # measured 0.4-0.9 %. With L = the nominal rim instead it would be 2.4 % off at rim 1.5 R
    # (first held ring 0.65 beyond it).
    for rho in RIMS:
        p = edge_pull(wide, XS, rim=rho * R)
        assert rho * R <= p.bath_radius < rho * R + SIZES["spacing"]
        ratio = p.pull / edge_pull_annulus(p.retraction, p.radius, p.bath_radius)
        assert np.abs(ratio - 1).max() <= TOL, (rho, ratio)
        # and it is the network's shear, not the hole: well above a liquid's 2 pi W
        assert (p.over_liquid > 1 + XS[0]).all()


# ------------------------------------------------------------------ (b) the area liquid
def test_area_liquid_pulls_like_a_liquid(pair):
    # A liquid pulls with 2 pi gamma W. Tolerance 2 % (the issue's): the chords' share
    # C/(pi R^2) = 0.9 % is common to both kappas (see the x = 0 test).
    mesh = pair[0]
    base = edge_pull(mesh, (0.0,)).over_liquid[0]  # the springs' = the area liquid's at x = 0
    # kappa = 0: a flat mesh's area does not depend on the free nodes, so pull / W is exactly
    # constant (1e-9: rounding)
    a0 = edge_pull(mesh, (0.0,) + XS, liquid="area", regularization=0.0)
    np.testing.assert_allclose(a0.over_liquid, base, rtol=1e-9)
    assert abs(base - 1) <= TOL
    # kappa = 0.01 (the default): the regulariser resists the liquid mesh's shear, an extra
    # ~kappa x (measured 0.29 % at x = 0.1, 0.58 % at 0.2; bound 10 kappa x)
    a = edge_pull(mesh, XS[1:], liquid="area", regularization=0.01)
    assert (np.abs(a.over_liquid - 1) <= TOL).all(), a.over_liquid
    extra = a.over_liquid - base
    assert (extra > 0).all() and (extra <= 10 * 0.01 * np.asarray(XS[1:])).all(), extra
    # on a pinned ring at 1.3 R (closer than this box's L = 1.8 R) the liquid is sheared more,
    # so the regulariser's extra is larger (measured 0.68 % against 0.58 %; the held ring's
    # reaction, counted by mistake, would make it 0.13 %)
    ring = edge_pull(mesh, XS[2:], liquid="area", regularization=0.01, rim=1.3 * R)
    assert abs(ring.over_liquid[0] - 1) <= TOL
    assert ring.over_liquid[0] - base > extra[-1]


# ------------------------------------------------------------------ (c) mesh convergence
def test_halving_the_mesh_moves_the_pull_less_than_the_tolerance(pair):
    # All sizes and the grading slope halved. Tolerance 2 % ((a)'s) on the change; measured
    # 0.4 % (periodic box: the same box, so the pulls themselves are compared) and 0.4 %
    # (pinned ring at 1.3 R: measured / formula compared, since the first held ring moves
    # from 13.16 to 13.04). The error against the formula is first order (the chords' share):
    # it must shrink.
    coarse, fine = pair
    pc, pf = edge_pull(coarse, XS), edge_pull(fine, XS)
    assert np.abs(pf.pull / pc.pull - 1).max() <= TOL
    rc, rf = (edge_pull(m, XS, rim=1.3 * R) for m in pair)
    qc = rc.pull / edge_pull_annulus(rc.retraction, rc.radius, rc.bath_radius)
    qf = rf.pull / edge_pull_annulus(rf.retraction, rf.radius, rf.bath_radius)
    assert np.abs(qf / qc - 1).max() <= TOL
    assert (np.abs(qf - 1) < np.abs(qc - 1)).all(), (qc, qf)
