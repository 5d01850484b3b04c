"""Tests of mdfilm.theory: scaling laws, the geometric-model solver and the JSON record.

Reference numbers are derived here independently (scipy's Airy and gamma functions, the
paper's printed values, closed-form identities of the model), never read back from the module.
The whole file runs in a few seconds.
"""

import json
import math

import numpy as np
import pytest
from scipy.special import airy, gamma as gamma_fn

from mdfilm import theory as th

# Fig. 9 film of the paper (SI).
FIG9 = dict(film_radius=44e-3, thickness=213e-9, youngs_modulus=3.4e9, poisson_ratio=1.0 / 3.0,
            surface_tension=72e-3, density=1000.0, gravity=9.81)


@pytest.fixture(scope="module")
def fig9():
    return th.scales(**FIG9)


# --------------------------------------------------------------------------------------------
# Constants
# --------------------------------------------------------------------------------------------


def test_airy_c3_matches_scipy_and_gamma_closed_form():
    ai, aip, _, _ = airy(0.0)
    # Same computation as the module: only rounding can differ.
    assert th.AIRY_C3 == pytest.approx(-aip / ai, rel=1e-15)
    # Independent closed form: Ai(0) = 1/(3^(2/3) G(2/3)), Ai'(0) = -1/(3^(1/3) G(1/3)),
    # so c3 = 3^(1/3) G(2/3) / G(1/3).  Agreement to a few ulps.
    c3 = 3.0 ** (1.0 / 3.0) * gamma_fn(2.0 / 3.0) / gamma_fn(1.0 / 3.0)
    assert th.AIRY_C3 == pytest.approx(c3, rel=1e-13)
    # The paper's 0.729 is c3 rounded to three decimals.
    assert abs(th.AIRY_C3 - 0.729) < 5e-4


def test_regime_III_prefactor_is_4_58():
    # 2 pi c3 = 4.5805; the paper prints 4.58, i.e. rounded: 1e-3 relative is the rounding.
    assert 2 * math.pi * th.AIRY_C3 == pytest.approx(4.58, rel=1e-3)
    assert th.COEFF_III_EXACT == pytest.approx(2 * math.pi * th.AIRY_C3, rel=1e-15)
    assert th.PAPER_COEFF_III == 4.58


def test_delta_3star_is_lcurv_over_c3(fig9):
    s = fig9
    l = s.curvature_length
    # Exact crossover of the regime-III line with the plateau: l_curv / c3, to rounding.
    assert s.delta_3star_exact == pytest.approx(l / th.AIRY_C3, rel=1e-12)
    assert th.force_III(s.delta_3star_exact, s) == pytest.approx(th.force_IV(s), rel=1e-12)
    # 1/0.729 = 1.3717 ~ 1.37: the paper's prefactor, to its printed precision (1.3717 vs 1.37
    # is 1.3e-3; allow 2e-3).
    assert 1.0 / 0.729 == pytest.approx(1.37, rel=2e-3)
    assert s.delta_3star_exact / l == pytest.approx(1.37, rel=2e-3)
    assert s.delta_3star == pytest.approx(1.37 * l, rel=1e-14)


# --------------------------------------------------------------------------------------------
# Scales for the Fig. 9 film
# --------------------------------------------------------------------------------------------


def test_fig9_scales_match_paper(fig9):
    s = fig9
    gamma, rho, g, R = 72e-3, 1000.0, 9.81, 44e-3
    lc = math.sqrt(gamma / (rho * g))
    # Paper quotes l_c ~ 2.71 mm (we get 2.709 mm: 3 significant figures -> 2e-3).
    assert s.capillary_length == pytest.approx(2.71e-3, rel=2e-3)
    assert s.capillary_length == pytest.approx(lc, rel=1e-14)
    assert s.curvature_length == pytest.approx((lc**2 * R) ** (1.0 / 3.0), rel=1e-14)
    # Paper: delta_*** ~ 9.4 mm (two figures; we get 9.399 mm -> 5e-3 is generous).
    assert s.delta_3star == pytest.approx(9.4e-3, rel=5e-3)
    # Paper: plateau "~20 mN" (2 pi R gamma = 19.905 mN: 0.5 % below 20, allow 1 %).
    assert s.plateau_IV == pytest.approx(20e-3, rel=1e-2)
    assert s.plateau_IV == pytest.approx(2 * math.pi * R * gamma, rel=1e-14)


