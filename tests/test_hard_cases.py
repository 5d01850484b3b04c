"""Hard cases stay numerically stable (issue 7): each scene runs to completion with finite
energies, no particle escaping, and a force in the physics band where theory holds — or stops
with a clear diagnosis. Guards are tested by runs built to trip them."""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm import theory
from mdfilm.config import ConfigError
from mdfilm.scene import Scene
from mdfilm.simulation import Simulation, StopRun

from hard_scenes import tiny


def run(cfg, on_record=None):
    sim = Simulation(Scene.from_config(cfg))
    sim.run(on_record=on_record)
    return sim


def assert_sane(sim, rising=True):
    recs = sim.records
    assert len(recs) == len(sim.schedule)
    F = np.array([r.force for r in recs])
    assert np.isfinite(F).all()
    assert all(np.isfinite(list(r.energies.values())).all() for r in recs)
    assert np.isfinite(sim.system.pos).all()
    # no particle escapes: everything stays within the box height the depth allows
    z = sim.system.pos[:, 2]
    assert z.min() > -sim.scene.max_depth - 2 * sim.indenter.radius - 1.0
    assert z.max() < sim.scene.max_depth + 1.0
    if rising:
        assert (np.diff(F) > 0).all(), F
    return F


@pytest.mark.slow  # ~15 s (68 s before the secant predictor worked): FIRE needs sqrt(Y/gamma)-many iterations
def test_stiff_film_gamma_over_Y_1e5():
    cfg = tiny(gamma_over_Y=1e-5, depth_over_lcurv=0.6)
    sim = run(cfg)
    F = assert_sane(sim)
    assert all(r.archimedes <= 1e-4 for r in sim.records)
    # Regime III holds from delta_** (0.02 l_c here) to delta_*** (1.37 l_curv): the last point
    # (0.6 l_curv) must sit in a band around 4.58 (gamma R)^(2/3) (rho g)^(1/3) delta. The band
    # is wide (0.6 - 1.3) because the lattice is very coarse (l_c/a = 2.5, R/l_c = 4: the edge
    # and the curvature length span only 10 and 6 spacings) and 0.6 l_curv is already bending
    # towards the plateau (the geometric model gives 0.90 of the linear law there).
    s = cfg.scales
    u = sim.scene.units
    d_last = sim.records[-1].depth * u.length
    ratio = F[-1] * u.force / theory.force_III(d_last, s)
    assert 0.6 < ratio < 1.3, ratio


def test_vanishing_bending_eps_1e8_and_zero():
    for cfg in (tiny(eps=1e-8), tiny(eps=1e-8, physics={"bending": "off"})):
        sim = run(cfg)
        assert_sane(sim)
        assert sim.system.has("bending") == (cfg.physics.bending != "off")


@pytest.mark.parametrize("indenter_over_a", [0.3, 2.0 * 2.5 * 1.5])  # 0.3 a and 1.5 l_c
def test_indenter_smaller_than_spacing_and_wider_than_lc(indenter_over_a):
    cfg = tiny(indenter_over_a=indenter_over_a, depth_over_lcurv=0.8)
    sim = run(cfg)
    assert_sane(sim)
    if indenter_over_a < 1:
        assert any("narrower" in w or "slips" in w for w in cfg.warnings), cfg.warnings


@pytest.mark.parametrize("lc_over_a,R_over_lc", [(2.0, 5.0), (8.0, 1.6)])
def test_coarsest_and_fine_lattices(lc_over_a, R_over_lc):
    # l_c/a = 2 is the coarsest the config accepts; l_c/a = 8 is fine for this film size
    cfg = tiny(lc_over_a=lc_over_a, R_over_lc=R_over_lc, margin_lc=2.0, depth_over_lcurv=0.5)
    sim = run(cfg)
    assert_sane(sim)


@pytest.mark.slow  # ~1e5 damped-dynamics steps
def test_fast_probe_warns_not_quasistatic():
    # 10x the automatic speed: it must not blow up, and the Archimedes residual must say the
    # force is not the equilibrium one
    cfg = tiny(depth_over_lcurv=0.3, protocol={"mode": "dynamic"})
    v_auto = Scene.from_config(cfg).speed()
    cfg = tiny(depth_over_lcurv=0.3, protocol={"mode": "dynamic", "speed": 10 * v_auto})
    sim = run(cfg)
    assert_sane(sim, rising=False)
    assert any("not quasi-static" in w for w in sim.warnings), sim.warnings


def test_time_step_above_the_limit_is_refused_before_running():
    cfg = tiny()
    sim = Simulation(Scene.from_config(cfg))
    bad = tiny(integrator={"dt": 1.01 * sim.dt_limit})
    with pytest.raises(ConfigError) as e:
        Simulation(Scene.from_config(bad))
    assert "integrator.dt" in str(e.value) and "stability limit" in str(e.value)
    assert f"{sim.dt_limit:.4g}" in str(e.value)


