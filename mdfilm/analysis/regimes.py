"""Regime analysis of a force curve F(delta): local exponent, regime coefficients, transitions.

Everything works on plain arrays (any consistent units; the run analysis passes SI) so that
synthetic curves can be tested, and degrades gracefully: a regime or a transition the data do
not span is returned with ``value = None`` and a ``reason``, never an exception.

Method
------
*Local exponent* ``p(delta) = d ln F / d ln delta``: least-squares slope of ``ln F`` against
``ln delta`` over the point and its ``half_width`` neighbours on each side (a local linear
regression, which is robust to noise and to uneven spacing), with its standard error.

*Regime windows*: regime I lives below ``delta_*``, II between ``delta_*`` and ``delta_**``,
III between ``delta_**`` and ``delta_***``, IV beyond ``delta_***``, and their scalings are
``F ~ delta^p`` with ``p = 1, 2, 1, 0``. The predicted range is widened by
:data:`BROADEN` on each side (a factor 2: the transitions are broad crossovers and their
prefactors uncertain), and within it the code slides a window of fixed size -- half the points
inside the predicted range (:data:`WINDOW_FRACTION`), at least :data:`MIN_POINTS` -- and keeps
the placement whose local exponents deviate least (rms) from ``p``. A fixed size makes the
search refine *where* the power law holds best instead of stretching the window into the
neighbouring crossovers. ``exponent_ok`` flags a window whose rms deviation is within
:data:`EXPONENT_TOL` (regime II's own logarithm makes its exponent ``2 - 1/(2 ln delta_tilde)``,
about 1.7-1.8 in practice, hence the loose tolerance); beyond :data:`REJECT_TOL` the regime is
reported absent. Without predictions, the curve is split at its largest local exponent: I is
sought before it, III and IV after it, II anywhere, with windows of half a decade.

*Coefficients*: with the exponent fixed at ``p``, the log-space least-squares coefficient is
``C = exp(mean(ln F - p ln delta))``; regime II's is also compared pointwise with
``2.26 sqrt(Y rho g / ln delta_tilde)`` (whose logarithm varies across the window). The
uncertainty combines the fit's (the standard error of that mean) and the spread of ``C`` over
window variations (the window shifted by one point either way, shrunk and grown by one point at
each end, and its two halves) in quadrature.

*Transitions*: ``delta_*`` by fitting the paper's collapse ``F = F_* [x + x^2]/2``,
``x = delta/delta_*``, in log space (``scipy.optimize.least_squares``) to the data below the end
of regime II (covariance from the Jacobian; spread over variations of the fit range), and only
when at least :data:`MIN_SIDE` points lie on each side of the fitted ``delta_*`` (the paper's
caveat); ``delta_**`` where the regime II and III fits cross, ``C_III / C_II``;
``delta_***`` where regime III meets the plateau, ``F_IV / C_III``.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

__all__ = [
    "TARGET_EXPONENT",
    "BROADEN",
    "MIN_POINTS",
    "MIN_SIDE",
    "EXPONENT_TOL",
    "REJECT_TOL",
    "Predictions",
    "RegimeFit",
    "TransitionFit",
    "RegimeAnalysis",
    "local_exponent",
    "choose_window",
    "fit_power",
    "fit_regime",
    "fit_delta_star",
    "crossing",
    "analyze_force_curve",
]

TARGET_EXPONENT = {"I": 1.0, "II": 2.0, "III": 1.0, "IV": 0.0}
UNITS = {"I": "N/m", "II": "N/m^2", "III": "N/m", "IV": "N"}
BROADEN = 2.0
MIN_POINTS = 4
MIN_SIDE = 3
EXPONENT_TOL = 0.25
#: A regime whose best window deviates from its exponent by more than this (rms) is reported
#: as absent: beyond ~0.5 the neighbouring integer law fits as well or better.
REJECT_TOL = 0.65
#: Default window size as a fraction of the points inside the predicted range.
WINDOW_FRACTION = 0.5


def _f(x):
    """float or None (NaN and inf become None) for JSON."""
    if x is None:
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


# ---------------------------------------------------------------------------------------------
# Predictions
# ---------------------------------------------------------------------------------------------

@dataclass
class Predictions:
    """The theory's numbers a force curve is compared with (any field may be None).

    ``coeff_II`` is either a number (N/m^2) or a callable ``coeff_II(delta)`` (the paper's
    coefficient carries ``1/sqrt(ln delta_tilde)``). ``delta_star`` is the band ``(lo, hi)``.
    ``coeff_I_cutoff`` is the lattice/indenter-cut-off form of regime I
    (:func:`mdfilm.theory.coeff_I_cutoff`); ``delta_star_unit`` is ``gamma/sqrt(Y rho g)``, so
    that a measured ``delta_*`` gives the prefactor ``c``.
    """

    delta_star: tuple | None = None
    delta_2star: float | None = None
    delta_3star: float | None = None
    coeff_I: float | None = None
    coeff_I_cutoff: float | None = None
    coeff_II: float | Callable | None = None
    coeff_III: float | None = None
    plateau_IV: float | None = None
    delta_star_unit: float | None = None

    @classmethod
    def from_scales(cls, s, spacing: float | None = None) -> "Predictions":
        """From :class:`mdfilm.theory.Scales` (SI); ``spacing`` enables ``coeff_I_cutoff``."""
        from .. import theory

        cut = theory.coeff_I_cutoff(s, spacing) if spacing else None
        return cls(delta_star=tuple(float(x) for x in s.delta_star),
                   delta_2star=_f(s.delta_2star), delta_3star=_f(s.delta_3star),
                   coeff_I=_f(s.coeff_I), coeff_I_cutoff=_f(cut),
                   coeff_II=lambda d, s=s: theory.coeff_II(d, s),
                   coeff_III=_f(s.coeff_III), plateau_IV=_f(s.plateau_IV),
                   delta_star_unit=s.surface_tension / math.sqrt(s.Y * s.rho_g))

    def range_of(self, regime: str):
        """Predicted (lo, hi) of a regime; None for an open end; None if unknown."""
        ds = self.delta_star
        if regime == "I":
            return (None, ds[0]) if ds else None
        if regime == "II":
            if ds is None and self.delta_2star is None:
                return None
            return (ds[1] if ds else None, self.delta_2star)
        if regime == "III":
            if self.delta_2star is None and self.delta_3star is None:
                return None
            return (self.delta_2star, self.delta_3star)
        if regime == "IV":
            return (self.delta_3star, None) if self.delta_3star else None
        raise KeyError(regime)

    def coefficient(self, regime: str, depth=None):
        """The predicted coefficient (II: the geometric mean of ``coeff_II`` over ``depth``)."""
        if regime == "I":
            return self.coeff_I
        if regime == "II":
            c = self.coeff_II
            if c is None or not callable(c):
                return c
            if depth is None or len(depth) == 0:
                return None
            v = np.asarray(c(np.asarray(depth, float)), float)
            v = v[np.isfinite(v) & (v > 0)]
            return float(np.exp(np.log(v).mean())) if len(v) else None
        if regime == "III":
            return self.coeff_III
        if regime == "IV":
            return self.plateau_IV
        raise KeyError(regime)


# ---------------------------------------------------------------------------------------------
# Local exponent
# ---------------------------------------------------------------------------------------------

def _valid(depth, force):
    d = np.asarray(depth, float)
    F = np.asarray(force, float)
    return d, F, np.isfinite(d) & np.isfinite(F) & (d > 0) & (F > 0)


def local_exponent(depth, force, half_width: int = 2):
    """``d ln F / d ln delta`` by local linear regression over ``2 half_width + 1`` points.

    Returns ``(p, stderr)`` arrays of the input's length (NaN at invalid points, i.e. where
    ``delta <= 0`` or ``F <= 0``, and where fewer than 3 valid points are available).
    """
    d, F, ok = _valid(depth, force)
    n = len(d)
    p = np.full(n, np.nan)
    se = np.full(n, np.nan)
    idx = np.flatnonzero(ok)
    x = np.log(d[idx])
    y = np.log(F[idx])
    m = len(idx)
    for k in range(m):
        lo, hi = max(0, k - half_width), min(m, k + half_width + 1)
        xs, ys = x[lo:hi], y[lo:hi]
        if len(xs) < 3:
            continue
        xm = xs - xs.mean()
        sxx = float((xm * xm).sum())
        if sxx <= 0:
            continue
        b = float((xm * (ys - ys.mean())).sum() / sxx)
        res = ys - ys.mean() - b * xm
        p[idx[k]] = b
        dof = len(xs) - 2
        se[idx[k]] = math.sqrt(float((res * res).sum()) / dof / sxx) if dof > 0 else np.nan
    return p, se


# ---------------------------------------------------------------------------------------------
# Windows and coefficients
# ---------------------------------------------------------------------------------------------

def choose_window(depth, exponent, target: float, lo=None, hi=None, broaden: float = BROADEN,
                  min_points: int = MIN_POINTS, tol: float = EXPONENT_TOL, candidates=None,
                  size: int | None = None, size_fraction: float = WINDOW_FRACTION):
    """The fit window for one regime.

    The predicted range ``[lo, hi]`` (None = open end) is widened by ``broaden`` on each side;
    within it, the contiguous window of ``size`` points whose local exponents have the smallest
    rms deviation from ``target`` is chosen. ``size`` defaults to ``size_fraction`` of the
    points inside the (unwidened) predicted range, and at least ``min_points``: a fixed size,
    so that the search refines *where* the power law holds best rather than stretching the
    window into the neighbouring crossovers.

    Parameters
    ----------
    depth, exponent : arrays
        Depths and local exponents (NaN = unusable point).
    target : float
        The regime's exponent.
    lo, hi : float or None
        Predicted range.
    candidates : bool array, optional
        Further restriction of the usable points.

    Returns
    -------
    (indices, info) or (None, reason)
        ``indices`` of the chosen contiguous window (into ``depth``); ``info`` holds
        ``rms_deviation``, ``exponent_ok`` (deviation <= ``tol``), ``size`` and the searched
        range.
    """
    d = np.asarray(depth, float)
    p = np.asarray(exponent, float)
    use, inside, searched = _search_range(d, p, lo, hi, broaden, candidates)
    idx = np.flatnonzero(use)
    if len(idx) < min_points:
        return None, _too_few_points(d, len(idx), searched, min_points)
    if size is None:
        size = _default_size(d[idx], int(inside.sum()), lo or hi, size_fraction)
    size = max(min_points, int(size))
    size = min(size, len(idx))
    runs = _contiguous_runs(idx)
    best = _best_placement(runs, p, target, size)
    if best is None:
        longest = max(len(r) for r in runs)
        if longest < min_points:
            return None, (f"no contiguous run of {min_points} usable points in the searched "
                          "depth range")
        return choose_window(d, p, target, lo, hi, broaden, min_points, tol, candidates,
                             size=longest)
    w, dev = best
    return w, {"rms_deviation": dev, "exponent_ok": dev <= tol, "searched": searched,
               "size": int(len(w))}


def _search_range(d, p, lo, hi, broaden, candidates):
    """The usable points in the widened range, those in the predicted one, and the widened
    range ``[lo_b, hi_b]`` (None = open end)."""
    use = np.isfinite(d) & np.isfinite(p) & (d > 0)
    if candidates is not None:
        use &= np.asarray(candidates, bool)
    inside = use.copy()
    if lo:
        inside &= d >= lo
    if hi:
        inside &= d <= hi
    lo_b = lo / broaden if lo else None
    hi_b = hi * broaden if hi else None
    if lo_b is not None:
        use &= d >= lo_b
    if hi_b is not None:
        use &= d <= hi_b
    return use, inside, [lo_b, hi_b]


def _too_few_points(d, n_usable: int, searched, min_points: int) -> str:
    lo_b, hi_b = searched
    rng = (f"[{'-' if lo_b is None else f'{lo_b:.3g}'}, "
           f"{'-' if hi_b is None else f'{hi_b:.3g}'}]")
    fin = np.isfinite(d) & (d > 0)
    span = (f"data span [{np.min(d[fin]):.3g}, {np.max(d[fin]):.3g}]" if fin.any()
            else "no valid data")
    return (f"{n_usable} usable point(s) in the searched depth range {rng} ({span}); need at "
            f"least {min_points}")


def _default_size(dd, n_inside: int, has_range, size_fraction: float) -> int:
    """``size_fraction`` of the points inside the predicted range; without a predicted range,
    half a decade's worth of the usable depths ``dd``."""
    if has_range:
        return int(math.ceil(size_fraction * n_inside))
    span = math.log10(dd.max() / dd.min()) if dd.min() > 0 else 0.0
    return int(math.ceil(0.5 * len(dd) / span)) if span > 0 else len(dd)


