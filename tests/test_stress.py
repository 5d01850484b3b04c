"""Membrane stress: a relaxed flat film carries gamma, affine deformations match linear
elasticity of the spring lattice, and the radial/azimuthal projection works on tilted planes.

Reduced units throughout (a = 1, gamma = 1).
"""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm.analysis.stress import (contract, membrane_stress, polar_basis, radial_bins,
                                    resolve_polar, stress_profile, vertex_areas,
                                    vertex_normals)
from mdfilm.forces import LiquidSprings, Stretch
from mdfilm.integrate import FIRE
from mdfilm.lattice import build_lattice
from mdfilm.system import System

SQRT3 = np.sqrt(3.0)
NU = 1.0 / 3.0  # the triangular spring lattice's Poisson ratio


def _voigt(S):
    """3x3 -> (6,) in the xx, yy, zz, xy, xz, yz order."""
    return np.array([S[0, 0], S[1, 1], S[2, 2], S[0, 1], S[0, 2], S[1, 2]])


# ---------------------------------------------------------------------------------------------
# relaxed flat film
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def relaxed_flat():
    youngs = 200.0
    lat = build_lattice(28, None, 8.0)
    system = System(lat.positions, lat.box,
                    [Stretch(lat.sheet_bonds, youngs), LiquidSprings(lat.liquid_bonds)],
                    threads=1, is_sheet=lat.is_sheet)
    w = system.omega_max()
    res = FIRE(system.compute, system.pos, dt=0.5 / w, dt_max=1.0 / w, ftol=1e-8,
               max_iter=200000).minimize()
    assert res.converged, res
    return lat, system


def test_relaxed_flat_film_carries_gamma(relaxed_flat):
    # A force-balanced flat sheet pulled at its edge by the bath's tension is uniformly and
    # isotropically stressed, sigma = gamma, and a lattice of zero-rest-length springs
    # k = gamma/sqrt(3) carries exactly gamma under any isotropic scaling. Particles within
    # two spacings of the edge (sharing bonds and triangles of both kinds) are left out. The
    # remaining deviation is a real property of the model, of order the sheet's strain
    # eps0 = (1 - nu) gamma / Y = 3.3e-3: the lattice liquid has a shear modulus of order
    # gamma (DESIGN, section 5), so it resists the sheet's expansion by eps0 and the sheet's
    # tension comes out uniform at ~(1 - 2.7 eps0) gamma = 0.991 gamma here. 2 % covers it
    # with a margin; the relaxation residual (ftol 1e-8) is negligible.
    lat, system = relaxed_flat
    ms = membrane_stress(system, triangles=lat.triangles)
    r = ms.r
    sheet_in = lat.is_sheet & (r > 0.5) & (r < lat.film_radius - 2.0)
    liquid_out = ~lat.is_sheet & (r > lat.film_radius + 2.0)
    assert sheet_in.sum() > 100 and liquid_out.sum() > 200
    for m in (sheet_in, liquid_out):
        np.testing.assert_allclose(ms.sigma_rr[m], 1.0, rtol=0.02)
        np.testing.assert_allclose(ms.sigma_tt[m], 1.0, rtol=0.02)
        assert np.abs(ms.sigma_rt[m]).max() < 0.02
    # flat: no out-of-plane stress, normals straight up
    assert np.abs(ms.sigma[:, 2]).max() < 1e-12
    np.testing.assert_allclose(ms.normal[:, 2], 1.0, atol=1e-12)
    # the azimuthal averages too, with their counts
    prof = stress_profile(ms, radial_bins(lat.film_radius + 1.0, 1.0), mask=lat.is_sheet)
    inner = (prof.r < lat.film_radius - 2.0) & (prof.count > 0)
    assert prof.count.sum() == int((lat.is_sheet & np.isfinite(ms.sigma_rr)).sum())
    np.testing.assert_allclose(prof.sigma_rr[inner], 1.0, rtol=0.02)
    np.testing.assert_allclose(prof.sigma_tt[inner], 1.0, rtol=0.02)


def test_virial_excludes_external_terms(relaxed_flat):
    # gravity and the indenter never enter the membrane stress: System.virial takes the
    # internal terms only (this guards the contract the analysis relies on)
    lat, system = relaxed_flat
    assert all(t.internal for t in system.terms)
    from mdfilm.forces import GravityLinear, Indenter

    ext = System(system.pos, lat.box, list(system.terms) + [
        GravityLinear(np.arange(lat.n), 0.1), Indenter(1.5, 100.0, depth=0.3)],
        threads=1, is_sheet=lat.is_sheet)
    np.testing.assert_array_equal(ext.virial(), system.virial())


# ---------------------------------------------------------------------------------------------
# affine deformations of a spring lattice
# ---------------------------------------------------------------------------------------------

