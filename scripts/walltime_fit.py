"""Parse the study runs' run.log files: per scene the lattice, the time step, the relaxation
iterations (= force evaluations) per depth and the wall time per depth; fit the iterations per
depth of the wall-time estimate (docs/WALLTIME.md).

    python scripts/walltime_fit.py docs/walltime_runs \
        --check docs/walltime_validation/qs_base/run.log \
        --validate docs/walltime_validation/{qs,R8_*,final_*}/run.log --json docs/walltime_fit.json

docs/walltime_runs: the run.log files of the regime-IV study (/work/wt-study/runs/regime4,
21:19 UTC 2026-12-17; term lines and tracebacks left out); docs/walltime_validation: the
validation runs of docs/WALLTIME.md.
"""
from __future__ import annotations

import argparse
import datetime as dt
import json
import re
from pathlib import Path

import numpy as np

from mdfilm.io.walltime import tolerance_f_init

_TS = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d) (.*)$")
_PAT = {
    "lattice": re.compile(r"lattice (\d+) x (\d+), spacing a = ([\d.]+) (um|mm)"),
    "particles": re.compile(r"particles: (\d+) \((\d+) sheet.*= ([\d.]+) a"),
    "dt": re.compile(r"dt = ([\d.e+-]+) tau .*omega_max = ([\d.e+-]+)/tau"),
    "header_ms": re.compile(r"then ([\d.e+-]+) ms per force evaluation"),
    "est": re.compile(r"estimated wall time: ~([\d.]+) (s|min|h)"),
    "lc": re.compile(r"scales: l_c = ([\d.]+) (um|mm), l_curv = ([\d.]+) (um|mm)"),
    "ftol": re.compile(r"FIRE to max force < ([\d.e+-]+) gamma a"),
    "gY": re.compile(r"gamma/Y = ([\d.e+-]+), R/l_c = ([\d.e+-]+)"),
    "lcurv": re.compile(r"max depth .* = ([\d.]+) l_curv"),
    "flat": re.compile(r"flat relaxation: (\d+) iterations"),
    "record": re.compile(r"record (\d+)/(\d+) \[\w+\]: depth ([\d.e+-]+) m.* n_iter (\d+), "
                         r"fmax ([\d.e+-]+) gamma a, converged (\d)"),
    "done": re.compile(r"done: .* in ([\d.]+) (s|min|h)"),
    "indenting": re.compile(r"indenting: "),
}
_LEN = {"um": 1e-6, "mm": 1e-3}
_UNIT = {"s": 1.0, "min": 60.0, "h": 3600.0}


def parse(log: Path) -> dict:
    """One run.log (the first attempt only: a resume appends a second header)."""
    out = {"name": log.parent.name, "records": []}
    t_prev = None
    for line in log.read_text().splitlines():
        m = _TS.match(line)
        if not m:
            continue
        t = dt.datetime.fromisoformat(m.group(1)).timestamp()
        s = m.group(2)
        if s.startswith("resuming"):
            break
        for k, p in _PAT.items():
            g = p.search(s)
            if not g:
                continue
            if k == "lattice":
                out.update(nx=int(g[1]), ny=int(g[2]), a=float(g[3]) * _LEN[g[4]])
            elif k == "particles":
                out.update(n=int(g[1]), n_sheet=int(g[2]), R_a=float(g[3]))
            elif k == "lc":
                out.update(lc=float(g[1]) * _LEN[g[2]], l_curv=float(g[3]) * _LEN[g[4]])
            elif k == "ftol":
                out["ftol"] = float(g[1])
            elif k == "dt":
                out.update(dt=float(g[1]), omega=float(g[2]))
            elif k == "header_ms":
                out["header_ms"] = float(g[1])
            elif k == "est":
                out["header_est_s"] = float(g[1]) * _UNIT[g[2]]
            elif k == "gY":
                out.update(gamma_over_Y=float(g[1]), R_lc=float(g[2]))
            elif k == "lcurv":
                out["max_depth_lcurv"] = float(g[1])
            elif k == "flat":
                out["flat_iter"] = int(g[1])
            elif k == "indenting":
                t_prev = t
            elif k == "record":
                out["records"].append({"k": int(g[1]), "n": int(g[2]), "depth": float(g[3]),
                                       "n_iter": int(g[4]), "converged": int(g[6]),
                                       "wall": t - t_prev})
                t_prev = t
            elif k == "done":
                out["wall_s"] = float(g[1]) * _UNIT[g[2]]
            break
    out["model"] = "_".join(out["name"].split("_")[-2:])
    return out


