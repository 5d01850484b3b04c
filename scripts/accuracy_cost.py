#!/usr/bin/env python
"""What accuracy costs in time: force-curve error against wall time, knob by knob.

On small scenes (~1e3-4e4 particles), one numerical knob at a time is varied around a base
scene and each run's force curve F(delta) is compared with the most refined run of that knob
(max and rms relative deviation over the recorded depths) and, where the theory holds, with
the regime-III coefficient 4.58 (gamma R)^(2/3) (rho g)^(1/3) (``analyze_force_curve``).
Beside each error: the wall time of the run (one thread, measured in this process, the numba
kernels compiled beforehand) and the on-line convergence indicators, the largest Archimedes
residual |F - rho g V|/F and the largest per-particle force over the records.

Studies (``--only`` picks some):

``headline``  quasi-static (a grid of relax_ftol x archimedes_tol) against damped dynamics
              (a scan of the probe speed, constant and ramped with depth), each compared with
              a tightly converged quasi-static reference at every recorded depth from delta_*
              to the deepest depth; the cheapest run of each mode within 2 % is then re-timed,
              alternately, in the same process, and the ratio of wall times reported.
``ndepths``   quasi-static, how many recorded depths (a subset of the reference's depths).
``dt``        dynamic mode, integrator.dt_safety.
``gravity``   physics.gravity linear against tilted (deep indentation).
``contact``   physics.contact on against off (deep indentation).
``spacing``   l_c/a from 2 to 16 at fixed physics (smaller R/l_c so that 16 fits).

Writes ``accuracy_cost.csv`` (one row per run), ``accuracy_results.json`` (everything, with
the headline) and ``accuracy_pareto.png`` (error against wall time, Pareto front marked) into
``--out`` (default ``docs/``; ``--quick``: a smoke run on a tinier scene with fewer values,
into a temporary directory unless ``--out`` is given).

Run it with one numba thread (the default here: ``NUMBA_NUM_THREADS`` is set to 1 unless
already set), on a quiet machine (``uptime`` is recorded).

    .venv/bin/python scripts/accuracy_cost.py                 # the full study, ~20-30 min
    .venv/bin/python scripts/accuracy_cost.py --quick         # smoke run, ~1-2 min
    .venv/bin/python scripts/accuracy_cost.py --only headline
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import mdfilm.run as mr  # noqa: E402
from mdfilm.analysis.regimes import Predictions, analyze_force_curve  # noqa: E402
from mdfilm.config import parse_config  # noqa: E402
from mdfilm.scene import Scene  # noqa: E402
from mdfilm.scenes import Groups  # noqa: E402

GAMMA, RHO, G = 0.072, 1000.0, 9.81
LC = math.sqrt(GAMMA / (RHO * G))
TOL = 0.02  # the headline's accuracy criterion: 2 % at every recorded depth
STUDIES = ("headline", "ndepths", "dt", "gravity", "contact", "spacing", "tuned")


# ---------------------------------------------------------------------------------------------
# Scenes
# ---------------------------------------------------------------------------------------------

def scene_dict(lc_over_a=2.5, R_over_lc=4.0, gamma_over_Y=1e-3, eps=1e-5, depth_over_d3=1.5,
               margin_lc=2.5, indenter_radius=None, n_depths=13, **tables) -> dict:
    """A config dict (SI) by dimensionless groups; depths log-spaced from delta_* (low end of
    the band) to ``depth_over_d3`` delta_***."""
    gr = Groups(R_over_lc, lc_over_a, gamma_over_Y, eps, margin_lc, gamma=GAMMA, rho=RHO,
                g=G, poisson_ratio=1.0 / 3.0)
    d = gr.config(indenter_radius=indenter_radius if indenter_radius else 2.0 * gr.spacing,
                  depth=depth_over_d3 * gr.delta_3star, n_depths=n_depths,
                  min_depth=gr.delta_star_low, run={"threads": 1},
                  output={"checkpoint_every": 1e6})
    for k, v in tables.items():
        d.setdefault(k, {}).update(v)
    return d


def with_keys(d: dict, keys: dict) -> dict:
    out = json.loads(json.dumps(d))
    for dotted, v in keys.items():
        t, k = dotted.split(".")
        out.setdefault(t, {})[k] = v
    return out


# ---------------------------------------------------------------------------------------------
# Running and comparing
# ---------------------------------------------------------------------------------------------

class Runner:
    def __init__(self, work: Path):
        self.work = work
        self.n = 0

    def run(self, d: dict, label: str) -> dict:
        """One timed run (one thread); the result's arrays in SI, or the failure."""
        self.n += 1
        out = self.work / f"run{self.n:03d}"
        cfg = parse_config(d)
        row = {"label": label, "n_particles": cfg.n_particles, "mode": cfg.protocol.mode,
               "ok": False}
        if cfg.protocol.mode == "dynamic":
            row["speed"] = Scene.from_config(cfg).speed()
        t0 = time.perf_counter()
        try:
            res = mr.run(cfg, out=out, overwrite=True, quiet=True, threads=1)
        except (mr.RunFailed, Exception) as e:  # a blow-up is a result too (error = inf)
            row.update(wall=time.perf_counter() - t0, error=" ".join(str(e).split())[:200])
            shutil.rmtree(out, ignore_errors=True)
            print(f"  {label}: FAILED after {row['wall']:.1f} s: {row['error'][:120]}",
                  flush=True)
            return row
        wall = time.perf_counter() - t0
        load = res.phase == "load"
        row.update(ok=True, wall=wall, steps=int(res.step[load][-1]),
                   depth=res.depth[load], force=res.force[load],
                   archimedes=res.archimedes[load], fmax=res.columns["fmax"][load],
                   spacing=cfg.domain.spacing, config=cfg)
        shutil.rmtree(out, ignore_errors=True)
        return row