def test_broken_run_stops_with_diagnosis_and_keeps_last_good_state():
    # dynamic run at 3x the stability limit, forced through with the override flag
    cfg = tiny(protocol={"mode": "dynamic"})
    limit = Simulation(Scene.from_config(cfg)).dt_limit
    bad = tiny(protocol={"mode": "dynamic"},
               integrator={"dt": 3 * limit, "allow_unstable_dt": True})
    sim = Simulation(Scene.from_config(bad))
    with pytest.raises(StopRun) as e:
        sim.run()
    msg = str(e.value)
    assert "time step" in msg and "dt_safety" in msg, msg
    st = e.value.state
    assert np.isfinite(st["pos"]).all()
    assert e.value.diagnostic is not None


def test_depth_steps_longer_than_the_probe_do_not_pass_it():
    # three depths to l_curv = 4 a on a 2a sphere: the last move (0.2 -> 4 a) is twice the
    # probe's radius. Moved in one go, the sphere landed with the film's tip in its upper half
    # and the penalty pushed the film up over it (force 0.89 -> -0.07: "slipped off or
    # through"); the protocol now splits such moves into steps of half the radius and treats
    # a particle past the probe's centre as penetrated.
    cfg = tiny(lc_over_a=2.5, R_over_lc=4.0, depth_over_lcurv=1.0, indenter_over_a=2.0,
               physics={"gravity": "tilted"}, protocol={"n_depths": 3})
    sim = run(cfg)
    F = assert_sane(sim)
    assert np.diff([r.depth for r in sim.records])[-1] > 1.5 * sim.indenter.radius
    # still on the regime III line (0.729 delta/l_curv x 2 pi R gamma within a factor 1.5)
    s = cfg.scales
    pred = theory.force_III(sim.records[-1].depth * cfg.domain.spacing, s)
    assert 0.67 < F[-1] * sim.scene.units.force / pred < 1.5


def test_no_relaxation_starts_with_the_probe_deep_in_the_film(monkeypatch):
    # Every move of the probe, the unrecorded intermediate ones included, starts from a
    # predicted state with no particle deeper than MAX_PENETRATION max(R, a) inside the
    # sphere. The intermediate moves used not to be checked: the first one from the flat film
    # (no predictor yet) put a 13.4 a sphere 6.7 a deep into a 10^5-particle film and FIRE
    # blew up (a particle moved 19 a in 50 steps; issue #13's scaling run); on the scene here
    # a 2 a sphere started one intermediate relaxation 0.73 a deep (limit 0.4 a).
    from mdfilm import protocols as pr

    seen = []
    orig = pr.QuasiStatic._relax_to

    def relax_to(self, depth, pred, n_before=0, final=False):
        saved = self.sim.indenter.depth
        self.sim.indenter.depth = depth
        seen.append((self._penetration(pred), pr.MAX_PENETRATION
                     * max(self.sim.indenter.radius, 1.0)))
        self.sim.indenter.depth = saved
        return orig(self, depth, pred, n_before, final)

    monkeypatch.setattr(pr.QuasiStatic, "_relax_to", relax_to)
    cfg = tiny(lc_over_a=2.5, R_over_lc=4.0, depth_over_lcurv=1.0, indenter_over_a=2.0,
               protocol={"n_depths": 4, "relax_ftol": 1e-5, "archimedes_tol": 1e-4})
    sim = run(cfg)
    assert_sane(sim)
    assert len(seen) > len(sim.records)  # intermediate moves were made
    assert all(p <= lim for p, lim in seen), seen


def test_a_probe_move_that_never_fits_still_moves_on(monkeypatch):
    # When no move fits (the state at the current depth already penetrates: a film that
    # slipped over the probe), the probe goes on by half the first move, unchecked, as before
    # the check existed (a bounded number of relaxations), and a remainder below 1e-3 a is
    # taken whole; a move that fits is halved only as far as needed.
    from mdfilm import protocols as pr

    sim = Simulation(Scene.from_config(tiny()))
    qs = sim.protocol
    monkeypatch.setattr(qs, "predict", lambda step: sim.system.pos.copy())
    monkeypatch.setattr(qs, "_penetration", lambda pos: float("inf"))
    assert qs._safe_move(3.0, 10.0)[0] == 1.5
    assert qs._safe_move(5e-4, 5e-4)[0] == 5e-4
    limit = pr.MAX_PENETRATION * max(sim.indenter.radius, 1.0)
    # fits once the move is at most the limit: 3 -> 1.5 -> 0.75 -> ... until <= limit
    monkeypatch.setattr(qs, "_penetration", lambda pos: sim.indenter.depth)
    move = qs._safe_move(3.0, 10.0)[0]
    assert move <= limit < 2 * move and sim.indenter.depth == 0.0


