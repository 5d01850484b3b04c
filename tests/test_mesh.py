"""The mesh layer (issue 24): reference geometry, every term on irregular triangles, patch tests.

Three kinds of check, each with its tolerance and why:

* **the lattice as a mesh** — :meth:`Mesh.from_triangles` on the lattice's own positions
  computes the reference arrays from geometry; they equal the lattice's exact constants to
  1e-12 (the computed cotangents, areas and lengths carry a few ulps of rounding), and so do
  the mesh-general forms of the terms built from them (cotangent springs = zero-rest springs,
  hinge weights = Seung-Nelson, lumped areas = sqrt(3)/2), force by force;
* **finite differences on an irregular mesh** — a lattice whose *reference* positions are
  jittered by up to 0.2 a (every triangle different), deformed in 3-D: each term's force is
  minus the gradient of its energy, to 1e-6 of the largest force (the central difference with
  h = 1e-6 carries ~h^2 U''' ~ 1e-12 truncation and ~1e-16 U / h ~ 1e-10 rounding);
* **patch tests** — a flat taut sheet under uniform biaxial strain carries uniform stress and
  no nodal force to 1e-10 relative (constant-strain elements reproduce a homogeneous state
  exactly, to rounding); the area liquid is in equilibrium at any uniform dilation with
  tension gamma in every element (its per-triangle energy is gamma A).
"""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm.forces import (AreaLiquid, Bending, GravityLinear, LiquidSprings, Stretch,
                           TensionField, TiltedGravity)
from mdfilm.lattice import build_lattice
from mdfilm.mesh import Mesh
from mdfilm.system import System
from mdfilm.units import SQRT3

from engine_fixtures import fd_forces

#: same-geometry comparisons: a few ulps of rounding in the computed constants
SAME = 1e-12
#: finite differences (see the module docstring)
FD_TOL = 1e-6


def _lattice_mesh(nx=14, radius=4.0):
    lat = build_lattice(nx, None, film_radius=radius)
    return lat, Mesh.from_triangles(lat.positions, lat.box, lat.triangles, lat.is_sheet)


def _irregular_mesh(nx=14, radius=4.0, jitter=0.2, seed=3):
    """A periodic mesh whose reference triangles are all different: the lattice's
    triangulation on reference positions jittered in the plane."""
    lat = build_lattice(nx, None, film_radius=radius)
    rng = np.random.default_rng(seed)
    ref = lat.positions.copy()
    ref[:, :2] += rng.uniform(-jitter, jitter, size=(lat.n, 2))
    r = np.hypot(ref[:, 0], ref[:, 1])
    return Mesh.from_triangles(ref, lat.box, lat.triangles, r <= radius)


def _mesh_terms(mesh, youngs=40.0, bending=1.5, rho_g=0.2, kappa=0.05):
    """Every mesh-general term, built from the mesh's reference geometry (the non-uniform
    path whatever the mesh)."""
    liquid = ~mesh.bond_is_sheet
    sheet_h = mesh.hinges
    from mdfilm.forces.bending import hinge_height

    area = AreaLiquid.from_lattice(_NonUniform(mesh), kappa)
    return [
        LiquidSprings(mesh.bonds[liquid], 1.0, SQRT3 * mesh.bond_cot[liquid]),
        Bending(sheet_h, bending, SQRT3 / 2.0 * mesh.hinge_weight, hinge_height(mesh)),
        GravityLinear(np.arange(mesh.n), rho_g, mesh.vertex_area),
        TiltedGravity(mesh.triangles, rho_g),
        TensionField.from_lattice(mesh, youngs),
        area,
        Stretch(mesh.sheet_bonds, youngs, mesh.rest_length[mesh.bond_is_sheet]),
    ]


class _NonUniform:
    """A view of a mesh that reports ``uniform = False`` (forces the per-element path)."""

    def __init__(self, mesh):
        self._m = mesh

    uniform = False

    def __getattr__(self, k):
        return getattr(self._m, k)


def _forces(mesh, terms, pos):
    s = System(pos, mesh.box, terms, threads=1, is_sheet=mesh.is_sheet)
    out = np.zeros_like(pos)
    e = s.compute(pos, out, terms)
    return out, e, s


def _deformed(mesh, seed=5, xy=0.1, z=0.4):
    rng = np.random.default_rng(seed)
    pos = mesh.positions.copy()
    pos[:, :2] += rng.uniform(-xy, xy, size=(mesh.n, 2))
    pos[:, 2] += rng.uniform(-z, z, size=mesh.n)
    return pos


