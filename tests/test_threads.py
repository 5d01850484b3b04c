"""The thread governor: it picks the faster thread count at a bounded cost, and the forces do
not depend on what it picks.

The schedule is tested with a fake clock (cycle costs given per thread count), so these tests
time nothing: they check the policy's arithmetic. The bound asserted is the issue's: never
more than 10 % slower than the better fixed choice over a run."""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm.threads import ThreadGovernor


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def simulate(cost, n_cycles, max_threads=2):
    """Run ``n_cycles`` cycles whose cost is ``cost(k, cycle)`` seconds under ``k`` threads;
    return (total time, governor)."""
    clock = FakeClock()
    applied = []
    gov = ThreadGovernor(max_threads, clock=clock, apply=applied.append)
    for c in range(n_cycles):
        k = gov.before_evaluation()
        clock.t += cost(k, c)
    return clock.t, gov


def best_fixed(cost, n_cycles, max_threads=2):
    return min(sum(cost(k, c) for c in range(n_cycles)) for k in (1, max_threads))


@pytest.mark.parametrize("ratio", [50.0, 3.0, 1.2])
def test_slow_parallel_costs_at_most_10_percent(ratio):
    """2 threads ``ratio`` times slower (a busy neighbour): the governor runs 1 thread and
    the run is within 10 % of an all-serial run."""
    cost = lambda k, c: 0.15e-3 * (ratio if k == 2 else 1.0)  # noqa: E731
    n = 20000
    total, gov = simulate(cost, n)
    assert gov.best == 1
    assert total <= 1.10 * best_fixed(cost, n), (total, best_fixed(cost, n))


def test_fast_parallel_is_kept():
    """2 threads 1.7x faster (an idle machine, a large film): it stays parallel."""
    cost = lambda k, c: 1e-3 / (1.7 if k == 2 else 1.0)  # noqa: E731
    n = 20000
    total, gov = simulate(cost, n)
    assert gov.best == 2
    assert total <= 1.10 * best_fixed(cost, n)


@pytest.mark.parametrize("loaded_first, n, best", [(False, 40000, 1), (True, 60000, 2)],
                         ids=["load starts", "load ends"])
def test_a_change_of_load_mid_run_is_noticed(loaded_first, n, best):
    """A neighbour starts (or stops) at cycle 5000 and slows 2 threads 50x (0.6 ms -> 30 ms
    against 1 ms on 1 thread): the governor ends on the right count and the whole run stays
    within 10 % of the best schedule in hindsight."""
    def loaded(c):
        return (c < 5000) == loaded_first

    def cost(k, c):
        if k == 1:
            return 1e-3
        return 30e-3 if loaded(c) else 0.6e-3
    total, gov = simulate(cost, n)
    hindsight = 5000 * (1e-3 if loaded_first else 0.6e-3) + \
        (n - 5000) * (0.6e-3 if loaded_first else 1e-3)
    assert gov.best == best
    assert total <= 1.10 * hindsight, (total, hindsight)


def test_serial_system_is_not_governed():
    clock = FakeClock()
    applied = []
    gov = ThreadGovernor(1, clock=clock, apply=applied.append)
    for _ in range(100):
        assert gov.before_evaluation() == 1
        clock.t += 1.0
    assert not gov.active and gov.switches == 0


def test_forces_do_not_depend_on_the_thread_count():
    """The system's chunks are fixed; 1 or 2 threads running them give bitwise the same
    forces and energy (so the governor can switch at any evaluation)."""
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread here")
    from engine_fixtures import all_terms, make_system, rough_configuration, small_lattice

    lat = small_lattice()
    pos = rough_configuration(lat)
    sys2 = make_system(lat, all_terms(lat), pos, threads=2)

    class Pick:  # stands in for the governor: the count it would have picked
        def __init__(self, k):
            self.current = k

        def before_evaluation(self):
            return self.current

    out = {}
    for k in (2, 1, 2):
        sys2.governor = Pick(k)
        f = np.zeros_like(pos)
        e = sys2.compute(pos, f)
        assert numba.get_num_threads() == k
        out.setdefault(k, []).append((e, f.copy()))
    (e2, f2), (e2b, f2b) = out[2]
    (e1, f1), = out[1]
    assert e1 == e2 == e2b
    assert np.array_equal(f1, f2) and np.array_equal(f2, f2b)


def test_fire_relaxation_does_not_depend_on_the_governors_picks():
    """A FIRE relaxation whose thread count flips at random between evaluations ends in
    bitwise the same state as one that ran on 2 threads throughout: the governor may switch
    at any evaluation of a run without changing its result."""
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread here")
    from engine_fixtures import all_terms, make_system, rough_configuration, small_lattice

    from mdfilm.integrate import FIRE

    lat = small_lattice()
    pos0 = rough_configuration(lat, z=0.05)
    terms = [t for t in all_terms(lat) if t.name != "contact"]

    class RandomPick:
        def __init__(self, seed):
            self.rng = np.random.default_rng(seed)
            self.current = 2

        def before_evaluation(self):
            self.current = int(self.rng.choice([1, 2]))
            return self.current

    finals = []
    for pick in (None, RandomPick(1), RandomPick(2)):
        system = make_system(lat, terms, pos0, threads=2)
        system.governor = pick
        w = system.omega_max()
        fire = FIRE(system.compute, system.pos, mass=system.mass, dt=0.5 / w, dt_max=1.0 / w,
                    dt_min=1e-3 / w, ftol=1e-6, max_iter=400)
        res = fire.minimize()
        finals.append((res.n_iter, system.pos.copy()))
    assert finals[0][0] == finals[1][0] == finals[2][0]
    assert np.array_equal(finals[0][1], finals[1][1])
    assert np.array_equal(finals[0][1], finals[2][1])
