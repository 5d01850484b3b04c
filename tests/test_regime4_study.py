"""The regime IV study script's table and extrapolation code on synthetic input (fast; no runs).

scripts/regime4_study.py is a script, not part of the package: it is imported by path.
"""
import math

import numpy as np
import pytest

from script_import import load_script

study = load_script("regime4_study")


def test_ratio_at_interpolates_in_log_depth_and_refuses_outside():
    x = np.array([0.5, 1.0, 2.0])
    y = np.array([1.0, 2.0, 3.0])
    # halfway in ln x between 1 and 2 is sqrt(2): the midpoint of 2 and 3
    assert study.ratio_at(x, y, math.sqrt(2.0)) == pytest.approx(2.5, abs=1e-12)
    assert study.ratio_at(x, y, 1.0) == pytest.approx(2.0, abs=1e-12)
    assert study.ratio_at(x, y, 3.0) is None      # beyond the data (5 % slack only)
    assert study.ratio_at(x[:1], y[:1], 0.5) is None


def test_extrapolate_recovers_exact_forms_and_reports_spread():
    h = np.array([1 / 3, 1 / 4, 1 / 6, 1 / 12])
    lin = 1.10 + 1.5 * h
    e = study.extrapolate(h, lin)
    assert e["fits"]["linear"]["y0"] == pytest.approx(1.10, abs=1e-10)
    assert e["fits"]["linear"]["y0_err"] == pytest.approx(0.0, abs=1e-8)
    # the free power finds p = 1 on exactly linear data (grid step 0.01)
    assert e["fits"]["power"]["p"] == pytest.approx(1.0, abs=0.011)
    # a quadratic fit of linear data extrapolates higher: the form spread sees it
    assert e["fits"]["quadratic"]["y0"] > 1.10
    assert e["form_spread"] == pytest.approx(
        0.5 * (max(f["y0"] for f in e["fits"].values())
               - min(f["y0"] for f in e["fits"].values())), abs=1e-12)
    q = study.extrapolate(h, 0.9 + 4.0 * h ** 2)
    assert q["fits"]["quadratic"]["y0"] == pytest.approx(0.9, abs=1e-10)
    # two points: linear and quadratic fits but no uncertainty from the fit, no free power
    two = study.extrapolate(h[:2], lin[:2])
    assert two["fits"]["linear"]["y0_err"] is None and "power" not in two["fits"]


def test_excess_split_is_an_identity():
    F, Fg, Pm = 2.0, 1.5, 0.9
    sheet, liquid, grav = 0.3, 0.35, 0.3
    res = 1.0 - sheet - liquid - grav     # the budget: the fractions add up to 1
    sp = study.excess_split(F, Fg, sheet, liquid, grav, res, Pm)
    assert sp["pull"] + sp["gravity"] + sp["residual"] == pytest.approx(sp["excess"], abs=1e-12)
    assert sp["excess"] == pytest.approx(F - Fg)
    assert sp["pull"] == pytest.approx(F * (sheet + liquid) - Pm)


def test_configs_are_valid_and_name_their_models():
    from mdfilm.config import parse_config
    import tomllib

    for sc in study.SCENES[:3]:
        cfg = parse_config(tomllib.loads(study.config_text(sc)))
        film, liquid = study.MODELS[sc.model]
        assert cfg.film.model == film and cfg.liquid.model == liquid
        assert cfg.indenter.radius == pytest.approx(sc.probe_lc * study.LC)
