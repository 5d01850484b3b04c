"""The two continuum-limit terms of issue 12: the area liquid (mdfilm.forces.area_liquid) and
the tension-field sheet (mdfilm.forces.tension_field).

Forces against central differences of the energy (the rough scene of test_forces covers both
terms alone and with every other term; here: the tension field near its taut/wrinkled/slack
boundaries), the flat lattice's tension against the springs', the edge pull on a retracted
hole, momentum, virials, the time-step bound and the config switches."""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm.analysis.model_limits import edge_pull
from mdfilm.config import ConfigError, parse_config
from mdfilm.forces import AreaLiquid, LammpsRefusal, LiquidSprings, Stretch, TensionField
from mdfilm.forces.tension_field import NU
from mdfilm.lattice import build_lattice, lattice_for_domain

from engine_fixtures import fd_forces, make_system, rough_configuration, small_lattice

# FD step and tolerance as in test_forces (1e-6 of the largest force; the truncation error
# h^2 |U'''| and the rounding eps |U| / h are both far below it away from a kink)
H = 1e-6
TOL = 1e-6


def _fd(system, pos, terms, idx=None):
    f, fd = fd_forces(system, pos, terms, idx, H)
    sel = slice(None) if idx is None else np.asarray(idx)
    return f, fd, np.abs(fd[sel] - f[sel]).max() / max(np.abs(f[sel]).max(), 1e-300)


def _principal_strains(tf, pos, box):
    """(e1, e2) per triangle, from the term's own reference geometry (numpy, for the tests)."""
    t = tf.triangles
    g1 = pos[t[:, 1]] - pos[t[:, 0]]
    g2 = pos[t[:, 2]] - pos[t[:, 0]]
    for g in (g1, g2):
        g[:, :2] -= box * np.round(g[:, :2] / box)
    G = np.stack([g1, g2], axis=2)
    F = G @ tf.dinv.reshape(-1, 2, 2)
    E = 0.5 * (np.transpose(F, (0, 2, 1)) @ F - np.eye(2))
    ev = np.linalg.eigvalsh(E)
    return ev[:, 1], ev[:, 0]


def _affine(lat, F2):
    """The lattice under a uniform in-plane deformation gradient F2 (2x2): positions and the
    deformed periodic box (F2 diagonal here, so the box stays rectangular)."""
    pos = lat.positions.copy()
    pos[:, :2] = lat.positions[:, :2] @ np.asarray(F2).T
    box = np.asarray(lat.box) * np.diag(F2)
    return pos, box


# ------------------------------------------------------------------ tension field
def test_tension_field_rough_scene_has_all_three_regimes():
    # the FD checks of test_forces on the rough scene are only meaningful if they visit every
    # branch of the relaxed energy
    lat = small_lattice()
    pos = rough_configuration(lat)
    tf = TensionField.from_lattice(lat, 50.0)
    e1, e2 = _principal_strains(tf, pos, lat.box)
    slack = e1 <= 0
    taut = ~slack & (e2 >= -NU * e1)
    wrinkled = ~slack & ~taut
    assert slack.sum() >= 1 and taut.sum() >= 1 and wrinkled.sum() >= 1, \
        (slack.sum(), taut.sum(), wrinkled.sum())


def _one_triangle(e1, e2, angle=0.4):
    """A single reference-equilateral triangle strained to principal Green strains (e1, e2),
    the major axis at ``angle`` to the reference x, then rotated rigidly out of the plane (so
    every force component is nonzero): positions (3, 3), the term and its system."""
    from mdfilm.system import System

    X = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, np.sqrt(3) / 2, 0.0]])
    c, s = np.cos(angle), np.sin(angle)
    Q = np.array([[c, -s], [s, c]])
    U = Q @ np.diag([np.sqrt(1 + 2 * e1), np.sqrt(1 + 2 * e2)]) @ Q.T  # stretch, E = Q e Q^T
    F = np.zeros((3, 3))
    F[:2, :2] = U
    F[2, 2] = 1.0
    a, b = 0.7, 0.3  # a rigid rotation about x then z
    Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    Rz = np.array([[np.cos(b), -np.sin(b), 0], [np.sin(b), np.cos(b), 0], [0, 0, 1]])
    pos = X @ (Rz @ Rx @ F).T + np.array([0.1, -0.2, 0.3])
    box = np.array([1e3, 1e3])
    tris = np.array([[0, 1, 2]])
    from mdfilm.forces.tension_field import reference_geometry

    dinv, area0 = reference_geometry(X, box, tris)
    tf = TensionField(tris, dinv, area0, 50.0)
    return pos, tf, System(pos, box, [tf], threads=1, is_sheet=np.ones(3, bool))


