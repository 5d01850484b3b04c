"""``newton_preconditioner = "direct"``: the Newton solver's preconditioner as a sparse
factorisation of its matrix ``M`` (mdfilm/precondition.py). It is an exact inverse of ``M``
on either backend (CHOLMOD where ``cholespy`` installs, scipy's SuperLU elsewhere), and it is
rebuilt by the pay-back rule, not on a fixed count."""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm import precondition
from mdfilm.config import parse_config
from mdfilm.precondition import StiffPreconditioner
from mdfilm.scene import Scene
from mdfilm.simulation import Simulation

from test_graded import graded_config


def _graded_state():
    """The tiny graded film (tension field, springs) pressed by the probe and relaxed: its
    indenter, sheet and bath all in M, on an irregular mesh."""
    d = graded_config(liquid={"model": "springs"})
    d["protocol"]["n_depths"] = 2
    d["indenter"]["depth"] = 2.0 * d["protocol"]["min_depth"]
    sim = Simulation(Scene.from_config(parse_config(d)), log=lambda m: None)
    sim.run()
    return sim


@pytest.fixture(scope="module")
def state():
    return _graded_state()


@pytest.mark.parametrize("backend", ["cholmod", "superlu"])
def test_direct_preconditioner_inverts_M(state, backend, monkeypatch):
    # apply() solves M y = r: the residual is rounding, ~cond(M) eps. M's condition number
    # here is ~1e7 (the probe's penalty stiffness against the shift), so a relative
    # residual of 1e-8 is rounding and an approximate inverse (one V-cycle: ~1e-1) fails.
    if backend == "cholmod":
        pytest.importorskip("cholespy")
    monkeypatch.setattr(precondition, "direct_backend", lambda: backend)
    x = state.system.pos
    pc = StiffPreconditioner(state.system, kind="direct", shift=1e-2)
    pc.build(x)
    r = np.random.default_rng(3).standard_normal(x.size)
    y = pc.apply(r).reshape(-1)
    assert np.linalg.norm(pc.M @ y - r) <= 1e-8 * np.linalg.norm(r)
    amg = StiffPreconditioner(state.system, kind="amg", shift=1e-2)
    amg.build(x)
    ya = amg.apply(r).reshape(-1)
    # the check can fail: one V-cycle is not an exact inverse
    assert np.linalg.norm(pc.M @ ya - r) > 1e-4 * np.linalg.norm(r)


def test_the_two_backends_give_the_same_solve(state, monkeypatch):
    pytest.importorskip("cholespy")
    x = state.system.pos
    r = np.random.default_rng(4).standard_normal(x.size)
    out = {}
    for backend in ("cholmod", "superlu"):
        monkeypatch.setattr(precondition, "direct_backend", lambda b=backend: b)
        pc = StiffPreconditioner(state.system, kind="direct", shift=1e-2)
        pc.build(x)
        out[backend] = pc.apply(r)
    # both solve the same SPD system to ~cond(M) eps
    scale = np.abs(out["superlu"]).max()
    assert np.abs(out["cholmod"] - out["superlu"]).max() <= 1e-7 * scale


def test_pay_back_rule_rebuilds_after_its_products(state):
    # stale once the caller's products since the build reach pay_back (a count, so a run
    # and its resumed checkpoint rebuild at the same steps), or after rebuild_every trial
    # steps; without pay_back only the step count matters (amg, jacobi)
    pc = StiffPreconditioner(state.system, kind="direct", shift=1e-2, rebuild_every=50,
                             pay_back=200)
    pc.build(state.system.pos)
    assert not pc.stale and pc.n_builds == 1
    pc.spent = 199
    assert not pc.stale
    pc.spent = 200
    assert pc.stale
    pc.build(state.system.pos)
    assert pc.spent == 0 and not pc.stale
    pc.age = 50
    assert pc.stale
    plain = StiffPreconditioner(state.system, kind="jacobi", shift=1e-2, rebuild_every=5)
    plain.build(state.system.pos)
    plain.spent = 10**9
    assert not plain.stale


def test_newton_rebuilds_the_factor_by_its_products(state, monkeypatch):
    # the wiring of the rule: NewtonTR counts its products into the preconditioner, so a
    # budget of one product rebuilds at every step that took one, and a budget no relaxation
    # reaches builds once (the trial-step cap, 50, is above this relaxation's steps)
    from mdfilm import newton

    def relax(budget):
        monkeypatch.setattr(newton, "DIRECT_PAY_BACK", budget)
        x = state.system.pos.copy()
        x[:, 2] += 1e-3 * np.sin(3.0 * x[:, 0])  # off the equilibrium, a few steps away
        nt = newton.NewtonTR(state.system.constrained_forces, state.system, x, ftol=1e-6,
                             preconditioner="direct")
        res = nt.minimize()
        assert res.converged, res.reason
        return res

    once = relax(10**9)
    assert once.n_precond == 1 and 1 < once.n_newton < newton.DIRECT_REBUILD_EVERY
    every = relax(1)
    assert every.n_precond >= every.n_newton, (every.n_precond, every.n_newton)
