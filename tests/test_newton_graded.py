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
    # the same geometric depths as graded_config's four, the last 4 - n_depths left out
    d["indenter"]["depth"] = d["protocol"]["min_depth"] * 5.0 ** ((n_depths - 1) / 3.0)
    d["protocol"]["n_depths"] = n_depths
    lines = []
    sim = Simulation(Scene.from_config(parse_config(d)), log=lines.append)
    recs = sim.run()
    assert all(r.converged for r in recs)
    return np.array([r.force for r in recs]), lines, sim.indenter.radius


@pytest.mark.parametrize("liquid,n_depths,pre", [("springs", 4, "amg"), ("area", 3, "amg"),
                                                 ("springs", 4, "direct")])
def test_newton_relaxes_a_graded_film_to_the_tight_equilibrium(liquid, n_depths, pre):
    """Newton at relax_ftol 1e-5 gamma a against unit-mass FIRE at 1e-7 (the reference of
    test_frozen_masses, whose frozen-mass FIRE at 1e-5 is within 5.2e-5 / 1.9e-5 of it).
    Measured: within 8.8e-6 (springs) and 3.1e-6 (area), no fallback, the longest probe move
    1.01 probe radii (9.1e-6 and 1.6e-6 before the bending term's sparse Hessian used each
    hinge's own gradient on graded meshes). Tolerance 1e-4: ten times Newton's error, below the frozen-mass run's.
    The same with the direct factorisation as preconditioner (newton_preconditioner =
    "direct"): measured within 7.4e-6.
    The area film's fourth depth is left out for the reason given there (two equilibria at
    1e-7)."""
    ref, _, _ = _forces(liquid, n_depths, relax_ftol=1e-7)
    F, lines, radius = _forces(liquid, n_depths, solver="newton", max_move=4.0,
                               relax_ftol=1e-5, newton_preconditioner=pre)
    assert not [m for m in lines if "falling back" in m], lines
    # the probe's positions at Newton's relaxations ("newton at depth X a"): some moves are
    # longer than the default's half radius, so the longer moves are what is tested
    at = [float(m.split("depth ")[1].split(" a")[0]) for m in lines
          if m.startswith("newton at")]
    assert max(np.diff(at)) > 0.5 * radius, (at, radius)
    rel = np.abs(F / ref - 1.0)
    assert rel.max() <= 1e-4, rel