def _deformed_stress(F3, youngs=50.0, nx=24):
    """Stress of an all-sheet lattice of stretch bonds mapped by the 3x3 matrix F3 (positions
    only; the box is left alone, so only interior particles -- whose six bonds do not cross
    the periodic seam -- are meaningful)."""
    lat = build_lattice(nx, None, film_radius=10.0 * nx)  # every particle is sheet
    pos = lat.positions @ F3.T
    system = System(pos, lat.box, [Stretch(lat.sheet_bonds, youngs)], threads=1,
                    is_sheet=lat.is_sheet)
    ms = membrane_stress(system, triangles=lat.triangles)
    x, y = lat.positions[:, 0], lat.positions[:, 1]
    interior = (np.abs(x) < 0.25 * lat.box[0]) & (np.abs(y) < 0.25 * lat.box[1])
    return lat, ms, interior


def _exact_lattice_stress(F3, youngs):
    """sigma = (1/A) sum_{6 bonds} (k/2)(|Fd| - 1) (Fd)(Fd)^T / |Fd|, A = (sqrt3/2) |F e1 x F e2|
    (each particle owns one third of its six deformed triangles): the definition evaluated
    in closed form for a uniform deformation, independently of the code."""
    k = SQRT3 / 2.0 * youngs
    S = np.zeros((3, 3))
    for t in range(6):
        d = F3 @ np.array([np.cos(t * np.pi / 3), np.sin(t * np.pi / 3), 0.0])
        r = np.linalg.norm(d)
        S += 0.5 * k * (r - 1.0) / r * np.outer(d, d)
    J = np.linalg.norm(np.cross(F3[:, 0], F3[:, 1]))
    return S / (SQRT3 / 2.0 * J)


@pytest.mark.parametrize("eps", [
    (1e-3, 1e-3, 0.0),      # biaxial
    (1e-3, 0.0, 0.0),       # uniaxial strain
    (1e-3, -1e-3, 0.0),     # pure shear along the axes
    (2e-4, -5e-4, 7e-4),    # general, with a shear component
])
def test_affine_strain_matches_continuum(eps):
    # Triangular lattice of springs k = (sqrt3/2) Y: 2D Young's modulus 2k/sqrt3 = Y, Poisson
    # 1/3 (Seung & Nelson 1988), so in plane stress sigma = C:eps with
    # C = Y/(1 - nu^2) [[1, nu, 0], [nu, 1, 0], [0, 0, (1 - nu)]] on (xx, yy, xy). For strains
    # ~1e-3 the geometric nonlinearity and the current-vs-reference area differ from linear
    # theory by O(eps) relative: 0.5 % of the largest component is a safe tolerance.
    exx, eyy, exy = eps
    youngs = 50.0
    F3 = np.eye(3)
    F3[0, 0] += exx
    F3[1, 1] += eyy
    F3[0, 1] += exy
    F3[1, 0] += exy
    lat, ms, interior = _deformed_stress(F3, youngs)
    c = youngs / (1 - NU**2)
    sxx = c * (exx + NU * eyy)
    syy = c * (eyy + NU * exx)
    sxy = c * (1 - NU) * exy
    scale = max(abs(sxx), abs(syy), abs(sxy))
    s = ms.sigma[interior]
    assert interior.sum() > 50
    np.testing.assert_allclose(s[:, 0], sxx, atol=5e-3 * scale)
    np.testing.assert_allclose(s[:, 1], syy, atol=5e-3 * scale)
    np.testing.assert_allclose(s[:, 3], sxy, atol=5e-3 * scale)
    np.testing.assert_allclose(s[:, [2, 4, 5]], 0.0, atol=1e-12 * youngs)
    # and the discrete answer exactly (round-off only)
    exact = _voigt(_exact_lattice_stress(F3, youngs))
    np.testing.assert_allclose(s, np.broadcast_to(exact, s.shape), atol=1e-10 * youngs)


def test_tilted_affine_strain_projects_to_the_plane_values():
    # The same biaxial-plus-shear strain, then the whole sheet rotated by 35 degrees about an
    # in-plane axis: the Cartesian tensor rotates (R sigma R^T), and the stress resolved in
    # the tangent plane with the triangles' normals must equal the flat sheet's values
    # exactly (up to round-off).
    youngs = 50.0
    F0 = np.eye(3)
    F0[0, 0] += 1e-3
    F0[1, 1] += 4e-4
    F0[0, 1] = F0[1, 0] = 3e-4
    ang = np.radians(35.0)
    axis = np.array([np.cos(0.4), np.sin(0.4), 0.0])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    Rot = np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K
    lat0, ms0, interior = _deformed_stress(F0, youngs)
    lat1, ms1, _ = _deformed_stress(Rot @ F0, youngs)
    S0 = _exact_lattice_stress(F0, youngs)
    np.testing.assert_allclose(ms1.sigma[interior],
                               np.broadcast_to(_voigt(Rot @ S0 @ Rot.T),
                                               ms1.sigma[interior].shape), atol=1e-9 * youngs)
    # tangent-plane components: use the rotated in-plane radial direction of the flat sheet
    n = np.broadcast_to(Rot[:, 2], (lat1.n, 3))
    np.testing.assert_allclose(ms1.normal[interior], n[interior], atol=1e-12)
    pos0 = lat0.positions @ F0.T
    er0, et0, _ = polar_basis(pos0, np.broadcast_to([0.0, 0.0, 1.0], (lat0.n, 3)))
    er1 = er0 @ Rot.T
    et1 = et0 @ Rot.T
    for (u0, v0), (u1, v1) in (((er0, er0), (er1, er1)), ((et0, et0), (et1, et1)),
                               ((er0, et0), (er1, et1))):
        a = contract(ms0.sigma[interior], u0[interior], v0[interior])
        b = contract(ms1.sigma[interior], u1[interior], v1[interior])
        np.testing.assert_allclose(b, a, atol=1e-9 * youngs)