@pytest.mark.parametrize("where, e1, ratio", [
    ("taut", 1e-2, -0.2),  # e2/e1 > -nu
    ("near taut side", 1e-2, -NU + 2e-3),  # 2e-5 from the kink, 20 FD steps
    ("near wrinkled side", 1e-2, -NU - 2e-3),
    ("wrinkled", 1e-2, -0.8),
    # e1 = 1e-4: wrinkled, 100 FD steps from slack (truncation h^2/(2 e1 (e1 - e2)) = 1e-7)
    ("near slack", 1e-4, -500.0),
    ("large taut", 0.3, 0.5),
    ("large wrinkled", 0.3, -1.2),
    ("slack", -1e-2, 1.5),  # both compressive
    # isotropic compression (e1 = e2 < 0): slack, and the one strain where the branch-free
    # kernel's unused wrinkled quotient Y e1/(e1 - e2) would divide by zero
    ("slack, isotropic", -1e-2, 1.0),
])
def test_tension_field_forces_near_the_regime_boundaries(where, e1, ratio):
    pos, tf, system = _one_triangle(e1, ratio * e1)
    got1, got2 = _principal_strains(tf, pos, system.box)
    assert got1[0] == pytest.approx(max(e1, ratio * e1), abs=1e-12)
    f, fd, err = _fd(system, pos, [tf])
    if where.startswith("slack"):
        assert np.abs(f).max() == 0.0 and system.energy_of(pos, [tf]) == 0.0
        return
    assert err <= TOL, f"{where}: FD error {err:.2e}"


@pytest.mark.parametrize("e1, e2", [(1e-2, -NU * 1e-2), (0.0, -1e-2)])
def test_tension_field_forces_on_the_kinks_are_continuous(e1, e2):
    # exactly on a boundary the energy is C^1 but not C^2: the central difference straddles
    # the kink and errs by O(h |jump of U''|) ~ h Y / (Y e1) = h / e1 = 1e-4 of the force; a
    # jump in the force itself (a C^0 energy) would show as an O(1) error. On the slack
    # boundary (e1 = 0) the force is zero and the FD force is O(Y h) = 5e-5.
    pos, tf, system = _one_triangle(e1, e2)
    f, fd, err = _fd(system, pos, [tf])
    if e1 == 0.0:
        assert np.abs(f).max() < 1e-12 and np.abs(fd).max() < 1e-4  # e1 = 0 to rounding
    else:
        assert err <= 1e-3, f"kink e2 = -nu e1: FD error {err:.2e}"
    # and the force is continuous across it: just inside either side differs by O(distance)
    for de in (-1e-7, 1e-7):
        p2, _, s2 = _one_triangle(e1 + (de if e1 == 0.0 else 0.0),
                                  e2 + (0.0 if e1 == 0.0 else de))
        f2 = np.zeros_like(p2)
        s2.compute(p2, f2, [tf])
        assert np.abs(f2 - f).max() <= 1e-4 * max(np.abs(f).max(), 1.0)


def test_tension_field_energy_is_the_relaxed_stvk():
    # uniform strains: taut = lambda/2 tr^2 + mu tr E^2, wrinkled = Y e1^2 / 2, slack = 0, per
    # reference area; lambda = mu = 3Y/8 (the lattice's Y and nu = 1/3)
    lat = build_lattice(8, None, film_radius=100.0)
    Y = 50.0
    tf = TensionField.from_lattice(lat, Y)
    area = tf.area0.sum()
    lam = mu = 3 * Y / 8
    for e1, e2, want in ((0.01, 0.004, lam / 2 * 0.014**2 + mu * (0.01**2 + 0.004**2)),
                         (0.01, -0.009, Y / 2 * 0.01**2),
                         (-0.001, -0.02, 0.0)):
        pos, box = _affine(lat, np.diag([np.sqrt(1 + 2 * e1), np.sqrt(1 + 2 * e2)]))
        system = make_system(lat, [tf], pos)
        system.box = np.asarray(box, float)
        assert system.energy_of(pos, [tf]) == pytest.approx(want * area, rel=1e-10)


