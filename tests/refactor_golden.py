"""Characterisation cases for the functions split up for issue #15 (regime analysis, the
geometric-model solver, sweep loading and running, the force figure, the theory table).

:func:`compute` runs every case on fixed inputs and returns its outputs as JSON-able data:
floats as floats (JSON keeps a float's repr, which round-trips; NaN and infinities as the
strings "nan", "inf"), numeric arrays of up to ``SMALL`` values as lists, longer ones as their
shape, dtype and values -- every value up to ``FULL`` (64); beyond, ``N_SAMPLE`` (64) values at
fixed, evenly spaced indices plus the count of finite values and their sum, sum of magnitudes,
min and max (the longest arrays here have 1,593 values: the file stays ~0.7 MB), paths with the
temporary directory replaced by ``<tmp>``, exceptions as their type and one-line message.
No float data is hashed (only inputs are: configs, the fake's traceback text).
``tests/data/refactor_golden.json`` holds the outputs; ``tests/test_refactor_golden.py``
compares the current code's outputs with it, case by case, with :func:`compare_case`.

What "the same outputs" means: the same *behaviour*, on any machine. Bit-for-bit equality holds
on one machine and one build only: numba compiles for the host processor, NumPy picks its
exp/log/sin/power kernels per processor (AVX-512, AVX2, baseline: a few ulps apart), OpenBLAS
its kernels (other summation orders), and IEEE 754 does not require transcendental functions to
be correctly rounded. (The bitwise guarantees that are about the code -- a resumed run, 1 vs 2
threads, numba's cache -- compare runs on one machine, and their tests stay bitwise.) So
:func:`compare` checks

* integers, booleans, None, dict keys, list lengths, array shapes, dtypes and sampled indices,
  and the words of every string: exactly;
* floats: ``|a - b| <= rtol max(|a|, |b|) + floor`` with ``rtol`` and ``floor`` per quantity
  (:data:`RULES`, first match; the constants below say how each is derived): ``RTOL`` = 1e-12 by
  default (a few ulps of input noise times the analysis' condition, <= 1000); local exponents
  with an absolute floor (``ATOL_EXPONENT``: they are O(1) and ~0 in regime IV); spreads and
  uncertainties with the floor ``RTOL`` x the value they belong to (they are differences); the
  geometric model's outputs at ``RTOL_SOLVER`` = 1e-10 (an adaptive ODE solver and Newton);
  the delta_* collapse fit's at ``RTOL_LM`` = 1e-6 (MINPACK's stopping tolerance); figure
  coordinates on a linear axis with the floor ``RTOL`` x the axis' extent; every floor at least
  ``TINY`` (1e-300: zero's sign, denormals); sums of sampled arrays within the sum of their
  elements' tolerances;
* numbers inside strings (messages, tables, CSV text): full-precision ones (>= 15 significant
  digits) like floats; ones printed to 3-14 digits to one unit in their last printed digit (a
  value within rounding noise of a rounding boundary prints either way); integers and 1-2 digit
  numbers exactly;
* what is decided by rounding, not by the code, only as far as its structure: the regime
  windows of an exact power law (``NOISE``) and the step points of the adaptive ODE solver
  (``GRID``: only the range they cover; the profile itself is compared at fixed radii);
* a case that sits on a knife edge of the code (:data:`KNIFE_EDGES`) against its records on
  both sides of it.

The tolerances were checked (not tuned) against the old bitwise file recorded on another
processor (largest difference 0.003 of its tolerance), against OpenBLAS/NumPy/numba variants
(OPENBLAS_CORETYPE, NPY_DISABLE_CPU_FEATURES, NUMBA_CPU_NAME=generic: <= 7e-6 of it) and
against emulated libms (every NumPy/math transcendental result moved by +-2 ulps, 10 seeds:
<= 0.11 of it; +-4 and +-8 ulps: <= 0.32). A change of 1e-9 relative in a value compared at
``RTOL`` or ``RTOL_SOLVER`` fails (tests/test_refactor_golden.py).

Regenerate (only when a behaviour change is intended, and say so in the commit), from a
checkout whose ``mdfilm`` is the reference::

    python tests/refactor_golden.py tests/data/refactor_golden.json

Everything here is deterministic: no random numbers (the "noise" is a fixed sine), no clocks
(the sweep's scene task is replaced by a fake that returns fixed times), no core count (patched).
"""
from __future__ import annotations

import dataclasses
import fnmatch
import hashlib
import json
import math
import os
import re
import shutil
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np

import test_sweep

ROOT = Path(__file__).resolve().parents[1]
SMALL = 8  # arrays up to this size are stored as plain lists
FULL = 64  # numeric arrays up to this size are stored value by value
N_SAMPLE = 64  # longer ones: this many values at fixed, evenly spaced indices, and summaries


# ---------------------------------------------------------------------------------------------
# Serialisation
# ---------------------------------------------------------------------------------------------

def _float(v: float):
    v = float(v)
    return v if math.isfinite(v) else repr(v)  # "nan", "inf", "-inf": strict JSON


def _array(a: np.ndarray) -> dict:
    """A numeric array longer than ``SMALL``: shape, dtype and its values (all of them up to
    ``FULL``; beyond, ``N_SAMPLE`` of them at fixed indices, plus the count of finite values
    and their sum, sum of magnitudes, min and max). Flattened in C order."""
    a = np.asarray(a)
    flat = a.reshape(-1)
    out = {"shape": list(a.shape), "dtype": str(a.dtype)}
    if a.dtype.kind in "iub":  # integers and booleans: exact, every value
        out["values"] = [v for v in flat.tolist()]
        return out
    flat = flat.astype(float)
    if flat.size <= FULL:
        out["values"] = [_float(v) for v in flat]
        return out
    idx = np.unique(np.linspace(0, flat.size - 1, N_SAMPLE).round().astype(np.int64))
    fin = flat[np.isfinite(flat)]
    out.update(index=idx.tolist(), values=[_float(v) for v in flat[idx]], n_finite=int(fin.size),
               sum=_float(fin.sum()) if fin.size else None,
               abs_sum=_float(np.abs(fin).sum()) if fin.size else None,
               min=_float(fin.min()) if fin.size else None,
               max=_float(fin.max()) if fin.size else None)
    return out


def is_array(x) -> bool:
    """Whether a JSON value is an array as :func:`_array` writes it."""
    return isinstance(x, dict) and set(x) >= {"shape", "dtype", "values"} and \
        set(x) <= {"shape", "dtype", "values", "index", "n_finite", "sum", "abs_sum", "min",
                   "max"}


def plain(x, tmp: str | None = None):
    """JSON-able form of ``x`` (see the module docstring)."""
    if isinstance(x, np.ndarray):
        if x.dtype.kind in "fiub" and x.size <= SMALL:
            return [plain(v, tmp) for v in x.tolist()]
        if x.dtype.kind in "fiub":
            return _array(x)
        return [plain(v, tmp) for v in x.tolist()]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return _float(x)
    if isinstance(x, dict):
        return {str(k): plain(v, tmp) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v, tmp) for v in x]
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: plain(getattr(x, f.name), tmp) for f in dataclasses.fields(x)}
    if isinstance(x, Path):
        x = str(x)
    if isinstance(x, str) and tmp:
        return x.replace(tmp, "<tmp>")
    if x is None or isinstance(x, str):
        return x
    return repr(x)


