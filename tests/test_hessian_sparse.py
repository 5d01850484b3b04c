"""Each term's ``hessian_sparse`` (the Newton solver's preconditioner, mdfilm.hessian): equal
to the central difference of the term's own forces where the approximation is exact
(tensile bonds, springs, gravity, the indenter's and a contact pair's normal stiffness, a
flat hinge, flat tilted gravity), symmetric positive semi-definite everywhere, and a term
without one is never skipped."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from mdfilm.forces import Term
from mdfilm.hessian import stiff_hessian
from mdfilm.system import System

from engine_fixtures import all_terms, continuum_terms, rough_configuration, small_lattice

# Central differences of the forces along v with step h = 1e-5 (a): truncation ~ h^2 |U''''|
# ~ 1e-10 x the stiffness, rounding ~ eps |f| / h ~ 1e-16 x 1e2 / 1e-5 = 1e-9 absolute; both
# far below 1e-6 of the largest |H v| component (~1 - 1e2), the tolerance used.
H_STEP = 1e-5
TOL = 1e-6


@pytest.fixture(scope="module")
def lat():
    return small_lattice()


def _term(lat, name, **kw):
    return next(t for t in all_terms(lat, **kw) if t.name == name)


def _dense(term, pos, box):
    r, c, v = term.hessian_sparse(pos, box)
    assert r.dtype == np.int64 and c.dtype == np.int64 and v.dtype == np.float64
    n = 3 * len(pos)
    M = np.zeros((n, n))
    np.add.at(M, (r, c), v)
    return M


def _fd_hv(system, term, pos, v):
    fa, fb = np.zeros_like(pos), np.zeros_like(pos)
    system.compute(pos + H_STEP * v, fa, terms=[term])
    system.compute(pos - H_STEP * v, fb, terms=[term])
    return ((fb - fa) / (2 * H_STEP)).reshape(-1)


def _check_exact(lat, term, pos, directions, box=None):
    box = lat.box if box is None else box
    system = System(pos, box, [term], is_sheet=lat.is_sheet)
    M = _dense(term, pos, box)
    for v in directions:
        hv = _fd_hv(system, term, pos, v)
        scale = np.abs(hv).max()
        assert scale > 1e-3, f"{term.name}: the direction does not load the term"
        err = np.abs(M @ v.reshape(-1) - hv).max() / scale
        assert err <= TOL, (term.name, err)


def _random_directions(n, k=3, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.standard_normal((n, 3)) for _ in range(k)]


def test_stretch_is_exact_for_tensile_bonds(lat):
    # the lattice stretched by 5 % with small perturbations: every sheet bond longer than its
    # rest length, where the bond Hessian k e e^T + k (1 - r0/r)(I - e e^T) is PSD and kept
    rng = np.random.default_rng(2)
    box = 1.05 * lat.box
    pos = lat.positions * 1.05
    pos[:, :2] += rng.uniform(-0.01, 0.01, (lat.n, 2))
    pos[:, 2] += rng.uniform(-0.1, 0.1, lat.n)
    t = _term(lat, "stretch")
    d = pos[t.bonds[:, 1]] - pos[t.bonds[:, 0]]
    d[:, :2] -= box * np.round(d[:, :2] / box)
    assert (np.linalg.norm(d, axis=1) > t.rest_length).all()
    _check_exact(lat, t, pos, _random_directions(lat.n), box=box)


@pytest.mark.parametrize("name", ["liquid_springs", "gravity_linear"])
def test_springs_and_linear_gravity_are_exact_anywhere(lat, name):
    _check_exact(lat, _term(lat, name), rough_configuration(lat), _random_directions(lat.n))


def test_bending_is_exact_for_flat_hinges(lat):
    # the flat, unstrained lattice: C (4/3) g g^T (x) n n^T is the hinge's exact Hessian
    _check_exact(lat, _term(lat, "bending"), lat.positions.copy(), _random_directions(lat.n))


def test_tilted_gravity_is_exact_when_flat(lat):
    # z = 0 with in-plane perturbations (every triangle still counter-clockwise): the
    # in-plane and mixed parts of (1/2) rho g A zbar^2 vanish with zbar, the zz one is kept
    pos = lat.positions.copy()
    pos[:, :2] += np.random.default_rng(3).uniform(-0.1, 0.1, (lat.n, 2))
    _check_exact(lat, _term(lat, "tilted_gravity"), pos, _random_directions(lat.n))


def _radial(pos, box, centre, members):
    """Unit displacements of ``members`` along their minimum-image direction from
    ``centre`` (3,), zero elsewhere."""
    v = np.zeros_like(pos)
    d = pos[members] - centre
    d[:, :2] -= box * np.round(d[:, :2] / box)
    v[members] = d / np.linalg.norm(d, axis=1)[:, None]
    return v


def test_indenter_normal_stiffness_is_exact(lat):
    # along each particle's own radius the sphere's Hessian is 2 K p (the transverse
    # -K p^2 / r is clipped, so only radial directions are exact)
    t = _term(lat, "indenter", indenter_depth=1.0, indenter_radius=2.5)
    pos = rough_configuration(lat)
    c = np.array([t.cx, t.cy, t.cz])
    d = pos - c
    d[:, :2] -= lat.box * np.round(d[:, :2] / lat.box)
    inside = np.flatnonzero(np.linalg.norm(d, axis=1) < t.radius)
    assert len(inside) >= 3
    rng = np.random.default_rng(4)
    dirs = [_radial(pos, lat.box, c, inside) * rng.uniform(0.5, 1.5, (lat.n, 1))
            for _ in range(2)]
    _check_exact(lat, t, pos, dirs)
    # rank one per particle inside: the transverse part is clipped, not kept with its size
    assert np.linalg.matrix_rank(_dense(t, pos, lat.box)) == len(inside)


def test_contact_normal_stiffness_is_exact_for_a_close_pair(lat):
    # a non-bonded sheet pair 0.6 a apart, beyond r_c / 2 = 0.45 a where U'' > 0 is kept (r_c
    # = 0.9 a: the pair is the only one in range); moving one end along the pair's axis sees
    # only the normal stiffness
    t = _term(lat, "contact", contact_cutoff=0.9)
    pos = lat.positions.copy()
    c = lat.centre_index
    p = c + 2 * lat.nx  # a second neighbour: not bonded
    pos[p] = pos[c] + np.array([0.0, 0.0, 0.6])
    v = _radial(pos, lat.box, pos[c], np.array([p]))
    t.nlist.update(pos)
    d = pos[t.nlist.pairs[:, 1]] - pos[t.nlist.pairs[:, 0]]
    d[:, :2] -= lat.box * np.round(d[:, :2] / lat.box)
    assert (np.linalg.norm(d, axis=1) < t.cutoff).sum() == 1
    _check_exact(lat, t, pos, [v])


def test_every_term_is_symmetric_psd_in_a_rough_configuration(lat):
    # the rough scene: compressed and stretched bonds, large slopes, a folded triangle, a
    # contact pair and a particle in the sphere (the true Hessians are indefinite there).
    # Symmetric up to the rounding of the products (kn - kt) e_a e_b taken in either order
    # (a few eps |M|: 1e-14 |M|); eigenvalues of a symmetric matrix are computed to
    # ~eps |M| x N: -1e-10 |M| allows that.
    pos = rough_configuration(lat)
    terms = all_terms(lat)
    for t in terms:
        M = _dense(t, pos, lat.box)
        norm = np.abs(M).max()
        assert norm > 0.0, t.name
        assert np.abs(M - M.T).max() <= 1e-14 * norm, t.name
        assert np.linalg.eigvalsh(M).min() >= -1e-10 * norm, t.name
    total = stiff_hessian(SimpleNamespace(terms=terms, pos=pos, box=lat.box), shift=1e-3)
    S = total.toarray()
    assert np.allclose(S, S.T, rtol=0, atol=1e-12 * np.abs(S).max())
    assert np.linalg.eigvalsh(S).min() >= 1e-3 * (1 - 1e-6)


def test_stiff_hessian_sums_the_terms_and_the_shift(lat):
    pos = rough_configuration(lat)
    terms = all_terms(lat)
    S = stiff_hessian(SimpleNamespace(terms=terms, pos=pos, box=lat.box), shift=0.5).toarray()
    ref = sum(_dense(t, pos, lat.box) for t in terms) + 0.5 * np.eye(3 * lat.n)
    assert np.allclose(S, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_a_term_without_hessian_sparse_is_never_skipped(lat):
    class NoSparse(Term):
        name = "no_sparse"

    system = SimpleNamespace(terms=all_terms(lat)[:1] + [NoSparse()], pos=lat.positions,
                             box=lat.box)
    with pytest.raises(NotImplementedError, match="NoSparse.hessian_sparse"):
        stiff_hessian(system)


def test_stiff_hessian_covers_the_continuum_models(lat):
    # issue 12's tension_field and area_liquid replace stretch and liquid_springs; with them
    # the Newton preconditioner must still assemble (each term's own hessian_sparse, tested
    # against differences in test_new_terms_hessian.py): symmetric, PSD + shift, and the sum
    # of the terms' matrices (same tolerances as above).
    pos = rough_configuration(lat)
    swap = {"stretch", "liquid_springs"}
    terms = [t for t in all_terms(lat) if t.name not in swap] + continuum_terms(lat)
    S = stiff_hessian(SimpleNamespace(terms=terms, pos=pos, box=lat.box), shift=1e-3).toarray()
    ref = sum(_dense(t, pos, lat.box) for t in terms) + 1e-3 * np.eye(3 * lat.n)
    assert np.allclose(S, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert np.linalg.eigvalsh(S).min() >= 1e-3 * (1 - 1e-6)


def test_bending_is_exact_for_flat_hinges_on_a_graded_mesh():
    # On an irregular mesh each hinge's own flat gradient g (mdfilm.forces.bending
    # ._flat_hinge_gradient) makes C w g g^T (x) n n^T the exact Hessian of the flat sheet's
    # hinges; with the lattice's constants it was a factor ~s^2 off for hinges of side s
    # (s ~ 0.2 a at the tiny graded film's probe: ~25x too soft there). Same tolerance.
    from mdfilm.config import parse_config
    from mdfilm.forces.bending import Bending
    from mdfilm.scene import Scene
    from test_graded import graded_config

    scene = Scene.from_config(parse_config(graded_config()))
    mesh = scene.mesh
    assert not mesh.uniform
    t = Bending.build(scene)
    assert not t.uniform and t.C > 0
    pos = np.zeros((mesh.n, 3))
    pos[:, :2] = mesh.positions[:, :2]
    lat = SimpleNamespace(box=mesh.box, is_sheet=mesh.is_sheet)
    # random directions of every particle, and pure z ones (the part that the lattice's
    # g = (1, -1, -1, 1) got wrong; in-plane parts are zero at a flat state)
    dirs = _random_directions(mesh.n, k=2, seed=7)
    z = np.zeros((mesh.n, 3))
    z[:, 2] = np.random.default_rng(8).standard_normal(mesh.n)
    _check_exact(lat, t, pos, dirs + [z])


def test_bending_stays_bounded_where_the_slack_sheet_crushes_a_triangle():
    # The tension-field sheet has no stiffness in compression, so a triangle can collapse
    # (measured on the R/l_c = 8 graded film: two nodes 0.49 a apart in the reference at
    # 9.4e-4 a). Flat-hinge gradients g ~ 1/h of the *current* wing heights then gave a
    # diagonal of 5.8e18 gamma, and CHOLMOD refused the matrix; taken at the reference
    # (Bending.reference) the matrix is that of the uncrushed hinges: the crushed sheet is
    # still flat, so the normals (the current triangles') are the same too, and the two
    # matrices agree to rounding (1e-12 of the largest entry).
    from mdfilm.config import parse_config
    from mdfilm.forces.bending import Bending
    from mdfilm.scene import Scene
    from test_graded import graded_config

    scene = Scene.from_config(parse_config(graded_config()))
    mesh = scene.mesh
    t = Bending.build(scene)
    assert t.reference is not None
    pos = np.zeros((mesh.n, 3))
    pos[:, :2] = mesh.positions[:, :2]
    ref_max = np.abs(t.hessian_sparse(pos, mesh.box)[2]).max()
    i, j = (int(v) for v in t.hinges[len(t.hinges) // 2, :2])  # a wing and an edge end
    assert mesh.is_sheet[i] and mesh.is_sheet[j]
    crushed = pos.copy()
    crushed[i, :2] = pos[j, :2] + 1e-6 * (pos[i, :2] - pos[j, :2])
    vals = t.hessian_sparse(crushed, mesh.box)[2]
    assert np.isfinite(vals).all()
    ref_vals = t.hessian_sparse(pos, mesh.box)[2]
    assert np.abs(vals - ref_vals).max() <= 1e-12 * ref_max
