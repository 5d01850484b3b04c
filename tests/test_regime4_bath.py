"""scripts/regime4_bath.py (issue 21, must-show 1): its core functions against recomputations."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import regime4_bath as rb  # noqa: E402
from mdfilm.analysis.model_limits import edge_pull, edge_pull_annulus  # noqa: E402
from mdfilm.lattice import build_lattice  # noqa: E402

SCENE = "R8_lca3_probe1p00_lat_spr"


def test_continuum_formula_limits():
    x = np.array([0.0, 0.05, 0.13, 0.3])
    R = 24.0
    # L -> infinity: 2 pi R (1 + x)
    assert np.allclose(rb.continuum_pull(x, R), 2 * np.pi * R * (1 + x), rtol=0, atol=1e-12)
    # finite L: the issue's form equals model_limits' (L^2 + R^2)/(L^2 - R^2) form
    for L in (1.34 * R, 1.55 * R, 4.0 * R):
        assert np.allclose(rb.continuum_pull(x, R, L), edge_pull_annulus(x, R, L), rtol=1e-12)
    # and approaches the infinite bath as L grows
    assert np.allclose(rb.continuum_pull(x, R, 1e6 * R), rb.continuum_pull(x, R), rtol=1e-9)


def test_rigid_disc_forces_match_edge_pull_derivative():
    """The direct forces' generalised pull sum f.(X0 - c)/R equals edge_pull's central
    difference -dU/dW (two different computations of the same harmonic map)."""
    lat = build_lattice(40, None, 10.0)
    xs = (0.0, 0.1, 0.25)
    t_rho, gen = rb.rigid_disc_radial_pull(lat, xs)
    ep = edge_pull(lat, retractions=xs)
    assert np.allclose(gen, ep.pull, rtol=1e-6)
    # the pull is outward and grows with the retraction
    assert np.all(t_rho > 0) and np.all(np.diff(t_rho) > 0)
    # sum f.e_rho against sum f.X0/R: the ring lies inside R, so t_rho > gen
    W0 = rb.ring_radius(lat)
    assert W0 < ep.radius
    assert np.all(t_rho > gen)


def test_scene_pulls_on_the_study_scene():
    """One scene of the study: x from the budget CSV's W and the lattice's ring, (b) equals a
    fresh edge_pull at that x, L is the box's equal-area radius, measured is the CSV's."""
    rows = rb.read_budget()[SCENE]
    cfg, mesh = rb.scene_mesh(SCENE)
    a = cfg.domain.spacing
    W = np.array([float(r["edge_radius"]) for r in rows]) / a
    meas = np.array([float(r["edge_pull_over_model"]) for r in rows])
    Rn = cfg.film.radius / a
    res = rb.scene_pulls(mesh, Rn, W, meas)

    X = mesh.positions[:, :2]
    W0 = np.hypot(*(X[mesh.edge_ring] - X[mesh.centre_index]).T).mean()
    x = 1 - W / W0
    assert np.allclose(res["x"], x, rtol=0, atol=1e-12)
    assert np.allclose(res["x_R"], 1 - W / Rn, rtol=0, atol=1e-12)
    assert np.array_equal(res["measured"], meas)
    assert res["L"] == pytest.approx(math.sqrt(mesh.box[0] * mesh.box[1] / math.pi), rel=1e-12)
    ep = edge_pull(mesh, retractions=x[[0, -1]])
    assert np.allclose(res["b"][[0, -1]], ep.pull / (2 * np.pi * Rn), rtol=1e-9)
    a_direct = 2 * np.pi * ep.radius * (1 + x + 2 * x / ((res["L"] / ep.radius) ** 2 - 1))
    assert np.allclose(res["a"], a_direct / (2 * np.pi * Rn), rtol=1e-12)
    assert np.allclose(res["a_inf"], ep.radius * (1 + x) / Rn, rtol=1e-12)


def test_infinite_bath_factorisation():
    ratio, trans, x, R, L, Rn = 2.0, 1.3, 0.29, 23.9, 37.2, 24.0
    A, B, pull = rb.infinite_bath(ratio, trans, x, R, L, Rn, offset=0.98)
    assert pull == pytest.approx((1 + x) * R / Rn * 0.98)
    assert A == pytest.approx(pull * trans)
    assert B == pytest.approx(ratio * (1 + x) / (1 + x + 2 * x / ((L / R) ** 2 - 1)))
    # a bath already infinite changes nothing
    assert rb.infinite_bath(ratio, trans, x, R, 1e9 * R, Rn)[1] == pytest.approx(ratio)


def test_lattice_pull_infinite_against_a_larger_box():
    """The L -> infinity extrapolation from boxes with L/R = 2, 3 lies below both and agrees
    with a direct box at L/R = 6 after the same straight line predicts that box."""
    class Cfg:  # the two config fields lattice_pull_infinite reads (SI)
        class film:
            radius = 10.0e-3

        class domain:
            spacing = 1.0e-3

    x = np.array([0.1, 0.3])
    out = rb.lattice_pull_infinite(Cfg, x, bath_ratios=(2.0, 3.0))
    (u1, p1, _), (u2, p2, _) = out["points"]
    assert np.all(out["inf"] < p2) and np.all(p2 < p1)
    big = rb.lattice_pull_infinite(Cfg, x, bath_ratios=(2.0, 6.0))
    u6, p6, _ = big["points"][-1]
    predicted = p2 + (u6 - u2) * (p1 - p2) / (u1 - u2)
    assert np.allclose(p6, predicted, rtol=5e-3)
    assert np.allclose(big["inf"], out["inf"], rtol=5e-3)


def test_scatter_reads_the_tables():
    sc = rb.scatter()
    assert len(sc) == 3
    for v, iv, fv, s, it, ft in sc:
        assert iv >= 2 and it >= 2 and fv > 1 and ft > 1