def compare(row: dict, ref: dict, lo: float | None = None, hi: float | None = None,
            at=None) -> dict:
    """Relative deviation of ``row``'s force from ``ref``'s at ``row``'s recorded depths in
    [lo, hi]. The schedules are chosen so that a run's depths are a subset of its reference's
    (a dynamic run records within one step of them); the reference is interpolated log-log
    in between, and a recorded depth outside the reference's range by more than 1 % counts
    as failed. A failed run has an infinite error."""
    if not row.get("ok") or not ref.get("ok"):
        return {"err_max": math.inf, "err_rms": math.inf, "n_cmp": 0}
    rd, rf = ref["depth"], ref["force"]
    d, F = row["depth"], row["force"]
    m = np.ones(len(d), bool)
    if lo is not None:
        m &= d >= lo * (1 - 1e-9)
    if hi is not None:
        m &= d <= hi * (1 + 1e-9)
    if at is not None:  # only the records at these depths (within 0.5 %)
        la = np.log(np.asarray(at, float))
        m &= np.min(np.abs(np.log(d)[:, None] - la[None, :]), axis=1) < 5e-3
    d, F = d[m], F[m]
    if len(d) == 0:
        return {"err_max": math.inf, "err_rms": math.inf, "n_cmp": 0}
    inside = (d >= rd[0] * 0.99) & (d <= rd[-1] * 1.01)
    x = np.clip(np.log(d), np.log(rd[0]), np.log(rd[-1]))
    f = np.exp(np.interp(x, np.log(rd), np.log(rf)))
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.abs(F / f - 1.0)
    rel[~inside | ~np.isfinite(rel)] = math.inf
    return {"err_max": float(rel.max()), "err_rms": float(np.sqrt(np.mean(rel**2))),
            "n_cmp": int(len(rel)), "rel": rel}


def theory_c3(row: dict) -> dict:
    """The regime-III coefficient of the curve against the theory's (ratio - 1)."""
    if not row.get("ok"):
        return {}
    cfg = row["config"]
    try:
        an = analyze_force_curve(row["depth"], row["force"],
                                 Predictions.from_scales(cfg.scales, spacing=cfg.domain.spacing))
        f = an.regimes["III"]
    except Exception as e:  # pragma: no cover - the analysis must not stop the study
        return {"c3_reason": str(e)[:100]}
    if f.value is None or not f.ratio:
        return {"c3_reason": (f.reason or "")[:100]}
    return {"c3_ratio": float(f.ratio), "c3_n_points": int(f.n_points),
            "c3_uncertainty": float(f.ratio_uncertainty or float("nan"))}


def indicators(row: dict) -> dict:
    if not row.get("ok"):
        return {}
    a = row["archimedes"]
    a = a[np.isfinite(a)]
    return {"max_archimedes": float(a.max()) if len(a) else float("nan"),
            "max_fmax": float(np.nanmax(row["fmax"]))}


# ---------------------------------------------------------------------------------------------
# The studies
# ---------------------------------------------------------------------------------------------