def test_scales_definitions(fig9):
    s = fig9
    E, t, nu = 3.4e9, 213e-9, 1.0 / 3.0
    gamma, rho, g, R = 72e-3, 1000.0, 9.81, 44e-3
    Y = E * t
    B = E * t**3 / (12 * (1 - nu**2))
    lc = math.sqrt(gamma / (rho * g))
    eps = B * rho * g / gamma**2
    # Closed forms re-evaluated here: agreement to rounding (1e-13).
    assert s.Y == pytest.approx(Y, rel=1e-13)
    assert s.B == pytest.approx(B, rel=1e-13)
    assert s.bendability == pytest.approx(eps, rel=1e-13)
    assert s.gamma_over_Y == pytest.approx(gamma / Y, rel=1e-13)
    assert s.R_over_lc == pytest.approx(R / lc, rel=1e-13)
    base = gamma / math.sqrt(Y * rho * g)
    assert s.delta_star[0] == pytest.approx(1.25 * base, rel=1e-13)
    assert s.delta_star[1] == pytest.approx(1.6 * base, rel=1e-13)
    d2 = 2.63 * R ** (2 / 3) * lc ** (1 / 3) * math.sqrt(gamma / Y * math.log(R / lc))
    assert s.delta_2star == pytest.approx(d2, rel=1e-13)
    assert s.coeff_I == pytest.approx(4 * math.pi * gamma / math.log(1 / eps), rel=1e-13)
    assert s.coeff_III == pytest.approx(
        2 * math.pi * th.AIRY_C3 * (gamma * R) ** (2 / 3) * (rho * g) ** (1 / 3), rel=1e-13)
    assert s.coeff_III_paper == pytest.approx(
        4.58 * (gamma * R) ** (2 / 3) * (rho * g) ** (1 / 3), rel=1e-13)
    # The paper's validity conditions hold for this film.
    assert s.bendability < 1e-3 and s.gamma_over_Y < 1e-3 and s.R_over_lc > 10


def test_regime_I_cutoff_reduces_to_ln_one_over_eps():
    s = th.scales(**FIG9)  # no indenter radius
    # ln(1/eps) = 2 ln(l_c / l_b) identically, so with r_cut = l_b (spacing below l_b) the
    # cut-off form equals eq. 1 to rounding.
    assert th.coeff_I_cutoff(s, 1e-3 * s.bending_length) == pytest.approx(s.coeff_I, rel=1e-12)
    # A coarser lattice cuts the log at the spacing.
    a = 0.3e-3
    assert th.coeff_I_cutoff(s, a) == pytest.approx(
        4 * math.pi * s.surface_tension / (2 * math.log(s.capillary_length / a)), rel=1e-13)
    # The probe radius, when larger than the spacing, takes over.
    s2 = th.scales(**FIG9, indenter_radius=110e-6)
    assert th.coeff_I_cutoff(s2, 1e-6) == pytest.approx(
        4 * math.pi * s.surface_tension / (2 * math.log(s.capillary_length / 110e-6)), rel=1e-13)


def test_regime_functions(fig9):
    s = fig9
    d = np.array([1e-6, 1e-4, 1e-3])
    assert np.allclose(th.force_I(d, s), s.coeff_I * d, rtol=1e-14)
    assert np.allclose(th.force_III(d, s), s.coeff_III * d, rtol=1e-14)
    assert th.force_IV(s) == s.plateau_IV
    assert np.all(th.force_IV(s, d) == s.plateau_IV)
    dt = th.delta_tilde(d, s)
    assert np.allclose(dt, d / s.capillary_length * math.sqrt(s.Y / s.surface_tension), rtol=1e-14)
    # delta_tilde <= 1 -> NaN; above, the closed form.
    c2 = th.coeff_II(d, s)
    assert np.isnan(c2[dt <= 1]).all()
    ok = dt > 1
    ref = 2.26 * np.sqrt(s.Y * s.rho_g / np.log(dt[ok]))
    assert np.allclose(c2[ok], ref, rtol=1e-14)
    assert np.allclose(th.force_II(d, s)[ok], ref * d[ok] ** 2, rtol=1e-14)
    # scalar in -> float out
    assert isinstance(th.force_I(1e-4, s), float)