def test_tension_field_small_strain_matches_the_bond_lattice():
    # both are the same linear-elastic continuum (Y, nu = 1/3): under a small uniform taut
    # strain the energies agree to O(strain) (Green vs engineering strain)
    lat = build_lattice(8, None, film_radius=100.0)
    Y = 50.0
    tf = TensionField.from_lattice(lat, Y)
    st = Stretch(lat.sheet_bonds, Y)
    for e1, e2 in ((1e-4, 1e-4), (1e-4, 0.0), (1e-4, -0.3e-4)):
        pos, box = _affine(lat, np.diag([1 + e1, 1 + e2]))
        system = make_system(lat, [tf, st], pos)
        system.box = np.asarray(box, float)
        assert system.energy_of(pos, [tf]) == pytest.approx(system.energy_of(pos, [st]),
                                                            rel=5e-4)


# ------------------------------------------------------------------ area liquid
def test_area_liquid_flat_lattice_forces_equal_the_springs():
    # the weights are derived for this (see the module): every particle, sheet and liquid,
    # feels the springs' force on the flat lattice, to rounding; the plain bond-share weights
    # (2/3 for two sheet vertices) do not (their edge pull is 5/6 gamma on a straight edge)
    lat = small_lattice()
    pos = lat.positions.copy()
    ls = LiquidSprings(lat.liquid_bonds)
    for kappa in (0.0, 0.01, 0.3):  # the regulariser carries no tension on the flat lattice
        al = AreaLiquid.from_lattice(lat, kappa)
        system = make_system(lat, [al, ls], pos)
        fa = np.zeros_like(pos)
        fs = np.zeros_like(pos)
        system.compute(pos, fa, [al])
        system.compute(pos, fs, [ls])
        assert np.abs(fs).max() > 0.5
        assert np.abs(fa - fs).max() <= 1e-12
    share = AreaLiquid.from_lattice(lat, 0.0, weighting="bond_share")
    fb = np.zeros_like(pos)
    make_system(lat, [share], pos).compute(pos, fb, [share])
    assert np.abs(fb - fs).max() > 0.1


def test_area_liquid_flat_stress_is_gamma():
    # an interior liquid particle of the flat lattice: -W / (sqrt3/2 a^2) = gamma I (in-plane)
    lat = small_lattice()
    al = AreaLiquid.from_lattice(lat)
    system = make_system(lat, [al], lat.positions.copy())
    W = system.virial(lat.positions.copy(), terms=[al])
    i = 3  # a liquid particle in the first row, far from the film
    assert not lat.is_sheet[i]
    sigma = -W[i] / (np.sqrt(3) / 2)
    np.testing.assert_allclose(sigma, [1, 1, 0, 0, 0, 0], atol=1e-12)


def test_area_liquid_energy_is_gamma_times_area():
    # a rough, all-liquid mesh: U = sum of 3-D areas + the regulariser, which is >= 0 and 0 on
    # the equilateral lattice
    lat = build_lattice(8, None, film_radius=0.0)
    pos = rough_configuration(lat)
    al0 = AreaLiquid.from_lattice(lat, 0.0)
    t = al0.triangles
    m = np.cross(pos[t[:, 1]] - pos[t[:, 0]], pos[t[:, 2]] - pos[t[:, 0]])
    interior = np.all(np.abs(pos[t, :2] - pos[t[:, :1], :2]).reshape(len(t), -1) < 3, axis=1)
    assert interior.sum() > 0.5 * len(t)
    sub = AreaLiquid(t[interior], np.ones(interior.sum()), np.zeros(interior.sum()), 0.0)
    system = make_system(lat, [sub], pos)
    assert system.energy_of(pos, [sub]) == pytest.approx(
        0.5 * np.linalg.norm(m[interior], axis=1).sum(), rel=1e-12)
    al = AreaLiquid.from_lattice(lat, 0.1)
    assert make_system(lat, [al], pos).energy_of(pos, [al]) > system.energy_of(pos, [al0])
    flat = lat.positions.copy()
    e_flat = make_system(lat, [al], flat).energy_of(flat, [al])
    assert e_flat == pytest.approx(len(t) * np.sqrt(3) / 4, rel=1e-12)