def _catch(fn, *a, **kw):
    try:
        return {"ok": fn(*a, **kw)}
    except (Exception, KeyboardInterrupt) as e:  # noqa: BLE001 - the error is the output
        return {"error": type(e).__name__, "message": str(e)}


# ---------------------------------------------------------------------------------------------
# Regime analysis
# ---------------------------------------------------------------------------------------------

def _film():
    from mdfilm import theory

    return theory.scales(0.044, 213e-9, 3.4e9, 1.0 / 3.0, 0.072, 1000.0, 9.81)


def _four_regimes(d, s, n=6, noise=0.01):
    """I -> II -> III -> IV with smooth crossovers and a fixed, noise-like ripple."""
    from mdfilm import theory

    c2 = float(theory.coeff_II(math.sqrt(s.delta_star[1] * s.delta_2star), s))

    def smax(a, b):
        return (a**n + b**n) ** (1.0 / n)

    def smin(a, b):
        return (a ** -n + b ** -n) ** (-1.0 / n)

    F = smin(smin(smax(s.coeff_I * d, c2 * d * d), s.coeff_III * d), s.plateau_IV)
    return F * (1.0 + noise * np.sin(37.0 * np.arange(len(d)) + 0.3)), c2


def _analysis(ra) -> dict:
    out = ra.to_dict()
    out["indices"] = {k: v.indices for k, v in ra.regimes.items()}
    out["curve"] = plain({"depth": ra.depth, "force": ra.force, "p": ra.local_exponent,
                          "pe": ra.local_exponent_err})
    return plain(out)


def regime_cases() -> dict:
    from mdfilm.analysis import regimes as rg

    s = _film()
    d = np.geomspace(1e-6, 0.1, 150)
    F, c2 = _four_regimes(d, s)
    full = rg.Predictions(delta_star=s.delta_star, delta_2star=s.delta_2star,
                          delta_3star=s.delta_3star, coeff_I=s.coeff_I, coeff_II=c2,
                          coeff_III=s.coeff_III, plateau_IV=s.plateau_IV)
    scaled = rg.Predictions.from_scales(s, spacing=1e-4)
    partial = rg.Predictions(delta_2star=s.delta_2star, coeff_III=s.coeff_III)
    out = {}

    def afc(name, *a, **kw):
        out[f"analyze_force_curve/{name}"] = _catch(lambda: _analysis(
            rg.analyze_force_curve(*a, **kw)))

    afc("full", d, F, full)
    afc("from_scales", d, F, scaled)
    afc("no_predictions", d, F)
    afc("partial_predictions", d, F, partial)
    afc("shuffled", d[::-1], F[::-1], full)
    afc("half_width_4", d, F, full, half_width=4)
    afc("strict_tol", d, F, full, tol=0.01, reject_tol=0.3)
    afc("min_points_20", d, F, full, min_points=20, broaden=1.2)
    afc("deep_only", d[90:], F[90:], scaled)
    afc("shallow_only", d[:40], F[:40], scaled)
    afc("linear", d, 3.0 * d, full)
    afc("linear_no_predictions", d, 3.0 * d)
    afc("short", d[::30], F[::30], full)
    afc("empty", np.array([]), np.array([]), full)
    afc("all_zero", d[:10], np.zeros(10), full)
    afc("with_nan", np.where(np.arange(150) % 7 == 0, np.nan, d), F, full)
    afc("negative_force", d, np.where(np.arange(150) % 11 == 0, -F, F), None)

    def fds(name, *a, **kw):
        out[f"fit_delta_star/{name}"] = _catch(lambda: plain(
            rg.fit_delta_star(*a, **kw).to_dict()))

    band = s.delta_star
    unit = s.surface_tension / math.sqrt(s.Y * s.rho_g)
    upper = 0.5 * s.delta_2star
    fds("default", d, F)
    fds("upper", d, F, upper=upper)
    fds("upper_lower", d, F, upper=upper, lower=2e-6)
    fds("guess", d, F, upper=upper, guess=3e-5)
    fds("prediction_unit", d, F, upper=upper, prediction=band, unit=unit)
    fds("prediction_only", d, F, upper=upper, prediction=band)
    fds("min_side_10", d, F, upper=upper, min_side=10)
    fds("few_points", d[:5], F[:5])
    fds("one_sided", d[:30], F[:30], upper=2e-5)
    fds("cubic", d, d**3, prediction=band)
    fds("empty", np.array([]), np.array([]))
    fds("noisy", d, F * (1 + 0.2 * np.sin(11.0 * np.arange(150))), upper=upper, unit=unit)

    p, _ = rg.local_exponent(d, F)

    def cw(name, *a, **kw):
        r = _catch(lambda: rg.choose_window(*a, **kw))
        if "ok" in r:
            w, info = r["ok"]
            r = {"ok": [None if w is None else [int(i) for i in w], plain(info)]}
        out[f"choose_window/{name}"] = r

    holes = p.copy()
    holes[::5] = np.nan
    cw("range_I", d, p, 1.0, None, band[0])
    cw("range_II", d, p, 2.0, band[1], s.delta_2star)
    cw("range_III", d, p, 1.0, s.delta_2star, s.delta_3star)
    cw("range_IV", d, p, 0.0, s.delta_3star, None)
    cw("open", d, p, 1.0)
    cw("candidates", d, p, 1.0, candidates=np.arange(150) > 100)
    cw("size", d, p, 2.0, band[1], s.delta_2star, size=7)
    cw("size_fraction", d, p, 2.0, band[1], s.delta_2star, size_fraction=0.9)
    cw("holes", d, holes, 1.0, s.delta_2star, s.delta_3star)
    cw("holes_large_size", d, holes, 1.0, s.delta_2star, s.delta_3star, size=12)
    cw("holes_min_points", d, holes, 1.0, s.delta_2star, s.delta_3star, min_points=5)
    cw("outside", d, p, 1.0, 1.0, 2.0)
    cw("outside_lo_only", d, p, 1.0, 1.0, None)
    cw("no_data", d * np.nan, p, 1.0, 1e-3, 1e-2)
    cw("broaden_1", d, p, 1.0, s.delta_2star, s.delta_3star, broaden=1.0, tol=0.05)
    return out


# ---------------------------------------------------------------------------------------------
# The geometric model
# ---------------------------------------------------------------------------------------------

def theory_cases() -> dict:
    from mdfilm import theory

    out = {}

    def sp(name, *a, **kw):
        out[f"solve_profile/{name}"] = _catch(lambda: plain(theory.solve_profile(*a, **kw)))

    for dd in (0.003, 0.01, 0.2, 1.0, 1.37, 4.0, 12.0, 40.0):
        sp(f"delta={dd:g}", dd)
    sp("r_eval", 1.0, r_eval=[0.0, 1e-9, 1e-3, 0.5, 1.0, 3.0, 5.0, 7.5])
    sp("r_eval_deep", 8.0, r_eval=np.linspace(0.0, 10.0, 41))
    ref = theory.solve_profile(2.0)
    sp("guess_neighbour", 2.1, guess=(ref.log_slope0, math.log(ref.amplitude)))
    sp("guess_poor", 2.0, guess=(ref.log_slope0 + 3.0, math.log(ref.amplitude) - 2.0))
    sp("guess_blowup", 0.5, guess=(40.0, 40.0))
    sp("max_iter_0", 1.0, max_iter=0)
    sp("max_iter_1", 3.0, max_iter=1)
    sp("zero", 0.0)
    sp("too_deep", theory.DELTA_MAX * 1.01)
    sp("nan", float("nan"))
    return out