def summarise(runs: list[dict]) -> list[dict]:
    rows = []
    for r in runs:
        recs = r["records"]
        if not recs:
            continue
        it = np.array([x["n_iter"] for x in recs], float)
        wall = np.array([x["wall"] for x in recs], float)
        rows.append({
            "name": r["name"], "model": r["model"], "n": r.get("n"), "nx": r.get("nx"),
            "ny": r.get("ny"), "R_a": r.get("R_a"), "dt": r.get("dt"),
            "finished": "wall_s" in r, "n_records": len(recs), "n_planned": recs[0]["n"],
            "iter_total": int(it.sum()), "iter_median": float(np.median(it)),
            "iter_first": int(it[0]), "iter_per_depth": it.astype(int).tolist(),
            "unconverged": int(sum(1 - x["converged"] for x in recs)),
            "wall_records_s": float(wall.sum()),
            "ms_per_iter_run": 1e3 * float(wall.sum() / it.sum()),
            "header_ms": r.get("header_ms"), "header_est_s": r.get("header_est_s"),
            "wall_s": r.get("wall_s"), "flat_iter": r.get("flat_iter")})
    return rows


#: the film x liquid model combinations of the study (run directory suffixes)
MODELS = ("lat_spr", "lat_area", "tf_spr", "tf_area")
#: FIRE's tolerance factor ln(F_INIT/ftol) / ln(F_INIT/1e-3): F_INIT from the relax_tol rows
#: of docs/accuracy_cost.csv (see mdfilm.io.walltime.tolerance_f_init)
FTOL_REF = 1e-3


def table(runs: list[dict], f_init: float) -> dict:
    """One row per recorded depth (and one per flat relaxation, depth 0)."""
    cols = {k: [] for k in ("name", "model", "lca", "d", "first", "flat", "n", "ok", "t")}
    for r in runs:
        t = np.log(f_init / r["ftol"]) / np.log(f_init / FTOL_REF)
        recs = [{"k": 0, "depth": 0.0, "n_iter": r["flat_iter"], "converged": 1}] + r["records"]
        for x in recs:
            for k, v in (("name", r["name"]), ("model", MODELS.index(r["model"])),
                         ("lca", r["lc"] / r["a"]), ("d", x["depth"] / r["l_curv"]),
                         ("first", x["k"] == 1), ("flat", x["k"] == 0), ("n", x["n_iter"]),
                         ("ok", x["converged"] == 1), ("t", t)):
                cols[k].append(v)
    return {k: np.array(v) for k, v in cols.items()}


def log_model(th: np.ndarray, tb: dict) -> np.ndarray:
    """ln n = ln A_m + alpha ln(l_c/a) + ln T(ftol) + ln(1 + (d/(d_m l_curv))^p_m)
    + ln(first-depth factor) + ln(flat factor)."""
    m = tb["model"]
    c, dc, p = th[0:4][m], th[4:8][m], th[8:12][m]
    alpha, lfirst, lflat = th[12:15]
    grow = np.log1p(np.exp(np.clip(p * (np.log(np.maximum(tb["d"], 1e-300)) - dc), -50, 50)))
    return (c + alpha * np.log(tb["lca"]) + np.log(tb["t"]) + np.where(tb["flat"], 0.0, grow)
            + lfirst * tb["first"] + lflat * tb["flat"])


def fit(runs: list[dict], f_init: float) -> tuple[np.ndarray, float]:
    """Least squares on ln(evaluations) per depth (converged depths only: a depth stopped at
    the iteration cap says nothing about the count to convergence)."""
    from scipy.optimize import least_squares

    tb = table(runs, f_init)
    used = tb["ok"]
    present = sorted(set(tb["model"][used]))
    th0 = np.r_[np.full(4, 6.0), np.zeros(4), np.full(4, 3.0), 1.5, 1.0, -1.0]
    res = least_squares(lambda th: (log_model(th, tb) - np.log(tb["n"]))[used], th0)
    for i in range(4):  # a model combination absent from the data: lat_spr's constants
        if i not in present:
            res.x[[i, 4 + i, 8 + i]] = res.x[[0, 4, 8]]
    return res.x, float(np.std(res.fun))


def total_ratio(th: np.ndarray, run: dict, f_init: float) -> float:
    """Predicted / actual evaluations of a run (its recorded depths and the flat start)."""
    tb = table([run], f_init)
    return float(np.exp(log_model(th, tb)).sum() / tb["n"].sum())


def backtest(th: np.ndarray, run: dict, f_init: float, frac: float = 1.0 / 3.0) -> float:
    """The run-time revision after ``frac`` of the depths: the model's remaining evaluations
    scaled by the median (measured/model) of the last <= 5 depths; predicted/actual."""
    tb = table([run], f_init)
    m, n = np.exp(log_model(th, tb))[1:], tb["n"][1:].astype(float)
    k = max(1, int(round(frac * len(n))))
    r = n[:k] / m[:k]
    s = np.median((r[1:] if k > 1 else r)[-5:])  # as mdfilm.io.walltime.Revision
    return float(s * m[k:].sum() / n[k:].sum())