@pytest.fixture(scope="module")
def pulls():
    # R = 12 a in a 60 a box (3,600 particles: ~5 s for the area liquid's minimisations)
    lat = lattice_for_domain(30.0, 1.0, 12.0)
    xs = (0.0, 0.1, 0.2, 0.3)
    return edge_pull(lat, xs), edge_pull(lat, xs, liquid="area")


def test_area_liquid_pulls_a_hole_like_a_liquid(pulls):
    # a liquid pulls a hole of radius W with 2 pi gamma W. Both models pull the unretracted,
    # jagged lattice edge with the same force (their flat forces are equal); that force is
    # 2 pi gamma R_eff with R_eff a fraction a/R below sqrt(A_film/pi) (0.948 here, 0.974 at
    # R = 24 a), so the measure is the pull relative to 2 pi gamma W with W scaled from it.
    # (R_eff = R - 0.63 a at R = 12 and 24 a alike: an offset of the edge, not a shear.)
    # Tolerance 2 % (the issue's); measured 0.9 % at x = 0.3 with kappa = 0.01, all of it the
    # regulariser's (with kappa = 0 the ratio is constant to 1e-4: a liquid).
    springs, area = pulls
    assert area.over_liquid[0] == pytest.approx(springs.over_liquid[0], rel=1e-6)
    rel = area.over_liquid / area.over_liquid[0]
    assert np.abs(rel - 1).max() <= 0.02, rel
    # the springs, for contrast, pull harder as the edge retracts: 0.97 + c x with c ~ 1-2.5
    assert springs.over_liquid[-1] / springs.over_liquid[0] > 1.5


# ------------------------------------------------------------------ both terms
@pytest.fixture(scope="module")
def rough():
    lat = small_lattice()
    pos = rough_configuration(lat)
    terms = [TensionField.from_lattice(lat, 50.0), AreaLiquid.from_lattice(lat, 0.05)]
    return lat, pos, terms


def test_new_terms_exert_no_net_force_and_their_virial_is_sum_r_f(rough):
    lat, pos, terms = rough
    system = make_system(lat, terms, pos)
    for t in terms:
        f = np.zeros_like(pos)
        system.compute(pos, f, [t])
        assert np.abs(f.sum(axis=0)).max() <= 1e-12 * np.abs(f).max() * len(pos)
    # virial: triangles away from the periodic seam, so absolute positions need no image
    tf, al = terms
    keep = np.all(np.abs(pos[al.triangles, :2]).max(axis=1) < 0.5 * lat.box - 2.0, axis=1)
    sub = AreaLiquid(al.triangles[keep], al.weight[keep], al.edge_share[keep], al.kappa)
    for t in (tf, sub):  # the sheet lies well inside the box
        f = np.zeros_like(pos)
        system.compute(pos, f, [t])
        W = system.virial(pos, terms=[t]).sum(axis=0)
        rf = np.einsum("ia,ib->ab", pos, f)
        want = [rf[0, 0], rf[1, 1], rf[2, 2], rf[0, 1], rf[0, 2], rf[1, 2]]
        np.testing.assert_allclose(W, want, atol=1e-10 * np.abs(rf).max())


def test_hessian_blocks_are_positive_and_exact_where_stated(rough):
    lat, pos, terms = rough
    for t in terms:
        Hb = np.zeros((lat.n, 3, 3))
        t.hessian_blocks(pos, lat.box, Hb)
        assert np.linalg.eigvalsh(0.5 * (Hb + Hb.transpose(0, 2, 1))).min() >= -1e-9
    # the area's block (kappa = 0) is exact away from the sheet edge (whose -beta |r|^2 term,
    # negative, is left out): compare with FD of the forces
    al = AreaLiquid.from_lattice(lat, 0.0)
    system = make_system(lat, [al], pos)
    Hb = np.zeros((lat.n, 3, 3))
    al.hessian_blocks(pos, lat.box, Hb)
    h = 1e-6
    edge = np.unique(al.triangles[al.edge_share != 0])
    picks = [i for i in (3, 40, 100, 150, 200) if i not in edge]
    assert len(picks) >= 3
    for i in picks:
        for a in range(3):
            p = pos.copy()
            p[i, a] += h
            fp = np.zeros_like(pos)
            system.compute(p, fp, [al])
            p[i, a] -= 2 * h
            fm = np.zeros_like(pos)
            system.compute(p, fm, [al])
            np.testing.assert_allclose(-(fp[i] - fm[i]) / (2 * h), Hb[i, a], atol=1e-5)