def theory_table_cases() -> dict:
    from mdfilm.cli.theory_cmd import theory_record, theory_table
    from mdfilm.config import load_config

    out = {}
    paths = ["examples/quickstart.toml", "examples/film_R11mm.toml",
             "examples/film_R44mm_fig9.toml", "examples/validation/base.toml",
             "examples/validation/fig9_lca4.toml"]
    for rel in paths:
        def one(rel=rel):
            cfg = load_config(ROOT / rel)
            return theory_table(cfg, theory_record(cfg)).replace(str(ROOT), "<root>")
        out[f"theory_table/{rel}"] = _catch(one)

    def small_film():  # R < l_c: no delta_**, a different set of regimes reached
        cfg = load_config(ROOT / "examples/quickstart.toml")
        cfg = cfg.with_overrides({"liquid.density": 30.0, "domain.half_width": 0.05})
        return theory_table(cfg, theory_record(cfg)).replace(str(ROOT), "<root>")
    out["theory_table/low_density"] = _catch(small_film)
    return out


# ---------------------------------------------------------------------------------------------
# Sweeps
# ---------------------------------------------------------------------------------------------

#: The inline base config of the sweep cases: test_sweep's tiny scene (1,020 particles).
BASE = test_sweep.BASE

#: name -> (sweep file body, files beside it, load_sweep keyword arguments); "<BASE>" in a body
#: is the inline base config above.
LOAD_CASES = {
    "grid_and_scenes": ("""
        [sweep]
        out = "out"
        workers = 3
        threads = 2
        analyze = false
        pictures = true
        [overrides]
        "protocol.n_depths" = 7
        [grid]
        "film.thickness" = [12e-6, 30e-6]
        [grid.indenter]
        radius = [1.5e-3, 2.0e-3]
        [[scene]]
        name = "soft"
        "film.youngs_modulus" = 1.8e6
        [[scene]]
        "liquid.surface_tension" = 0.06
        <BASE>""", {}, {}),
    "base_path": ('[sweep]\nbase = "base.toml"\nname = "named"\n[grid]\n'
                  '"liquid.surface_tension" = [0.07, 0.072]\n', {"base.toml": "<FLAT>"}, {}),
    "base_path_absolute_out": ('[sweep]\nbase = "base.toml"\nout = "<TMP>/abs_out"\n',
                               {"base.toml": "<FLAT>"}, {}),
    "out_argument": ('[grid]\n"film.thickness" = [15e-6]\n<BASE>', {}, {"out": "elsewhere"}),
    "base_only": ("<BASE>", {}, {}),
    "one_scene_table": ('[scene]\nname = "solo"\n"film.thickness" = 15e-6\n<BASE>', {}, {}),
    "scenes_only": ('[[scene]]\n"film.thickness" = 15e-6\n[[scene]]\n'
                    '"indenter.radius" = 1.5e-3\n"film.radius" = 9e-3\n<BASE>', {}, {}),
    "scenes_only_valid": ('[[scene]]\n"film.thickness" = 15e-6\n[[scene]]\n'
                          '"indenter.radius" = 1.5e-3\n"liquid.density" = 1100.0\n<BASE>', {}, {}),
    "name_clash_keys": ('[grid]\n"film.radius" = [10e-3]\n"indenter.radius" = [2e-3, 1.5e-3]\n'
                        '<BASE>', {}, {}),
    "bool_and_string_values": ('[grid]\n"physics.gravity" = ["linear", "tilted"]\n<BASE>', {},
                               {}),
    # errors
    "grid_value_then_key": ('[grid]\n"film.thickness" = []\n"film.thicknes" = [1e-5]\n<BASE>',
                            {}, {}),
    "overrides_then_grid": ('[overrides]\n"film.x" = 1\n[grid]\n"film.y" = [1]\n<BASE>', {},
                            {}),
    "workers_then_threads": ('[sweep]\nthreads = -1\nworkers = -2\n<BASE>', {}, {}),
    "out_then_base": ('[sweep]\nout = ""\nbase = 3\n', {}, {}),
    "bad_key_typo": ('[grid]\n"film.thicknes" = [1e-5]\n<BASE>', {}, {}),
    "bad_key_table": ('[grid]\n"flim.thickness" = [1e-5]\n<BASE>', {}, {}),
    "bad_key_no_dot": ('[overrides]\nthickness = 1e-5\n<BASE>', {}, {}),
    "bad_key_two_dots": ('[overrides]\n"film.a.b" = 1e-5\n<BASE>', {}, {}),
    "empty_grid_values": ('[grid]\n"film.thickness" = []\n<BASE>', {}, {}),
    "grid_not_array": ('[grid]\n"film.thickness" = 1e-5\n<BASE>', {}, {}),
    "grid_repeated": ('[grid]\n"film.thickness" = [1e-5, 1e-5]\n<BASE>', {}, {}),
    "grid_not_table": ('grid = 3\n<BASE>', {}, {}),
    "overrides_not_table": ('overrides = "x"\n<BASE>', {}, {}),
    "scene_not_tables": ('scene = [1, 2]\n<BASE>', {}, {}),
    "scene_bad_name": ('[[scene]]\nname = "a/b"\n<BASE>', {}, {}),
    "scene_name_not_string": ('[[scene]]\nname = 3\n<BASE>', {}, {}),
    "scene_twice": ('[[scene]]\nname = "a"\n[[scene]]\nname = "a"\n<BASE>', {}, {}),
    "scene_and_grid": ('[grid]\n"film.radius" = [10e-3]\n[[scene]]\n"film.radius" = 1.0\n<BASE>',
                       {}, {}),
    "scene_bad_value": ('[grid]\n"film.thickness" = [-1e-5]\n<BASE>', {}, {}),
    "scene_bad_depth": ('[grid]\n"indenter.depth" = [1.0]\n<BASE>', {}, {}),
    "workers_negative": ('[sweep]\nworkers = -1\n<BASE>', {}, {}),
    "threads_bool": ('[sweep]\nthreads = true\n<BASE>', {}, {}),
    "analyze_not_bool": ('[sweep]\nanalyze = 1\n<BASE>', {}, {}),
    "pictures_not_bool": ('[sweep]\npictures = "yes"\n<BASE>', {}, {}),
    "name_not_string": ('[sweep]\nname = 3\n<BASE>', {}, {}),
    "out_empty": ('[sweep]\nout = ""\n<BASE>', {}, {}),
    "unknown_sweep_key": ('[sweep]\nwokers = 2\n<BASE>', {}, {}),
    "unknown_top_level": ('[grids]\n"film.radius" = [1]\n<BASE>', {}, {}),
    "sweep_not_table": ('sweep = 1\n<BASE>', {}, {}),
    "base_both": ('[sweep]\nbase = "x.toml"\n<BASE>', {}, {}),
    "base_neither": ('[grid]\n"film.radius" = [1e-2]\n', {}, {}),
    "base_path_missing": ('[sweep]\nbase = "missing.toml"\n', {}, {}),
    "base_path_not_string": ('[sweep]\nbase = 3\n', {}, {}),
    "base_path_bad_config": ('[sweep]\nbase = "base.toml"\n', {"base.toml": "[film]\nradius = -1\n"},
                             {}),
    "base_not_table": ('base = 3\n', {}, {}),
    "base_bad_table": ('[base.film]\nradius = -1.0\n', {}, {}),
    "not_toml": ('[sweep\n', {}, {}),
}


