"""FIRE's frozen block-Jacobi masses on the continuum sheet (issue 24, item 4).

The masses are built once per relaxation from the terms' :meth:`mass_blocks`. The tension
field's relaxed Hessian is zero on a slack triangle and has no out-of-plane part on an
unstressed flat one, but either gains ~Y (in-plane) or ~gamma (out-of-plane, from the bath's
pull) within a few steps; masses that do not know it let FIRE overshoot. So the sheet's
masses are those of the taut sheet under an isotropic tension gamma. The tests: that this is
what the blocks are, to round-off; and that FIRE with frozen masses relaxes graded scenes to
the same forces as unit-mass FIRE.
"""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm.config import parse_config
from mdfilm.forces import TensionField
from mdfilm.forces.tension_field import reference_stiffness
from mdfilm.lattice import build_lattice
from mdfilm.mesh import Mesh
from mdfilm.scene import Scene
from mdfilm.simulation import Simulation

from test_graded import graded_config


def _irregular_sheet(nx=10, jitter=0.2, seed=7):
    lat = build_lattice(nx, None, film_radius=1e9)
    ref = lat.positions.copy()
    ref[:, :2] += np.random.default_rng(seed).uniform(-jitter, jitter, size=(lat.n, 2))
    return Mesh.from_triangles(ref, lat.box, lat.triangles, np.ones(lat.n, bool))


def _expected_taut_blocks(term, n, stretch):
    """Per vertex, summed over its triangles: ``stretch^2`` x the reference element's
    in-plane stiffness block (F = stretch I) and ``A0 |grad N_v|^2 gamma`` on x, y, z (the
    geometric stiffness of the isotropic tension gamma; the slack sheet has no stress)."""
    H = np.zeros((n, 3, 3))
    Y = term.youngs_2d
    for t, tri in enumerate(term.triangles):
        K = reference_stiffness(Y, term.dinv[t], term.area0[t])  # (6, 6), dofs 2 v + c
        D = term.dinv[t].reshape(2, 2)
        gN = np.vstack([-(D[0] + D[1]), D[0], D[1]])
        for v, i in enumerate(tri):
            H[i, :2, :2] += stretch ** 2 * K[2 * v:2 * v + 2, 2 * v:2 * v + 2]
            H[i] += term.area0[t] * (gN[v] @ gN[v]) * np.eye(3)
    return H


def test_a_slack_sheet_gets_the_masses_of_the_taut_sheet_under_tension_gamma():
    mesh = _irregular_sheet()
    term = TensionField.from_lattice(mesh, 40.0)
    s = 0.99  # 1 % biaxial compression: every triangle slack
    pos, box = mesh.positions * s, mesh.box * s
    Hrel = np.zeros((mesh.n, 3, 3))
    term.hessian_blocks(pos, box, Hrel)
    assert np.abs(Hrel).max() == 0.0, "a slack triangle has no stiffness"
    Hm = np.zeros((mesh.n, 3, 3))
    term.mass_blocks(pos, box, Hm)
    want = _expected_taut_blocks(term, mesh.n, s)
    # assembled sums of O(10) products: round-off 1e-12 of the largest entry
    assert np.abs(Hm - want).max() <= 1e-12 * np.abs(want).max()


def test_a_taut_sheet_masses_are_its_hessian_plus_the_tension_gamma():
    mesh = _irregular_sheet()
    term = TensionField.from_lattice(mesh, 40.0)
    s = 1.01  # taut: the masses' material part is the Hessian's
    pos, box = mesh.positions * s, mesh.box * s
    Hrel, Hm = np.zeros((mesh.n, 3, 3)), np.zeros((mesh.n, 3, 3))
    term.hessian_blocks(pos, box, Hrel)
    term.mass_blocks(pos, box, Hm)
    geo = np.zeros((mesh.n, 3, 3))
    for t, tri in enumerate(term.triangles):
        D = term.dinv[t].reshape(2, 2)
        gN = np.vstack([-(D[0] + D[1]), D[0], D[1]])
        for v, i in enumerate(tri):
            geo[i] += term.area0[t] * (gN[v] @ gN[v]) * np.eye(3)
    assert np.abs(Hm - Hrel - geo).max() <= 1e-12 * np.abs(Hrel).max()


@pytest.mark.parametrize("liquid,n_depths", [("springs", 4), ("area", 3)])
def test_frozen_masses_relax_a_graded_film_to_the_tight_equilibrium(liquid, n_depths):
    """FIRE with frozen masses at relax_ftol 1e-5 gamma a against unit-mass FIRE at 1e-7 (the
    reference: at 1e-7 the two agree to 5e-6). Measured: frozen at 1e-5 within 5.2e-5
    (springs) and 1.9e-5 (area) of the reference, unit-mass FIRE at 1e-5 within 5.3e-4 (it
    stops less converged); the tolerance 5e-4 is ten times the frozen run's error. The area
    film's fourth depth (0.6 l_curv) is left out: there the two reach different equilibria
    at 1e-7 (forces 15.8357 and 15.7627, total energies 378.19941 and 378.19604 gamma a^2,
    the frozen one higher), a multistability, not a tolerance. Without the taut masses FIRE
    with frozen masses blows up here (it then falls back to unit masses, which this test
    refuses)."""
    runs = {}
    for prec, tol in (("none", 1e-7), ("frozen", 1e-5)):
        d = graded_config(liquid={"model": liquid},
                          protocol={"preconditioner": prec, "relax_ftol": tol})
        # the same geometric depths as graded_config's four, the last n_depths - 4 left out
        d["indenter"]["depth"] = d["protocol"]["min_depth"] * 5.0 ** ((n_depths - 1) / 3.0)
        d["protocol"]["n_depths"] = n_depths
        lines = []
        recs = Simulation(Scene.from_config(parse_config(d)), log=lines.append).run()
        assert all(r.converged for r in recs)
        # the taut masses relax this film without the unit-mass fallback
        assert not [m for m in lines if m.startswith("fire fallback")], lines
        runs[prec] = np.array([r.force for r in recs])
    assert np.all(np.isfinite(runs["frozen"]))
    rel = np.abs(runs["frozen"] / runs["none"] - 1.0)
    assert rel.max() <= 5e-4, rel


def test_a_move_where_frozen_masses_blow_up_is_relaxed_again_with_unit_masses(monkeypatch):
    """Masses that do not know a stiffness appearing later in the relaxation (here: the
    tension field's relaxed blocks, which blew up at the first depths above) make FIRE
    diverge; the move is then relaxed again from its start with unit masses, logged, and the
    run goes on to the tight equilibrium (unit-mass FIRE at 1e-7, as above) within the same
    5e-4 (measured 2.0e-5: here the flat start fell back and the depths did not)."""
    from mdfilm.forces.base import Term

    d = graded_config(protocol={"relax_ftol": 1e-7})
    ref = np.array([r.force for r in Simulation(Scene.from_config(parse_config(d))).run()])
    monkeypatch.setattr(TensionField, "mass_blocks", Term.mass_blocks)
    d["protocol"].update({"preconditioner": "frozen", "relax_ftol": 1e-5})
    lines = []
    sim = Simulation(Scene.from_config(parse_config(d)), log=lines.append)
    recs = sim.run()
    fallbacks = [m for m in lines if m.startswith("fire fallback")]
    assert fallbacks, "the relaxed blocks as masses were expected to blow up"
    F = np.array([r.force for r in recs])
    assert np.all(np.isfinite(F)) and all(r.converged for r in recs)
    assert np.abs(F / ref - 1.0).max() <= 5e-4, (F / ref - 1.0, fallbacks)