class Study:
    def __init__(self, quick: bool, work: Path, lean: bool = False):
        self.quick = quick
        self.lean = lean  # the headline with trimmed grids, no constant-speed scan, 1 re-timing
        self.runner = Runner(work)
        self.rows: list[dict] = []
        self.extra: dict = {}
        if quick:
            self.base = scene_dict(lc_over_a=2.5, R_over_lc=4.0, depth_over_d3=1.0,
                                   n_depths=7, margin_lc=2.0)
            self.n_ref = 25
        else:
            self.base = scene_dict()
            self.n_ref = 49
        # the reference takes 4x finer depth steps than the headline's records; gravity and
        # contact are compared on 2x finer ones
        self.n_knob = 2 * self.base["protocol"]["n_depths"] - 1
        self.ref_cache: dict = {}

    # -- bookkeeping ------------------------------------------------------------------------
    def add(self, study, knob, value, row, ref, refname, lo=None, hi=None, theory=False,
            at=None):
        c = compare(row, ref, lo, hi, at)
        r = {"study": study, "knob": knob, "value": value, "mode": row.get("mode"),
             "n_particles": row.get("n_particles"), "wall_s": row.get("wall"),
             "steps": row.get("steps"), "speed_a_per_tau": row.get("speed"),
             "err_max": c["err_max"], "err_rms": c["err_rms"], "n_compared": c["n_cmp"],
             "reference": refname, "ok": row.get("ok"), "failure": row.get("error", "")}
        r.update(indicators(row))
        if theory:
            r.update(theory_c3(row))
        r["within_2pct"] = bool(np.isfinite(c["err_max"]) and c["err_max"] <= TOL)
        if row.get("ok"):  # the curve itself (SI), so that comparisons can be redone offline
            r["curve"] = {"depth_m": [float(x) for x in row["depth"]],
                          "force_N": [float(x) for x in row["force"]],
                          "archimedes": [float(x) for x in row["archimedes"]]}
        self.rows.append(r)
        print(f"  [{study}] {knob} = {value}: wall {r['wall_s']:.2f} s, err max "
              f"{r['err_max']:.3g} rms {r['err_rms']:.3g}, max |F-rho g V|/F "
              f"{r.get('max_archimedes', float('nan')):.2g}"
              + (f", C_III/theory {r['c3_ratio']:.3f}" if 'c3_ratio' in r else ""), flush=True)
        return r

    def reference(self, d: dict, name: str) -> dict:
        """The tightly converged quasi-static run of a scene (cached by name)."""
        if name not in self.ref_cache:
            rd = with_keys(d, {"protocol.relax_ftol": 1e-8, "protocol.archimedes_tol": 1e-7,
                               "protocol.mode": "quasistatic"})
            print(f"reference {name}: relax_ftol 1e-8, archimedes_tol 1e-7", flush=True)
            ref = self.runner.run(rd, f"reference {name}")
            if not ref["ok"]:
                raise SystemExit(f"the reference run {name} failed: {ref['error']}")
            self.ref_cache[name] = ref
            self.add("reference", "reference", name, ref, ref, name)
        return self.ref_cache[name]

    def base_refs(self):
        """(fine reference, reference at the headline depths, the headline depths).

        The headline's deliverable is F at the base scene's ``n_depths`` log-spaced depths.
        Beyond delta_*** the quasi-static equilibrium depends on the depth steps taken to
        reach it (metastable folds), so the reference takes 4x finer steps (its depths include
        the headline's) at tight tolerances; the same-depth tight run measures the tolerance
        error alone."""
        n = self.base["protocol"]["n_depths"]
        fine = self.reference(with_keys(self.base, {"protocol.n_depths": self.n_ref}), "base")
        same = self.reference(self.base, f"base n_depths {n}")
        return fine, same, same["depth"]

    # -- headline -----------------------------------------------------------------------------
    def headline(self) -> None:
        print("== headline: quasi-static against damped dynamics, 2 % everywhere", flush=True)
        base = self.base
        n_rec = base["protocol"]["n_depths"]
        ref, same, hd = self.base_refs()
        # the reference's own step convergence: the tight runs with 1x and 2x the headline's
        # depth count against the 4x one, at the headline depths
        mid = self.reference(with_keys(base, {"protocol.n_depths": 2 * n_rec - 1}),
                             f"base n_depths {2 * n_rec - 1}")
        self.extra["reference_check"] = {
            k: {kk: v for kk, v in compare(r, ref, at=hd).items() if kk != "rel"}
            | {"rel": [float(x) for x in compare(r, ref, at=hd)["rel"]]}
            for k, r in ((f"n_depths {n_rec}", same), (f"n_depths {2 * n_rec - 1}", mid))}
        if self.quick:
            ftols, atols = [1e-2, 1e-4], [1e-1, 1e-3]
            cand = {2 * n_rec - 1: [(1e-2, 1e-2)]}
        else:
            ftols, atols = [1e-1, 1e-2, 1e-3, 1e-4, 1e-5], [1.0, 1e-1, 1e-2, 1e-3, 1e-4]
            grid = [(f, a) for f in (1e-1, 1e-2, 1e-3) for a in (1e-1, 1e-2, 1e-3)]
            cand = {2 * n_rec - 1: grid, 4 * n_rec - 3: grid}
            if self.lean:
                ftols, atols = [1e-1, 1e-2, 1e-3, 1e-5], [1e-1, 1e-2, 1e-3]
                grid = [(1e-2, 1e-2), (1e-2, 1e-3)]
                cand = {2 * n_rec - 1: grid, 4 * n_rec - 3: grid}
        qs = []
        for ft in ftols:
            for at in atols:
                d = with_keys(base, {"protocol.relax_ftol": ft, "protocol.archimedes_tol": at})
                row = self.runner.run(d, f"qs ftol {ft:g} atol {at:g}")
                # the tolerances alone (same depth steps), and the deliverable
                self.add("relax_tol", "relax_ftol,archimedes_tol", f"{ft:g},{at:g}", row, same,
                         f"base n_depths {n_rec}")
                r = self.add("quasistatic", "n_depths,relax_ftol,archimedes_tol",
                             f"{n_rec},{ft:g},{at:g}", row, ref, "base", at=hd)
                qs.append((r, d))
        for nd, grid in cand.items():  # finer depth steps, recording the headline depths too
            for ft, at in grid:
                d = with_keys(base, {"protocol.relax_ftol": ft, "protocol.archimedes_tol": at,
                                     "protocol.n_depths": nd})
                row = self.runner.run(d, f"qs n_depths {nd} ftol {ft:g} atol {at:g}")
                r = self.add("quasistatic", "n_depths,relax_ftol,archimedes_tol",
                             f"{nd},{ft:g},{at:g}", row, ref, "base", at=hd)
                qs.append((r, d))
        # dynamics: scan the speed (factors of the auto speed), fastest first; a mode's scan
        # stops at the first run within 2 %, and one slower factor is run to confirm
        v_auto = Scene.from_config(parse_config(with_keys(base, {"protocol.mode": "dynamic"}))
                                   ).speed()
        self.extra["auto_speed_a_per_tau"] = v_auto
        dyn = []
        scans = {True: [30, 10, 5, 3, 2, 1], False: [100, 30, 10, 3, 1]}
        if self.quick:
            scans = {True: [100, 10], False: [100, 30]}
        elif self.lean:
            scans = {True: [3, 2, 1.5, 1], False: []}
        for ramp in (True, False):
            # s: skip a run predicted to cost more (constant speed is the expensive one)
            budget = 30.0 if self.quick else (250.0 if ramp else 450.0)
            passed = 0
            last = None
            for fac in scans[ramp]:
                if last is not None and last[1] * last[0] / fac > budget:
                    print(f"  dynamic ramp={ramp} x{fac}: skipped (predicted "
                          f"{last[1] * last[0] / fac:.0f} s > budget {budget:.0f} s)")
                    self.extra.setdefault("skipped", []).append(
                        {"ramp": ramp, "factor": fac,
                         "predicted_wall_s": last[1] * last[0] / fac})
                    break
                d = with_keys(base, {"protocol.mode": "dynamic", "protocol.speed": fac * v_auto,
                                     "protocol.speed_ramp": ramp})
                row = self.runner.run(d, f"dyn x{fac} ramp {ramp}")
                r = self.add("dynamic_ramp" if ramp else "dynamic_constant", "speed/auto", fac,
                             row, ref, "base", at=hd)
                dyn.append((r, d))
                if row.get("ok"):
                    last = (fac, row["wall"])
                if r["within_2pct"]:
                    passed += 1
                    if passed >= 2:
                        break
        # the cheapest of each mode within 2 %, re-timed alternately (same process, same load)
        def cheapest(rs):
            good = [x for x in rs if x[0]["within_2pct"]]
            return min(good, key=lambda x: x[0]["wall_s"]) if good else None

        best_qs = cheapest(qs)
        best_ramp = cheapest([x for x in dyn if x[0]["study"] == "dynamic_ramp"])
        best_const = cheapest([x for x in dyn if x[0]["study"] == "dynamic_constant"])
        hl = {"n_recorded_depths": n_rec, "criterion": f"max relative deviation <= {TOL}",
              "depth_range_m": [float(ref["depth"][0]), float(ref["depth"][-1])],
              "n_particles": ref["n_particles"]}
        s = ref["config"].scales
        hl.update(delta_star_m=list(map(float, s.delta_star)), delta_3star_m=float(s.delta_3star),
                  two_delta_3star_m=2 * float(s.delta_3star))
        cands = {"quasistatic": best_qs, "dynamic_ramp": best_ramp,
                 "dynamic_constant": best_const}
        # re-timed: the quasi-static and the ramped dynamic runs (the constant-speed run, if
        # any passed, is too long to repeat: its scan time is used)
        times = {k: [] for k, v in cands.items() if v is not None}
        retime = [k for k in ("quasistatic", "dynamic_ramp") if k in times]
        reps = 1 if (self.quick or self.lean) else 2
        for rep in range(reps):
            for k in retime:
                r, d = cands[k]
                row = self.runner.run(d, f"headline {k} rep {rep}")
                c = compare(row, ref, at=hd)
                times[k].append(row["wall"])
                self.extra.setdefault("headline_rel_per_depth", {})[k] = {
                    "depth_m": [float(x) for x in row["depth"]],
                    "rel": [float(x) for x in c["rel"]],
                    "archimedes": [float(x) for x in row["archimedes"]]}
                print(f"  headline {k} ({r['value']}): wall {row['wall']:.2f} s, err max "
                      f"{c['err_max']:.3g}", flush=True)
        for k, v in cands.items():
            if v is None:
                hl[k] = None
                continue
            r = v[0]
            hl[k] = {"setting": r["value"], "err_max": r["err_max"], "err_rms": r["err_rms"],
                     "max_archimedes": r.get("max_archimedes"), "max_fmax": r.get("max_fmax"),
                     "wall_s_scan": r["wall_s"], "wall_s_retimed": times[k],
                     "wall_s": float(np.median(times[k] + [r["wall_s"]]))}
        if best_qs is not None:
            for k in ("dynamic_ramp", "dynamic_constant"):
                if hl.get(k):
                    hl[f"ratio_{k}_over_quasistatic"] = hl[k]["wall_s"] / hl["quasistatic"]["wall_s"]
        self.extra["headline"] = hl
        print("headline:", json.dumps({k: v for k, v in hl.items()}, default=str), flush=True)
        self._best_dyn = best_ramp or best_const

    # -- n_depths -------------------------------------------------------------------------
    def ndepths(self) -> None:
        print("== n_depths (quasi-static, default tolerances)", flush=True)
        ref, _, _ = self.base_refs()
        n = self.n_ref - 1  # intervals; subsets that land on the reference's depths
        for k in ([1, 2, 6] if self.quick else [1, 2, 4, 6, 8]):
            nd = n // k + 1
            row = self.runner.run(with_keys(self.base, {"protocol.n_depths": nd}),
                                  f"n_depths {nd}")
            self.add("n_depths", "n_depths", nd, row, ref, "base")

    # -- dt ---------------------------------------------------------------------------------
    def dt(self) -> None:
        print("== dt_safety (dynamic)", flush=True)
        v = self._speed_for_dt()
        vals = [0.25, 1.0, 1.9] if self.quick else ([0.5, 1.0, 1.9] if self.lean
                                                   else [0.25, 0.5, 1.0, 1.9])
        d0 = with_keys(self.base, {"protocol.mode": "dynamic", "protocol.speed": v,
                                   "protocol.speed_ramp": True})
        ref, _, hd = self.base_refs()
        rows = []
        for s in vals:
            rows.append((s, self.runner.run(with_keys(d0, {"integrator.dt_safety": s}),
                                            f"dt_safety {s}")))
        okr = [s for s, r in rows if r.get("ok")]
        if not okr:
            for s, r in rows:
                self.add("dt_safety_vs_qs", "dt_safety", s, r, ref, "base", at=hd)
            return
        finest = min(okr)
        fr = dict(rows)[finest]
        for s, r in rows:
            self.add("dt_safety", "dt_safety", s, r, fr, f"dt_safety {finest}")
            self.add("dt_safety_vs_qs", "dt_safety", s, r, ref, "base", at=hd)
        self.extra["dt_speed_a_per_tau"] = v

    def _speed_for_dt(self) -> float:
        hl = self.extra.get("headline", {})
        r = hl.get("dynamic_ramp") if hl else None
        v_auto = Scene.from_config(parse_config(with_keys(self.base, {"protocol.mode":
                                                                      "dynamic"}))).speed()
        if r:
            fac = float(r["setting"])
        else:  # the slowest ramped factor that ran, else 10
            tried = [x["value"] for x in self.rows if x["study"] == "dynamic_ramp" and x["ok"]]
            fac = float(min(tried)) if tried else 10.0
        return fac * v_auto

    # -- tuned: both modes at their cheapest, dynamics with its largest harmless time step ----
    def tuned(self) -> None:
        """The headline pair again, each mode at its cheapest within 2 %: the quasi-static
        run of the headline, and the ramped dynamic run at the largest dt_safety of the dt
        study that stayed within 2 % (the time step hardly changes a damped run's force, so a
        fair comparison lets dynamics take it); re-timed alternately, in this process."""
        print("== tuned: quasi-static against ramped dynamics at its largest dt_safety", flush=True)
        hl = self.extra.get("headline") or {}
        if not hl.get("quasistatic") or not hl.get("dynamic_ramp"):
            print("  no headline pair to re-time")
            return
        ok_dt = [r for r in self.rows if r["study"] == "dt_safety_vs_qs" and r["within_2pct"]]
        if not ok_dt:
            print("  no dt_safety within 2 %")
            return
        dts = max(float(r["value"]) for r in ok_dt)
        ref, _, hd = self.base_refs()
        nd, ft, at = hl["quasistatic"]["setting"].split(",")
        dq = with_keys(self.base, {"protocol.n_depths": int(nd), "protocol.relax_ftol": float(ft),
                                   "protocol.archimedes_tol": float(at)})
        v = float(hl["dynamic_ramp"]["setting"]) * self.extra["auto_speed_a_per_tau"]
        dd = with_keys(self.base, {"protocol.mode": "dynamic", "protocol.speed": v,
                                   "protocol.speed_ramp": True, "integrator.dt_safety": dts})
        res = {"quasistatic": [], "dynamic_ramp": []}
        errs = {}
        for rep in range(1 if self.quick else 2):
            for k, d in (("quasistatic", dq), ("dynamic_ramp", dd)):
                row = self.runner.run(d, f"tuned {k} rep {rep}")
                c = compare(row, ref, at=hd)
                res[k].append(row["wall"])
                errs[k] = c["err_max"]
                print(f"  tuned {k}: wall {row['wall']:.2f} s, err max {c['err_max']:.3g}",
                      flush=True)
        t = {k: float(np.median(v)) for k, v in res.items()}
        self.extra["tuned"] = {"quasistatic_setting": hl["quasistatic"]["setting"],
                               "dynamic_ramp_speed_factor": hl["dynamic_ramp"]["setting"],
                               "dynamic_dt_safety": dts, "wall_s": res, "median_wall_s": t,
                               "err_max": errs,
                               "ratio": t["dynamic_ramp"] / t["quasistatic"]}
        print("tuned:", self.extra["tuned"], flush=True)

    # -- gravity, contact -----------------------------------------------------------------
    def gravity(self) -> None:
        print("== gravity linear / tilted (quasi-static)", flush=True)
        rows = {g: self.runner.run(with_keys(self.base, {"physics.gravity": g,
                                                         "protocol.n_depths": self.n_knob}),
                                   f"gravity {g}") for g in ("tilted", "linear")}
        for g, r in rows.items():
            self.add("gravity", "physics.gravity", g, r, rows["tilted"], "gravity tilted",
                     theory=True)

    def contact(self) -> None:
        print("== contact on / off (quasi-static, deep)", flush=True)
        rows = {c: self.runner.run(with_keys(self.base, {"physics.contact": c,
                                                         "protocol.n_depths": self.n_knob}),
                                   f"contact {c}") for c in ("on", "off")}
        for c, r in rows.items():
            self.add("contact", "physics.contact", c, r, rows["on"], "contact on")

    # -- spacing --------------------------------------------------------------------------
    def spacing(self) -> None:
        print("== lattice spacing l_c/a (quasi-static, default tolerances)", flush=True)
        vals = [2.0, 2.5] if self.quick else [2.0, 2.5, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0]
        cap = 60.0 if self.quick else 300.0  # s: stop refining when a run is predicted to cost more
        rows = []
        for q in vals:
            # R/a >= 10 is required: R/l_c = 5 lets l_c/a start at 2
            d = scene_dict(lc_over_a=q, R_over_lc=5.0, depth_over_d3=1.0, margin_lc=2.0,
                           indenter_radius=LC, n_depths=13)
            if rows and rows[-1][1].get("ok"):
                q0, r0 = rows[-1]
                # FIRE iterations grow ~ with the side, the step cost ~ with N: wall ~ (l_c/a)^3
                pred = r0["wall"] * (q / q0) ** 3
                if pred > cap:
                    print(f"  l_c/a = {q}: skipped (predicted {pred:.0f} s > {cap:.0f} s)")
                    self.extra["spacing_skipped"] = {"lc_over_a": q, "predicted_wall_s": pred,
                                                     "n_particles": parse_config(d).n_particles}
                    break
            rows.append((q, self.runner.run(d, f"l_c/a {q}")))
        good = [(q, r) for q, r in rows if r.get("ok")]
        qref, ref = good[-1]
        for q, r in rows:
            self.add("spacing", "lc_over_a", q, r, ref, f"l_c/a {qref}", theory=True)


