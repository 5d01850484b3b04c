"""The Newton trust-region quasi-static solver (``[protocol] solver = "newton"``, mdfilm.newton)
and its preconditioner (mdfilm.hessian)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

from mdfilm.cli.main import cli
from mdfilm.config import ConfigError, parse_config
from mdfilm.hessian import stiff_hessian
from mdfilm.scene import Scene
from mdfilm.simulation import Simulation

from run_configs import tiny_config, write_config


def _scene(**protocol):
    # the tiny pipeline scene taken to 1 l_curv (self-contact on from there: regime III-IV)
    # at the production tolerances: relax_ftol = 1e-5 gamma a, archimedes_tol = 1e-4
    d = tiny_config(n_depths=4, depth_over_lcurv=1.0, gamma_over_Y=1e-3,
                    protocol={"relax_ftol": 1e-5, "archimedes_tol": 1e-4, **protocol})
    return Scene.from_config(parse_config(d))


def test_solver_key_is_validated(tmp_path):
    with pytest.raises(ConfigError) as info:
        parse_config(tiny_config(protocol={"solver": "newtons"}))
    msg = str(info.value)
    assert msg.startswith("protocol.solver") and "\n" not in msg and '"newton"' in msg
    assert parse_config(tiny_config()).protocol.solver == "fire"  # the default
    path = write_config(tmp_path / "bad.toml", tiny_config(protocol={"solver": "lbfgs"}))
    r = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "out")])
    assert r.exit_code == 2
    err = r.stderr if hasattr(r, "stderr") else r.output
    assert "protocol.solver" in err and err.strip().count("\n") == 0, err


def test_stiff_hessian_is_the_exact_hessian_of_a_tense_flat_film():
    # At the relaxed flat state every sheet bond is in tension (no clipping) and the hinges
    # are flat: there the analytic blocks of stretch, liquid springs and gravity are exact, so
    # M v must equal the central difference of each term's forces (tolerance 1e-7 of |H v|:
    # the difference quotient's rounding, ~1e-9 absolute, is far below it). The flat-hinge
    # block assumes equilateral triangles; the bath's tension strains them by ~gamma/Y = 1e-3,
    # so bending is held to 1e-2. The probe is lifted clear of the film (touching, the
    # indenter's C1 penalty has no Hessian); nothing is in contact.
    sc = _scene()
    sim = Simulation(sc)
    sim.relax_flat()
    s = sim.system
    sim.indenter.depth = -1.0
    pos = s.pos.copy()
    pos[:, 2] = 0.0  # exactly flat (the relaxation seeded a z imperfection)
    rng = np.random.default_rng(1)
    v = rng.standard_normal(pos.shape)
    h = 1e-5
    tol = {"stretch": 1e-7, "liquid_springs": 1e-7, "tilted_gravity": 1e-7,
           "gravity_linear": 1e-7, "bending": 1e-2, "indenter": 1e-7, "contact": 1e-7}
    for t in s.terms:
        fa, fb = np.zeros_like(pos), np.zeros_like(pos)
        s.compute(pos + h * v, fa, terms=[t])
        s.compute(pos - h * v, fb, terms=[t])
        hv = ((fb - fa) / (2 * h)).reshape(-1)
        one = SimpleNamespace(terms=[t], pos=pos, box=s.box)
        mv = stiff_hessian(one, pos) @ v.reshape(-1)
        scale = max(np.abs(hv).max(), 1e-12)
        assert np.abs(mv - hv).max() <= tol[t.name] * scale, t.name
    # positive semi-definite where the true Hessian is not (compressed bonds: a compressed
    # sheet has negative transverse stiffness, clipped here)
    M2 = stiff_hessian(s, pos * 0.97)
    for _ in range(5):
        w = rng.standard_normal(3 * len(pos))
        assert w @ (M2 @ w) >= 0.0


def _curve(solver):
    logs = []
    sim = Simulation(_scene(solver=solver), log=logs.append)
    recs = sim.run()
    return logs, np.array([r.depth for r in recs]), np.array([r.force for r in recs]), \
        np.array([r.n_iter for r in recs]), recs


def test_newton_force_curve_equals_fire_within_half_a_percent():
    # Both solvers stop at the same criteria (largest force < 1e-5 gamma a and
    # |F - rho g V|/F < 1e-4) from the same predictor, so they find the same equilibria up to
    # what those tolerances allow: on the quickstart the two curves differ by <= 0.12 % (the
    # shallowest depths, where F is ~0.02 gamma a and the residual forces weigh most). 0.5 %
    # is the requirement and leaves room for that tolerance-limited spread.
    _, d_f, F_f, n_f, rec_f = _curve("fire")
    log_n, d_n, F_n, n_n, rec_n = _curve("newton")
    assert np.allclose(d_f, d_n, rtol=0, atol=1e-12)
    assert "e_contact" in rec_n[-1].energies or "contact" in rec_n[-1].energies  # folds
    assert all(r.converged for r in rec_f) and all(r.converged for r in rec_n)
    rel = np.abs(F_n / F_f - 1.0)
    assert rel.max() < 5e-3, rel
    # Newton converged by itself at every depth (no FIRE fallback)
    assert sum("newton at depth" in m for m in log_n) >= len(rec_n)
    assert not any("falling back" in m for m in log_n), [m for m in log_n if "falling" in m]
    # fewer force evaluations (counted honestly: 2 per Hessian-vector product)
    assert n_n.sum() < n_f.sum()


def test_forward_difference_hvp_equals_central_at_half_the_evaluations():
    # H d one-sided from the force at x (1 evaluation) against the central difference (2).
    # Forward's error is O(h |E'''|) ~ h / a = 1e-6 relative for bonds and hinges (their
    # third derivative over the second is ~ 1 / length); 1e-4 of the largest |H d| leaves
    # room for the stiffest hinges and still fails for a wrong sign, scale or base force
    # (errors of order 1). At an indented, relaxed state of the tiny scene.
    from mdfilm.newton import NewtonTR

    sim = Simulation(_scene(solver="newton"), log=lambda m: None)
    sim.run(stop_after=2)
    x = sim.system.pos
    rng = np.random.default_rng(3)
    out = {}
    for fd in ("central", "forward"):
        tr = NewtonTR(sim.forces, sim.system, x, fd=fd)
        tr.force_fn(x, tr.f)
        tr._evals = tr._n_hvp = 0
        d = rng.standard_normal(x.shape)
        sim.system.remove_sheet_and_bath_mean_xy(d)
        rng = np.random.default_rng(3)  # the same directions for both
        out[fd] = (tr._hvp(x, d.reshape(-1)), tr._evals)
    (hc, nc), (hf, nf) = out["central"], out["forward"]
    assert (nc, nf) == (2, 1)
    assert np.abs(hf - hc).max() <= 1e-4 * np.abs(hc).max()


def test_own_vcycle_is_pyamgs_vcycle():
    # StiffPreconditioner(cycle="own") runs pyamg's V-cycle on pyamg's hierarchy without the
    # residual norms pyamg's solve() adds: the same operations in the same order, so equal
    # to rounding (measured: bitwise; 1e-12 relative allows a different summation order).
    from mdfilm.precondition import StiffPreconditioner

    sim = Simulation(_scene(), log=lambda m: None)
    sim.relax_flat()
    for max_coarse in (500, 50):  # two levels and more than two on the tiny scene
        pc = StiffPreconditioner(sim.system, shift=1e-3, max_coarse=max_coarse, cycle="own")
        pc.build(sim.system.pos)
        b = np.random.default_rng(0).standard_normal(3 * sim.system.n)
        ref = pc._ml.aspreconditioner(cycle="V").matvec(b)
        own = pc.apply(b).reshape(-1)
        assert np.abs(own - ref).max() <= 1e-12 * np.abs(ref).max()
        assert len(pc._ml.levels) >= 2