def test_crossover_collapse():
    # F/F* = (x + x^2)/2: 1 at x = 1, x/2 for x -> 0, x^2/2 for x -> inf.
    assert th.crossover_collapse(2.0, 2.0, 3.0) == pytest.approx(3.0, rel=1e-15)
    assert th.crossover_collapse(1e-8, 1.0, 1.0) == pytest.approx(0.5e-8, rel=1e-7)
    assert th.crossover_collapse(1e8, 1.0, 1.0) == pytest.approx(0.5e16, rel=1e-7)


def test_stress_limits(fig9):
    r = np.array([1e-3, 1e-2, 44e-3])
    out = th.stress_limits(r, fig9)
    assert np.allclose(out["sigma_rr_flat"], 72e-3) and np.allclose(out["sigma_tt_flat"], 72e-3)
    assert np.allclose(out["sigma_rr_wrinkled"], 72e-3 * 44e-3 / r)
    assert np.all(out["sigma_tt_wrinkled"] == 0)


# --------------------------------------------------------------------------------------------
# Geometric model (dimensionless)
# --------------------------------------------------------------------------------------------


def test_small_depth_is_the_airy_solution():
    d = 0.01
    p = th.solve_profile(d)
    ai0 = airy(0.0)[0]
    z_airy = -d * airy(p.r)[0] / ai0
    # Nonlinear corrections are O(slope^2) = O((0.729 d)^2) ~ 5e-5: 1e-3 is the brief's bound,
    # with a wide margin.
    assert np.max(np.abs(p.zeta - z_airy)) <= 1e-3 * d
    f_airy = 2 * math.pi * (-airy(0.0)[1] / ai0) * d  # 2 pi zeta'(0), units gamma R
    assert p.force == pytest.approx(f_airy, rel=1e-3)
    assert p.slope0 == pytest.approx(-airy(0.0)[1] / ai0 * d, rel=1e-3)
    assert p.zeta[0] == -d and p.r[0] == 0.0


@pytest.mark.parametrize("d", [0.01, 0.1, 1.0, 3.0, 10.0])
def test_force_equals_energy_derivative(d):
    # F = dU/d(delta) (envelope theorem; both in units gamma R).  Central differences with
    # h = 1e-4 delta: truncation ~ (h/delta)^2 F'''/F ~ 1e-8 at most, round-off
    # ~ (1e-13 U) / (h F) ~ 1e-9 with the solver's rtol 1e-13.  Measured: <= ~1e-9.
    h = 1e-4 * d
    up, um, p = th.solve_profile(d + h), th.solve_profile(d - h), th.solve_profile(d)
    fd = (up.energy - um.energy) / (2 * h)
    assert fd == pytest.approx(p.force, rel=1e-6)


def test_force_monotone_to_plateau():
    ds = np.geomspace(0.01, 20, 25)
    ps = [th.solve_profile(d) for d in ds]
    f = np.array([p.force for p in ps])
    # Strictly rising until sin(alpha) rounds to 1, flat (not falling) afterwards.
    rising = f < 2 * math.pi * (1 - 1e-15)
    assert rising.sum() >= 15 and np.all(np.diff(f[rising]) > 0)
    assert np.all(np.diff(f) >= -2 * math.pi * 2.3e-16)  # one ulp of 2 pi
    assert np.all(f <= 2 * math.pi * (1 + 1e-15))
    # sin(alpha) = 1 to double precision well before delta = 20 l_curv ...
    assert f[-1] == pytest.approx(2 * math.pi, rel=1e-15)
    # ... yet the solver still resolves the angle: pi/2 - alpha keeps falling (like
    # exp(-(2/3) delta^1.5)).
    c = np.array([p.complement_angle for p in ps])
    assert np.all(np.diff(c) < 0) and c[-1] < 1e-20