def _write_case(d: Path, body: str, files: dict) -> Path:
    flat = BASE.replace("[base.", "[")
    d.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (d / name).write_text(text.replace("<FLAT>", flat))
    p = d / "s.toml"
    body = textwrap.dedent(body).replace("<BASE>", BASE).replace("<TMP>", str(d))
    p.write_text(body)
    return p


def _sweep(s, tmp) -> dict:
    def cfg_hash(c):
        return hashlib.sha256(json.dumps(c.to_dict(), sort_keys=True,
                                         default=str).encode()).hexdigest()[:16]

    return plain({"path": s.path, "name": s.name, "out": s.out, "workers": s.workers,
                  "threads": s.threads, "analyze": s.analyze, "pictures": s.pictures,
                  "swept_keys": s.swept_keys, "base": cfg_hash(s.base),
                  "base_source": s.base.source,
                  "scenes": [{"name": c.name, "overrides": c.overrides, "index": c.index,
                              "hash": c.config_hash, "source": c.config.source,
                              "warnings": list(c.config.warnings)} for c in s.scenes]}, tmp)


def load_sweep_cases(tmp: Path) -> dict:
    from mdfilm import sweep as sw

    out = {}
    for name, (body, files, kw) in LOAD_CASES.items():
        d = tmp / "load" / name
        p = _write_case(d, body, files)
        kw = {k: (str(d / v) if k == "out" else v) for k, v in kw.items()}
        r = _catch(lambda: _sweep(sw.load_sweep(p, **kw), str(tmp)))
        out[f"load_sweep/{name}"] = plain(r, str(tmp))
    # a parsed mapping instead of a file, with and without a source name
    import tomllib

    data = tomllib.loads(textwrap.dedent(LOAD_CASES["grid_and_scenes"][0]).replace("<BASE>",
                                                                                    BASE))
    cwd = os.getcwd()
    os.chdir(tmp)
    try:
        out["load_sweep/mapping"] = plain(_catch(lambda: _sweep(sw.load_sweep(data), str(tmp))),
                                          str(tmp))
        out["load_sweep/mapping_source"] = plain(_catch(lambda: _sweep(
            sw.load_sweep(data, source="given"), str(tmp))), str(tmp))
        bad = dict(data, grid={"film.thickness": []})
        out["load_sweep/mapping_error"] = plain(_catch(lambda: sw.load_sweep(bad, source="given")),
                                                str(tmp))
    finally:
        os.chdir(cwd)
    out["load_sweep/missing_file"] = plain(_catch(lambda: sw.load_sweep(tmp / "none.toml")),
                                           str(tmp))
    (tmp / "latin1.toml").write_bytes(b"# \xe9\xff\n")
    out["load_sweep/not_utf8"] = plain(_catch(lambda: sw.load_sweep(tmp / "latin1.toml")),
                                       str(tmp))
    return out


class _FakeScenes:
    """Stands in for :func:`mdfilm.sweep._scene_task`: writes a small run directory (force.csv
    and an empty trajectory; ``summary.json`` for the scenes listed in ``summary``) and returns
    fixed times. ``plan``: scene name -> "fail", "interrupt" (KeyboardInterrupt),
    "analysis_fail", "worker_died" (an "interrupted" result without a run)."""

    def __init__(self):
        self.plan: dict = {}
        self.summary: set = set()
        self.calls: list = []

    def __call__(self, spec: dict) -> dict:
        from mdfilm.io import runfiles as rf

        self.calls.append({k: v for k, v in spec.items() if k != "config"})
        self.calls[-1]["config_hash"] = hashlib.sha256(json.dumps(
            spec["config"], sort_keys=True).encode()).hexdigest()[:20]
        name = spec["name"]
        what = self.plan.get(name, "done")
        out = Path(spec["out"])
        if what == "interrupt":
            raise KeyboardInterrupt
        if what == "worker_died":
            return {"name": name, "status": "interrupted",
                    "error": "worker process failed: BrokenProcessPool: gone"}
        res = {"name": name, "status": "done", "error": None, "started": 100.0,
               "host": "host", "pid": 7, "ran": False, "analysis": "skipped",
               "analysis_error": None, "n_records": None, "run_wall_time": 1.5,
               "finished": 102.0, "wall_time": 2.0}
        complete = (out / rf.FORCE_CSV).is_file()
        if what == "fail":
            res.update(status="failed", error="RunFailed: injected failure",
                       traceback="Traceback (most recent call last):\n  fake\n" + "x" * 5000)
            return res
        if spec.get("fresh") or not complete:
            out.mkdir(parents=True, exist_ok=True)
            cfg_depth = spec["config"]["indenter"]["depth"]
            d = np.geomspace(1e-4, cfg_depth, 12)
            k = spec["config"]["film"]["thickness"] * 1e5
            with open(out / rf.FORCE_CSV, "w") as f:
                f.write("step,time,depth,force,phase\n")
                for i, x in enumerate(d):
                    f.write(f"{i},{i},{x!r},{k * x * (1 + 0.1 * math.sin(i))!r},load\n")
                f.write(f"12,12,{d[-1] / 2!r},{k * d[-1]!r},unload\n")
            (out / rf.TRAJECTORY).write_bytes(b"")
            res["ran"] = True
            res["n_records"] = 12
        if spec.get("analyze", True):
            if what == "analysis_fail":
                res.update(analysis="failed", analysis_error="ValueError: injected")
            elif name in self.summary:
                (out / "analysis").mkdir(exist_ok=True)
                (out / "analysis" / "summary.json").write_text(json.dumps({
                    "regimes": {"I": {"value": 0.5, "uncertainty": 0.01, "prediction": 0.4,
                                      "ratio": 1.25},
                                "III": {"value": 2.0, "uncertainty": None}},
                    "transitions": {"delta_star": {"value": 1e-4, "ratio": None}}}))
                res["analysis"] = "done"
            else:
                (out / "analysis").mkdir(exist_ok=True)
                (out / "analysis" / "summary.json").write_text("not json")
                res["analysis"] = "done"
        return res


_TIMES = ("updated", "created", "submitted")


def _manifest(man: dict | None) -> dict | None:
    """The manifest without its clock times; tracebacks as their length and digest."""
    if man is None:
        return None
    for t in _TIMES:
        man.pop(t, None)
    for ent in man.get("scenes", {}).values():
        ent.pop("submitted", None)
        if "traceback" in ent:
            tb = ent["traceback"]
            ent["traceback"] = [len(tb), hashlib.sha256(tb.encode()).hexdigest()[:20]]
    return man


def _result(res, tmp: str, fake: _FakeScenes, logs: list) -> dict:
    from mdfilm import sweep as sw

    man = _manifest(json.loads(res.manifest.read_text()))
    out = {"ran": res.ran, "skipped": res.skipped, "failed": res.failed, "ok": res.ok,
           "out": res.out, "table": res.table, "plots": [Path(p).name for p in res.plots],
           "manifest": man, "calls": list(fake.calls), "log": list(logs),
           "csv": Path(res.table).read_text() if res.table else None,
           "files": sorted(str(p.relative_to(res.out)) for p in Path(res.out).rglob("*")
                           if p.suffix != ".png")}
    fake.calls.clear()
    logs.clear()
    assert sw.MANIFEST  # the manifest's name is part of the interface
    return plain(out, tmp)


