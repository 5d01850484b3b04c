"""The regime IV study's numbers (mdfilm.analysis.convergence) on synthetic input, and its
checked-in scene configs (examples/regime4/, written by scripts/regime4_study.py)."""
import math
import re
from pathlib import Path

import numpy as np
import pytest

from mdfilm.analysis import convergence as study

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "regime4"
MODELS = {"lat_spr": ("lattice", "springs"), "tf_spr": ("tension_field", "springs"),
          "lat_area": ("lattice", "area"), "tf_area": ("tension_field", "area")}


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
    import tomllib

    from mdfilm.config import parse_config

    paths = sorted(EXAMPLES.glob("*.toml"))
    assert paths
    for p in paths:
        m = re.fullmatch(r"R(\d+)_lca(\d+)_probe(\d+)p(\d+)_(\w+)", p.stem)
        assert m, p.name
        cfg = parse_config(tomllib.loads(p.read_text()))
        lc = cfg.capillary_length
        film, liquid = MODELS[m[5]]
        assert cfg.film.model == film and cfg.liquid.model == liquid
        assert cfg.film.radius / lc == pytest.approx(float(m[1]), rel=1e-6)
        assert lc / cfg.domain.spacing == pytest.approx(float(m[2]), rel=1e-6)
        assert cfg.indenter.radius / lc == pytest.approx(float(f"{m[3]}.{m[4]}"), abs=6e-3)