# ---------------------------------------------------------------------------------------------
# the radial / azimuthal frame on a tilted tangent plane
# ---------------------------------------------------------------------------------------------

def test_polar_frame_on_a_cone():
    # A cone z = -s rho (slope s, like the film around the indenter): at azimuth theta the
    # tangent plane has normal n = (s cos, s sin, 1)/sqrt(1+s^2), radial tangent
    # t_r = (cos, sin, -s)/sqrt(1+s^2) and azimuthal tangent t_t = (-sin, cos, 0). A stress
    # a t_r t_r + b t_t t_t + c (t_r t_t + t_t t_r) + d n n must resolve into sigma_rr = a,
    # sigma_tt = b, sigma_rt = c, whatever d (the normal part lies outside the plane).
    rng = np.random.default_rng(4)
    n_pts = 200
    th = rng.uniform(-np.pi, np.pi, n_pts)
    rho = rng.uniform(0.5, 5.0, n_pts)
    s = 0.8
    pos = np.stack([rho * np.cos(th), rho * np.sin(th), -s * rho], 1)
    q = np.sqrt(1 + s * s)
    nrm = np.stack([s * np.cos(th), s * np.sin(th), np.ones(n_pts)], 1) / q
    tr = np.stack([np.cos(th), np.sin(th), -s * np.ones(n_pts)], 1) / q
    tt = np.stack([-np.sin(th), np.cos(th), np.zeros(n_pts)], 1)
    a, b, c, d = 1.7, 0.3, -0.4, 5.0
    S = (a * np.einsum("ni,nj->nij", tr, tr) + b * np.einsum("ni,nj->nij", tt, tt)
         + c * (np.einsum("ni,nj->nij", tr, tt) + np.einsum("ni,nj->nij", tt, tr))
         + d * np.einsum("ni,nj->nij", nrm, nrm))
    s6 = np.stack([S[:, 0, 0], S[:, 1, 1], S[:, 2, 2], S[:, 0, 1], S[:, 0, 2], S[:, 1, 2]], 1)
    er, et, rr = polar_basis(pos, nrm)
    np.testing.assert_allclose(er, tr, atol=1e-12)
    np.testing.assert_allclose(et, tt, atol=1e-12)
    np.testing.assert_allclose(rr, rho, rtol=1e-12)
    res = resolve_polar(s6, pos, nrm)
    np.testing.assert_allclose(res["sigma_rr"], a, atol=1e-12)
    np.testing.assert_allclose(res["sigma_tt"], b, atol=1e-12)
    np.testing.assert_allclose(res["sigma_rt"], c, atol=1e-12)
    # an off-axis centre shifts the frame with it
    res2 = resolve_polar(s6, pos + [1.0, -2.0, 0.0], nrm, centre=(1.0, -2.0))
    np.testing.assert_allclose(res2["sigma_rr"], a, atol=1e-12)
    # on the axis the radial direction is undefined: NaN, not a crash
    er0, _, _ = polar_basis(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))
    assert np.isnan(er0).all()


def test_lattice_normals_and_areas_on_a_cone():
    # The triangulated lattice mapped onto the cone: the area-weighted vertex normals equal the
    # cone's normal (the six triangles around a vertex away from the apex lie on one
    # developable cone, curvature ~ s/rho: a few 1e-3 at rho > 4), and one third of the
    # triangles' area per particle is the flat cell sqrt3/2 times the cone's area stretch
    # sqrt(1 + s^2) to the same order.
    s = 0.6
    lat = build_lattice(30, None, 0.0)
    p = lat.positions.copy()
    rho = np.hypot(p[:, 0], p[:, 1])
    p[:, 2] = -s * rho
    nrm = vertex_normals(p, lat.box, lat.triangles)
    area = vertex_areas(p, lat.box, lat.triangles)
    th = np.arctan2(p[:, 1], p[:, 0])
    q = np.sqrt(1 + s * s)
    exact = np.stack([s * np.cos(th), s * np.sin(th), np.ones(lat.n)], 1) / q
    m = (rho > 4.0) & (rho < 12.0)
    assert m.sum() > 300
    ang = np.degrees(np.arccos(np.clip(np.einsum("ni,ni->n", nrm[m], exact[m]), -1, 1)))
    assert ang.max() < 1.0, ang.max()
    np.testing.assert_allclose(area[m], SQRT3 / 2 * q, rtol=0.02)