def run_sweep_cases(tmp: Path) -> dict:
    from mdfilm import sweep as sw

    fake = _FakeScenes()
    logs: list = []
    saved = (sw._scene_task, sw.os.cpu_count)
    sw._scene_task = fake
    sw.os.cpu_count = lambda: 4
    out = {}
    try:
        body = """
            [sweep]
            out = "out"
            [overrides]
            "protocol.n_depths" = 6
            [grid]
            "film.thickness" = [15e-6, 25e-6]
            [[scene]]
            name = "stiff"
            "film.youngs_modulus" = 7.2e6
            [[scene]]
            "liquid.density" = 1200.0
            <BASE>"""
        d = tmp / "run"
        p = _write_case(d, body, {})
        names = [s.name for s in sw.load_sweep(p).scenes]
        fake.plan = {names[1]: "fail", names[2]: "analysis_fail"}
        fake.summary = {names[0]}

        def step(key, **kw):
            r = _catch(lambda: sw.run_sweep(p, log=logs.append, **kw))
            if "ok" in r:
                out[f"run_sweep/{key}"] = _result(r["ok"], str(tmp), fake, logs)
            else:
                man = d / "out" / sw.MANIFEST
                m = _manifest(json.loads(man.read_text()) if man.exists() else None)
                out[f"run_sweep/{key}"] = plain({"raised": r, "manifest": m,
                                                 "calls": list(fake.calls), "log": list(logs)},
                                                str(tmp))
                fake.calls.clear()
                logs.clear()

        step("first", workers=0)
        step("again", workers=0, plots=False)
        fake.plan = {}
        step("retry_failed", workers=0, retry_failed=True, threads=2, plots=False)
        step("no_analysis", workers=0, analyze=False, plots=False)
        # the resolved config changes (the common overrides): every scene is stale
        p.write_text(p.read_text().replace('"protocol.n_depths" = 6', '"protocol.n_depths" = 7'))
        step("stale", workers=0, plots=False)
        # interrupted in the middle, then resumed
        fake.plan = {names[2]: "interrupt"}
        p.write_text(p.read_text().replace('"protocol.n_depths" = 7', '"protocol.n_depths" = 8'))
        step("interrupted", workers=0, plots=False)
        fake.plan = {names[0]: "worker_died"}
        step("resumed", workers=0, plots=False)
        fake.plan = {}
        step("resumed_again", workers=0, plots=False)
        # a lost manifest: the finished runs are not recognised (the fake trajectory is empty)
        (d / "out" / sw.MANIFEST).unlink()
        step("lost_manifest", workers=0, plots=False)
        # elsewhere, from a loaded Sweep and an explicit out
        s = sw.load_sweep(p)
        r = sw.run_sweep(s, out=d / "other", workers=0, threads=3, analyze=False, plots=False,
                         log=logs.append)
        out["run_sweep/sweep_object"] = _result(r, str(tmp), fake, logs)
        (d / "afile").write_text("")
        out["run_sweep/out_is_a_file"] = plain(_catch(lambda: sw.run_sweep(
            p, out=d / "afile", workers=0)), str(tmp))
        (d / "bad").mkdir()
        (d / "bad" / sw.MANIFEST).write_text("{")
        out["run_sweep/bad_manifest"] = plain(_catch(lambda: sw.run_sweep(
            p, out=d / "bad", workers=0)), str(tmp))
        # the table of a sweep without log, default workers (patched core count: 4)
        r = sw.run_sweep(p, out=d / "defaults", plots=False, workers=0)
        out["run_sweep/defaults"] = _result(r, str(tmp), fake, logs)
    finally:
        sw._scene_task, sw.os.cpu_count = saved
    return out


# ---------------------------------------------------------------------------------------------
# The force figure
# ---------------------------------------------------------------------------------------------

def _figure(fig) -> dict:
    """What a figure shows: per axes its scales, limits, labels, lines, collections, patches,
    texts and legend."""
    from matplotlib import colors as mc

    def colour(c):
        try:
            return mc.to_hex(c, keep_alpha=True)
        except (ValueError, TypeError):
            return repr(c)

    axes = []
    for ax in fig.axes:
        a = {"xscale": ax.get_xscale(), "yscale": ax.get_yscale(),
             "xlim": list(ax.get_xlim()), "ylim": list(ax.get_ylim()),
             "xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel(), "title": ax.get_title(),
             "lines": [], "collections": [], "patches": [], "texts": []}
        for ln in ax.get_lines():
            a["lines"].append({"label": ln.get_label(), "x": np.asarray(ln.get_xdata(), float),
                               "y": np.asarray(ln.get_ydata(), float),
                               "color": colour(ln.get_color()), "ls": ln.get_linestyle(),
                               "lw": ln.get_linewidth(), "alpha": ln.get_alpha(),
                               "marker": str(ln.get_marker()), "ms": ln.get_markersize(),
                               "transform_is_data": ln.get_transform() == ax.transData})
        for c in ax.collections:
            paths = [np.asarray(pth.vertices, float) for pth in c.get_paths()]
            a["collections"].append({"type": type(c).__name__, "label": c.get_label(),
                                     "paths": paths,
                                     "colors": [colour(x) for x in c.get_edgecolor()],
                                     "lw": list(np.atleast_1d(c.get_linewidth())),
                                     "alpha": c.get_alpha()})
        for pt in ax.patches:
            a["patches"].append({"type": type(pt).__name__,
                                 "verts": np.asarray(pt.get_path().vertices, float),
                                 "transform": np.asarray(pt.get_patch_transform().get_matrix()),
                                 "color": colour(pt.get_facecolor()), "alpha": pt.get_alpha(),
                                 "lw": pt.get_linewidth()})
        for t in ax.texts:
            a["texts"].append({"text": t.get_text(), "pos": list(t.get_position()),
                               "rotation": t.get_rotation(), "ha": t.get_ha(),
                               "va": t.get_va(), "size": t.get_fontsize(),
                               "color": colour(t.get_color()),
                               "xycoords": repr(getattr(t, "xycoords", None))})
        leg = ax.get_legend()
        a["legend"] = None if leg is None else {
            "texts": [t.get_text() for t in leg.get_texts()], "ncols": leg._ncols,
            "loc": leg._loc}
        axes.append(a)
    return plain({"size": list(fig.get_size_inches()), "axes": axes})


