"""The wall-time estimate of a run (docs/WALLTIME.md): the cost of one solver iteration measured
on the spot, times a model of the iterations the run will need; revised after every record from
the run's own history.

Quasi-static FIRE: evaluations per depth (one force evaluation per FIRE iteration)

    n(d) = A_m (l_c/a)^alpha T(ftol) (1 + (d / (d_m l_curv))^p_m)   (x F_first at the first depth)
    n_flat = F_flat A_m (l_c/a)^alpha T(ftol)                         (the flat start)
    T(ftol) = ln(F_INIT/ftol) / ln(F_INIT/1e-3)                        (FIRE converges linearly)

``m`` is the film x liquid model combination. The constants are the least-squares fit of
``scripts/walltime_fit.py`` on ln(evaluations) of the 206 converged depths of the 15 regime-IV
study runs (5,016-80,256 particles, l_c/a = 3-12, ftol = 1e-3; ``docs/walltime_fit.json``, rms
0.54 in ln n per depth); F_INIT from the relaxation-tolerance rows of docs/accuracy_cost.csv.
Dynamic protocol: the steps are known exactly.
"""
from __future__ import annotations

import math
import time as _time
from statistics import median

import numpy as np

#: ftol of the fitted runs, and F_INIT (gamma a) of the tolerance factor T(ftol)
FTOL_REF = 1e-3
F_INIT = 0.49962
#: exponent of l_c/a, ln of the first-depth and flat-start factors
ALPHA, LN_FIRST, LN_FLAT = 1.63, 1.153, -1.551
#: (ln A_m, ln d_m, p_m) per (film.model, liquid.model)
MODEL = {("lattice", "springs"): (5.233, -0.362, 2.564),
         ("lattice", "area"): (4.542, -1.198, 2.79),
         ("tension_field", "springs"): (5.325, 0.2183, 4.314),
         ("tension_field", "area"): (5.032, -0.4054, 4.787)}
#: the revision's scale: median (measured / model) over the last this many depths
REVISION_WINDOW = 5


def tolerance_factor(ftol: float) -> float:
    """T(ftol): FIRE's evaluations at ``ftol`` relative to those at FTOL_REF."""
    ftol = min(max(float(ftol), 1e-300), 0.5 * F_INIT)
    return math.log(F_INIT / ftol) / math.log(F_INIT / FTOL_REF)


def fire_evaluations(depth_lcurv, lc_over_a: float, ftol: float, film_model: str = "lattice",
                     liquid_model: str = "springs") -> tuple[float, np.ndarray]:
    """(flat start, per depth of the schedule): the model's FIRE evaluations; depths in
    l_curv, in the order they are run (the first gets the first-depth factor)."""
    lnA, lnd, p = MODEL.get((film_model, liquid_model), MODEL[("lattice", "springs")])
    base = math.exp(lnA) * max(lc_over_a, 1e-3) ** ALPHA * tolerance_factor(ftol)
    d = np.abs(np.asarray(depth_lcurv, dtype=np.float64))
    n = base * (1.0 + (d / math.exp(lnd)) ** p)
    if len(n):
        n[0] *= math.exp(LN_FIRST)
    return base * math.exp(LN_FLAT), n


def time_iteration(sim, budget_s: float = 0.5, batches: int = 5) -> tuple[float, float]:
    """(seconds per force evaluation, seconds per FIRE iteration) measured now: after one
    warm-up call (compilation or cache load excluded), the median of ``batches`` batches, with
    the run's threads and the machine's present load. The iteration is :class:`FIRE`'s own
    loop on a copy of the positions, with a step of 1e-9/omega_max (the copy moves by ~1e-9 a:
    no neighbour-list rebuild, the run's state is untouched)."""
    from ..integrate import FIRE

    system = sim.system
    pos = system.pos.copy()
    f = np.zeros_like(pos)
    force = system.constrained_forces

    h = 1e-9 / max(system.omega_max(), 1e-300)
    fire = FIRE(force, pos, mass=system.mass, dt=h, dt_max=h, dt_min=h, ftol=0.0)

    def per_call(fn, k_min: int = 1) -> float:
        fn(k_min)  # warm-up: compiles or loads the kernels
        t0 = _time.perf_counter()
        fn(k_min)
        one = max(_time.perf_counter() - t0, 1e-7) / k_min
        k = max(k_min, int(budget_s / (2 * batches) / one))
        times = []
        for _ in range(batches):
            t0 = _time.perf_counter()
            fn(k)
            times.append((_time.perf_counter() - t0) / k)
        return median(times)

    def forces(k):
        for _ in range(k):
            force(pos, f)

    # minimize(k): k iterations plus the first evaluation: k >= 10 keeps that below 10 %
    t_iter = per_call(lambda k: fire.minimize(max_iter=k), k_min=10)
    return per_call(forces), t_iter