# ---------------------------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------------------------

COLUMNS = ["study", "knob", "value", "mode", "n_particles", "wall_s", "steps", "speed_a_per_tau",
           "err_max", "err_rms", "n_compared", "reference", "within_2pct", "max_archimedes",
           "max_fmax", "c3_ratio", "c3_uncertainty", "c3_n_points", "ok", "failure"]


def pareto(points):
    """Indices of the non-dominated points (lower time and lower error)."""
    idx = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in idx:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def write(rows, extra, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "accuracy_cost.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v)
                        for k, v in r.items()})
    with open(out / "accuracy_results.json", "w") as fh:
        json.dump({"rows": rows, **extra}, fh, indent=1, default=str)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover
        print("matplotlib missing: no plot")
        return
    # filled: error against the base scene's converged quasi-static reference (the headline
    # runs, n_depths, dt_safety against quasi-static); hollow: against the most refined run
    # of the knob (other scenes); each knob's own reference (error 0) is left out
    pts = [r for r in rows if r["study"] not in ("reference",) and r.get("ok")
           and np.isfinite(r["err_max"]) and r["err_max"] > 1e-12]
    fig, ax = plt.subplots(figsize=(8, 5.5))
    marks = {"quasistatic": "o", "dynamic_ramp": "^", "dynamic_constant": "v",
             "n_depths": "s", "dt_safety_vs_qs": "D", "dt_safety": "D", "gravity": "P",
             "contact": "X", "spacing": "*"}
    colors = {k: f"C{i}" for i, k in enumerate(marks)}
    colors["dt_safety"] = colors["dt_safety_vs_qs"]
    for st, mk in marks.items():
        sel = [r for r in pts if r["study"] == st]
        if not sel:
            continue
        base = sel[0]["reference"] == "base"
        lab = st + ("" if base else f" (vs {sel[0]['reference']})")
        ax.scatter([r["wall_s"] for r in sel], [r["err_max"] for r in sel], marker=mk,
                   s=46, label=lab, alpha=0.85, edgecolors=colors[st],
                   facecolors=colors[st] if base else "none")
    comparable = [r for r in pts if r["reference"] == "base"]
    f = pareto([(r["wall_s"], r["err_max"]) for r in comparable])
    fr = [comparable[i] for i in f]
    if fr:
        xs = [r["wall_s"] for r in fr] + [max(r["wall_s"] for r in pts) * 1.5]
        ys = [r["err_max"] for r in fr] + [fr[-1]["err_max"]]
        ax.step(xs, ys, where="post", color="k", lw=1.2,
                label="Pareto front (filled points)")
    ax.axhline(TOL, color="grey", ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.text(0.99, TOL * 1.15, "2 %", color="grey", ha="right", transform=ax.get_yaxis_transform())
    ax.set_xlabel("wall time of the run (s, one thread)")
    ax.set_ylabel("max relative deviation of F over the recorded depths")
    ax.set_title("What accuracy costs in time (mdfilm, small scenes)")
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(out / "accuracy_pareto.png", dpi=130)
    plt.close(fig)
    try:
        extra["headline_ranges"] = headline_ranges(rows, extra)
    except Exception as e:  # pragma: no cover - post-processing must not lose the results
        extra["headline_ranges"] = {"error": str(e)}
    extra["pareto_front"] = [{k: r[k] for k in ("study", "knob", "value", "wall_s", "err_max")}
                             for r in fr]
    with open(out / "accuracy_results.json", "w") as fh:
        json.dump({"rows": rows, **extra}, fh, indent=1, default=str)


def _curve(r):
    c = r["curve"]
    return {"ok": True, "depth": np.asarray(c["depth_m"]), "force": np.asarray(c["force_N"]),
            "archimedes": np.asarray(c["archimedes"])}


def headline_ranges(rows: list[dict], extra: dict) -> dict:
    """The headline redone from the stored curves for two depth ranges: the records up to
    delta_*** (where the quasi-static curve is single-valued) and all of them (up to the
    deepest depth, where it is not: see ACCURACY.md). For each range and mode, the cheapest
    run within 2 % at every headline depth of the range (wall time of its scan run)."""
    hl = extra.get("headline")
    refs = {r["value"]: r for r in rows if r["study"] == "reference" and "curve" in r}
    if not hl or "base" not in refs:
        return {}
    ref = _curve(refs["base"])
    same = [v for k, v in refs.items() if k.startswith("base n_depths")]
    n_rec = hl["n_recorded_depths"]
    hd = _curve(refs[f"base n_depths {n_rec}"])["depth"] if f"base n_depths {n_rec}" in refs \
        else ref["depth"]
    out = {}
    for name, hi in (("to_delta_3star", hl["delta_3star_m"]), ("to_max_depth", None)):
        res = {"max_depth_m": float(hd[hd <= hi].max()) if hi else float(hd.max()),
               "n_depths": int((hd <= hi).sum()) if hi else int(len(hd))}
        for mode in ("quasistatic", "dynamic_ramp", "dynamic_constant"):
            cands = []
            for r in rows:
                if r["study"] != mode or "curve" not in r:
                    continue
                c = compare(_curve(r), ref, hi=hi, at=hd)
                cands.append({"setting": r["value"], "wall_s": r["wall_s"],
                              "err_max": c["err_max"], "err_rms": c["err_rms"],
                              "max_archimedes": r.get("max_archimedes"),
                              "ok": c["err_max"] <= TOL})
            good = [c for c in cands if c["ok"]]
            res[mode] = min(good, key=lambda c: c["wall_s"]) if good else None
            res[mode + "_best_error"] = min(cands, key=lambda c: c["err_max"]) if cands else None
        q = res["quasistatic"]
        for mode in ("dynamic_ramp", "dynamic_constant"):
            if q and res[mode]:
                res[f"ratio_{mode}_over_quasistatic"] = res[mode]["wall_s"] / q["wall_s"]
        out[name] = res
    return out


def _g(x, fmt=".3g"):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—" if x is None else ("inf" if x == math.inf else "nan")
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return str(x)
    return str(x) if isinstance(x, int) else format(x, fmt)


def tables(rows: list[dict], extra: dict) -> str:
    """Markdown tables of the results (for docs/ACCURACY.md)."""
    out = []

    def table(title, sel, cols):
        if not sel:
            return
        out.append(f"\n**{title}**\n")
        out.append("| " + " | ".join(c[0] for c in cols) + " |")
        out.append("|" + "---|" * len(cols))
        for r in sel:
            out.append("| " + " | ".join(_g(c[1](r)) for c in cols) + " |")

    std = [("value", lambda r: r["value"]), ("wall (s)", lambda r: r["wall_s"]),
           ("max err", lambda r: r["err_max"]), ("rms err", lambda r: r["err_rms"]),
           ("max abs(F-ρgV)/F", lambda r: r.get("max_archimedes")),
           ("≤ 2 %", lambda r: "yes" if r["within_2pct"] else "no")]
    by = lambda st: [r for r in rows if r["study"] == st]  # noqa: E731
    table("references (tight quasi-static: relax_ftol 1e-8, archimedes_tol 1e-7)",
          by("reference"), [("run", lambda r: r["value"]), ("wall (s)", lambda r: r["wall_s"]),
                            ("steps", lambda r: r["steps"]), ("N", lambda r: r["n_particles"])])
    table("FIRE tolerances alone: relax_ftol, archimedes_tol at 13 depths, against the tight "
          "run with the same 13 depth steps", by("relax_tol"), std)
    table("quasi-static candidates: n_depths, relax_ftol, archimedes_tol, against the 49-depth "
          "reference at the 13 headline depths", by("quasistatic"), std)
    table("damped dynamics, speed ramped with depth (speed = factor x auto)", by("dynamic_ramp"),
          std + [("steps", lambda r: r["steps"])])
    table("damped dynamics, constant speed (the paper's protocol)", by("dynamic_constant"),
          std + [("steps", lambda r: r["steps"])])
    table("n_depths (default tolerances) against the 49-depth reference at each run's depths",
          by("n_depths"), std)
    table("dt_safety (dynamic, ramped), against the smallest dt_safety", by("dt_safety"), std)
    table("dt_safety (dynamic, ramped), against the quasi-static reference",
          by("dt_safety_vs_qs"), std)
    extra_c3 = std + [("C_III / theory", lambda r: r.get("c3_ratio")),
                      ("N", lambda r: r["n_particles"])]
    table("gravity (25 depths), against tilted", by("gravity"), extra_c3)
    table("contact (25 depths), against on", by("contact"), std)
    table("lattice spacing l_c/a (R/l_c = 5, 13 depths to delta_***), against the finest",
          by("spacing"), extra_c3)
    hr = extra.get("headline_ranges") or {}
    for name, res in hr.items():
        if not isinstance(res, dict) or "quasistatic" not in res:
            continue
        out.append(f"\n**headline, records up to {res['max_depth_m'] * 1e3:.3g} mm "
                   f"({res['n_depths']} depths)**\n")
        out.append("| mode | cheapest setting within 2 % | wall (s) | max err | "
                   "max abs(F-ρgV)/F | ratio to quasi-static |")
        out.append("|---|---|---|---|---|---|")
        for mode in ("quasistatic", "dynamic_ramp", "dynamic_constant"):
            c = res.get(mode)
            if c is None:
                b = res.get(mode + "_best_error") or {}
                out.append(f"| {mode} | none (best: {_g(b.get('setting'))}, "
                           f"{_g(b.get('err_max'))}) | | | | |")
                continue
            ratio = res.get(f"ratio_{mode}_over_quasistatic")
            out.append(f"| {mode} | {c['setting']} | {_g(c['wall_s'])} | {_g(c['err_max'])} "
                       f"| {_g(c.get('max_archimedes'))} | {_g(ratio) if ratio else '1'} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=None, help="output directory (default docs/)")
    ap.add_argument("--quick", action="store_true", help="smoke run: tinier scene, fewer values")
    ap.add_argument("--only", default=",".join(STUDIES),
                    help="comma-separated studies: " + ",".join(STUDIES))
    ap.add_argument("--keep-work", action="store_true", help="keep the run directories")
    ap.add_argument("--lean", action="store_true",
                    help="trimmed headline: fewer tolerance pairs, ramped dynamics only, one "
                         "re-timing; dt_safety 0.5, 1, 1.9")
    ap.add_argument("--extend", default=None, metavar="JSON",
                    help="start from the rows of an accuracy_results.json (e.g. to add --only tuned)")
    ap.add_argument("--tables", action="store_true",
                    help="print the results in OUT/accuracy_results.json as markdown tables")
    ap.add_argument("--replot", action="store_true",
                    help="only redraw the plot and the csv from OUT/accuracy_results.json")
    args = ap.parse_args(argv)
    if args.tables:
        out = args.out or ROOT / "docs"
        data = json.loads((out / "accuracy_results.json").read_text())
        print(tables(data.pop("rows"), data))
        return 0
    if args.replot:
        out = args.out or ROOT / "docs"
        data = json.loads((out / "accuracy_results.json").read_text())
        rows = data.pop("rows")
        for r in rows:
            for k in ("err_max", "err_rms"):
                r[k] = float(r[k])
        write(rows, data, out)
        print(f"redrew {out}/accuracy_pareto.png")
        return 0
    out = args.out or (Path(tempfile.mkdtemp(prefix="mdfilm_accuracy_quick_")) if args.quick
                       else ROOT / "docs")
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    for s in only:
        if s not in STUDIES:
            ap.error(f"unknown study {s!r}; choose from {', '.join(STUDIES)}")
    work = Path(tempfile.mkdtemp(prefix="mdfilm_accuracy_"))
    up0 = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print(f"uptime: {up0}\nNUMBA_NUM_THREADS = {os.environ['NUMBA_NUM_THREADS']}", flush=True)
    st = Study(args.quick, work, lean=args.lean)
    try:
        rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                             text=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "mdfilm"],
                               capture_output=True, text=True).stdout.strip()
        st.extra["git"] = {"head": rev, "mdfilm_modified": dirty.splitlines()}
    except OSError:  # pragma: no cover
        pass
    if args.extend:  # continue a study: its rows and results are kept, its references reused
        data = json.loads(Path(args.extend).read_text())
        st.rows = data.pop("rows")
        st.extra = data
        for r in st.rows:
            if r["study"] == "reference" and "curve" in r:
                c = _curve(r)
                c.update(n_particles=r["n_particles"], wall=r["wall_s"], steps=r["steps"])
                st.ref_cache[r["value"]] = c
    # compile (or load) the kernels outside the timings: one short run of each mode
    warm = scene_dict(lc_over_a=2.5, R_over_lc=4.0, depth_over_d3=0.3, n_depths=2, margin_lc=2.0)
    st.runner.run(warm, "warm-up quasistatic")
    st.runner.run(with_keys(warm, {"protocol.mode": "dynamic", "protocol.speed": 0.01}),
                  "warm-up dynamic")
    t0 = time.perf_counter()
    for s in STUDIES:
        if s in only:
            getattr(st, s)()
            up = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
            st.extra.setdefault("uptime", {})[s] = up
            print(f"uptime after {s}: {up}", flush=True)
            write(st.rows, st.extra, out)  # partial results survive an interruption
    st.extra.update(uptime_start=up0, total_wall_s=time.perf_counter() - t0,
                    machine=platform.node(), python=sys.version.split()[0],
                    numba_threads=os.environ["NUMBA_NUM_THREADS"], quick=args.quick,
                    date=time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()))
    write(st.rows, st.extra, out)
    print(f"wrote {out}/accuracy_cost.csv, accuracy_results.json, accuracy_pareto.png "
          f"(total {st.extra['total_wall_s']:.0f} s)")
    if not args.keep_work:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