def test_volume_saturates_and_equals_force():
    ds = [0.1, 1.0, 3.0, 10.0, 20.0]
    ps = [th.solve_profile(d) for d in ds]
    for p in ps:
        # Vertical force balance: F = rho g V, i.e. V/l^3 = F/(gamma R) exactly; the solver
        # gets it to ~1e-9 (residual of the Airy far field cut at r = 5 l_curv).
        assert p.volume == pytest.approx(p.force, rel=1e-8)
    v = np.array([p.volume for p in ps])
    assert np.all(np.diff(v) >= -1e-10 * v[-1])  # non-decreasing to the solver's accuracy
    # Plateau 2 pi l_curv^3 (= 2 pi R l_c^2): reached to 1e-8 by delta = 10.
    assert v[-2] == pytest.approx(2 * math.pi, rel=1e-8)
    assert abs(v[-1] - v[-2]) < 1e-8 * v[-1]


def test_surface_energy_overtakes_gravity():
    # Small slopes: the scaling zeta(r) -> zeta(r / lambda) gives U_surface = 2 U_gravity
    # exactly in the Airy limit; corrections are O(delta^2): 4e-5 at 0.01, 4e-3 at 0.1.
    # (So U_surface < U_gravity never happens in this model; "overtakes" means the ratio
    # grows from 2 to >> 1, see Fig. 8c.)
    p = th.solve_profile(0.01)
    assert p.u_surface / p.u_gravity == pytest.approx(2.0, rel=1e-4)
    p = th.solve_profile(0.1)
    assert p.u_surface / p.u_gravity == pytest.approx(2.0, rel=1e-2)
    ratios = [th.solve_profile(d).u_surface / th.solve_profile(d).u_gravity
              for d in (0.1, 1.0, 3.0, 10.0)]
    assert np.all(np.diff(ratios) > 0)
    # At delta = 10 l_curv U_gravity has saturated and U_surface ~ 2 pi delta: ratio ~ 31.
    assert ratios[-1] > 10


def test_large_depth_approaches_universal_shape():
    # SI "Limiting shape": zeta -> -[1.5 ln(1/r)]^(2/3) as r -> 0 for delta -> inf.  The
    # asymptote has an O(1) shift of ln(1/r) at subleading order, so the relative error decays
    # only like 1/ln(1/r): ~3 % at r = 1e-4, ~1.6 % at 1e-12 for delta = 20.
    r = np.array([1e-12, 1e-8, 1e-6, 1e-4])
    p = th.solve_profile(20.0, r_eval=r)
    rel = np.abs(p.zeta / th.universal_shape(r) - 1)
    assert np.all(rel < 0.05)
    assert np.all(np.diff(rel) > 0)  # closer as r -> 0


def test_r_eval_matches_step_points():
    # The dense re-integration (rtol 1e-12) and the Newton shots (rtol 1e-13) describe the
    # same solution: agree to ~1e-10 of delta.
    for d in (0.05, 2.0):
        p = th.solve_profile(d)
        q = th.solve_profile(d, r_eval=p.r)
        assert np.allclose(q.zeta, p.zeta, rtol=0, atol=1e-9 * d)


def test_solver_speed_and_range():
    import time
    for d in (0.01, 1.0, 10.0):
        t0 = time.perf_counter()
        p = th.solve_profile(d)
        # ~5-30 ms measured; 0.1 s is the budget (generous for slow CI machines x3).
        assert time.perf_counter() - t0 < 0.3
        assert p.iterations <= 5
    with pytest.raises(ValueError):
        th.solve_profile(0.0)
    with pytest.raises(ValueError):
        th.solve_profile(th.DELTA_MAX * 1.01)


# --------------------------------------------------------------------------------------------
# Geometric model (SI) and the exact-area variant
# --------------------------------------------------------------------------------------------


def test_geometric_model_si(fig9):
    s = fig9
    l = s.curvature_length
    d = np.array([0.0, 0.01 * l, l, 5 * l])
    gm = th.geometric_model(d, s)
    assert gm.force[0] == 0 and gm.volume[0] == 0 and gm.edge_radius[0] == s.film_radius
    # Small depth: regime III (2 pi c3 ...) to the O(delta^2) nonlinearity (5e-5): 1e-3.
    assert gm.force[1] == pytest.approx(th.force_III(d[1], s), rel=1e-3)
    # Large depth: the plateau (sin alpha = 1 - 1e-6 at 5 l_curv).
    assert gm.force[3] == pytest.approx(s.plateau_IV, rel=1e-5)
    # Archimedes in SI.
    assert np.allclose(gm.force[1:], s.rho_g * gm.volume[1:], rtol=1e-8)
    # Energies in J: U = gamma R l_curv u.
    p = th.solve_profile(1.0)
    assert gm.u_gravity[2] == pytest.approx(s.surface_tension * s.film_radius * l * p.u_gravity,
                                            rel=1e-9)
    assert gm.edge_radius[2] == pytest.approx(s.film_radius - l * p.retraction, rel=1e-12)


