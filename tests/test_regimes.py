"""Regime analysis on synthetic force curves built from the theory's formulas.

The film is the paper's reference (Fig. 9: R = 44 mm, t = 213 nm, E = 3.4 GPa, water), whose
regimes are well separated: delta_* ~ 4e-5 m, delta_** ~ 8e-4 m, delta_*** ~ 9e-3 m.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mdfilm import theory
from mdfilm.analysis.regimes import (Predictions, analyze_force_curve, choose_window,
                                     fit_delta_star, local_exponent)

S = theory.scales(0.044, 213e-9, 3.4e9, 1.0 / 3.0, 0.072, 1000.0, 9.81)
C1 = S.coeff_I
C3 = S.coeff_III
C4 = S.plateau_IV
#: regime II's coefficient at the middle of its range (held constant in the synthetic curve)
C2 = float(theory.coeff_II(math.sqrt(S.delta_star[1] * S.delta_2star), S))
DEPTH = np.geomspace(1e-6, 0.1, 150)  # 30 points per decade, 5 decades


def smax(a, b, n):
    return (a**n + b**n) ** (1.0 / n)


def smin(a, b, n):
    return (a ** -n + b ** -n) ** (-1.0 / n)


def four_regimes(d, n=6, noise=0.01, seed=0):
    """I -> II -> III -> IV with smooth crossovers (sharpness n) and multiplicative noise."""
    F = smin(smin(smax(C1 * d, C2 * d * d, n), C3 * d, n), C4, n)
    return F * (1.0 + noise * np.random.default_rng(seed).standard_normal(len(d)))


def predictions():
    return Predictions(delta_star=S.delta_star, delta_2star=S.delta_2star,
                       delta_3star=S.delta_3star, coeff_I=C1, coeff_II=C2, coeff_III=C3,
                       plateau_IV=C4)


@pytest.mark.parametrize("seed", [0, 1])
def test_four_regimes_recovered(seed):
    # 1 % noise over windows of >= 12 points gives ~0.3 % statistical error on a coefficient;
    # the smooth crossovers (sharpness 6) bias a coefficient by <= 0.5 % at the window ends
    # (checked on noise-free curves): 2 % for the coefficients, 3 % for the crossings (ratios
    # of two coefficients, and delta_** divides by regime II's).
    F = four_regimes(DEPTH, seed=seed)
    res = analyze_force_curve(DEPTH, F, predictions())
    for name, c in zip(("I", "II", "III", "IV"), (C1, C2, C3, C4)):
        r = res.regimes[name]
        assert r.value is not None, (name, r.reason)
        assert r.value == pytest.approx(c, rel=0.02), name
        assert r.ratio == pytest.approx(1.0, rel=0.02), name
        assert 0 < r.uncertainty < 0.02 * r.value
        assert r.exponent_ok
        lo, hi = r.window
        assert lo < hi and r.n_points >= 4
    # windows in order along the curve, each around its predicted range
    w = [res.regimes[k].window for k in ("I", "II", "III", "IV")]
    assert w[0][1] <= w[1][1] <= w[2][1] <= w[3][1]
    assert w[0][1] <= S.delta_star[0] * 2 and w[3][0] >= S.delta_3star / 2
    t2 = res.transitions["delta_2star"]
    t3 = res.transitions["delta_3star"]
    assert t2.value == pytest.approx(C3 / C2, rel=0.03)
    assert t3.value == pytest.approx(C4 / C3, rel=0.03)
    assert t2.uncertainty > 0 and t3.uncertainty > 0
    assert t2.ratio == pytest.approx(t2.value / S.delta_2star)
    # the whole result serialises to strict JSON (None for missing numbers)
    json.dumps(res.to_dict(with_curve=True), allow_nan=False)


def test_no_predictions_splits_at_the_exponent_maximum():
    # without any theory the windows come from the local exponent alone (half a decade each,
    # I before its maximum, III and IV after); same accuracy argument as above
    F = four_regimes(DEPTH, seed=2)
    res = analyze_force_curve(DEPTH, F)
    for name, c in zip(("I", "II", "III", "IV"), (C1, C2, C3, C4)):
        r = res.regimes[name]
        assert r.value == pytest.approx(c, rel=0.02), name
        assert r.prediction is None and r.ratio is None
    assert res.transitions["delta_2star"].value == pytest.approx(C3 / C2, rel=0.03)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_collapse_recovers_delta_star(seed):
    # The paper's I -> II collapse, F = F_* (x + x^2)/2, sampled two decades each side of
    # delta_* with 1 % noise: the two-parameter log-space fit pins delta_* and F_* to ~0.3 %
    # (its own error bar); 1.5 % leaves margin, and the error must be within 4 sigma.
    ds, Fs = 3.8e-5, 2.0e-6
    d = np.geomspace(ds / 100, ds * 30, 90)
    x = d / ds
    F = Fs * 0.5 * (x + x * x) * (1 + 0.01 * np.random.default_rng(seed).standard_normal(len(d)))
    t = fit_delta_star(d, F, prediction=S.delta_star,
                       unit=S.surface_tension / math.sqrt(S.Y * S.rho_g))
    assert t.value == pytest.approx(ds, rel=0.015)
    assert t.extra["F_star"] == pytest.approx(Fs, rel=0.015)
    assert abs(t.value - ds) < 4 * t.uncertainty
    unit = S.surface_tension / math.sqrt(S.Y * S.rho_g)
    assert t.extra["prefactor_c"] == pytest.approx(t.value / unit, rel=1e-12)
    assert t.ratio == pytest.approx(t.value / math.sqrt(S.delta_star[0] * S.delta_star[1]))
    # and through the full analysis (regimes I and II come out of the same curve: their
    # windows lie where the collapse is closest to its two limits, a few % off)
    res = analyze_force_curve(d, F, Predictions(delta_star=(ds / 1.2, ds * 1.2),
                                                delta_2star=ds * 60))
    assert res.transitions["delta_star"].value == pytest.approx(ds, rel=0.015)
    assert res.regimes["I"].value == pytest.approx(Fs / (2 * ds), rel=0.1)


def test_regime_two_against_the_log_corrected_law():
    # Pure regime II from the theory's own formula, F = 2.26 sqrt(Y rho g / ln delta~) delta^2
    # (exponent 2 - 1/(2 ln delta~)): the fitted F/delta^2 is the geometric mean of the
    # formula over the window, and the pointwise ratio to the prediction is 1 up to the noise
    # (0.5 % over >= 10 points: 0.5 % tolerance). The curve starts at delta~ = 3: closer to
    # delta~ = 1 the formula's 1/sqrt(ln delta~) diverges (its exponent drops towards 0), a
    # limit of the formula, not of the fit.
    d0 = 3.0 * S.capillary_length * math.sqrt(S.surface_tension / S.Y)
    d = np.geomspace(d0, S.delta_2star, 40)
    F = theory.force_II(d, S) * (1 + 0.005 * np.random.default_rng(3).standard_normal(len(d)))
    res = analyze_force_curve(d, F, Predictions.from_scales(S, spacing=1e-4))
    r = res.regimes["II"]
    assert r.value is not None, r.reason
    assert r.ratio == pytest.approx(1.0, abs=0.005)
    assert 1.6 < r.mean_local_exponent < 2.0  # the logarithm lowers the exponent
    # regimes the data do not reach are null, with a reason
    for name in ("I", "IV"):
        assert res.regimes[name].value is None and res.regimes[name].reason


def test_missing_regimes_are_null_with_a_reason():
    # data from 2 delta_** to 10 delta_***: only III and IV can be measured
    m = DEPTH > 2 * S.delta_2star
    F = four_regimes(DEPTH)[m]
    res = analyze_force_curve(DEPTH[m], F, Predictions.from_scales(S, spacing=1e-3))
    d = res.to_dict()
    for name in ("I", "II"):
        assert d["regimes"][name]["value"] is None
        assert "not spanned" in d["regimes"][name]["reason"]
    assert d["regimes"]["III"]["value"] == pytest.approx(C3, rel=0.03)
    assert d["transitions"]["delta_star"]["value"] is None
    assert d["transitions"]["delta_star"]["reason"]
    assert d["transitions"]["delta_2star"]["value"] is None
    assert "regime II" in d["transitions"]["delta_2star"]["reason"]
    assert d["transitions"]["delta_3star"]["value"] == pytest.approx(C4 / C3, rel=0.03)
    json.dumps(d, allow_nan=False)


@pytest.mark.parametrize("depth,force", [
    ([], []),
    ([1e-3], [1e-4]),
    ([1e-3, 2e-3, 3e-3], [np.nan, -1.0, 0.0]),
    (np.geomspace(1e-3, 2e-3, 6), np.ones(6)),             # flat: only IV may be found
    (np.geomspace(1e-3, 1e-2, 20), np.geomspace(1e-3, 1e-2, 20) ** 3),  # no such law
])
def test_degenerate_curves_never_raise(depth, force):
    for pred in (None, Predictions.from_scales(S)):
        res = analyze_force_curve(np.asarray(depth, float), np.asarray(force, float), pred)
        d = res.to_dict(with_curve=True)
        json.dumps(d, allow_nan=False)
        for name, r in d["regimes"].items():
            assert (r["value"] is None) == bool(r["reason"]), (name, r)
        for name, t in d["transitions"].items():
            assert (t["value"] is None) == bool(t["reason"]), (name, t)
    # a cubic curve matches none of the regime laws closely enough
    if len(depth) == 20:
        res = analyze_force_curve(np.asarray(depth), np.asarray(force))
        assert res.regimes["I"].value is None and "not found" in res.regimes["III"].reason


def test_local_exponent_and_window_choice():
    d = np.geomspace(1e-4, 1e-1, 31)
    p, se = local_exponent(d, 3.0 * d**1.5)
    np.testing.assert_allclose(p, 1.5, atol=1e-12)
    assert np.nanmax(se) < 1e-10
    # the window settles where the exponent is nearest the target
    expo = np.where(d < 1e-2, 1.0, 2.0)
    w, info = choose_window(d, expo, 2.0, lo=1e-3, hi=None)
    assert d[w].min() >= 1e-2 and info["rms_deviation"] == 0.0
    w, reason = choose_window(d, expo, 1.0, lo=None, hi=1e-9)
    assert w is None and "usable point" in reason