# ---------------------------------------------------------------------------------------------
def test_the_lattice_reference_geometry_is_its_exact_constants():
    lat, mesh = _lattice_mesh()
    assert lat.uniform and not mesh.uniform
    np.testing.assert_array_equal(mesh.bonds[:, 0] < mesh.bonds[:, 1], True)
    for name in ("bond_cot", "rest_length"):
        # the mesh lists bonds sorted; compare as sorted sets of values
        np.testing.assert_allclose(np.sort(getattr(mesh, name)), np.sort(getattr(lat, name)),
                                   rtol=SAME, atol=0)
    for name in ("triangle_area", "triangle_cot", "vertex_area", "local_spacing"):
        np.testing.assert_allclose(getattr(mesh, name), getattr(lat, name), rtol=SAME, atol=0)
    assert len(mesh.hinges) == len(lat.hinges)
    np.testing.assert_allclose(mesh.hinge_weight, 2.0 / SQRT3, rtol=SAME)
    assert abs(lat.bond_cot[0] - 1.0 / SQRT3) == 0.0  # the lattice's are exact


def _lattice_terms(lat, youngs=40.0, bending=1.5, rho_g=0.2, kappa=0.05):
    return [
        LiquidSprings(lat.liquid_bonds),
        Bending(lat.hinges, bending),
        GravityLinear(np.arange(lat.n), rho_g),
        TiltedGravity(lat.triangles, rho_g),
        TensionField.from_lattice(lat, youngs),
        AreaLiquid.from_lattice(lat, kappa),
        Stretch(lat.sheet_bonds, youngs),
    ]


@pytest.mark.parametrize("k", range(7))
def test_mesh_general_forms_equal_the_lattice_kernels_on_the_lattice(k):
    lat, mesh = _lattice_mesh()
    pos = _deformed(lat)
    t_lat = _lattice_terms(lat)[k]
    t_mesh = _mesh_terms(mesh)[k]
    assert t_lat.name == t_mesh.name
    f1, e1, _ = _forces(lat, [t_lat], pos)
    f2, e2, _ = _forces(mesh, [t_mesh], pos)
    scale = np.abs(f1).max()
    assert scale > 0
    assert np.abs(f1 - f2).max() <= SAME * scale * 10, t_lat.name  # 10: sums of ~10 terms
    assert abs(e1 - e2) <= SAME * max(abs(e1), 1.0) * 10, t_lat.name
    assert t_mesh.omega2_bound() == pytest.approx(t_lat.omega2_bound(), rel=1e-12)


@pytest.mark.parametrize("k", range(7))
def test_every_term_on_an_irregular_mesh_is_minus_its_energy_gradient(k):
    mesh = _irregular_mesh()
    assert np.ptp(mesh.rest_length) > 0.3  # genuinely irregular
    term = _mesh_terms(mesh)[k]
    pos = _deformed(mesh)
    s = System(pos, mesh.box, [term], threads=1, is_sheet=mesh.is_sheet)
    f, fd = fd_forces(s, pos, [term], h=1e-6)
    scale = np.abs(f).max()
    assert scale > 0, f"{term.name} exerts no force"
    assert np.abs(fd - f).max() <= FD_TOL * scale, term.name


def test_all_terms_together_on_an_irregular_mesh():
    mesh = _irregular_mesh(seed=11)
    terms = [t for t in _mesh_terms(mesh) if t.name != "stretch"]
    pos = _deformed(mesh, seed=9)
    s = System(pos, mesh.box, terms, threads=1, is_sheet=mesh.is_sheet)
    f, fd = fd_forces(s, pos, terms, h=1e-6)
    assert np.abs(fd - f).max() <= FD_TOL * np.abs(f).max()


def test_cotangent_springs_are_the_dirichlet_energy():
    # (1/2) sum_b k_b |x_i - x_j|^2 with cotangent weights = (1/2) int |grad X|^2 exactly for
    # any piecewise-linear map: here the affine map X = M x of an all-liquid irregular mesh,
    # whose Dirichlet energy is (1/2) |M|_F^2 x area
    mesh = _irregular_mesh(radius=-1.0)
    assert mesh.n_sheet == 0
    M3 = np.array([[1.3, 0.2, 0.0], [-0.1, 0.8, 0.0], [0.25, 0.4, 0.0]])  # X = M3 (x, y, 0)
    t = LiquidSprings(mesh.bonds, 1.0, SQRT3 * mesh.bond_cot)
    # the affine image of the periodic mesh: bond vectors M d (d the reference bond, min image)
    d = mesh.positions[mesh.bonds[:, 1]] - mesh.positions[mesh.bonds[:, 0]]
    d[:, :2] -= mesh.box * np.round(d[:, :2] / mesh.box)
    md = d @ M3.T
    U = 0.5 * float((t.k * t.weight * (md * md).sum(axis=1)).sum())
    area = float(mesh.box[0] * mesh.box[1])
    assert U == pytest.approx(0.5 * float((M3[:, :2] ** 2).sum()) * area, rel=1e-12)


