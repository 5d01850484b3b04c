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
    return _curve_with(solver=solver)


def _curve_with(**protocol):
    logs = []
    sim = Simulation(_scene(**protocol), log=logs.append)
    recs = sim.run()
    return logs, np.array([r.depth for r in recs]), np.array([r.force for r in recs]), \
        np.array([r.n_iter for r in recs]), recs


@pytest.fixture(scope="module")
def curves():
    """Both solvers' force curves on the tiny scene (computed once for the tests below)."""
    return _curve("fire"), _curve("newton")


def _folded(rec) -> bool:
    return rec.energies.get("contact", 0.0) > 0.0 or rec.energies.get("e_contact", 0.0) > 0.0


def test_newton_force_curve_equals_fire_within_half_a_percent(curves):
    # Both solvers stop at the same criteria (largest force < 1e-5 gamma a and
    # |F - rho g V|/F < 1e-4) from the same predictor, so up to the folding onset they find
    # the same equilibria up to what those tolerances allow: on this scene <= 0.03 %, on the
    # quickstart <= 0.12 % (the shallowest depths, where F is ~0.02 gamma a and the residual
    # forces weigh most). 0.5 % is the requirement and leaves room for that spread.
    # The folded depth is the next test's.
    (_, d_f, F_f, n_f, rec_f), (log_n, d_n, F_n, n_n, rec_n) = curves
    assert np.allclose(d_f, d_n, rtol=0, atol=1e-12)
    assert all(r.converged for r in rec_f) and all(r.converged for r in rec_n)
    flat = np.array([not (_folded(a) or _folded(b)) for a, b in zip(rec_f, rec_n)])
    assert flat.sum() >= 3
    rel = np.abs(F_n / F_f - 1.0)
    assert rel[flat].max() < 5e-3, rel
    # Newton converged by itself at every depth (no FIRE fallback)
    assert sum("newton at depth" in m for m in log_n) >= len(rec_n)
    assert not any("falling back" in m for m in log_n), [m for m in log_n if "falling" in m]
    # fewer force evaluations (counted honestly: 1 per forward-difference product)
    assert n_n.sum() < n_f.sum()


@pytest.mark.xfail(strict=True, reason=(
    "issue #13 must-show 1, not met: at the last depth (1 l_curv, self-contact on) Newton "
    "settles in another metastable state, with two layers in contact where FIRE's has none: "
    "0.96 % above FIRE's force and 0.17 gamma a^2 above its energy (measured; 0.28 % before "
    "the protocol checked its intermediate moves for penetration: the agreement depended on "
    "the path)"))
def test_newton_finds_fires_fold_state(curves):
    # strict: the day Newton finds FIRE's fold state here, this xpass fails and says so
    (_, _, F_f, _, rec_f), (_, _, F_n, _, rec_n) = curves
    assert _folded(rec_f[-1]) or _folded(rec_n[-1])  # the last depth is the folded one
    assert abs(F_n[-1] / F_f[-1] - 1.0) < 5e-3


def test_jacobi_newton_equals_fire_before_folding():
    # newton_preconditioner = "jacobi" (the stiff Hessian's 3x3 diagonal blocks instead of an
    # AMG V-cycle): the same criteria, so the same equilibria up to the tolerances at the
    # unfolded depths (0.5 %, the bound, as for the AMG-preconditioned solver above)
    _, _, F_f, _, rec_f = _curve("fire")
    log_j, _, F_j, _, rec_j = _curve_with(newton_preconditioner="jacobi", solver="newton")
    assert all(r.converged for r in rec_j)
    assert not any("falling back" in m for m in log_j)
    flat = np.array([not (_folded(a) or _folded(b)) for a, b in zip(rec_f, rec_j)])
    assert flat.sum() >= 3
    assert np.abs(F_j / F_f - 1.0)[flat].max() < 5e-3


def test_jacobi_preconditioner_inverts_its_blocks():
    # apply() is the exact inverse of the block-diagonal M that mnorm2() uses (so the
    # trust-region norm and the preconditioner agree), and M is symmetric positive definite
    from mdfilm.precondition import StiffPreconditioner

    sim = Simulation(_scene(), log=lambda m: None)
    sim.relax_flat()
    pc = StiffPreconditioner(sim.system, kind="jacobi", shift=1e-2)
    pc.build(sim.system.pos)
    rng = np.random.default_rng(5)
    a, b = rng.standard_normal((2, 3 * sim.system.n))
    assert pc.mnorm2(a, a) > 0.0
    assert np.isclose(pc.mnorm2(a, b), pc.mnorm2(b, a), rtol=1e-12)
    # M a, column by column through mnorm2 would be slow: use the blocks' own product
    from mdfilm.precondition import _sym_apply
    Ma = _sym_apply(pc._blocks, a.reshape(-1, 3)).reshape(-1)
    assert np.allclose(pc.apply(Ma).reshape(-1), a, rtol=0, atol=1e-9 * np.abs(a).max())


def test_preconditioner_builds_are_reproducible():
    # pyamg's spectral-radius estimates start from np.random.rand; the build seeds NumPy's
    # global stream and restores it, so two builds on the same matrix give the same V-cycle
    # bit for bit (unseeded they differed by ~5e-5 and Newton's runs were not reproducible)
    # and the caller's random stream is not disturbed.
    from mdfilm.precondition import StiffPreconditioner

    sim = Simulation(_scene(), log=lambda m: None)
    sim.relax_flat()
    x = sim.system.pos.copy()
    x[:, 2] += 0.01 * np.sin(x[:, 0])
    b = np.random.default_rng(0).standard_normal(3 * sim.system.n)
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    outs = []
    for _ in range(2):
        pc = StiffPreconditioner(sim.system, shift=1e-2)
        pc.build(x)
        outs.append(pc.apply(b))
    assert np.array_equal(np.random.get_state()[1], before)
    assert np.array_equal(outs[0], outs[1])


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
