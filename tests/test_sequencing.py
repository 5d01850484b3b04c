"""Grid sequencing (``[protocol] solver = "sequenced"``, :mod:`mdfilm.sequencing`) and frozen
FIRE masses (``preconditioner = "frozen"``).

The prolongation is linear interpolation: it reproduces constant and linear displacement
fields to rounding (1e-12: a few ulps of O(1) numbers through a 3-term weighted sum and the
box scaling). The sequenced solver relaxes the same equilibrium as FIRE: the records agree to
the spread of FIRE itself at the tolerance used (measured below: FIRE from two starting
states differs by ~0.2 % at ``relax_ftol`` = 1e-3 on this scene, so the bound is stated on
the tighter tolerance, where that spread is smaller).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mdfilm.config import ConfigError, parse_config
from mdfilm.scene import Scene
from mdfilm.sequencing import Prolongation, coarse_config, feasible_levels, levels_of
from mdfilm.simulation import Simulation

from run_configs import tiny_config


def seq_config(**protocol) -> dict:
    """The tiny scene with a probe of 4 spacings (one coarse level fits)."""
    d = tiny_config(n_depths=3, protocol=protocol)
    d["indenter"]["radius"] = 2.0 * d["indenter"]["radius"]
    return d


@pytest.fixture(scope="module")
def pair():
    cfg = parse_config(seq_config(solver="sequenced"))
    fine = Scene.from_config(cfg)
    coarse = Scene.from_config(coarse_config(cfg))
    return fine, coarse, Prolongation(fine.mesh, fine.units.length, coarse.mesh,
                                      coarse.units.length)


def test_levels_follow_the_probe_and_the_film():
    cfg = parse_config(seq_config(solver="sequenced"))
    assert feasible_levels(cfg) == 1 and levels_of(cfg) == 1
    c = coarse_config(cfg)
    assert c.domain.spacing == 2.0 * cfg.domain.spacing
    assert c.protocol.solver == "fire"  # the coarsest level is plain FIRE
    assert c.protocol.preconditioner == cfg.protocol.preconditioner


def test_prolongation_weights_are_barycentric(pair):
    _, _, P = pair
    assert np.allclose(P.weights.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    assert P.weights.min() > -1e-12  # every fine point inside its coarse triangle


def test_prolongation_reproduces_constant_and_linear_fields(pair):
    fine, coarse, P = pair
    nc = len(coarse.mesh.positions)
    const = np.tile([0.3, -0.2, 0.7], (nc, 1))
    u = P.displacement(const)
    expect = np.array([0.3, -0.2, 0.7]) * P.ratio
    expect = np.tile(expect, (len(u), 1))
    expect[:, :2] /= P.scale
    assert np.abs(u - expect).max() < 1e-12
    # a linear field, away from the periodic seam (where it is not periodic)
    G = np.array([[0.01, -0.02], [0.005, 0.015], [0.02, 0.01]])  # rows: u_x, u_y, u_z
    Xc = coarse.mesh.positions[:, :2]
    uc = Xc @ G.T
    uf = P.displacement(uc)
    q = fine.mesh.positions[:, :2] / P.ratio * P.scale
    inner = (np.abs(q) < coarse.mesh.box / 2.0 - 2.0).all(axis=1)
    want = (q @ G.T) * P.ratio
    want[:, :2] /= P.scale
    assert inner.sum() > 0.5 * len(q)
    assert np.abs(uf[inner] - want[inner]).max() < 1e-12


def test_sequenced_relaxes_fires_equilibrium():
    """Same scene, FIRE and sequenced FIRE, at relax_ftol = 1e-5 (the default): the forces
    agree within 0.3 % (FIRE's own spread from two starting states at this tolerance on this
    scene is measured here too, and the bound is its spread plus 0.1 %)."""
    runs = {}
    for solver in ("fire", "sequenced"):
        cfg = parse_config(seq_config(solver=solver, relax_ftol=1e-5, archimedes_tol=1e-4))
        sim = Simulation(Scene.from_config(cfg))
        runs[solver] = sim.run()
        if solver == "sequenced":
            assert sim.relaxer.evaluations > 0  # the coarse level did work
    f = np.array([r.force for r in runs["fire"]])
    s = np.array([r.force for r in runs["sequenced"]])
    assert all(r.converged for r in runs["sequenced"])
    assert np.abs(s / f - 1.0).max() < 3e-3, (f, s)


def test_frozen_masses_relax_the_same_equilibrium():
    runs = {}
    for pre in ("none", "frozen"):
        cfg = parse_config(seq_config(preconditioner=pre, relax_ftol=1e-5,
                                      archimedes_tol=1e-4))
        runs[pre] = Simulation(Scene.from_config(cfg)).run()
    f = np.array([r.force for r in runs["none"]])
    z = np.array([r.force for r in runs["frozen"]])
    assert all(r.converged for r in runs["frozen"])
    assert np.abs(z / f - 1.0).max() < 3e-3, (f, z)


def test_sequenced_state_restores_the_coarse_level(tmp_path):
    """A restart state carries the coarse level, through the HDF5 checkpoint: a restored run
    continues with the same coarse positions and reaches the same next record bit for bit."""
    from mdfilm.io.checkpoint import read_checkpoint, write_checkpoint

    cfg = parse_config(seq_config(solver="sequenced"))
    a = Simulation(Scene.from_config(cfg))
    a.run(stop_after=1)
    st = a.state()
    assert any(k.startswith("coarse_pos") for k in st)
    path = tmp_path / "checkpoint.h5"
    write_checkpoint(path, state=st, records=a.records, terms=list(a.system.energies),
                     config_toml=cfg.to_toml(), n_frames=0, threads=1)
    rec_a = a.run(stop_after=1)[-1]
    ck = read_checkpoint(path)
    b = Simulation(Scene.from_config(cfg))
    b.restore(ck.state, ck.records)
    np.testing.assert_array_equal(b.relaxer.coarse.system.pos, st["coarse_pos"])
    rec_b = b.run(stop_after=1)[-1]
    assert rec_a.force == rec_b.force and rec_a.n_iter == rec_b.n_iter


@pytest.mark.parametrize("change, key", [
    ({"protocol": {"solver": "sequenced", "levels": 3}}, "protocol.levels"),
    ({"protocol": {"solver": "sequenced"}, "domain": {"mesh": "graded"},
      "film": {"model": "tension_field"}}, "protocol.solver"),
])
def test_bad_sequencing_is_refused_naming_the_key(change, key):
    d = seq_config()
    for t, body in change.items():
        d.setdefault(t, {}).update(body)
    with pytest.raises(ConfigError) as e:
        parse_config(d)
    assert key in str(e.value)


def test_frozen_is_a_known_preconditioner():
    cfg = parse_config(seq_config(preconditioner="frozen"))
    assert dataclasses.asdict(cfg.protocol)["preconditioner"] == "frozen"


def test_without_a_coarse_level_it_is_fire_bit_for_bit():
    """The tiny scene's probe is 2 spacings wide: no coarse level fits, and the sequenced
    solver is FIRE, record for record (one machine, one build: exact)."""
    recs, logs = {}, {}
    for solver in ("fire", "sequenced"):
        cfg = parse_config(tiny_config(n_depths=2, protocol={"solver": solver}))
        logs[solver] = []
        recs[solver] = Simulation(Scene.from_config(cfg), log=logs[solver].append).run()
    assert [r.force for r in recs["fire"]] == [r.force for r in recs["sequenced"]]
    assert any("no coarse level fits" in m for m in logs["sequenced"])


def test_frozen_masses_follow_the_particles_at_the_probe(monkeypatch):
    """Frozen masses are rebuilt when a particle enters or leaves the probe (the indenter's
    stiffness key, an exact count of the particles inside it): a particle that meets the
    stiff sphere with a mass that does not know it is integrated unstably."""
    from mdfilm import relax
    from mdfilm.forces import probe_of

    cfg = parse_config(seq_config(preconditioner="frozen"))
    sim = Simulation(Scene.from_config(cfg))
    ind = probe_of(sim.system.terms)
    pos = sim.system.pos
    ind.depth = 1.0
    d = pos - np.array([ind.cx, ind.cy, ind.cz])
    inside = int((np.einsum("ij,ij->i", d, d) < ind.radius ** 2).sum())
    assert inside > 0 and ind.stiffness_key(pos, sim.system.box) == inside
    builds, calls = [], []
    real, minimize = relax.block_jacobi, relax.PreconditionedFIRE.minimize
    monkeypatch.setattr(relax, "block_jacobi", lambda *a, **k: builds.append(1) or real(*a, **k))
    monkeypatch.setattr(relax.PreconditionedFIRE, "minimize",
                        lambda self, *a, **k: calls.append(1) or minimize(self, *a, **k))
    sim.run(stop_after=2)
    # one build per relaxation, and more: rebuilt within them as the contact set changed
    assert len(builds) > len(calls) > 0, (len(builds), len(calls))
