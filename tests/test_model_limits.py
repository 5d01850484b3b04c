"""The liquid-shear limit of the zero-rest-length bath, measured on the lattice
(mdfilm.analysis.model_limits): a liquid pulls a hole of radius W open with 2 pi gamma W, the
spring network pulls a retracted film edge harder, as the harmonic annulus predicts."""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm.analysis.model_limits import edge_pull, edge_pull_annulus
from mdfilm.lattice import lattice_for_domain


@pytest.fixture(scope="module")
def pull():
    lat = lattice_for_domain(60.0, 1.0, 24.0)  # R = 24 a in a 120 a box (16,560 particles)
    return edge_pull(lat, (0.0, 0.05, 0.1, 0.2, 0.3))


def test_unretracted_edge_is_pulled_with_the_surface_tension(pull):
    # at x = 0 the network is at its reference (isotropic tension gamma): the pull is gamma
    # times the edge's perimeter. The lattice edge is jagged at the scale a, so its effective
    # radius differs from sqrt(A/pi) by O(a): 3 % allows ~0.7 a on R = 24 a.
    assert pull.over_paper[0] == pytest.approx(1.0, abs=0.03)


def test_retracted_edge_is_pulled_harder_than_by_a_liquid(pull):
    # a liquid's pull falls as 2 pi gamma W = 2 pi gamma R (1 - x); the network's grows. Its
    # growth (pull(x) - pull(0)) matches the harmonic annulus 2 pi gamma R x (L^2+R^2)/(L^2-R^2)
    # within 15 % (the periodic square box is not a held circular rim: L is the radius of the
    # box's area; measured 4 % low: the pull is exactly linear in x, the problem being quadratic).
    p = pull.over_paper
    assert (np.diff(p) > 0).all()
    assert (pull.over_liquid[1:] > 1.04).all()
    L = np.sqrt(pull.box[0] * pull.box[1] / np.pi)
    pred = edge_pull_annulus(pull.retraction, pull.radius, L) / (2 * np.pi * pull.radius) - 1
    growth = p - p[0]
    np.testing.assert_allclose(growth[1:], pred[1:], rtol=0.15)
