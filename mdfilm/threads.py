"""How many threads run the kernels: measured while the run goes, never guessed.

Why (the measurement behind it: docs/PERFORMANCE.md, "History of the code's choices"): every
kernel splits its work into static chunks, one per thread, and waits at the end of each
parallel region for the slowest chunk; when the OS has parked one of our threads behind another
busy process, that wait is a scheduler time slice (milliseconds), paid by every parallel
region of every evaluation. No static rule (problem size, load average at start) predicts that:
the other process may start an hour into the run. So :class:`ThreadGovernor` times the real
work under each thread count and keeps the faster, re-checking the other now and then at a
bounded cost.

Results do not depend on the choice: the work is split into the system's *chunks*, fixed when
the system is built (``System.threads``), and the governor only changes how many threads run
those chunks (``numba.set_num_threads``). One thread running two chunks adds them in the same
order as two threads do, so forces are bitwise the same whatever the governor picks.

What is timed is the *cycle*: from one force evaluation's start to the next one's, i.e. the
evaluation plus the integrator or minimiser work between the two, which runs under the same
thread count. Outliers (a checkpoint written between two evaluations) are handled by medians.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numba

#: Cycles timed per thread count in a measurement window (the median decides)
WINDOW = 5
#: Cycles between two re-checks of the thread count that lost, at the start
FIRST_INTERVAL = 200
#: Ceiling of the re-check interval (cycles)
MAX_INTERVAL = 200000
#: Largest share of the cycles spent re-checking a slower thread count: the interval after a
#: re-check is stretched so that ``WINDOW * slowdown / interval`` stays below it
PROBE_BUDGET = 0.02
#: A re-check is abandoned after its first cycle if that cycle was slower than this many times
#: the current median (a parked thread shows at once)
ABANDON = 2.0


def _median(xs: list[float]) -> float:
    s = sorted(xs)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


@dataclass
class ThreadGovernor:
    """Chooses between 1 thread and ``max_threads`` threads by timing the cycles of each.

    Call :meth:`before_evaluation` at the start of every force evaluation: it records how
    long the previous cycle took under the thread count then in force and sets the count for
    the next cycle. With ``max_threads == 1`` it does nothing.

    Parameters
    ----------
    max_threads : int
        The parallel alternative (the system's chunk count).
    clock : callable
        Seconds, monotonic (tests pass a fake clock).
    apply : callable
        Sets the thread count (default ``numba.set_num_threads``).
    """

    max_threads: int
    clock: object = time.perf_counter
    apply: object = numba.set_num_threads
    current: int = field(init=False)
    best: int = field(init=False)
    interval: int = field(init=False, default=FIRST_INTERVAL)
    medians: dict = field(init=False, default_factory=dict)
    switches: int = field(init=False, default=0)
    cycles: int = field(init=False, default=0)
    _samples: list = field(init=False, default_factory=list)
    _state: str = field(init=False, default="explore")
    _since_check: int = field(init=False, default=0)
    _slow_blocks: int = field(init=False, default=0)
    _probe_cost: float = field(init=False, default=0.0)
    _n_probe: int = field(init=False, default=0)
    _last: float | None = field(init=False, default=None)
    _order: list = field(init=False, default_factory=list)

    def __post_init__(self):
        self.max_threads = max(1, int(self.max_threads))
        # time the serial count first: it is never pathologically slow, so it gives the
        # reference against which a parked parallel count is abandoned after one cycle
        self._order = [1, self.max_threads] if self.max_threads > 1 else [1]
        self.current = self._order[0]
        self.best = self.current
        self._set(self.current)

    @property
    def active(self) -> bool:
        return self.max_threads > 1

    def _set(self, k: int) -> None:
        if k != self.current or self.cycles == 0:
            self.apply(k)
            if k != self.current:
                self.switches += 1
        self.current = k

    def before_evaluation(self) -> int:
        """Account the cycle that just ended and return the thread count for the next one."""
        now = self.clock()
        last, self._last = self._last, now
        if not self.active:
            return 1
        if last is not None:
            self.cycles += 1
            self._account(now - last)
        return self.current

    # -- the schedule -----------------------------------------------------------------
    def _account(self, dt: float) -> None:
        if self._state == "explore":
            self._samples.append(dt)
            self._probe_cost += dt
            ref = self.medians.get(1)
            if len(self._samples) >= WINDOW or (ref is not None and dt > ABANDON * ref):
                self.medians[self.current] = _median(self._samples)
                self._n_probe = len(self._samples)
                self._samples = []
                pending = [k for k in self._order if k not in self.medians]
                if pending:
                    self._probe_cost = 0.0
                    self._set(pending[0])
                else:
                    self._settle()
        elif self._state == "exploit":
            self._samples.append(dt)
            self._since_check += 1
            if len(self._samples) < WINDOW:
                return
            # a block of WINDOW cycles: its median, then the samples start afresh
            recent = _median(self._samples)
            self._samples = []
            # the chosen count got slower than the other was when last timed (a neighbour
            # started): look again now rather than at the end of the interval. (Not against
            # the chosen count's own median: short cycles are too noisy for that, and each
            # false alarm costs cycles of the other count, maybe hundreds of times slower.)
            slow = recent > self.medians.get(self._other(), float("inf"))
            # two slow blocks in a row: one can be a checkpoint or a log write between cycles
            self._slow_blocks = self._slow_blocks + 1 if slow else 0
            if self._slow_blocks >= 2 or self._since_check >= self.interval:
                self._slow_blocks = 0
                self.medians[self.best] = recent
                self._probe_cost = 0.0
                self._state = "check"
                self._set(self._other())
        else:  # check
            self._samples.append(dt)
            self._probe_cost += dt
            ref = self.medians[self.best]
            if dt > ABANDON * ref or len(self._samples) >= WINDOW:
                self.medians[self.current] = _median(self._samples)
                self._n_probe = len(self._samples)
                self._samples = []
                self._settle()

    def _other(self) -> int:
        return 1 if self.best == self.max_threads else self.max_threads

    def _settle(self) -> None:
        """Keep the faster count; stretch the re-check interval by what the last re-check
        cost beyond the winner's own cycles (the real cost, not the other's median: a parked
        thread makes single cycles vary a hundredfold), so that re-checking never takes more
        than :data:`PROBE_BUDGET` of the time."""
        a, b = self.max_threads, 1
        winner = a if self.medians[a] <= self.medians[b] else b
        n_probe = self._n_probe
        extra = max(self._probe_cost - n_probe * self.medians[winner], 0.0)
        slowdown = extra / max(self.medians[winner], 1e-12)  # in winner cycles
        changed = winner != self.best
        self.best = winner
        if changed:
            self.interval = FIRST_INTERVAL
        else:
            self.interval = min(MAX_INTERVAL, max(2 * self.interval,
                                                  int(slowdown / PROBE_BUDGET)))
        self._state = "exploit"
        self._since_check = 0
        self._set(winner)

    def describe(self) -> str:
        """One line for the run log: what was measured and chosen."""
        if not self.active:
            return "1 thread (serial)"
        ms = ", ".join(f"{k} thread{'s' if k > 1 else ''} {v * 1e3:.3g} ms"
                       for k, v in sorted(self.medians.items()))
        return (f"{self.best} of {self.max_threads} threads (median cycle: {ms or 'not yet timed'}; "
                f"{self.switches} switches in {self.cycles} cycles)")