def _contiguous_runs(idx):
    """``idx`` (sorted indices) cut into runs of consecutive indices."""
    runs, start = [], 0
    for k in range(1, len(idx) + 1):
        if k == len(idx) or idx[k] != idx[k - 1] + 1:
            runs.append(idx[start:k])
            start = k
    return runs


def _best_placement(runs, p, target: float, size: int):
    """(indices, rms deviation) of the ``size``-point window, within one run, whose exponents
    ``p`` deviate least from ``target``; None if no run is that long."""
    best = None
    for run in runs:
        if len(run) < size:
            continue
        c = np.concatenate([[0.0], np.cumsum((p[run] - target) ** 2)])
        dev = np.sqrt((c[size:] - c[:-size]) / size)
        a = int(np.argmin(dev))
        if best is None or dev[a] < best[1]:
            best = (run[a:a + size], float(dev[a]))
    return best


def fit_power(depth, force, exponent: float):
    """``C`` of ``F = C delta^p`` with ``p`` fixed, by least squares in log space.

    Returns ``(C, rel_err)`` with ``rel_err`` the standard error of ``ln C``.
    """
    d, F, ok = _valid(depth, force)
    res = np.log(F[ok]) - exponent * np.log(d[ok])
    n = len(res)
    if n == 0:
        return float("nan"), float("nan")
    c = float(np.exp(res.mean()))
    err = float(res.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")
    return c, err


def _variations(w: np.ndarray, n: int, min_points: int = 3):
    """Index windows around ``w``: shifted by one point either way, shrunk and grown by one at
    each end, and its two halves (within ``[0, n)``, contiguous)."""
    a, b = int(w[0]), int(w[-1]) + 1
    out = []
    for da, db in ((-1, -1), (1, 1), (1, -1), (-1, 1), (1, 0), (0, -1), (-1, 0), (0, 1)):
        aa, bb = a + da, b + db
        if aa < 0 or bb > n or bb - aa < min_points:
            continue
        out.append(np.arange(aa, bb))
    half = (b - a) // 2
    if half >= min_points:
        out.append(np.arange(a, a + half))
        out.append(np.arange(b - half, b))
    return out


@dataclass
class RegimeFit:
    """One regime's coefficient (SI when the inputs are SI). ``value is None`` = not measured."""

    regime: str
    exponent: float
    unit: str
    value: float | None = None
    uncertainty: float | None = None
    fit_uncertainty: float | None = None
    window_spread: float | None = None
    window: list | None = None
    n_points: int = 0
    mean_local_exponent: float | None = None
    exponent_ok: bool | None = None
    prediction: float | None = None
    ratio: float | None = None
    ratio_uncertainty: float | None = None
    reason: str | None = None
    extra: dict = field(default_factory=dict)
    indices: list | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("indices")
        return _clean(d)


def fit_regime(regime: str, depth, force, exponent_local, window_idx, predictions=None):
    """Fit one regime on the given window (indices) and compare with the prediction."""
    d = np.asarray(depth, float)
    F = np.asarray(force, float)
    p = TARGET_EXPONENT[regime]
    fit = RegimeFit(regime=regime, exponent=p, unit=UNITS[regime])
    w = np.asarray(window_idx, int)
    C, err = fit_power(d[w], F[w], p)
    if not np.isfinite(C):
        fit.reason = "no valid (positive) force in the window"
        return fit
    vals = [C]
    for v in _variations(w, len(d)):
        cv, _ = fit_power(d[v], F[v], p)
        if np.isfinite(cv):
            vals.append(cv)
    spread = float(np.std(np.log(vals), ddof=1)) if len(vals) > 1 else 0.0
    rel = math.sqrt((err if np.isfinite(err) else 0.0) ** 2 + spread ** 2)
    fit.value = C
    fit.fit_uncertainty = C * err if np.isfinite(err) else None
    fit.window_spread = C * spread
    fit.uncertainty = C * rel
    fit.window = [float(d[w[0]]), float(d[w[-1]])]
    fit.n_points = int(len(w))
    pl = np.asarray(exponent_local, float)[w]
    fit.mean_local_exponent = _f(np.nanmean(pl)) if np.isfinite(pl).any() else None
    fit.indices = [int(i) for i in w]
    if predictions is not None:
        pred = predictions.coefficient(regime, d[w])
        fit.prediction = _f(pred)
        if regime == "II" and callable(predictions.coeff_II):
            # pointwise against 2.26 sqrt(Y rho g / ln delta_tilde), whose log varies
            cp = np.asarray(predictions.coeff_II(d[w]), float)
            good = np.isfinite(cp) & (cp > 0)
            if good.any():
                r = np.log(F[w][good] / (cp[good] * d[w][good] ** 2))
                fit.ratio = float(np.exp(r.mean()))
                fit.ratio_uncertainty = fit.ratio * rel
        elif fit.prediction:
            fit.ratio = C / fit.prediction
            fit.ratio_uncertainty = fit.ratio * rel
        if regime == "I" and predictions.coeff_I_cutoff:
            fit.extra["prediction_cutoff"] = predictions.coeff_I_cutoff
            fit.extra["ratio_cutoff"] = C / predictions.coeff_I_cutoff
            fit.extra["ratio_cutoff_uncertainty"] = C / predictions.coeff_I_cutoff * rel
    return fit


# ---------------------------------------------------------------------------------------------
# Transitions
# ---------------------------------------------------------------------------------------------

@dataclass
class TransitionFit:
    """One transition depth. ``value is None`` = not measured (see ``reason``)."""

    name: str
    method: str
    value: float | None = None
    uncertainty: float | None = None
    fit_uncertainty: float | None = None
    window_spread: float | None = None
    prediction: float | list | None = None
    ratio: float | None = None
    ratio_uncertainty: float | None = None
    reason: str | None = None
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return _clean(asdict(self))


def _collapse_fit(x, y, guess):
    """Least squares of ln F = ln F_* + ln((x/ds + (x/ds)^2)/2) over (ln F_*, ln ds)."""
    from scipy.optimize import least_squares

    lx = np.log(x)
    ly = np.log(y)

    def resid(q):
        u = np.exp(lx - q[1])
        return q[0] + np.log(0.5 * (u + u * u)) - ly

    def jac(q):
        u = np.exp(lx - q[1])
        J = np.empty((len(x), 2))
        J[:, 0] = 1.0
        J[:, 1] = -(u + 2 * u * u) / (u + u * u)
        return J

    r = least_squares(resid, guess, jac=jac, method="lm")
    n = len(x)
    J = r.jac
    s2 = float((r.fun ** 2).sum()) / max(n - 2, 1)
    try:
        cov = np.linalg.inv(J.T @ J) * s2
    except np.linalg.LinAlgError:
        cov = np.full((2, 2), np.nan)
    return r.x, cov, r.success


def fit_delta_star(depth, force, upper: float | None = None, lower: float | None = None,
                   guess: float | None = None, prediction=None, unit: float | None = None,
                   min_side: int = MIN_SIDE) -> TransitionFit:
    """``delta_*`` (and ``F_*``) from the collapse ``F = F_* [x + x^2]/2`` in log space.

    Parameters
    ----------
    depth, force : arrays
    upper, lower : float, optional
        Fit only ``lower <= delta <= upper`` (the data of regimes I and II).
    guess : float, optional
        Starting ``delta_*`` (default: where the local exponent crosses 1.5).
    prediction : (lo, hi), optional
        The predicted band; the ratio is to its geometric mean.
    unit : float, optional
        ``gamma / sqrt(Y rho g)``: the measured prefactor ``c = delta_* / unit`` is reported.
    """
    out = TransitionFit(name="delta_star", method="collapse F = F_*[x + x^2]/2 (log-space "
                        "least squares)")
    if prediction is not None:
        out.prediction = [float(prediction[0]), float(prediction[1])]
    d, F, ok = _valid(depth, force)
    sel = ok.copy()
    if upper is not None:
        sel &= d <= upper
    if lower is not None:
        sel &= d >= lower
    idx = np.flatnonzero(sel)
    if len(idx) < 2 * min_side:
        out.reason = (f"{len(idx)} point(s) in the fit range; the collapse needs at least "
                      f"{min_side} on each side of delta_*")
        return out
    x, y = d[idx], F[idx]
    g0 = _collapse_start(x, y, guess)
    base = _try_collapse(x, y, g0)
    if base is None:
        out.reason = "the collapse fit did not converge"
        return out
    q, cov = base
    ds, Fs = math.exp(q[1]), math.exp(q[0])
    n_below = int((x < ds).sum())
    n_above = int((x > ds).sum())
    out.extra.update({"F_star": Fs, "n_below": n_below, "n_above": n_above,
                      "fit_range": [float(x[0]), float(x[-1])]})
    if n_below < min_side or n_above < min_side:
        out.reason = (f"fitted delta_* = {ds:.3g} has {n_below} point(s) below and {n_above} "
                      f"above in the fit range; need {min_side} on each side for a reliable "
                      "collapse")
        out.extra["unreliable_value"] = ds
        return out
    spread = _collapse_spread(x, y, g0, q[1], min_side)
    fit_err = math.sqrt(cov[1, 1]) if np.isfinite(cov[1, 1]) and cov[1, 1] >= 0 else 0.0
    rel = math.sqrt(fit_err ** 2 + spread ** 2)
    out.value = ds
    out.fit_uncertainty = ds * fit_err
    out.window_spread = ds * spread
    out.uncertainty = ds * rel
    out.extra["F_star_uncertainty"] = Fs * (math.sqrt(cov[0, 0]) if cov[0, 0] >= 0 else 0.0)
    _compare_delta_star(out, ds, rel, prediction, unit)
    return out


def _collapse_start(x, y, guess):
    """Starting (ln F_*, ln delta_*) of the collapse fit; ``guess`` defaults to where the local
    exponent first reaches 1.5 (else the middle of the range, in log)."""
    if guess is None:
        p, _ = local_exponent(x, y)
        cross = np.flatnonzero(np.isfinite(p) & (p >= 1.5))
        guess = float(x[cross[0]]) if len(cross) else float(np.sqrt(x[0] * x[-1]))
    u = x / guess
    return [float(np.median(np.log(y) - np.log(0.5 * (u + u * u)))), math.log(guess)]


def _try_collapse(x, y, g0):
    """``(q, cov)`` of :func:`_collapse_fit`, or None if it fails or does not converge."""
    try:
        q, cov, success = _collapse_fit(x, y, g0)
    except Exception:  # noqa: BLE001 - a failed fit is a reported reason, not a crash
        return None
    if not success or not np.all(np.isfinite(q)):
        return None
    return q, cov


def _collapse_spread(x, y, g0, ln_ds: float, min_side: int) -> float:
    """Standard deviation of ln delta_* over the fit and its refits on the range trimmed by a
    point or two at either end (those keeping ``2 min_side`` points)."""
    vals = [ln_ds]
    m = len(x)
    for a, b in ((0, m - 1), (0, m - 2), (1, m), (2, m), (1, m - 1)):
        if b - a >= 2 * min_side:
            r = _try_collapse(x[a:b], y[a:b], g0)
            if r is not None:
                vals.append(r[0][1])
    return float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0


def _compare_delta_star(out: TransitionFit, ds: float, rel: float, prediction, unit) -> None:
    """The measured ``delta_*`` against the predicted band and as the prefactor ``c``."""
    if prediction is not None:
        mid = math.sqrt(prediction[0] * prediction[1])
        out.ratio = ds / mid
        out.ratio_uncertainty = out.ratio * rel
        out.extra["prediction_mid"] = mid
        out.extra["within_band"] = bool(prediction[0] <= ds <= prediction[1])
        out.extra["ratio_to_low"] = ds / prediction[0]
        out.extra["ratio_to_high"] = ds / prediction[1]
    if unit:
        out.extra["prefactor_c"] = ds / unit
        out.extra["prefactor_c_uncertainty"] = ds / unit * rel
        out.extra["prefactor_c_predicted"] = [1.25, 1.6]


def crossing(name: str, fa: RegimeFit, fb: RegimeFit, prediction=None) -> TransitionFit:
    """Depth where two power-law fits ``C_a delta^pa`` and ``C_b delta^pb`` cross."""
    t = TransitionFit(name=name, method=f"crossing of the regime {fa.regime} and "
                      f"{fb.regime} fits")
    t.prediction = _f(prediction)
    if fa.value is None or fb.value is None:
        miss = [f.regime for f in (fa, fb) if f.value is None]
        t.reason = "regime " + " and ".join(miss) + " not measured"
        return t
    dp = fa.exponent - fb.exponent
    if dp == 0:
        t.reason = "parallel fits"
        return t
    x = (fb.value / fa.value) ** (1.0 / dp)
    ra = (fa.uncertainty or 0.0) / fa.value
    rb = (fb.uncertainty or 0.0) / fb.value
    rel = math.sqrt(ra * ra + rb * rb) / abs(dp)
    t.value = x
    t.uncertainty = x * rel
    fra = (fa.fit_uncertainty or 0.0) / fa.value
    frb = (fb.fit_uncertainty or 0.0) / fb.value
    t.fit_uncertainty = x * math.sqrt(fra * fra + frb * frb) / abs(dp)
    sa = (fa.window_spread or 0.0) / fa.value
    sb = (fb.window_spread or 0.0) / fb.value
    t.window_spread = x * math.sqrt(sa * sa + sb * sb) / abs(dp)
    t.extra["force_at_crossing"] = fb.value * x ** fb.exponent
    # is the crossing inside the data between the two windows?
    t.extra["between_windows"] = bool(fa.window and fb.window and
                                      fa.window[0] <= x <= fb.window[1])
    if t.prediction:
        t.ratio = x / t.prediction
        t.ratio_uncertainty = t.ratio * rel
    return t


# ---------------------------------------------------------------------------------------------
# The whole curve
# ---------------------------------------------------------------------------------------------

@dataclass
class RegimeAnalysis:
    """Result of :func:`analyze_force_curve`."""

    depth: np.ndarray
    force: np.ndarray
    local_exponent: np.ndarray
    local_exponent_err: np.ndarray
    regimes: dict
    transitions: dict

    def to_dict(self, with_curve: bool = False) -> dict:
        d = {"regimes": {k: v.to_dict() for k, v in self.regimes.items()},
             "transitions": {k: v.to_dict() for k, v in self.transitions.items()}}
        if with_curve:
            d["local_exponent"] = {"depth": [_f(x) for x in self.depth],
                                   "exponent": [_f(x) for x in self.local_exponent],
                                   "stderr": [_f(x) for x in self.local_exponent_err]}
        return d


def analyze_force_curve(depth, force, predictions: Predictions | None = None,
                        half_width: int = 2, min_points: int = MIN_POINTS,
                        tol: float = EXPONENT_TOL, broaden: float = BROADEN,
                        reject_tol: float = REJECT_TOL) -> RegimeAnalysis:
    """Local exponent, the four regime coefficients and the three transitions of a curve.

    ``depth`` and ``force`` are sorted by depth (only the loading branch should be passed);
    non-positive or non-finite points are ignored. Never raises on data that do not span a
    regime: such entries have ``value = None`` and a ``reason``.
    """
    d = np.asarray(depth, float)
    F = np.asarray(force, float)
    order = np.argsort(d, kind="stable")
    d, F = d[order], F[order]
    p, pe = local_exponent(d, F, half_width)
    split = None
    if predictions is None and np.isfinite(p).any():
        split = int(np.nanargmax(p))
    regimes: dict[str, RegimeFit] = {}
    for reg in ("I", "II", "III", "IV"):
        if predictions is not None:
            rng = predictions.range_of(reg)
            if rng is None:
                regimes[reg] = _absent(reg, "no predicted range for this regime")
                continue
            lo, hi = rng
            cand = None
        else:
            lo = hi = None
            cand = _split_candidates(reg, split, len(d))
        w, info = choose_window(d, p, TARGET_EXPONENT[reg], lo, hi, broaden, min_points, tol,
                                cand)
        regimes[reg] = _regime_in_window(reg, d, F, p, w, info, predictions, tol, reject_tol)
    # the same window must not serve two regimes: regime III's window has to lie beyond
    # regime II's and IV's beyond III's, else the later one is rejected
    _order_check(regimes)
    return RegimeAnalysis(depth=d, force=F, local_exponent=p, local_exponent_err=pe,
                          regimes=regimes, transitions=_transitions(d, F, regimes, predictions))


def _absent(regime: str, reason: str) -> RegimeFit:
    """A regime not measured, and why."""
    return RegimeFit(regime=regime, exponent=TARGET_EXPONENT[regime], unit=UNITS[regime],
                     reason=reason)


def _split_candidates(regime: str, split, n: int):
    """Without predictions, the points a regime is sought among: I up to the largest local
    exponent (index ``split``), III and IV from it on, II anywhere; None if there is no split."""
    if split is None:
        return None
    cand = np.zeros(n, bool)
    if regime == "I":
        cand[:split + 1] = True
    elif regime == "II":
        cand[:] = True
    else:
        cand[split:] = True
    return cand


def _regime_in_window(reg: str, d, F, p, w, info, predictions, tol: float,
                      reject_tol: float) -> RegimeFit:
    """The regime's fit on the window :func:`choose_window` chose (``w, info``), or its absence:
    no window, or one whose exponents deviate by more than ``reject_tol``."""
    target = TARGET_EXPONENT[reg]
    if w is None:
        return _absent(reg, f"not spanned by the data: {info}")
    if info["rms_deviation"] > reject_tol:
        fit = _absent(reg, f"not found: the best window [{d[w[0]]:.3g}, {d[w[-1]]:.3g}] has "
                      f"local exponents {np.nanmean(p[w]):.2f} on average, "
                      f"{info['rms_deviation']:.2f} rms from {target:g} (more than "
                      f"{reject_tol:g})")
        fit.extra["best_window"] = [float(d[w[0]]), float(d[w[-1]])]
        return fit
    fit = fit_regime(reg, d, F, p, w, predictions)
    fit.exponent_ok = info["exponent_ok"]
    fit.extra["rms_exponent_deviation"] = info["rms_deviation"]
    fit.extra["searched_range"] = info["searched"]
    if not info["exponent_ok"]:
        fit.extra["warning"] = (f"no window with local exponents within {tol} of "
                                f"{target:g}: the best {info['size']} points deviate by "
                                f"{info['rms_deviation']:.2f} rms")
    return fit


def _transitions(d, F, regimes: dict, pred: Predictions | None) -> dict[str, TransitionFit]:
    """delta_* by the collapse (on the data up to regime II's end), delta_** and delta_*** where
    the neighbouring fits cross."""
    upper = None
    if regimes["II"].value is not None:
        upper = regimes["II"].window[1]
    elif pred is not None and pred.delta_2star:
        upper = 0.5 * pred.delta_2star
    guess = None
    if pred is not None and pred.delta_star:
        guess = math.sqrt(pred.delta_star[0] * pred.delta_star[1])
    return {
        "delta_star": fit_delta_star(
            d, F, upper=upper, guess=guess,
            prediction=pred.delta_star if pred is not None else None,
            unit=pred.delta_star_unit if pred is not None else None),
        "delta_2star": crossing("delta_2star", regimes["II"], regimes["III"],
                                pred.delta_2star if pred is not None else None),
        "delta_3star": crossing("delta_3star", regimes["III"], regimes["IV"],
                                pred.delta_3star if pred is not None else None),
    }


def _order_check(regimes: dict) -> None:
    names = ["I", "II", "III", "IV"]
    for a, b in zip(names[:-1], names[1:]):
        fa, fb = regimes[a], regimes[b]
        if fa.value is None or fb.value is None:
            continue
        if fb.window[1] <= fa.window[0]:
            fb_reason = (f"its best window [{fb.window[0]:.3g}, {fb.window[1]:.3g}] lies "
                         f"below regime {a}'s [{fa.window[0]:.3g}, {fa.window[1]:.3g}]")
            regimes[b] = _absent(b, f"not resolved: {fb_reason}")


def _clean(obj):
    """Recursively turn NaN/inf into None and numpy scalars into Python ones."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _f(obj)
    return obj