def test_exact_area_force_is_energy_derivative(fig9):
    s = fig9
    dl = 2 * s.curvature_length
    h = 1e-4 * dl

    def energy(x):
        g = th.geometric_model(x, s, exact_area=True)
        return g.u_gravity[0] + g.u_surface[0]

    gm = th.geometric_model(dl, s, exact_area=True)
    # F = 2 pi gamma W sin(alpha) must be dU/d(delta) of the exact-area energy if W is truly
    # self-consistent (W converged to 1e-13 R); same FD budget as above.
    assert (energy(dl + h) - energy(dl - h)) / (2 * h) == pytest.approx(gm.force[0], rel=1e-6)
    # Exact exposed area, by definition.
    W = gm.edge_radius[0]
    assert gm.u_surface[0] == pytest.approx(math.pi * s.surface_tension * (s.film_radius**2 - W**2),
                                            rel=1e-14)


def test_plateau_exact_area(fig9):
    s = fig9
    # At tiny depth the two surface energies coincide (R - W ~ 1e-6 R).
    small = th.plateau_exact_area(s, 0.01 * s.curvature_length)
    assert small["relative_change"] == pytest.approx(0.0, abs=1e-4)
    big = th.plateau_exact_area(s, 2 * s.delta_3star)
    R = s.film_radius
    assert big["force_exact"] < big["force_paper"] <= s.plateau_IV
    assert big["plateau_exact"] == pytest.approx(2 * math.pi * s.surface_tension
                                                 * big["edge_radius_exact"], rel=1e-14)
    assert big["relative_change_plateau"] == pytest.approx(-(R - big["edge_radius_exact"]) / R,
                                                           rel=1e-12)
    # Once sin(alpha) = 1 the exact-area force is the pull of the retracted edge.
    assert big["force_exact"] == pytest.approx(big["plateau_exact"], rel=1e-2)
    # Inextensibility: the edge moves in by int (sqrt(1 + z'^2) - 1) dr <= int |z'| dr = delta.
    assert 0 < R - big["edge_radius_exact"] < big["delta"]
    assert 0 < R - big["edge_radius_paper"] < big["delta"]


# --------------------------------------------------------------------------------------------
# JSON record
# --------------------------------------------------------------------------------------------


def test_to_json_dict(fig9):
    s = fig9
    depths = np.linspace(0, 2 * s.delta_3star, 7)
    out = th.to_json_dict(s, depths)
    keys = ["capillary_length", "curvature_length", "bendability", "delta_star", "delta_2star",
            "delta_3star", "coeff_I", "coeff_II_at_delta_tilde_6", "coeff_III", "plateau_IV",
            "geometric_model"]
    for k in keys:
        assert k in out, k
    assert len(out["delta_star"]) == 2
    assert out["coeff_II_at_delta_tilde_6"] == pytest.approx(
        2.26 * math.sqrt(s.Y * s.rho_g / math.log(6.0)), rel=1e-14)
    gm = out["geometric_model"]
    for k in ("depth", "force", "volume", "u_gravity", "u_surface"):
        assert k in gm, k
    lengths = {len(v) for v in gm.values()}
    assert lengths == {len(depths)}
    assert gm["depth"] == pytest.approx(list(depths), rel=1e-15)
    for k, v in out.items():
        if k == "geometric_model":
            assert all(isinstance(x, float) for vals in v.values() for x in vals)
        elif k == "delta_star":
            assert all(isinstance(x, float) for x in v)
        else:
            assert isinstance(v, float), k
    text = json.dumps(out, allow_nan=False)
    assert json.loads(text)["plateau_IV"] == pytest.approx(s.plateau_IV)