def force_plot_cases(tmp: Path) -> dict:
    import matplotlib.pyplot as plt

    from mdfilm import theory
    from mdfilm.analysis import pictures as pic
    from mdfilm.analysis import regimes as rg

    s = _film()
    d = np.geomspace(1e-6, 0.1, 150)
    F, _ = _four_regimes(d, s)
    pred = rg.Predictions.from_scales(s, spacing=1e-4)
    ra = rg.analyze_force_curve(d, F, pred)
    geo = (np.concatenate([[0.0], d[60:]]), np.concatenate([[0.0], 0.9 * F[60:]]))
    # a film smaller than l_c: no delta_** (NaN), regime II's line not drawn
    small = theory.scales(0.002, 213e-9, 3.4e9, 1.0 / 3.0, 0.072, 1000.0, 9.81)
    ds = np.geomspace(1e-6, 3e-3, 40)
    Fs = small.coeff_III * ds / (1 + ds / small.delta_3star)
    ra_small = rg.analyze_force_curve(ds, Fs)
    bad = F.copy()
    bad[::9] = np.nan
    bad[::13] = -1.0

    captured = {}
    saved = pic._save

    def capture(fig, path):  # what is drawn, not the PNG (slow to render, and its bytes
        captured["fig"] = _figure(fig)  # depend on the matplotlib version)
        plt.close(fig)
        return Path(path)

    pic._save = capture
    out = {}
    try:
        cases = {
            "full": ((d, F), dict(analysis=ra, scales=s, geometric=geo,
                                  coeff_I_cutoff=pred.coeff_I_cutoff, title="T")),
            "scales_only": ((d, F), dict(scales=s)),
            "scales_cutoff_nan": ((d, F), dict(scales=s, coeff_I_cutoff=float("nan"))),
            "analysis_only": ((d, F), dict(analysis=ra)),
            "geometric_only": ((d[::3], F[::3]), dict(geometric=geo)),
            "curve_only": ((d, bad), {}),
            "empty": (([], []), dict(scales=s)),
            "small_film": ((ds, Fs), dict(analysis=ra_small, scales=small,
                                          coeff_I_cutoff=0.1)),
        }
        for name, (args, kw) in cases.items():
            captured.clear()
            r = _catch(lambda: pic.force_plot(tmp / f"{name}.png", *args, **kw))
            out[f"force_plot/{name}"] = plain(dict(r, figure=captured.get("fig")), str(tmp))
    finally:
        pic._save = saved
    return out


# ---------------------------------------------------------------------------------------------

#: Cases whose outcome hinges on a knife edge of the code, recorded a second time on the other
#: side of it (the key gets ``ALT`` and the side appended); the current output must match one of
#: the records. ``mdfilm.analysis.regimes._default_size`` sizes a window without a predicted
#: range as ``ceil(0.5 n / log10(max/min))``; for these cases' depths (150 points over exactly
#: five decades) the argument is 15 in exact arithmetic, and ``log10(0.1 / 1e-6)`` (the ratio
#: rounds to 100000.00000000001) is 5.0 with a correctly rounded log10 but 4.999999999999999
#: with a libm one ulp low (IEEE 754 does not require log10 to be correctly rounded): the
#: window has 15 or 16 points, regime II of ``no_predictions`` sits elsewhere and what is
#: fitted over it changes by O(1). Both are this code's behaviour.
KNIFE_EDGES = {"analyze_force_curve/no_predictions": "log10 one ulp low",
               "choose_window/open": "log10 one ulp low"}
ALT = " @ "


def _one_ulp_low(v: float) -> float:
    return math.nextafter(v, -math.inf) if math.isfinite(v) and v != 0.0 else v


def knife_edge_cases() -> dict:
    """The :data:`KNIFE_EDGES` cases on the other side of their knife edge."""
    log10 = math.log10
    math.log10 = lambda x: _one_ulp_low(log10(x))
    try:
        out = regime_cases()
    finally:
        math.log10 = log10
    return {f"{k}{ALT}{side}": out[k] for k, side in KNIFE_EDGES.items()}


def compute() -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="mdfilm-golden-"))
    try:
        out = {}
        out.update(regime_cases())
        out.update(knife_edge_cases())
        out.update(theory_cases())
        out.update(theory_table_cases())
        out.update(load_sweep_cases(tmp))
        out.update(run_sweep_cases(tmp))
        out.update(force_plot_cases(tmp))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    # through JSON once, so that the result compares equal to the stored file's
    return json.loads(json.dumps(out, sort_keys=True, allow_nan=False))


# ---------------------------------------------------------------------------------------------
# Comparison (see the module docstring: what is compared how, and why)
# ---------------------------------------------------------------------------------------------

#: The default relative tolerance. Where the outputs differ between machines: NumPy's
#: exp/log/sin/power kernels are chosen per processor (AVX-512, AVX2, baseline) and differ by up
#: to a few ulps; OpenBLAS picks its kernels per processor (other summation orders); numba
#: compiles for the host. So the inputs of the analysis (np.geomspace depths, the sine ripple)
#: already differ by <= 4 ulps (9e-16), and the analysis amplifies that: local exponents are
#: differences of logarithms over neighbouring points (|ln delta| ~ 14 over a step of 0.077 in
#: ln delta: x180), least-squares fits and their residual-based uncertainties (the 1 % ripple:
#: x100). 9e-16 x 1000 = 1e-12. Measured for the quantities under this rule (the others have
#: their own rules below): at most 1e-15 relative between the machine that recorded the old
#: bitwise file and an AMD EPYC, 7e-15 with emulated libms (every NumPy/math transcendental
#: result moved by up to 2 ulps, 10 seeds; tests/golden_noise.py), 1.2e-14 at 8 ulps.
RTOL = 1e-12

#: Absolute floor for local exponents and their statistics (d ln F / d ln delta: dimensionless,
#: O(1), and ~0 in the plateau IV, where a relative tolerance means nothing): their error is
#: absolute, 4 ulps of ln F (|ln F| <= 16: 1.4e-14) over the step in ln delta (0.077): 2e-13;
#: rounded up to RTOL's 1e-12. Measured: 1.3e-15 between the two machines, 1.1e-13 with libms
#: 2 ulps off, 3.2e-13 with 8.
ATOL_EXPONENT = 1e-12

#: The geometric model (``theory.solve_profile``): DOP853 at rtol 1e-13 with adaptive steps,
#: Newton until its step is below 1e-11. A last-bit change can flip a step-size decision, after
#: which every later step commits other local errors (<= 1e-13 relative each; 200-1600 steps:
#: ~sqrt(N) 1e-13 <= 4e-12), and can end Newton one iteration earlier (a step below 1e-11 in
#: ln tan(alpha), ln A: <= 1e-11 relative). Ten times the larger: 1e-10.
RTOL_SOLVER = 1e-10

#: The delta_* collapse fit (``regimes._collapse_fit``): scipy's least_squares, method "lm"
#: (MINPACK), stops at its default xtol = 1e-8 relative to the parameter vector
#: (ln F_*, ln delta_*), |.| <= 20 here: if a last-bit change flips the stopping test, delta_* and
#: F_* move by up to 2e-7 relative, the uncertainties (from the Jacobian there) likewise. 1e-6.
#: (Measured: 200 inputs moved by +-2 ulps gave the same evaluation count and delta_* within
#: 2e-15; the tolerance is the solver's, not the measurement's.)
RTOL_LM = 1e-6

#: Magnitudes below this count as zero (sign of zero, denormals).
TINY = 1e-300


@dataclasses.dataclass(frozen=True)
class Tol:
    """``|a - b| <= rtol max(|a|, |b|) + floor``, ``floor`` = max(``atol``, TINY, and per
    ``scale``: "value" -> rtol |the sibling value this is the spread/uncertainty of|, "axis" ->
    rtol max|limits| of the figure axis the coordinate is on when that axis is linear (0 on a
    log axis), "norm" -> rtol max|array| (a matrix: entries share one scale))."""
    rtol: float
    atol: float = 0.0
    scale: str = ""
    why: str = ""


NOISE = "noise"  # compared only as far as the keys at its root (see RULES)
GRID = "grid"  # an adaptive integrator's step points: only their min and max are compared

