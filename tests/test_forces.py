"""Forces are the exact negative gradient of the energies, term by term and together, on a
rough configuration with large slopes, a folded triangle and contact pairs; internal terms
obey Newton's third law; the gravity terms weigh the lifted volume they report."""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm.forces import TERMS
from mdfilm.forces._kernels import min_image

from engine_fixtures import (all_terms, continuum_terms, fd_forces, make_system,
                             rough_configuration, small_lattice)

# Central differences with h = 1e-6: truncation error ~ h^2 |U'''| ~ 1e-12 * (stiffness ~1e2),
# rounding ~ eps |U| / h ~ 1e-16 * 1e3 / 1e-6 = 1e-7 absolute; both below 1e-6 of the largest
# force component (~1e1 - 1e2), the tolerance the issue asks for.
H = 1e-6
TOL = 1e-6


@pytest.fixture(scope="module")
def scene():
    lat = small_lattice()
    pos = rough_configuration(lat)
    terms = all_terms(lat) + continuum_terms(lat)
    return lat, terms, pos


def _fd_check(system, pos, terms):
    f, fd = fd_forces(system, pos, terms, h=H)
    scale = np.abs(f).max()
    return np.abs(fd - f).max() / scale, scale


def test_scene_has_the_hard_features(scene):
    lat, terms, pos = scene
    tris = lat.sheet_triangles
    d1 = pos[tris[:, 1], :2] - pos[tris[:, 0], :2]
    d2 = pos[tris[:, 2], :2] - pos[tris[:, 0], :2]
    area = 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    assert (area < 0).sum() >= 1, "no folded triangle"
    contact = next(t for t in terms if t.name == "contact")
    contact.nlist.build(pos)
    pr = contact.nlist.pairs
    d = pos[pr[:, 1]] - pos[pr[:, 0]]
    r = np.linalg.norm(d, axis=1)
    assert (r < contact.cutoff).sum() >= 1, "no contact pair inside the cut-off"
    # large slopes: some sheet bonds steeper than 45 degrees
    b = lat.sheet_bonds
    dz = np.abs(pos[b[:, 1], 2] - pos[b[:, 0], 2])
    assert (dz > 0.7).sum() > 5
    ind = next(t for t in terms if t.name == "indenter")
    rr = np.linalg.norm(pos - np.array([0, 0, ind.cz]), axis=1)
    assert (rr < ind.radius).sum() >= 1


@pytest.mark.parametrize("name", list(TERMS))
def test_force_is_minus_gradient_per_term(scene, name):
    lat, terms, pos = scene
    term = next(t for t in terms if t.name == name)
    system = make_system(lat, terms, pos)
    err, scale = _fd_check(system, pos, [term])
    assert scale > 0, f"{name} exerts no force in the test scene"
    assert err <= TOL, f"{name}: FD error {err:.2e} relative to max force {scale:.2e}"


def test_force_is_minus_gradient_all_terms(scene):
    lat, terms, pos = scene
    system = make_system(lat, terms, pos)
    err, scale = _fd_check(system, pos, terms)
    assert err <= TOL, f"all terms: FD error {err:.2e}"


def test_internal_terms_exert_no_net_force(scene):
    lat, terms, pos = scene
    system = make_system(lat, terms, pos)
    internal = [t for t in terms if t.internal]
    assert {t.name for t in internal} == {"stretch", "bending", "liquid_springs", "contact",
                                          "tension_field", "area_liquid", "sheet_shape"}
    for t in internal:
        f = np.zeros_like(pos)
        system.compute(pos, f, [t])
        net = np.abs(f.sum(axis=0)).max()
        assert net <= 1e-10 * np.abs(f).max(), f"{t.name}: net force {net:.2e}"


@pytest.mark.parametrize("name", ["gravity_linear", "tilted_gravity"])
def test_gravity_weighs_the_volume_it_reports(scene, name):
    # sum_i f_z = rho g V exactly, for the V each gravity term defines (Archimedes)
    lat, terms, pos = scene
    term = next(t for t in terms if t.name == name)
    system = make_system(lat, terms, pos)
    f = np.zeros_like(pos)
    system.compute(pos, f, [term])
    V = term.volume(pos, lat.box)
    assert f[:, 2].sum() == pytest.approx(term.weight_density * V, rel=1e-12)


def test_tilted_gravity_equals_linear_when_flat():
    lat = small_lattice()
    pos = lat.positions.copy()
    pos[:, 2] = 0.01 * np.random.default_rng(0).standard_normal(lat.n)
    terms = all_terms(lat)
    system = make_system(lat, terms, pos)
    lin = next(t for t in terms if t.name == "gravity_linear")
    til = next(t for t in terms if t.name == "tilted_gravity")
    # on the flat lattice every particle owns 6 triangles / 3 = sqrt(3)/2 of area: the volumes
    # agree to first order in z (they differ by the centroid averaging, O(z^2 / z) ~ 1e-2 here)
    assert til.volume(pos, lat.box) == pytest.approx(lin.volume(pos, lat.box), rel=0.05)
    pos[:, 2] = -0.3
    assert til.volume(pos, lat.box) == pytest.approx(lin.volume(pos, lat.box), rel=1e-12)


def test_indenter_reaction_is_minus_the_force_on_particles(scene):
    lat, terms, pos = scene
    ind = next(t for t in terms if t.name == "indenter")
    system = make_system(lat, terms, pos)
    f = np.zeros_like(pos)
    system.compute(pos, f, [ind])
    assert ind.force > 0
    np.testing.assert_allclose(ind.reaction, -f.sum(axis=0), rtol=1e-12, atol=1e-14)


def test_bending_is_zero_for_any_flat_sheet():
    lat = small_lattice()
    terms = all_terms(lat)
    bend = next(t for t in terms if t.name == "bending")
    for angle in (0.0, 0.3, 1.1):
        c, s = np.cos(angle), np.sin(angle)
        pos = lat.positions @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
        pos[:, 2] = 0.4  # a flat sheet lifted, rotated in plane
        system = make_system(lat, terms, pos)
        f = np.zeros_like(pos)
        assert system.compute(pos, f, [bend]) == pytest.approx(0.0, abs=1e-12)
        assert np.abs(f).max() < 1e-12


def test_contact_excludes_exactly_the_bonded_pairs(scene):
    lat, terms, pos = scene
    contact = next(t for t in terms if t.name == "contact")
    bonded = {tuple(sorted(b)) for b in lat.sheet_bonds.tolist()}
    # compress the whole sheet to 0.5 a spacing: every sheet pair is now inside the cut-off
    p = lat.positions.copy()
    p[:, :2] *= 0.5
    contact.nlist.build(p)
    got = {tuple(x) for x in contact.nlist.pairs.tolist()}
    assert not (got & bonded), "a bonded pair is in the contact list"
    sheet = np.flatnonzero(lat.is_sheet)
    expect = set()
    for ii, i in enumerate(sheet):
        for j in sheet[ii + 1:]:
            dx = min_image(p[j, 0] - p[i, 0], lat.box[0], 1 / lat.box[0])
            dy = min_image(p[j, 1] - p[i, 1], lat.box[1], 1 / lat.box[1])
            if dx * dx + dy * dy < contact.nlist.rlist**2 and (i, j) not in bonded:
                expect.add((int(i), int(j)))
    assert got == expect
    # hinge wings (i, l) are not excluded: they are in the list when close
    wing = {tuple(sorted((h[0], h[3]))) for h in lat.hinges.tolist()}
    assert wing & got