def test_scales_rejects_bad_input():
    bad = dict(FIG9, thickness=-1.0)
    with pytest.raises(ValueError, match="thickness"):
        th.scales(**bad)
    with pytest.raises(ValueError, match="poisson_ratio"):
        th.scales(**dict(FIG9, poisson_ratio=0.7))


# --------------------------------------------------------------------------------------------
# Finite probe: the sheet wrapping a sphere (solve_profile_sphere, geometric_model with
# probe_radius, F_geo_finite_probe)
# --------------------------------------------------------------------------------------------


def _point_force_slope(d):
    # dF_point/d(delta) by central differences (h = 1e-4 delta: error ~1e-8 relative).
    h = 1e-4 * d
    return (th.solve_profile(d + h).force - th.solve_profile(d - h).force) / (2 * h)


@pytest.mark.parametrize("d", [0.3, 1.0, 2.5])
def test_sphere_tends_to_point_probe(d):
    p = th.solve_profile(d)
    q = th.solve_profile_sphere(d, 1e-4)
    # The first correction is O(rho) (next test), with F_point'(sec alpha - 1)/F_point
    # <= 0.3 for these depths: |F/F_point - 1| <= 3e-5 at rho = 1e-4.  1e-4 leaves 3x margin;
    # a wrong cap or contact condition would show as an O(1) or O(rho^0) difference.
    assert q.force == pytest.approx(p.force, rel=1e-4)
    assert q.energy == pytest.approx(p.energy, rel=1e-4)
    # The sheet leaves the sphere at the point probe's angle, so c / rho -> sin(alpha) and
    # c -> 0 with rho; same O(rho) budget.
    assert q.contact_angle == pytest.approx(p.alpha, rel=1e-3)
    assert q.contact_radius == pytest.approx(1e-4 * math.sin(p.alpha), rel=1e-3)
    r = [th.solve_profile_sphere(d, rho).contact_radius for rho in (1e-3, 1e-2, 0.1, 0.5)]
    assert np.all(np.diff(r) > 0) and all(ci <= rho for ci, rho in zip(r, (1e-3, 1e-2, 0.1, 0.5)))
    # rho = 0 is the point probe itself.
    z = th.solve_profile_sphere(d, 0.0)
    assert z.force == p.force and z.contact_radius == 0.0


@pytest.mark.parametrize("d", [0.3, 1.0, 2.0])
def test_sphere_first_order_in_radius(d):
    # To O(rho) a small sphere is a point probe at the depth of the apex of the tangent cone
    # from the contact line: delta_eff = delta + rho (sec(alpha) - 1) (the cap's shape and the
    # curvature of the free sheet over x < c are O(rho^2)).  So
    # dF/d(rho) at rho = 0 is F_point'(delta) (sec(alpha) - 1).  At rho = 1e-3 the O(rho^2)
    # remainder is measured at <= 0.15 % of the O(rho) term for these depths: tolerance 1 %.
    p = th.solve_profile(d)
    rho = 1e-3
    slope = (th.solve_profile_sphere(d, rho).force - p.force) / rho
    assert slope == pytest.approx(_point_force_slope(d) * (1 / math.cos(p.alpha) - 1), rel=1e-2)


@pytest.mark.parametrize("d, rho", [(0.3, 0.17), (1.37, 0.5), (2.5, 0.33)])
def test_sphere_force_is_energy_derivative(d, rho):
    # F = 2 pi sin(beta) + 2 pi int_cap x (-zeta) dx must be dU/d(delta) at fixed rho, with U
    # over the whole sheet (cap included).  (2.5, 0.33) has the sheet wrapped past the
    # equator.  Same finite-difference budget as the point probe (h = 1e-4 delta): tolerance
    # 1e-6; measured <= 2e-9.
    p = th.solve_profile_sphere(d, rho)
    assert p.wrapped == (d == 2.5)
    g = (p.contact_angle, math.log(p.amplitude))
    h = 1e-4 * d
    up = th.solve_profile_sphere(d + h, rho, guess=g)
    um = th.solve_profile_sphere(d - h, rho, guess=g)
    assert (up.energy - um.energy) / (2 * h) == pytest.approx(p.force, rel=1e-6)
    # Archimedes (the free Euler-Lagrange equation integrated once): F = rho g V; to the
    # solver's far-field cut (~1e-9), tolerance 1e-8 as for the point probe.
    assert p.volume == pytest.approx(p.force, rel=1e-8)
    # The free sheet is concave (zeta'' < 0 where zeta < 0), the sphere convex: leaving
    # tangentially, the sheet stays outside the sphere, wrapped or not.  Its points beyond the
    # cap (from index 33 on) keep a distance >= rho from the centre (0, -delta + rho), to
    # rounding (1e-12 relative).
    r, z = p.r[33:], p.zeta[33:]
    assert np.all(np.hypot(r, z + d - rho) >= rho * (1 - 1e-12))
    assert 0 < p.contact_radius <= rho


