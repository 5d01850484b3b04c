"""``hessian_sparse`` of the continuum-limit terms (issue 12): the tension-field sheet
(mdfilm.forces.tension_field, exact) and the area liquid (mdfilm.forces.area_liquid, a PSD
approximation, exact where its docstring says).

Reference: central differences of the term's forces, column by column (``-(f(x + h e_j) -
f(x - h e_j)) / 2h``). Tolerance 1e-7 of the largest matrix entry: with h = 1e-6 the rounding
error is ~ eps |f| / h ~ 1e-10 |f| and the truncation h^2 |U''''| ~ 1e-12 |H|, both far below
it, while a wrong block, a missing factor or a step across a regime kink (a jump of U'' of
order Y) errs by O(1) of |H|."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mdfilm.forces import AreaLiquid, TensionField
from mdfilm.lattice import build_lattice

from engine_fixtures import make_system, rough_configuration, small_lattice

H_FD = 1e-6
TOL = 1e-7


def _dense(term, pos, box):
    rows, cols, vals = term.hessian_sparse(pos, box)
    assert rows.dtype == np.int64 and cols.dtype == np.int64 and vals.dtype == np.float64
    n = 3 * len(pos)
    return sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).toarray()


def _fd_columns(system, term, pos, particles):
    """(3N, 3 len(particles)): FD Hessian columns of ``term`` for the dofs of ``particles``."""
    cols = []
    for i in particles:
        for a in range(3):
            out = []
            for s in (1.0, -1.0):
                p = pos.copy()
                p[i, a] += s * H_FD
                f = np.zeros_like(pos)
                system.compute(p, f, [term])
                out.append(f.ravel())
            cols.append(-(out[0] - out[1]) / (2 * H_FD))
    return np.stack(cols, axis=1)


def _check_columns(term, pos, box, lat, particles):
    system = make_system(lat, [term], pos)
    system.box = np.asarray(box, float)
    H = _dense(term, pos, box)
    dofs = (3 * np.asarray(particles)[:, None] + np.arange(3)).ravel()
    fd = _fd_columns(system, term, pos, particles)
    err = np.abs(fd - H[:, dofs]).max() / np.abs(H).max()
    assert err <= TOL, f"{term.name}: Hessian vs FD of the forces {err:.2e}"
    return H


@pytest.mark.parametrize("make", [lambda lat: TensionField.from_lattice(lat, 50.0),
                                  lambda lat: AreaLiquid.from_lattice(lat, 0.05)],
                         ids=["tension_field", "area_liquid"])
def test_hessian_sparse_is_symmetric_and_psd_on_a_wrinkled_film(make):
    # the rough scene: slopes ~ a, a folded sheet triangle, taut, wrinkled and slack sheet
    # triangles (test_new_terms checks all three are present). Symmetric to rounding (every
    # block is symmetric by construction); PSD to 1e-10 of the norm (the spec's bound:
    # eigenvalue rounding of a 864 x 864 matrix is ~1e-13 |H|)
    lat = small_lattice()
    pos = rough_configuration(lat)
    term = make(lat)
    H = _dense(term, pos, lat.box)
    norm = np.abs(H).max()
    assert norm > 0
    assert np.abs(H - H.T).max() <= 1e-12 * norm
    assert np.linalg.eigvalsh(0.5 * (H + H.T)).min() >= -1e-10 * np.linalg.norm(H, 2)


def test_tension_field_hessian_is_exact_on_a_uniformly_stretched_film():
    # every triangle taut: material + geometric stiffness is the whole Hessian. A deformed
    # box (the affine map of the periodic lattice) so that the whole film is uniformly
    # strained; every particle's columns
    lat = build_lattice(8, None, film_radius=100.0)
    F2 = np.diag([1.01, 1.004])
    pos = lat.positions.copy()
    pos[:, :2] = lat.positions[:, :2] @ F2.T
    box = np.asarray(lat.box) * np.diag(F2)
    tf = TensionField.from_lattice(lat, 50.0)
    H = _check_columns(tf, pos, box, lat, np.arange(lat.n))
    assert np.abs(H[2::3, 2::3]).max() > 0  # the tension's out-of-plane (geometric) stiffness


def test_tension_field_hessian_is_exact_in_every_regime():
    # the rough scene's taut, wrinkled and slack triangles: the relaxed energy's Hessian is
    # PSD in each regime, so hessian_sparse is the exact one there (none of these triangles
    # lies within the FD step of a regime boundary: a kink would show as an O(1) error)
    lat = small_lattice()
    pos = rough_configuration(lat)
    sheet = np.flatnonzero(lat.is_sheet)
    _check_columns(TensionField.from_lattice(lat, 50.0), pos, lat.box, lat, sheet)


def test_area_liquid_hessian_normal_part_is_exact_for_any_triangle():
    # per triangle, the approximation is the exact normal-normal part of the area's Hessian
    # (kappa = 0): N^T (H_fd - H) N = 0 with N the three vertices' normals, on random 3-D
    # triangles; the in-plane remainder is what is left out, and it is not zero
    lat = small_lattice()
    rng = np.random.default_rng(3)
    box = np.array([1e3, 1e3])
    for _ in range(5):
        pos = np.zeros((lat.n, 3))
        pos[:3] = rng.normal(size=(3, 3))
        al = AreaLiquid(np.array([[0, 1, 2]]), np.ones(1), np.zeros(1), 0.0)
        system = make_system(lat, [al], pos)
        system.box = box
        H = _dense(al, pos, box)[:9, :9]
        fd = _fd_columns(system, al, pos, [0, 1, 2])[:9]
        m = np.cross(pos[1] - pos[0], pos[2] - pos[0])
        N = np.kron(np.eye(3), (m / np.linalg.norm(m))[:, None])  # (9, 3)
        assert np.abs(N.T @ (fd - H) @ N).max() <= TOL * np.abs(H).max()
        assert np.abs(fd - H).max() > 0.1 * np.abs(H).max()  # the dropped in-plane part


@pytest.mark.parametrize("kappa, shape", [(0.0, "perturbed"), (0.05, "equilateral")])
def test_area_liquid_hessian_is_exact_for_liquid_particles_on_a_flat_film(kappa, shape):
    # the null-Lagrangian cancellation (see AreaLiquid.hessian_sparse): on a flat mesh every
    # liquid particle's column is exact, with kappa = 0 for any in-plane shape and with the
    # regulariser on the equilateral lattice (here dilated by 1 %: any scale)
    lat = small_lattice()
    pos = lat.positions.copy()
    box = np.asarray(lat.box, float)
    if shape == "perturbed":
        pos[:, :2] += np.random.default_rng(5).uniform(-0.15, 0.15, size=(lat.n, 2))
    else:
        pos *= 1.01
        box = box * 1.01
    al = AreaLiquid.from_lattice(lat, kappa)
    liquid = np.flatnonzero(~lat.is_sheet)
    H = _check_columns(al, pos, box, lat, liquid)
    # and the test is not empty: the liquid's in-plane stiffness is the regulariser's
    # (zero without it), the out-of-plane one the tension's
    inplane = H[0::3, 0::3][np.ix_(liquid, liquid)]
    assert (np.abs(inplane).max() > 1e-3) == (kappa > 0)
    assert np.abs(H[2::3, 2::3]).max() > 0.5


def test_area_liquid_regulariser_hessian_is_exact_on_an_equilateral_triangle():
    # the regulariser alone (weight 0, kappa = 1) on one equilateral triangle of random size
    # and orientation in 3-D: its whole 9x9 Hessian is exact (Q = S - 4 sqrt3 A and dQ vanish
    # there). On the lattice its in-plane area part cancels between triangles (the test
    # above cannot see it); here it does not
    lat = small_lattice()
    rng = np.random.default_rng(7)
    box = np.array([1e3, 1e3])
    X = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, np.sqrt(3) / 2, 0.0]])
    for _ in range(3):
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        Q *= np.sign(np.linalg.det(Q))  # a rotation: the triangle keeps its orientation
        pos = np.zeros((lat.n, 3))
        pos[:3] = rng.uniform(0.5, 2.0) * X @ Q.T + rng.normal(size=3)
        al = AreaLiquid(np.array([[0, 1, 2]]), np.zeros(1), np.zeros(1), 1.0)
        system = make_system(lat, [al], pos)
        system.box = box
        H = _dense(al, pos, box)[:9, :9]
        fd = _fd_columns(system, al, pos, [0, 1, 2])[:9]
        assert np.abs(fd - H).max() <= TOL * np.abs(H).max()