#: (pattern, rule): the first pattern (fnmatch) matching "case/key/key/..." (list indices left
#: out) decides. Everything else: Tol(RTOL).
RULES = [
    # an exact power law (F = 3 delta): every local exponent is 1 to the last bit, so every
    # window ties with every other and the chosen ones -- and whether regime I is found at all
    # -- are decided by rounding (emulated libms: I found / "not spanned", windows anywhere)
    ("analyze_force_curve/linear*/ok/regimes", NOISE),
    ("analyze_force_curve/linear*/ok/transitions", NOISE),
    ("analyze_force_curve/linear*/ok/indices", NOISE),
    # the geometric model at given radii: a smooth function of the solution
    ("solve_profile/r_eval*", Tol(RTOL_SOLVER, why="geometric model")),
    # ... at the solver's own step points: their number and places are the step-size control's
    # decisions (delta = 2 and 0.2 give one step more or less when delta moves by 10 ulps)
    ("solve_profile/*/ok/r", GRID),
    ("solve_profile/*/ok/zeta", GRID),
    ("solve_profile/*", Tol(RTOL_SOLVER, why="geometric model")),
    ("fit_delta_star/*", Tol(RTOL_LM, why="collapse fit")),
    ("analyze_force_curve/*/transitions/delta_star/*", Tol(RTOL_LM, why="collapse fit")),
    ("*/curve/p", Tol(RTOL, ATOL_EXPONENT, why="local exponent")),
    ("*/curve/pe", Tol(RTOL, ATOL_EXPONENT, why="local exponent")),
    ("*/mean_local_exponent", Tol(RTOL, ATOL_EXPONENT, why="local exponent")),
    ("*/rms_exponent_deviation", Tol(RTOL, ATOL_EXPONENT, why="local exponent")),
    ("choose_window/*/rms_deviation", Tol(RTOL, ATOL_EXPONENT, why="local exponent")),
    # spreads and uncertainties are differences (of fits over neighbouring windows; of data and
    # fit): their error is that of the value they belong to, not a fraction of themselves
    ("*window_spread", Tol(RTOL, scale="value", why="spread of a value")),
    ("*uncertainty", Tol(RTOL, scale="value", why="uncertainty of a value")),
    ("force_plot/*/figure/axes/patches/transform", Tol(RTOL, scale="norm", why="a matrix")),
    ("force_plot/*/figure/axes/*", Tol(RTOL, scale="axis", why="figure coordinate")),
]

#: In the force figure, the fitted delta_* carries the collapse fit's tolerance: its label
#: "δ* (fit)" and the measured transitions' lines (orange, dotted: delta_*, delta_** and
#: delta_*** are drawn alike, so all three get it).
_FIT_MARK = {"color": "#ff7f0eff", "ls": ":"}


def rule(case: str, keys: list) -> object:
    """The comparison rule of the value at ``keys`` (dict keys from the case's root)."""
    where = "/".join([case, *keys])
    for pat, r in RULES:
        if fnmatch.fnmatchcase(where, pat):
            return r
    return Tol(RTOL)


_NUM = re.compile(r"(?<![\w.])[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?(?![\w.])")


def _digits(tok: str) -> tuple[int, float]:
    """(significant digits, unit of the last printed digit) of a number as printed."""
    t = tok.lstrip("+-")
    mant, _, exp = t.lower().partition("e")
    whole, _, frac = mant.partition(".")
    sig = len((whole + frac).lstrip("0")) or 1
    return sig, 10.0 ** ((int(exp) if exp else 0) - len(frac))


def _numbers_close(ta: str, tb: str, tol: Tol) -> bool:
    """Two numbers printed in a text: equal; or, both full precision (>= 15 significant
    digits, ``repr``), within ``tol``; or, printed to 3-14 significant digits, at most one
    unit apart in the last printed digit (a value within rounding noise of a rounding boundary
    prints either way). Integers and numbers of 1-2 digits: only equal."""
    if ta == tb:
        return True
    if not any(c in ta + tb for c in ".eE"):
        return False
    (na, ua), (nb, ub) = _digits(ta), _digits(tb)
    a, b = float(ta), float(tb)
    if max(na, nb) >= 15:
        return abs(a - b) <= tol.rtol * max(abs(a), abs(b)) + max(tol.atol, TINY)
    if max(na, nb) >= 3:
        return abs(a - b) <= min(ua, ub) * (1 + 1e-9)
    return False


def _text_differs(a: str, b: str, tol: Tol) -> bool:
    ta, tb = _NUM.split(a), _NUM.split(b)
    if ta != tb:  # the words (everything but the numbers) differ, or the count of numbers
        return True
    return not all(_numbers_close(x, y, tol) for x, y in zip(_NUM.findall(a), _NUM.findall(b)))


def _close(a: float, b: float, tol: Tol, floor: float) -> bool:
    return abs(a - b) <= tol.rtol * max(abs(a), abs(b)) + max(floor, tol.atol, TINY)


def _axis_floor(tol: Tol, axes: dict | None, which: str) -> float:
    if axes is None or axes.get(f"{which}scale") != "linear":
        return 0.0
    return tol.rtol * max(abs(v) for v in axes[f"{which}lim"])


def _floors(tol: Tol, keys: list, ctx: dict, n: int, rec) -> np.ndarray:
    """Per-element absolute floors of a value (or the elements of an array) at ``keys``."""
    f = np.full(n, max(tol.atol, TINY))
    if tol.scale == "value":
        sib = ctx.get("sibling")
        if isinstance(sib, (int, float)) and not isinstance(sib, bool) and math.isfinite(sib):
            f = np.maximum(f, tol.rtol * abs(sib))
    elif tol.scale == "norm":
        vals = [abs(v) for v in rec if isinstance(v, float)]
        f = np.maximum(f, tol.rtol * max(vals, default=0.0))
    elif tol.scale == "axis":
        axes, key = ctx.get("axes"), keys[-1]
        fx, fy = _axis_floor(tol, axes, "x"), _axis_floor(tol, axes, "y")
        if key in ("x", "xlim"):
            f = np.maximum(f, fx)
        elif key in ("y", "ylim"):
            f = np.maximum(f, fy)
        elif key in ("paths", "pos", "verts"):  # (x, y) pairs, flattened
            f[0::2], f[1::2] = np.maximum(f[0::2], fx), np.maximum(f[1::2], fy)
    return f


def _sibling(keys: list, parent: dict | None):
    """The value a spread or an uncertainty belongs to: ``x_uncertainty`` -> ``x``; otherwise
    ``value`` (``window_spread``, ``uncertainty``, ``fit_uncertainty``)."""
    if not isinstance(parent, dict):
        return None
    k = keys[-1]
    if k.endswith("_uncertainty") and k[: -len("_uncertainty")] in parent:
        return parent[k[: -len("_uncertainty")]]
    return parent.get("value")


def compare(recorded, current, case: str, limit: int = 10) -> list[str]:
    """Where ``current`` differs from ``recorded`` (the JSON outputs of ``case``) beyond what
    the machine may change (the first ``limit`` differences, each a line)."""
    out: list[str] = []
    _walk(recorded, current, case, [], "", {}, out, limit)
    return out