def test_omega2_bound_covers_the_stiffest_mode():
    # the bound against the largest eigenvalue of the full Hessian (FD of the forces) on the
    # flat lattice, the sheet pre-stretched by 1e-3 (taut, as after the flat relaxation)
    lat = build_lattice(8, None, film_radius=3.0)
    pos = lat.positions.copy()
    pos[:, :2] *= 1.001
    for t in (TensionField.from_lattice(lat, 50.0), AreaLiquid.from_lattice(lat)):
        system = make_system(lat, [t], pos)
        n = lat.n * 3
        K = np.zeros((n, n))
        h = 1e-6
        for j in range(n):
            p = pos.copy().ravel()
            p[j] += h
            fp = np.zeros_like(pos)
            system.compute(p.reshape(-1, 3), fp, [t])
            p[j] -= 2 * h
            fm = np.zeros_like(pos)
            system.compute(p.reshape(-1, 3), fm, [t])
            K[:, j] = -(fp - fm).ravel() / (2 * h)
        lmax = np.linalg.eigvalsh(0.5 * (K + K.T)).max()
        assert lmax <= t.omega2_bound(), (t.name, lmax, t.omega2_bound())
        assert lmax >= 0.2 * t.omega2_bound()  # and is not absurdly loose


# ------------------------------------------------------------------ config, scene, export
BASE = {"film": {"radius": 0.006, "thickness": 1e-6, "youngs_modulus": 1e8},
        "liquid": {"surface_tension": 0.072, "density": 1000.0},
        "domain": {"half_width": 0.012, "spacing": 0.0005},
        "indenter": {"radius": 0.001, "depth": 0.001}}


def _cfg(film=None, liquid=None, **tables):
    d = {k: dict(v) for k, v in BASE.items()}
    d.update(tables)
    d["film"].update(film or {})
    d["liquid"].update(liquid or {})
    return parse_config(d)


def test_model_keys_validate_and_choose_the_terms():
    from mdfilm.scene import Scene

    default = Scene.from_config(_cfg())
    assert default.decisions["stretch"].on and default.decisions["liquid_springs"].on
    assert not default.decisions["tension_field"].on and not default.decisions["area_liquid"].on
    s = Scene.from_config(_cfg({"model": "tension_field"}, {"model": "area"}))
    assert not s.decisions["stretch"].on and not s.decisions["liquid_springs"].on
    assert s.decisions["tension_field"].on and s.decisions["area_liquid"].on
    assert "tension_field" in s.decisions["stretch"].reason
    names = [t.name for t in s.build_terms()]
    assert "tension_field" in names and "area_liquid" in names and "stretch" not in names
    for film, liquid, key in (({"model": "tension-field"}, None, "film.model"),
                              (None, {"model": "surface"}, "liquid.model"),
                              (None, {"area_regularization": -1}, "liquid.area_regularization")):
        with pytest.raises(ConfigError) as e:
            _cfg(film, liquid)
        assert e.value.key == key and "\n" not in str(e.value)


def test_lammps_export_refuses_the_new_models(tmp_path):
    from mdfilm.export_lammps import export_lammps

    for film, liquid, key in (({"model": "tension_field"}, None, "film.model"),
                              (None, {"model": "area"}, "liquid.model")):
        with pytest.raises(ConfigError) as e:
            export_lammps(_cfg(film, liquid, physics={"gravity": "linear"}), tmp_path)
        assert e.value.key == key and "stock LAMMPS has no" in str(e.value)
    with pytest.raises(LammpsRefusal):
        TensionField.lammps(None)


def test_block_jacobi_preconditioner_takes_the_new_terms(rough):
    # the (experimental) preconditioner adds the terms' own diagonal blocks: finite, and the
    # new terms' stiffness is in them (heavier blocks than without)
    from mdfilm.precondition import block_jacobi

    lat, pos, terms = rough
    with_terms = block_jacobi(make_system(lat, terms, pos), pos)
    without = block_jacobi(make_system(lat, [terms[0]], pos), pos)
    assert np.isfinite(with_terms).all()
    assert with_terms.shape == (lat.n, 6)
    liquid = ~lat.is_sheet
    # inverse blocks: the area liquid's stiffness makes the liquid particles' inverses smaller
    assert (with_terms[liquid, 2] < without[liquid, 2]).mean() > 0.9
