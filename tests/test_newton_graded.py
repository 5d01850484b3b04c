"""The Newton solver on graded meshes (issue 24, item 4): the tension-field sheet's relaxed
energy has no wrinkles to cross, so the trust-region Newton steps are not bounded by them as
on the Seung-Nelson lattice (docs/PERFORMANCE.md, "Third round"). The test: Newton, with
probe moves of up to 4 probe radii, relaxes the tiny graded film (springs and area liquid) to
the equilibria of unit-mass FIRE at a tight tolerance, without falling back to FIRE."""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm.config import parse_config
from mdfilm.scene import Scene
from mdfilm.simulation import Simulation

from test_graded import graded_config


def _forces(liquid, n_depths, **protocol):
    d = graded_config(liquid={"model": liquid}, protocol=protocol)
    # the same geometric depths as graded_config's four, the last n_depths - 4 left out
    d["indenter"]["depth"] = d["protocol"]["min_depth"] * 5.0 ** ((n_depths - 1) / 3.0)
    d["protocol"]["n_depths"] = n_depths
    lines = []
    recs = Simulation(Scene.from_config(parse_config(d)), log=lines.append).run()
    assert all(r.converged for r in recs)
    return np.array([r.force for r in recs]), lines


@pytest.mark.parametrize("liquid,n_depths", [("springs", 4), ("area", 3)])
def test_newton_relaxes_a_graded_film_to_the_tight_equilibrium(liquid, n_depths):
    """Newton at relax_ftol 1e-5 gamma a against unit-mass FIRE at 1e-7 (the reference of
    test_frozen_masses, whose frozen-mass FIRE at 1e-5 is within 5.2e-5 / 1.9e-5 of it).
    Measured: within 1.9e-4 (springs) and 1.5e-4 (area), no fallback. Tolerance 5e-4, as
    there (ten times the frozen run's error; 2.6 times Newton's). The area film's fourth
    depth is left out for the reason given there (two equilibria at 1e-7)."""
    ref, _ = _forces(liquid, n_depths, relax_ftol=1e-7)
    F, lines = _forces(liquid, n_depths, solver="newton", max_move=4.0)
    assert not [m for m in lines if "falling back" in m], lines
    assert any(m.startswith("newton at") for m in lines)
    rel = np.abs(F / ref - 1.0)
    assert rel.max() <= 5e-4, rel