def test_sphere_matching_radius_does_not_matter(monkeypatch):
    # The matching radius is a numerical choice (max(1, 2 rho)); the solution must not depend
    # on it.  Matching at 1.7 instead of 1 moves the inner/outer split and the Bi-mode
    # amplification (x ~ e^(4/3 x^1.5)), so agreement at ~1e-12 (measured 1e-15) is the
    # solver's tolerance; 1e-9 allows for the extra amplification.
    ref = th.solve_profile_sphere(1.0, 0.33)
    monkeypatch.setattr(th, "_sphere_match", lambda rho: 1.7)
    q = th.solve_profile_sphere(1.0, 0.33)
    assert q.force == pytest.approx(ref.force, rel=1e-9)
    assert q.energy == pytest.approx(ref.energy, rel=1e-9)


def test_sphere_force_grows_with_radius():
    # Regime III (delta < 1.37 l_curv): at fixed depth a larger sphere lifts more (the cap
    # both pushes the free sheet's virtual apex deeper and displaces liquid itself).
    radii = [0.0, 0.016, 0.05, 0.17, 0.33, 0.5]
    for d in (0.3, 1.0):
        f = [th.solve_profile_sphere(d, rho).force for rho in radii]
        assert np.all(np.diff(f) > 0), (d, f)


def test_sphere_small_slope_series():
    # Small slopes: the linearised model (paraboloid cap zeta = -delta + x^2 / 2 rho, Airy
    # sheet beyond c) is invariant under zeta -> lambda zeta, rho -> rho / lambda, so
    # F / F_III depends on y = rho delta / l_curv^2 only, and expanding the matching at c
    # (c = rho zeta'(c), Ai(c) / -Ai'(c) = (1 - c3 c + c^2 / 2 c3) / c3) gives
    #     F / F_point = 1 + (c3^2 / 2) y + (c3^4 / 2) y^2 + O(y^3, delta^2 y).
    # (Not 1 + 0.73 rho / l_curv: the contact radius c ~ c3 rho delta, not rho, enters.)
    # At delta = 0.003 the remainder is O(y^3) ~ 3e-8 and O(delta^2 y) ~ 3e-8 against a
    # correction of 8e-4: tolerance 1e-4 relative to the correction.
    c3 = th.AIRY_C3
    d = 0.003
    p = th.solve_profile(d)
    for rho in (0.2, 1.0):
        y = rho * d
        q = th.solve_profile_sphere(d, rho)
        series = c3**2 / 2 * y + c3**4 / 2 * y**2
        assert q.force / p.force - 1 == pytest.approx(series, rel=1e-4)


def test_geometric_model_with_probe(fig9):
    s = fig9
    l = s.curvature_length
    rp = 0.17 * l
    d = np.array([1.0, 0.0, 0.3, 2.5]) * l  # unsorted, with the flat state
    gm = th.geometric_model(d, s, probe_radius=rp)
    assert gm.force[1] == 0 and gm.contact_radius[1] == 0 and gm.probe_radius == rp
    for i in (0, 2, 3):
        q = th.solve_profile_sphere(d[i] / l, 0.17)
        # SI scaling of the dimensionless solution (gamma R, l_curv); continuation vs a fresh
        # start converge to the same solution to the Newton tolerance: 1e-9.
        assert gm.force[i] == pytest.approx(s.surface_tension * s.film_radius * q.force, rel=1e-9)
        assert gm.contact_radius[i] == pytest.approx(l * q.contact_radius, rel=1e-9)
        assert gm.alpha[i] == pytest.approx(q.contact_angle, rel=1e-9)
        assert gm.edge_radius[i] == pytest.approx(s.film_radius - l * q.retraction, rel=1e-12)
    assert np.allclose(gm.force[[0, 2, 3]], s.rho_g * gm.volume[[0, 2, 3]], rtol=1e-8)
    assert "contact_radius" in gm.as_dict()
    assert "contact_radius" not in th.geometric_model(d, s).as_dict()
    with pytest.raises(ValueError, match="probe_radius"):
        th.geometric_model(d, s, probe_radius=1.01 * th.PROBE_RADIUS_MAX * l)
    with pytest.raises(ValueError, match="probe_radius"):
        th.geometric_model(d, s, probe_radius=-1e-6)