def validate(log: Path) -> dict:
    """A run.log of this version: the header's estimate against the time from that line to
    "done", and the revision after the record at 1/3 of the run against the time left then."""
    est, rev, done, hdr, evals = None, [], None, (float("nan"),) * 2, 0
    for line in log.read_text().splitlines():
        m = _TS.match(line)
        if not m:
            continue
        t, s = dt.datetime.fromisoformat(m.group(1)).timestamp(), m.group(2)
        g = _PAT["est"].search(s)
        if g:
            est = (t, float(g[1]) * _UNIT[g[2]])
        g = re.search(r"\(([\d.e+-]+) ms per iteration x ([\d.e+-]+) FIRE evaluations", s)
        if g:
            hdr = (float(g[1]), float(g[2]))
        g = _PAT["flat"].search(s) or _PAT["record"].search(s)
        if g:
            evals += int(g[1] if s.startswith("flat") else g[4])
        g = re.search(r"^remaining ~([\d.]+) (s|min|h)", s)
        if g:
            rev.append((t, float(g[1]) * _UNIT[g[2]]))
        if s.startswith("done:"):
            done = t
    k = max(1, int(round(len(rev) / 3.0)))
    t_k, left_k = rev[k - 1]
    return {"log": str(log), "header_estimate_s": est[1], "actual_s": done - est[0],
            "ratio": est[1] / max(done - est[0], 1.0), "revision_at": k,
            "revised_remaining_s": left_k, "actual_remaining_s": done - t_k,
            "revision_ratio": left_k / max(done - t_k, 1.0), "header_ms_per_iter": hdr[0],
            "header_evals": hdr[1], "evals": evals,
            "run_ms_per_eval": 1e3 * (done - est[0]) / max(evals, 1)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--check", nargs="*", default=[], help="run.log files to check (not fit)")
    ap.add_argument("--accuracy-csv", default="docs/accuracy_cost.csv")
    ap.add_argument("--validate", nargs="*", default=[], help="run.log files of this version")
    ap.add_argument("--json")
    a = ap.parse_args()
    f_init = tolerance_f_init(Path(a.accuracy_csv))
    logs = sorted(p for d in a.dirs for p in Path(d).glob("*/run.log"))
    runs = [r for r in (parse(p) for p in logs) if r["records"]]
    th, rms = fit(runs, f_init)
    names = ["lnA_" + m for m in MODELS] + ["lnd_" + m for m in MODELS] + \
        ["p_" + m for m in MODELS] + ["alpha", "ln_first", "ln_flat"]
    print(f"F_INIT = {f_init:.3g} gamma a; fit (rms of ln n per depth {rms:.3f}, "
          f"{int(table(runs, f_init)['ok'].sum())} depths, {len(runs)} runs):")
    print("  " + ", ".join(f"{k} = {v:.4g}" for k, v in zip(names, th)))
    out = {"f_init": f_init, "theta": dict(zip(names, th.tolist())), "rms_ln": rms,
           "runs": []}
    for r in runs:
        same = [x for x in runs if x["model"] == r["model"]]
        loo = (total_ratio(fit([x for x in runs if x is not r], f_init)[0], r, f_init)
               if len(same) > 1 else float("nan"))  # LOO needs another run of its model
        row = {"name": r["name"], "n": r["n"], "finished": "wall_s" in r,
               "in_sample": total_ratio(th, r, f_init), "loo": loo,
               "revision_third": backtest(th, r, f_init)}
        out["runs"].append(row)
        print(f"  {r['name']:30s} N={r['n']:6d} evals pred/actual {row['in_sample']:.2f} "
              f"(leave-one-out {loo:.2f}); revision at 1/3: remaining pred/actual "
              f"{row['revision_third']:.2f}")
    for p in a.check:
        r = parse(Path(p))
        r["model"] = "lat_spr"
        print(f"  check {p}: evals pred/actual {total_ratio(th, r, f_init):.2f}, revision at "
              f"1/3 {backtest(th, r, f_init):.2f}")
    out["validation"] = []
    for p in a.validate:
        v = validate(Path(p))
        out["validation"].append(v)
        print(f"  validate {p}: header ~{v['header_estimate_s']:.0f} s, actual "
              f"{v['actual_s']:.0f} s (ratio {v['ratio']:.2f}); after record "
              f"{v['revision_at']}: ~{v['revised_remaining_s']:.0f} s left, actual "
              f"{v['actual_remaining_s']:.0f} s (ratio {v['revision_ratio']:.2f}); evals "
              f"modelled {v['header_evals']:.4g} / run {v['evals']}, ms per iteration "
              f"measured {v['header_ms_per_iter']:.3g} / run {v['run_ms_per_eval']:.3g}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
