"""``[protocol] max_move``: the longest single probe move of the quasi-static protocol, in
probe radii (default 0.5, :data:`mdfilm.protocols.MAX_MOVE`). A longer depth step is split
into unrecorded intermediate relaxations, each at most ``max_move`` probe radii."""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm.config import ConfigError, parse_config
from mdfilm.protocols import MAX_MOVE, QuasiStatic
from mdfilm.scene import Scene
from mdfilm.simulation import Simulation

from run_configs import small_config


def _moves(monkeypatch, max_move=None):
    """The probe moves of the tiny scene's quasi-static run (reduced lengths), and the
    recorded depths' targets."""
    proto = {} if max_move is None else {"max_move": max_move}
    cfg = parse_config(small_config(n_depths=3, protocol=proto))
    sim = Simulation(Scene.from_config(cfg))
    moves = []
    real = QuasiStatic._relax_to

    def spy(self, depth, pred, n_before=0, final=False):
        moves.append(depth - self.sim.indenter.depth)
        return real(self, depth, pred, n_before, final)

    with monkeypatch.context() as m:
        m.setattr(QuasiStatic, "_relax_to", spy)
        recs = sim.run()
    return moves, recs, sim.indenter.radius


def test_the_default_is_the_protocol_constant():
    cfg = parse_config(small_config())
    assert cfg.protocol.max_move == MAX_MOVE == 0.5
    # a config that does not write the key keeps the identity it had before the key existed
    assert "max_move" not in cfg.identity()["protocol"]
    other = parse_config(small_config(protocol={"max_move": 2.0}))
    assert other.identity()["protocol"]["max_move"] == 2.0


@pytest.mark.parametrize("bad", [0.0, -1.0, "far"])
def test_a_bad_max_move_names_the_key(bad):
    with pytest.raises(ConfigError, match=r"protocol\.max_move"):
        parse_config(small_config(protocol={"max_move": bad}))


def test_no_move_is_longer_than_max_move_radii_and_a_longer_limit_takes_fewer(monkeypatch):
    short, rec_s, r = _moves(monkeypatch)
    long_, rec_l, _ = _moves(monkeypatch, max_move=4.0)
    # every move within its bound (the first may be halved further for penetration)
    assert max(abs(m) for m in short) <= 0.5 * r * (1 + 1e-12)
    assert max(abs(m) for m in long_) <= 4.0 * r * (1 + 1e-12)
    # the tiny scene's last step (1.4 -> 4.3 a, probe radius 2 a) is longer than the
    # default's bound: it is split, and less with 4 radii (measured: 10 moves against 7; the
    # rest of the splitting is the penetration check's halving, the same for both)
    assert len(short) > len(long_)
    assert max(abs(m) for m in long_) > 0.5 * r


def test_a_sphere_that_went_through_the_film_is_refused():
    # a flat patch of film at z = 0 and a sphere of radius 0.2 whose bottom is 0.5 below it:
    # no particle is inside the sphere, but those right above it show it went through
    from mdfilm.protocols import penetration
    from mdfilm.forces.indenter import Indenter

    xy = np.stack(np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41)), -1)
    pos = np.column_stack([xy.reshape(-1, 2), np.zeros(41 * 41)])
    ind = Indenter(0.2, 1e3, depth=0.5)
    assert (np.linalg.norm(pos - [ind.cx, ind.cy, ind.cz], axis=1) >= ind.radius).all()
    assert penetration(ind, pos) == np.inf
    ind.depth = 0.05  # the film 0.05 inside the sphere's bottom: a finite penetration
    assert 0.04 < penetration(ind, pos) <= 0.05
    ind.depth = 0.15  # centre 0.05 above the film: the deepest particle 0.15 inside
    assert penetration(ind, pos) == pytest.approx(0.15)
    ind.depth = 0.25  # centre below the film: particles inside, above the centre (the old rule)
    assert penetration(ind, pos) == np.inf


def test_a_film_wrapped_round_the_sphere_and_rising_beside_it_is_not_refused():
    # a sheath: the film hugs the lower half of the sphere and rises vertically at its
    # equator (just outside it), above the centre but not over the sphere
    from mdfilm.protocols import penetration
    from mdfilm.forces.indenter import Indenter

    ind = Indenter(0.2, 1e3, depth=1.0)
    c = np.array([ind.cx, ind.cy, ind.cz])
    th = np.linspace(0, 2 * np.pi, 36, endpoint=False)
    ring = np.column_stack([np.cos(th), np.sin(th)])
    shell = [c + 1.001 * ind.radius * np.array([np.sin(p) * x, np.sin(p) * y, -np.cos(p)])
             for p in np.linspace(0, np.pi / 2, 10) for x, y in ring]
    wall = [c + [1.001 * ind.radius * x, 1.001 * ind.radius * y, z]
            for z in np.linspace(0.01, 0.5, 10) for x, y in ring]
    pos = np.array(shell + wall)
    assert np.isfinite(penetration(ind, pos))
    # one particle over the sphere (half its radius off the axis) above it: went through
    over = np.vstack([pos, c + [0.5 * ind.radius, 0.0, 1.5 * ind.radius]])
    assert penetration(ind, over) == np.inf