def test_exact_area_with_probe_is_energy_derivative(fig9):
    s = fig9
    dl, rp = 1.5 * s.curvature_length, 0.33 * s.curvature_length
    h = 1e-4 * dl

    def energy(x):
        g = th.geometric_model(x, s, exact_area=True, probe_radius=rp)
        return g.u_gravity[0] + g.u_surface[0]

    gm = th.geometric_model(dl, s, exact_area=True, probe_radius=rp)
    # As for the point probe: F = 2 pi gamma W (sin beta + cap) = dU/d(delta) if W is
    # self-consistent; FD budget 1e-6.
    assert (energy(dl + h) - energy(dl - h)) / (2 * h) == pytest.approx(gm.force[0], rel=1e-6)
    paper = th.geometric_model(dl, s, probe_radius=rp)
    assert gm.edge_radius[0] < s.film_radius and gm.force[0] < paper.force[0]


def test_F_geo_finite_probe(fig9):
    s = fig9
    l = s.curvature_length
    rp = 0.05 * l
    d = np.array([[2.0, 0.5], [0.0, np.nan]]) * l
    f = th.F_geo_finite_probe(d, s, rp)
    assert f.shape == d.shape
    assert f[1, 0] == 0 and np.isnan(f[1, 1])
    gm = th.geometric_model(np.array([0.5, 2.0]) * l, s, probe_radius=rp)
    assert f[0, 1] == pytest.approx(gm.force[0], rel=1e-9)
    assert f[0, 0] == pytest.approx(gm.force[1], rel=1e-9)
    # Scalar in, float out; radius 0 is the point probe exactly.
    f0 = th.F_geo_finite_probe(0.5 * l, s, 0.0)
    assert isinstance(f0, float) and f0 == th.geometric_model(0.5 * l, s).force[0]
    # Beyond the solver's range: NaN, not an exception.
    assert np.isnan(th.F_geo_finite_probe(1.01 * th.DELTA_MAX * l, s, rp))
    with pytest.raises(ValueError, match="probe_radius"):
        th.F_geo_finite_probe(d, s, 2 * th.PROBE_RADIUS_MAX * l)


def test_theory_command_probe_table():
    from pathlib import Path

    from mdfilm.cli.theory_cmd import theory_record, theory_table
    from mdfilm.config import load_config

    root = Path(__file__).resolve().parents[1]
    cfg = load_config(root / "examples/quickstart.toml").with_overrides({"protocol.n_depths": 5})
    plain_rec = theory_record(cfg)
    assert "geometric_model_probe" not in plain_rec
    assert "finite probe" not in theory_table(cfg, plain_rec)
    rec = theory_record(cfg, probe=True)
    gp = rec["geometric_model_probe"]
    assert rec["probe_radius"] == cfg.indenter.radius
    assert gp["depth"] == rec["geometric_model"]["depth"]
    assert gp["force_point"] == rec["geometric_model"]["force"]
    assert {len(v) for v in gp.values()} == {5}
    # quickstart: R_i = 0.31 l_curv, down to 1.5 l_curv: the probe stiffens by up to ~13 %.
    assert all(r > 1 for r in gp["ratio"]) and 1.05 < gp["ratio"][-1] < 1.3
    table = theory_table(cfg, rec)
    assert "finite probe" in table and "F_geo_probe" in table
    assert table.startswith(theory_table(cfg, plain_rec).split("\nwarning")[0])
    json.dumps(rec, allow_nan=False)