class Revision:
    """The estimate revised after every record from this session's history: wall time and
    evaluations (or steps) per record."""

    def __init__(self, model_evals: np.ndarray, start: int, steps_left: float | None = None):
        self.model = np.asarray(model_evals, dtype=np.float64)  # per record of the schedule
        self.start = int(start)
        self.steps_left = steps_left  # dynamic: integration steps still to run
        self.n_iter: list[int] = []
        self.wall: list[float] = []
        self.t_last = _time.perf_counter()

    def mark(self) -> None:
        """The clock of the next record starts now (the indentation begins)."""
        self.t_last = _time.perf_counter()

    def log_record(self, log, k_done: int, n_iter: int) -> float:
        """:meth:`record` with the wall time since the last record (or :meth:`mark`); writes
        its line to run.log (``log.file_only``); returns the remaining seconds."""
        now = _time.perf_counter()
        left, line = self.record(k_done, n_iter, now - self.t_last)
        self.t_last = now
        log.file_only(line)
        return left

    def record(self, k_done: int, n_iter: int, wall_s: float) -> tuple[float, str]:
        """After record ``k_done`` (1-based) cost ``n_iter`` evaluations/steps and ``wall_s``:
        (remaining seconds, the run.log line)."""
        from .runfiles import human_seconds

        self.n_iter.append(max(int(n_iter), 0))
        self.wall.append(max(float(wall_s), 0.0))
        w = REVISION_WINDOW
        it_w, wall_w = sum(self.n_iter[-w:]), sum(self.wall[-w:])
        per = wall_w / it_w if it_w > 0 else float("nan")
        n_done = len(self.n_iter)
        if self.steps_left is not None:
            self.steps_left = max(self.steps_left - n_iter, 0.0)
            left = self.steps_left * per
            return left, (f"remaining ~{human_seconds(left)} (from {n_done} records: "
                          f"{self.steps_left:.4g} steps to go, {per * 1e3:.3g} ms/step)")
        done = self.model[self.start:self.start + n_done]
        ratio = np.asarray(self.n_iter, dtype=np.float64) / np.maximum(done, 1.0)
        if self.start == 0 and n_done > 1:  # the first depth (from the flat start, no
            ratio = ratio[1:]                # predictor) is no guide to the others
        scale = float(np.median(ratio[-w:]))
        left = scale * float(self.model[k_done:].sum()) * per
        return left, (f"remaining ~{human_seconds(left)} (from {n_done} depths: median "
                      f"{median(self.n_iter):.4g} evals/depth, {per * 1e3:.3g} ms/eval; "
                      f"{scale:.2g} x the model's evals for the {len(self.model) - k_done} "
                      "depths left)")


__all__ = ["ALPHA", "F_INIT", "FTOL_REF", "LN_FIRST", "LN_FLAT", "MODEL", "REVISION_WINDOW",
           "Revision", "fire_evaluations", "time_iteration", "tolerance_factor"]


def tolerance_f_init(csv_path) -> float:
    """F_INIT (gamma a) of the tolerance factor: FIRE converges linearly, n ~ ln(F_INIT/ftol);
    from the steps at ftol = 1e-3 and 1e-5 (archimedes_tol 1e-4) of docs/accuracy_cost.csv:
    n3/n5 = (x - ln 1e-3)/(x - ln 1e-5), x = ln F_INIT."""
    import csv

    steps = {}
    for row in csv.DictReader(open(csv_path)):
        if row["study"] == "relax_tol":
            ftol, atol = (float(v) for v in row["value"].split(","))
            if atol == 1e-4:
                steps[ftol] = float(row["steps"])
    q = steps[1e-3] / steps[1e-5]
    x = (np.log(1e-3) - q * np.log(1e-5)) / (1.0 - q)
    return float(np.exp(x))