@pytest.mark.slow  # ~4 min on one core
def test_huge_slopes_fold_without_interpenetration_and_soften():
    # depth 3 l_curv with tilted gravity and contact, on a film wide enough (R/l_c = 8) for
    # regime III to give way: folds form, the sheet never passes through itself, and the
    # force bends over onto the softening branch without jumps. (At R/l_c = 3.5 the curve
    # never softens: the lattice liquid's shear pull on the retracting edge keeps it rising.)
    # the fold's layers press on each other with ~20 gamma a per particle at 3 l_curv: the
    # default contact strength K_c = 20 gamma a (the sine repulsion's barrier) let them come
    # within 0.20-0.24 a (r_c = a), which the self-penetration guard now stops; K_c = 100 holds
    # them apart
    cfg = tiny(lc_over_a=3.0, R_over_lc=8.0, depth_over_lcurv=3.0, gamma_over_Y=1e-4,
               indenter_over_a=3.0,
               physics={"gravity": "tilted", "contact": "on", "contact_strength": 100.0},
               protocol={"n_depths": 24})
    closest = []

    def on_record(sim, rec):
        nl = sim.system.term("contact").nlist
        nl.build(sim.system.pos)
        p = nl.pairs
        d = sim.system.pos[p[:, 1]] - sim.system.pos[p[:, 0]]
        d[:, :2] -= sim.system.box * np.round(d[:, :2] / sim.system.box)
        closest.append(np.sqrt((d**2).sum(1)).min() if len(p) else np.inf)

    sim = run(cfg, on_record)
    F = assert_sane(sim, rising=False)
    rc = cfg.physics.contact_cutoff
    assert min(closest) >= 0.5 * rc, min(closest)
    d = np.array([r.depth for r in sim.records])
    lcurv = cfg.curvature_length / cfg.domain.spacing
    assert d[-1] >= 2.99 * lcurv
    # no jumps: between consecutive (log-spaced) depths the local exponent d ln F / d ln delta
    # stays within what the regimes allow (0 on the plateau ... 2 in regime II, with margin)
    slope = np.diff(np.log(F)) / np.diff(np.log(d))
    assert (slope > -0.5).all() and (slope < 2.5).all(), slope
    assert (np.diff(F) > 0).all()
    # softening: past l_curv the exponent falls from regime III's 1 (measured 1.1-1.3 at
    # 0.3-1.6 l_curv) towards the plateau's 0 — below 0.8 over the last depth step (measured
    # 0.55; the geometric model gives 0.1 there) and falling over the last three steps; the
    # stiffness F/delta falls too. A curve that kept growing linearly (no softening) or
    # jumped (a fold snapping through) fails here.
    assert slope[-1] < 0.8, slope[-3:]
    assert slope[-1] < slope[-2] < slope[-3], slope[-3:]
    k = F / d
    assert k[-1] < k[-2] < k[-3], k[-3:]


def test_broken_run_through_the_cli_exits_1_and_keeps_the_last_good_state(tmp_path):
    # the same broken run end to end: `mdfilm run` exits 1 with one line saying what to
    # change, and the run directory keeps a checkpoint (last good state) and a diagnostic
    import subprocess
    import sys

    from mdfilm.config import parse_config

    from run_configs import tiny_config, to_toml

    d = tiny_config(protocol={"mode": "dynamic"})
    limit = Simulation(Scene.from_config(parse_config(d))).dt_limit
    d = tiny_config(protocol={"mode": "dynamic"},
                    integrator={"dt": 3 * limit, "allow_unstable_dt": True})
    path = tmp_path / "broken.toml"
    path.write_text(to_toml(d))
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "mdfilm", "run", str(path), "--out", str(out),
                          "--quiet"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 1, res.stderr
    err = [l for l in res.stderr.splitlines() if l.strip() and not l.startswith("warning")]
    assert len(err) == 1 and "dt_safety" in err[0], res.stderr
    assert (out / "checkpoint.h5").exists()
    assert any(p.name.startswith("diagnostic") for p in out.iterdir())


def test_float32_is_refused_with_the_reason_on_the_stiff_case():
    # float32 is not offered (docs/PERFORMANCE.md): asked for on the stiff film, the config
    # stops before anything runs, naming the key and why
    from mdfilm.config import parse_config

    d = tiny(gamma_over_Y=1e-5).to_dict()
    d["run"]["dtype"] = "float32"
    with pytest.raises(ConfigError) as e:
        parse_config(d)
    msg = str(e.value)
    assert "run.dtype" in msg and "float32 is not offered" in msg and "strain" in msg
    assert "\n" not in msg
    d["run"]["dtype"] = "float64"
    assert parse_config(d).run.dtype == "float64"