def _walk(a, b, case, keys, where, ctx, out, limit):
    if len(out) >= limit:
        return
    r = rule(case, keys)
    if r == NOISE:
        if type(a) is not type(b) or (isinstance(a, dict) and sorted(a) != sorted(b)):
            out.append(f"{where}: recorded {_short(a)}, now {_short(b)} (structure)")
        return
    if isinstance(a, dict) and is_array(a):
        if not is_array(b):
            out.append(f"{where}: recorded an array, now {_short(b)}")
        else:
            _walk_array(a, b, case, keys, where, ctx, r, out)
        return
    if isinstance(a, dict) and isinstance(b, dict):
        if "xscale" in a and "lines" in a:  # a figure's axes: its scales and limits
            ctx = dict(ctx, axes=a)
        fit_mark = all(a.get(k) == v for k, v in _FIT_MARK.items()) or \
            str(a.get("text", "")).startswith("δ* (fit)")
        if fit_mark:
            ctx = dict(ctx, fit_mark=True)
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}/{k}: only in {'recorded' if k in a else 'current'}")
                continue
            sub = dict(ctx, sibling=_sibling([*keys, k], a))
            _walk(a[k], b[k], case, [*keys, k], f"{where}/{k}", sub, out, limit)
        return
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: recorded {len(a)} items, now {len(b)}")
            return
        if r == GRID and a and all(isinstance(v, float) for v in a + b):  # short step points
            tol = Tol(RTOL_SOLVER, why="geometric model, range of the step points")
            _floats([a[0], a[-1]], [b[0], b[-1]], case, keys, f"{where} (ends)", {}, tol, out)
            return
        if isinstance(r, Tol) and a and all(isinstance(v, float) for v in a + b):
            _floats(a, b, case, keys, where, ctx, r, out)  # a short array or a pair
            return
        for i, (x, y) in enumerate(zip(a, b)):
            _walk(x, y, case, keys, f"{where}[{i}]", ctx, out, limit)
        return
    if isinstance(a, float) and isinstance(b, float) and isinstance(r, Tol):
        _floats([a], [b], case, keys, where, ctx, r, out)
        return
    if isinstance(a, str) and isinstance(b, str) and isinstance(r, Tol):
        if _text_differs(a, b, _tol(r, ctx)):
            out.append(f"{where}: recorded {_short(a)}, now {_short(b)}")
        return
    # integers, booleans, None, and anything of another type: exactly
    if type(a) is not type(b) or a != b:
        out.append(f"{where}: recorded {_short(a)}, now {_short(b)}")


def _tol(r: Tol, ctx: dict) -> Tol:
    if ctx.get("fit_mark"):
        return Tol(RTOL_LM, r.atol, r.scale, "collapse fit (figure)")
    return r


def _floats(a: list, b: list, case, keys, where, ctx, r, out, floors=None):
    tol = _tol(r, ctx)
    f = _floors(tol, keys, ctx, len(a), a) if floors is None else floors
    for i, (x, y) in enumerate(zip(a, b)):
        if not _close(x, y, tol, f[i]):
            lim = tol.rtol * max(abs(x), abs(y)) + max(f[i], tol.atol, TINY)
            idx = f"[{i}]" if len(a) > 1 else ""
            out.append(f"{where}{idx}: recorded {x!r}, now {y!r} (|diff| {abs(x - y):.3g} > "
                       f"{lim:.3g}: rtol {tol.rtol:g}{', ' + tol.why if tol.why else ''})")
            return


def _walk_array(a: dict, b: dict, case, keys, where, ctx, r, out):
    """An array as :func:`_array` writes it: shape, dtype, sampled indices and the count of
    finite values exactly; integer and boolean values exactly; float values and summaries
    within the rule's tolerance (a sum within the sum of its elements' tolerances)."""
    if r == GRID:  # step points: only the range they cover
        if len(a["shape"]) != len(b["shape"]):
            out.append(f"{where}: recorded shape {a['shape']}, now {b['shape']}")
            return
        ends = ("min", "max") if "index" in a else ()
        pa = [a[k] for k in ends] or [a["values"][0], a["values"][-1]]
        pb = [b.get(k) for k in ends] or [b["values"][0], b["values"][-1]]
        if not all(isinstance(v, float) for v in pa + pb):
            if pa != pb:
                out.append(f"{where}: recorded range {pa}, now {pb}")
            return
        tol = Tol(RTOL_SOLVER, why="geometric model, range of the step points")
        _floats(pa, pb, case, keys, f"{where} (min, max)", {}, tol, out)
        return
    for k in ("shape", "dtype", "index", "n_finite"):
        if a.get(k) != b.get(k):
            out.append(f"{where}/{k}: recorded {_short(a.get(k))}, now {_short(b.get(k))}")
            return
    va, vb = a["values"], b["values"]
    if a["dtype"][0] != "f" or not isinstance(r, Tol):  # integers, booleans: exactly
        if va != vb:
            out.append(f"{where}: values differ (integers: exactly)")
        return
    tol = _tol(r, ctx)
    n = int(np.prod(a["shape"]))
    sampled = "index" in a
    # per-element floors over the whole array ("norm": from its largest magnitude)
    scale = [a["min"], a["max"]] if sampled else va
    floors = _floors(tol, keys, ctx, n, [v for v in scale if isinstance(v, float)])
    idx = a["index"] if sampled else range(n)
    for i, x, y in zip(idx, va, vb):
        if isinstance(x, float) and isinstance(y, float):
            if not _close(x, y, tol, floors[i]):
                _floats([x], [y], case, keys, f"{where}[{i}]", ctx, r, out, floors=[floors[i]])
                return
        elif x != y:  # "nan", "inf" against a number or another non-finite value
            out.append(f"{where}[{i}]: recorded {x!r}, now {y!r}")
            return
    if not sampled:
        return
    fsum = float(floors.sum())
    # |error of a sum| <= sum of the elements' errors <= rtol sum|x| + sum of the floors
    checks = [("min", float(floors.max())), ("max", float(floors.max())),
              ("sum", tol.rtol * (a["abs_sum"] or 0.0) + fsum), ("abs_sum", fsum)]
    for k, fl in checks:
        x, y = a[k], b[k]
        if isinstance(x, float) and isinstance(y, float):
            if not _close(x, y, tol, fl):
                _floats([x], [y], case, keys, f"{where}/{k}", ctx, r, out, floors=[fl])
                return
        elif x != y:
            out.append(f"{where}/{k}: recorded {x!r}, now {y!r}")
            return


def _short(x) -> str:
    return repr(str(x)[:200]) if not isinstance(x, (int, float, bool, type(None))) else repr(x)


def compare_case(golden: dict, current: dict, case: str, limit: int = 10) -> list[str]:
    """:func:`compare` of one case against its record, or against any of its records on the
    other side of a knife edge (:data:`KNIFE_EDGES`); the differences to the main record when
    none matches."""
    diff = compare(golden[case], current[case], case, limit)
    for k in golden:
        if diff and k.startswith(case + ALT):
            if not compare(golden[k], current[case], case, limit):
                return []
    return diff


if __name__ == "__main__":
    import mdfilm

    print(f"mdfilm from {Path(mdfilm.__file__).parent}", file=sys.stderr)
    res = compute()
    Path(sys.argv[1]).parent.mkdir(parents=True, exist_ok=True)
    Path(sys.argv[1]).write_text(json.dumps(res, sort_keys=True, indent=0) + "\n")
    print(f"{len(res)} cases -> {sys.argv[1]}", file=sys.stderr)