def _strained(mesh, eps):
    """Positions and box of a uniform biaxial strain eps of the flat reference."""
    pos = mesh.positions.copy()
    pos[:, :2] *= 1.0 + eps
    return pos, mesh.box * (1.0 + eps)


def test_patch_a_taut_sheet_under_biaxial_strain_has_uniform_stress_and_no_force():
    mesh = _irregular_mesh(radius=1e9)  # all sheet: the periodic sheet alone
    assert mesh.n_sheet == mesh.n
    Y, eps = 40.0, 0.01
    term = TensionField.from_lattice(mesh, Y)
    pos, box = _strained(mesh, eps)
    vir = np.zeros((1, mesh.n, 6))
    fbuf = np.zeros((1, mesh.n, 3))
    term.compute(pos, box, fbuf, np.zeros(1), vir)
    f = fbuf[0]
    # StVK, lambda = mu = 3Y/8, Green strain E = (eps + eps^2/2) I: 2nd P-K S = (2 lam + 2 mu) E
    E = eps + 0.5 * eps * eps
    S = 2.0 * (3.0 * Y / 8.0) * 2.0 * E
    sigma = S * (1.0 + eps) ** 2 / (1.0 + eps) ** 2  # Cauchy in 2-D: F S F^T / det F
    assert np.abs(f).max() <= 1e-10 * S
    # the whole sheet, then each constant-strain element alone, carries sigma
    total = -vir[0].sum(axis=0) / float(box[0] * box[1])
    assert total[0] == pytest.approx(sigma, rel=1e-10)
    assert total[1] == pytest.approx(sigma, rel=1e-10)
    assert abs(total[3]) <= 1e-10 * sigma
    # per triangle: the stress of a constant-strain element is its own; one triangle at a
    # time carries sigma exactly
    for t in range(0, len(term.triangles), max(1, len(term.triangles) // 25)):
        one = TensionField(term.triangles[t:t + 1], term.dinv[t:t + 1], term.area0[t:t + 1], Y)
        v = np.zeros((1, mesh.n, 6))
        one.compute(pos, box, np.zeros((1, mesh.n, 3)), np.zeros(1), v)
        A = term.area0[t] * (1.0 + eps) ** 2
        st = -v[0].sum(axis=0) / A
        assert st[0] == pytest.approx(sigma, rel=1e-10)
        assert st[1] == pytest.approx(sigma, rel=1e-10)
        assert abs(st[3]) <= 1e-10 * sigma


def test_patch_the_area_liquid_has_tension_gamma_in_every_element():
    mesh = _irregular_mesh(radius=-1.0)  # all liquid
    for kappa in (0.0, 0.05):
        term = AreaLiquid.from_lattice(_NonUniform(mesh), kappa)
        for eps in (0.0, 0.03):
            pos, box = _strained(mesh, eps)
            fbuf = np.zeros((1, mesh.n, 3))
            vir = np.zeros((1, mesh.n, 6))
            term.compute(pos, box, fbuf, np.zeros(1), vir)
            # equilibrium at any dilation (the regulariser is zero at every similarity)
            assert np.abs(fbuf[0]).max() <= 1e-10
            total = -vir[0].sum(axis=0) / float(box[0] * box[1])
            assert total[0] == pytest.approx(1.0, rel=1e-10)  # gamma = 1
            assert total[1] == pytest.approx(1.0, rel=1e-10)
            assert abs(total[3]) <= 1e-10
        # element by element: gamma on each triangle (regulariser zero at the reference)
        for t in range(0, len(term.triangles), max(1, len(term.triangles) // 25)):
            one = AreaLiquid(term.triangles[t:t + 1], term.weight[t:t + 1],
                             term.edge_share[t:t + 1], kappa, 1.0, term.shape[:, t:t + 1],
                             term.area0[t:t + 1])
            v = np.zeros((1, mesh.n, 6))
            one.compute(mesh.positions, mesh.box, np.zeros((1, mesh.n, 3)), np.zeros(1), v)
            st = -v[0].sum(axis=0) / term.area0[t]
            assert st[0] == pytest.approx(1.0, rel=1e-10)
            assert st[1] == pytest.approx(1.0, rel=1e-10)


def test_the_regulariser_is_zero_at_the_reference_shape_of_any_triangle():
    mesh = _irregular_mesh(radius=-1.0)
    term = AreaLiquid.from_lattice(_NonUniform(mesh), 0.05)
    no_reg = AreaLiquid.from_lattice(_NonUniform(mesh), 0.0)
    e = [t.compute(mesh.positions, mesh.box, np.zeros((1, mesh.n, 3)), np.zeros(1))
         for t in (term, no_reg)]
    assert e[0] == pytest.approx(e[1], rel=1e-12)
    assert e[1] == pytest.approx(float(mesh.box[0] * mesh.box[1]), rel=1e-12)
