#!/usr/bin/env python
"""Regime IV study of issue #12: where does the force in excess of the geometric model come from?

R/l_c = 8 film of the validation study (gamma/Y = 1e-3, eps = 8e-4, domain R + 3 l_c), deep
depths only (0.25 -> 2.5 l_curv, log-spaced), with the four model combinations
(``film.model`` lattice / tension_field x ``liquid.model`` springs / area), probe radii l_c,
0.67 l_c and 2a, and l_c/a = 3, 6 (12: estimate only). Each scene is one mdfilm config in
``examples/regime4/`` (generated from ``SCENES`` by ``--write-configs``), run quasi-statically
into ``runs/regime4/<scene>/`` (not committed; resumable from its checkpoint), analysed with
``mdfilm analyze`` (regime fits + force budget), and reported in ``docs/REGIME_IV.md`` with
``docs/regime4_table.csv``, ``docs/regime4_budget.csv``, ``docs/regime4_extrapolation.json``
and the figures ``docs/regime4_*.png``.

    .venv/bin/python scripts/regime4_study.py --write-configs
    .venv/bin/python scripts/regime4_study.py --worker [--only A,B] [--budget-s 1800]
    .venv/bin/python scripts/regime4_study.py --report

``--worker`` runs the scenes (priority order) that are neither finished nor claimed by another
live worker; several workers can run side by side (one numba thread each). A scene whose run
exceeds ``--budget-s`` of wall time is interrupted (its checkpoint kept; ``--worker`` again
resumes it) and, if it has recorded depths, its partial results are analysed as a *truncated*
run (``runs/regime4/<scene>/truncated/``) so that the report can say how far it got.
"""
from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import csv  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from mdfilm.analysis.convergence import excess_split, extrapolate, ratio_at  # noqa: E402
from mdfilm.scenes import Groups  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from validate_regimes import G, _fmt, _uptime  # noqa: E402  (the validation study's)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "regime4"
RUNS = ROOT / "runs" / "regime4"
DOCS = ROOT / "docs"
GAMMA, RHO = 0.072, 1000.0
LC = math.sqrt(GAMMA / (RHO * G))
#: the paper's regime III coefficient C_III = 4.58 (gamma R)^(2/3) (rho g)^(1/3) and delta_***
C3_PREFACTOR = 4.58
D3_OVER_LCURV = 1.37

MODELS = {"lat_spr": ("lattice", "springs"), "tf_spr": ("tension_field", "springs"),
          "lat_area": ("lattice", "area"), "tf_area": ("tension_field", "area")}
MODEL_LABEL = {"lat_spr": "paper's (lattice + springs)", "tf_spr": "tension-field + springs",
               "lat_area": "lattice + area", "tf_area": "tension-field + area"}


@dataclass
class Scene:
    """One scene: R/l_c, l_c/a, probe radius in l_c, model key, depths (l_curv)."""

    R_lc: float
    lc_a: float
    probe_lc: float
    model: str
    priority: int
    n_depths: int = 14
    dmin: float = 0.25
    dmax: float = 2.5
    gY: float = 1e-3
    eps: float = 8e-4
    margin: float = 3.0
    relax_ftol: float = 1e-3
    archimedes_tol: float = 1e-4
    relax_max_iter: int = 60000

    @property
    def name(self) -> str:
        p = f"{self.probe_lc:.2f}".replace(".", "p")
        return f"R{self.R_lc:g}_lca{self.lc_a:g}_probe{p}_{self.model}"

    def si(self) -> dict:
        gr = Groups(self.R_lc, self.lc_a, self.gY, self.eps, self.margin, gamma=GAMMA,
                    rho=RHO, g=G)
        lcurv = gr.curvature_length
        film, liquid = MODELS[self.model]
        return gr.config(indenter_radius=self.probe_lc * LC, depth=self.dmax * lcurv,
                         film={"model": film}, liquid={"model": liquid},
                         protocol={"mode": "quasistatic", "min_depth": self.dmin * lcurv,
                                   "n_depths": self.n_depths, "relax_ftol": self.relax_ftol,
                                   "archimedes_tol": self.archimedes_tol,
                                   "relax_max_iter": self.relax_max_iter},
                         run={"threads": 1})


# Priority 1: what must-show 4 needs (both new models, R/l_c = 8, l_c/a = 3, probes l_c and
# 2a = 0.67 l_c) and the paper's model beside them; 2: l_c/a = 4 and 6 (a -> 0 of the paper's
# model, its 2a = 0.33 l_c probe); 3: the two single swaps; 4: the rest; 5: l_c/a = 12 (80k
# particles: started early in a worker of its own, with a wall-time budget).
SCENES = [
    Scene(8, 3, 1.0, "lat_spr", 1), Scene(8, 3, 1.0, "tf_area", 1),
    Scene(8, 3, 2 / 3, "tf_area", 1), Scene(8, 3, 2 / 3, "lat_spr", 1),
    Scene(8, 6, 1.0, "lat_spr", 2), Scene(8, 6, 1 / 3, "lat_spr", 2),
    Scene(8, 3, 1.0, "tf_spr", 3), Scene(8, 3, 1.0, "lat_area", 3),
    Scene(8, 6, 1.0, "tf_area", 3), Scene(8, 6, 2 / 3, "lat_spr", 4),
    Scene(8, 4, 1.0, "lat_spr", 2), Scene(8, 12, 1.0, "lat_spr", 5),
    # added once the first runs showed the new terms relax in ~10^3-10^4 iterations per depth:
    # the new models' own a -> 0 and probe series, and R/l_c = 16
    Scene(8, 4, 1.0, "tf_area", 3), Scene(8, 6, 1 / 3, "tf_area", 3),
    Scene(16, 3, 1.0, "lat_spr", 3), Scene(16, 3, 1.0, "tf_area", 3),
    Scene(8, 6, 2 / 3, "tf_area", 4), Scene(16, 3, 2 / 3, "tf_area", 4),
    Scene(16, 3, 1.0, "tf_spr", 4), Scene(16, 3, 1.0, "lat_area", 4),
]
SCENES.sort(key=lambda s: s.priority)
BY_NAME = {s.name: s for s in SCENES}


def config_text(sc: Scene) -> str:
    lcurv = LC ** (2 / 3) * (sc.R_lc * LC) ** (1 / 3)
    head = [f"# Regime IV study (issue #12), scene {sc.name}: generated by",
            "#   .venv/bin/python scripts/regime4_study.py --write-configs",
            f"# R/l_c = {sc.R_lc:g}, gamma/Y = {sc.gY:g}, eps = {sc.eps:g}, l_c/a = {sc.lc_a:g}, "
            f"probe radius {sc.probe_lc:.3g} l_c, model {MODEL_LABEL[sc.model]},",
            f"# {sc.n_depths} log-spaced depths {sc.dmin:g} -> {sc.dmax:g} l_curv "
            f"(l_curv = {lcurv * 1e3:.3f} mm), domain R + {sc.margin:g} l_c.", ""]
    out = head
    for t, kv in sc.si().items():
        out.append(f"[{t}]")
        out += [f"{k} = {_fmt(v)}" for k, v in kv.items()]
        out.append("")
    return "\n".join(out)


def write_configs() -> list:
    EXAMPLES.mkdir(parents=True, exist_ok=True)
    paths = []
    for sc in SCENES:
        p = EXAMPLES / f"{sc.name}.toml"
        p.write_text(config_text(sc))
        paths.append(p)
    return paths


# ---------------------------------------------------------------------------------------------
# Running (resumable, several workers side by side)
# ---------------------------------------------------------------------------------------------

def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError:
        return False
    return True


def _claim(rd: Path) -> bool:
    """Claim ``rd`` for this worker (a file holding our pid); a dead worker's claim is stale."""
    rd.mkdir(parents=True, exist_ok=True)
    cp = rd / "worker.pid"
    for _ in range(2):
        try:
            fd = os.open(cp, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                pid = int(cp.read_text().strip() or 0)
            except (OSError, ValueError):
                pid = 0
            if pid and _alive(pid):
                return False
            cp.unlink(missing_ok=True)
            continue
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        return True
    return False


def _meta_path(rd: Path) -> Path:
    return rd / "study_meta.json"


def _run_one(sc: Scene, budget_s: float, log) -> dict:
    from mdfilm.sweep import run_complete

    cfg = EXAMPLES / f"{sc.name}.toml"
    rd = RUNS / sc.name
    meta = json.loads(_meta_path(rd).read_text()) if _meta_path(rd).exists() else {}
    if run_complete(rd) and (rd / "analysis" / "summary.json").exists():
        log(f"{sc.name}: finished before")
        return meta
    resume = (rd / "checkpoint.h5").exists()
    cmd = [str(ROOT / ".venv" / "bin" / "mdfilm"), "run", str(cfg), "--out", str(rd), "-q",
           "--threads", "1"] + (["--resume"] if resume else ["--overwrite"])
    t0 = time.time()
    meta.setdefault("attempts", []).append({"started": time.strftime("%H:%M:%S", time.gmtime()),
                                            "load_before": _uptime(), "resume": resume})
    log(f"{sc.name}: {'resuming' if resume else 'starting'} ({time.strftime('%H:%M:%S')} UTC)")
    # a background shell starts its jobs with SIGINT ignored, and Python then installs no
    # KeyboardInterrupt handler: restore the default so that the budget's SIGINT stops the run
    # cleanly (run.py closes its files and keeps the checkpoint)
    proc = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    interrupted = False
    while proc.poll() is None:
        if time.time() - t0 > budget_s:
            proc.send_signal(signal.SIGINT)  # run.py closes its files and keeps a checkpoint
            interrupted = True
            try:
                proc.wait(timeout=120)
            except subprocess.TimeoutExpired:
                proc.kill()
            break
        time.sleep(5)
    wall = time.time() - t0
    at = meta["attempts"][-1]
    at.update(wall_s=wall, load_after=_uptime(), returncode=proc.returncode,
              interrupted=interrupted)
    meta["wall_time_s"] = sum(a.get("wall_s", 0.0) for a in meta["attempts"])
    if run_complete(rd):
        subprocess.run([str(ROOT / ".venv" / "bin" / "mdfilm"), "analyze", str(rd), "-q",
                        "--no-pictures"], cwd=ROOT)
        meta["status"] = "finished"
    else:
        meta["status"] = "interrupted" if interrupted else f"failed (rc {proc.returncode})"
        salvage(rd, log)
    _meta_path(rd).write_text(json.dumps(meta, indent=1))
    log(f"{sc.name}: {meta['status']} after {wall:.0f} s")
    return meta


def _copy_h5(src: Path, dst: Path) -> None:
    """Copy an HDF5 file whose writer was killed: its consistency flag is still set, so only
    a SWMR read opens it; the copy is a clean file."""
    import h5py

    try:
        shutil.copyfile(src, dst)
        with h5py.File(dst, "r"):
            return
    except OSError:
        pass
    tmp = dst.with_suffix(".copy")
    with h5py.File(src, "r", swmr=True) as a, h5py.File(tmp, "w") as b:
        for k, v in a.attrs.items():
            b.attrs[k] = v
        for k in a:
            a.copy(k, b)
    os.replace(tmp, dst)


def salvage(rd: Path, log) -> None:
    """Analyse the recorded depths of an unfinished run: copies of its ``*.partial`` results
    under their final names in ``rd/truncated/`` (the run itself stays resumable)."""
    tr = rd / "truncated"
    fp, tp = rd / "force.csv.partial", rd / "trajectory.h5.partial"
    if not (fp.exists() and tp.exists()):
        return
    rows = fp.read_text().strip().splitlines()
    if len(rows) < 3:
        return
    tr.mkdir(exist_ok=True)
    shutil.copyfile(fp, tr / "force.csv")
    _copy_h5(tp, tr / "trajectory.h5")
    for extra in ("run.log",):
        if (rd / extra).exists():
            shutil.copyfile(rd / extra, tr / extra)
    r = subprocess.run([str(ROOT / ".venv" / "bin" / "mdfilm"), "analyze", str(tr), "-q",
                        "--no-pictures"], cwd=ROOT, capture_output=True, text=True)
    log(f"{rd.name}: truncated analysis ({len(rows) - 1} depths) rc {r.returncode} "
        f"{r.stderr.strip()[-300:]}")


def worker(only=None, budget_s: float = 1800.0, log=print) -> None:
    for sc in SCENES:
        if only and sc.name not in only:
            continue
        rd = RUNS / sc.name
        if not _claim(rd):
            continue
        try:
            _run_one(sc, budget_s, log)
        finally:
            (rd / "worker.pid").unlink(missing_ok=True)


# ---------------------------------------------------------------------------------------------
# Collecting the runs
# ---------------------------------------------------------------------------------------------

@dataclass
class Result:
    sc: Scene
    dir: Path
    truncated: bool
    s: object
    cfg: object
    x: np.ndarray          # depth / l_curv
    depth: np.ndarray      # m
    F: np.ndarray          # N
    Fgeo: np.ndarray       # N (NaN outside the model's range): the paper's functional
    Fexact: np.ndarray     # N: the geometric model with the exact exposed area (2 pi gamma W)
    Wgeo: np.ndarray       # model edge radius (m)
    n_iter: np.ndarray
    converged: np.ndarray  # 1 where FIRE met both tolerances within relax_max_iter
    W: np.ndarray
    summary: dict
    meta: dict

    @property
    def ratio(self):
        return self.F / self.Fgeo


def collect(log=print) -> list:
    from mdfilm import theory
    from mdfilm.analysis.reader import RunDir
    from mdfilm.io.runfiles import read_force_csv
    from mdfilm.sweep import run_complete

    out = []
    for sc in SCENES:
        rd = RUNS / sc.name
        src, trunc = rd, False
        if not (run_complete(rd) and (rd / "analysis" / "summary.json").exists()):
            src, trunc = rd / "truncated", True
            if not (src / "analysis" / "summary.json").exists():
                log(f"report: {sc.name}: no results")
                continue
        with RunDir(src) as r:
            cfg = r.config
        s = cfg.scales
        cols = read_force_csv(src / "force.csv")
        load = cols["phase"] != "unload"
        cols = {k: np.asarray(v)[load] for k, v in cols.items()}
        depth = np.asarray(cols["depth"], float)
        Fg, Wg = np.full(len(depth), np.nan), np.full(len(depth), np.nan)
        Fx = np.full(len(depth), np.nan)
        for i, d in enumerate(depth):
            try:
                gm = theory.geometric_model(d, s)
                Fg[i], Wg[i] = float(gm.force[0]), float(gm.edge_radius[0])
                # the exact exposed area pi gamma (R^2 - W^2): the edge pulls with 2 pi gamma W
                Fx[i] = float(theory.geometric_model(d, s, exact_area=True).force[0])
            except (RuntimeError, ValueError):
                pass
        meta = json.loads(_meta_path(rd).read_text()) if _meta_path(rd).exists() else {}
        out.append(Result(sc, src, trunc, s, cfg, depth / s.curvature_length, depth,
                          np.asarray(cols["force"], float), Fg, Fx, Wg,
                          np.asarray(cols["n_iter"], float),
                          np.asarray(cols["converged"], float),
                          np.asarray(cols["edge_radius"], float),
                          json.loads((src / "analysis" / "summary.json").read_text()), meta))
    return out


def budget_rows(r: Result) -> list:
    """Per recorded depth: the force budget's numbers and the excess split (SI)."""
    fb = r.summary.get("force_budget") or {}
    rows = []
    for fr in fb.get("frames", []):
        d = fr.get("depth")
        if d is None or not fr.get("force"):
            continue
        i = int(np.argmin(np.abs(r.depth - d)))
        Fg = r.Fgeo[i]
        e = fr.get("edge") or {}
        ins = fr.get("at_edge_inside") or {}
        row = {"scene": r.sc.name, "x": d / r.s.curvature_length, "depth": d,
               "F": fr["force"], "F_geo": Fg, "ratio": fr["force"] / Fg,
               "closes": fr.get("closes"), "max_res": fr.get("max_residual_over_force"),
               "n_iter": r.n_iter[i], "edge_radius": e.get("radius"),
               "model_edge_radius": r.Wgeo[i],
               "tension_over_gamma": e.get("tension_over_gamma"),
               # the horizontal pull of the liquid on the film's edge, 2 pi W T, against the
               # geometric model's 2 pi gamma R (the paper's functional: the plateau force)
               "edge_pull_over_model": None if e.get("pull_outward") is None else
               e["pull_outward"] / r.s.plateau_IV,
               # F/F_geo = (2 pi W T / 2 pi gamma R) x transmission, transmission = (F / 2 pi W
               # T) / (F_geo / 2 pi gamma R): how much vertical force the sheet makes of the
               # edge pull, against the model's sin(alpha). Exact by construction.
               "transmission": None if not e.get("pull_outward") else
               (fr["force"] / e["pull_outward"]) / (Fg / r.s.plateau_IV),
               "F_over_2pi_gamma_W": None if not e.get("radius") else
               fr["force"] / (2 * np.pi * r.s.surface_tension * e["radius"]),
               "angle_deg": e.get("meniscus_angle_force_deg"),
               "model_angle_deg": e.get("model_angle_deg"),
               "u_surface_over_model": (fr.get("energies") or {}).get("u_surface_over_model"),
               "u_gravity_over_model": (fr.get("energies") or {}).get("u_gravity_over_model")}
        mv = e.get("model_vertical_at_edge_over_force")
        if ins and mv is not None and np.isfinite(Fg):
            F = fr["force"]
            sp = excess_split(F, Fg, ins["sheet"] or 0.0, ins["liquid"] or 0.0,
                              ins["gravity"] or 0.0, ins["residual"] or 0.0, mv * F)
            row.update({f"ex_{k}": v / Fg for k, v in sp.items()})
            for t, v in (ins.get("by_term") or {}).items():
                row[f"term_{t}"] = v   # fraction of F carried across the edge by term t
        rows.append(row)
    return rows


def curve_rows(r: Result, r_over_R=(0.25, 0.5)) -> list:
    """From the analysed frames' F(r) curves nearest 1.4 l_curv and the deepest: the vertical
    force carried across r by the sheet's in-plane term, bending and the liquid, and the
    buoyancy inside r, against the model's (units of F_geo)."""
    curves = (r.summary.get("force_budget") or {}).get("curves") or []
    if not curves:
        return []
    picks = {id(max(curves, key=lambda c: c["depth"])): None}
    near = min(curves, key=lambda c: abs(math.log(c["depth"] / (1.4 * r.s.curvature_length))))
    picks[id(near)] = None
    out = []
    for c in sorted([c for c in curves if id(c) in picks], key=lambda c: c["depth"]):
        mf = c.get("model_force")
        if not mf or not c.get("model_r"):
            continue
        rr = np.asarray(c["r"])
        for q in r_over_R:
            r0 = q * r.s.film_radius
            i = int(np.argmin(np.abs(rr - r0)))
            mr = np.asarray(c["model_r"])
            j = int(np.argmin(np.abs(mr - r0)))
            ms = c["model_carried"][j]
            inplane = sum(c["carried"][t][i] for t in ("stretch", "tension_field")
                          if t in c["carried"])
            liq = sum(c["carried"][t][i] for t in ("liquid_springs", "area_liquid",
                                                    "area_regularization") if t in c["carried"])
            out.append({"x": c["depth"] / r.s.curvature_length, "r_over_R": rr[i] / r.s.film_radius,
                        "in_plane": inplane / mf,
                        "bending": c["carried"].get("bending", [0.0] * len(rr))[i] / mf,
                        "liquid": liq / mf, "model_sheet": ms / mf,
                        "gravity": c["gravity"][i] / mf, "model_gravity": (mf - ms) / mf})
    return out


def scene_row(r: Result) -> dict:
    su = r.summary
    s = r.s
    reg, tr = su.get("regimes", {}), su.get("transitions", {})
    d3 = (tr.get("delta_3star") or {}).get("value")
    c3 = (reg.get("III") or {}).get("value")
    ratio = r.ratio
    x3 = d3 / s.curvature_length if d3 else None
    # must-show 4: max F/F_geo from the fitted delta_*** (the predicted one if none) to 2.5
    xlo = x3 if x3 else D3_OVER_LCURV
    sel = (r.x >= xlo * 0.999) & np.isfinite(ratio)
    fb = su.get("force_budget") or {}
    wc = fb.get("worst_frame") or {}
    n = r.n_iter
    row = {"scene": r.sc.name, "model": r.sc.model, "R_lc": r.sc.R_lc, "lc_a": r.sc.lc_a,
           "probe_lc": r.sc.probe_lc, "N": r.cfg.n_particles, "truncated": r.truncated,
           "depths_done": len(r.x), "depths_planned": r.sc.n_depths,
           "x_max": float(r.x.max()), "wall_s": r.meta.get("wall_time_s"),
           "evals_median": float(np.median(n)) if len(n) else None,
           "evals_max": float(n.max()) if len(n) else None,
           "evals_total": float(n.sum()),
           "budget_closes": fb.get("closes_on_every_frame"),
           "worst_residual": wc.get("max_residual_over_force"),
           "not_converged": int(np.sum(r.converged == 0)),
           "C_III": c3, "C_III_pred": s.coeff_III_paper,
           "C_III_ratio": c3 / s.coeff_III_paper if c3 else None,
           "d3_over_lcurv": x3, "d3_ratio": x3 / D3_OVER_LCURV if x3 else None,
           "IV_reason": None if (reg.get("IV") or {}).get("value") else
           (reg.get("IV") or {}).get("reason"),
           "max_ratio_beyond_d3": float(ratio[sel].max()) if sel.any() else None,
           "ratio_beyond_from": xlo}
    for x0 in (0.3, 0.8, 1.0, 1.37, 2.0, 2.5):
        row[f"ratio_{x0:g}"] = ratio_at(r.x, ratio, x0)
        row[f"ratio_exact_{x0:g}"] = ratio_at(r.x, r.F / r.Fexact, x0)
    rx = r.F / r.Fexact
    selx = (r.x >= xlo * 0.999) & np.isfinite(rx)
    row["max_ratio_exact_beyond_d3"] = float(rx[selx].max()) if selx.any() else None
    row["min_ratio_beyond_d3"] = float(ratio[sel].min()) if sel.any() else None
    # F decreasing with depth: the largest relative drop between recorded depths
    dF = np.diff(r.F) / r.F[:-1]
    row["largest_drop"] = float(-dF.min()) if len(dF) and dF.min() < 0 else 0.0
    row["exp_local_1p16_1p4"] = None
    lf = np.log(r.F)
    for i in range(1, len(r.x)):
        if r.x[i - 1] < 1.4 <= r.x[i] * 1.02:
            row["exp_local_1p16_1p4"] = float((lf[i] - lf[i - 1]) /
                                              math.log(r.x[i] / r.x[i - 1]))
    return row


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------

#: The discussion of docs/REGIME_IV.md (written from the tables below; kept here so that
#: ``--report`` regenerates the whole document).
NARRATIVE = """
**What was run.** R/ℓc = 8, with the four model combinations at ℓc/a = 3, the paper's model at
ℓc/a = 3, 4, 6 (and 12, truncated) and probes ℓc, 0.67 ℓc and 0.33 ℓc, and the new models at
ℓc/a = 4 and 6 as far as they got. At R/ℓc = 16 (ℓc/a = 3, 15,048 particles): the four model
combinations with probe ℓc and the tension-field + area models with 0.67 ℓc (the second
session: one run at a time beside the other work, load 2-10; 7-45 min per run). On
the 2-core machine shared with three other helpers (load 8–11) a run got a third to half a core.
The paper's model costs 1.5–12 × 10³ FIRE iterations per depth (median), up to 1.2 × 10⁵ at the
deepest ℓc/a = 6 depths. Those are 75 s – 4 min per run at ℓc/a = 3–4 and 23 min at ℓc/a = 6.
The tension-field + area runs relax like the paper's model down to 1 ℓ_curv (1–3 × 10³ per
depth). From 1.2 ℓ_curv on they crawl: 2.6 × 10⁴, 6.6 × 10⁴ (at the 60,000 cap: |F − ρgV|/F =
5e-4 instead of 1e-4), then 1.2–1.4 × 10⁵ per depth, about 19–22 min per run at ℓc/a = 3. This is the case for
the Newton solver (branch `newton`; not merged here: it was not ready when the runs started,
and there was no time to validate it on these terms). At
ℓc/a = 6 (20,064 particles, 17.9 ms per force evaluation on the loaded machine) a deep depth
would take about 30 min, and the ℓc/a = 6 tension-field + area run was stopped at 0.61
ℓ_curv; its last recorded depth was lost to a kill and a resume. The lattice + area run needs
1.7 × 10⁴ iterations per depth (median) and up to 1.3 × 10⁵. An evaluation count above 60,000
with "converged" means several sub-moves of one depth, each under the cap; the table's
"not converged" column counts the depths where FIRE stopped at the cap. ℓc/a = 12 (80,256 particles) took 62 min for 11 depths to 1.47 ℓ_curv (8.5 min for the
first, 2–10 min for each later one; 0.72 ℓ_curv not converged: fmax 0.08 γa at the cap). On the move to 1.75 ℓ_curv
it stopped at 1.72 ℓ_curv ("a particle moved 27.9 a in 50 steps"). The whole curve would be
≈ 1.5–2 h here. Its 11 depths are analysed as a truncated run. The budget closes (max |res|/F ≤ 2 %) on every analysed
frame of every run at relax_ftol = 1e-3 γa.

**The paper's model: where the excess comes from.** At every circle inside the film, bending
carries < 0.2 % of F, and the liquid's terms carry < 6 % across any circle. The excess is all in
the sheet's in-plane (stretch) force and in the buoyancy. At r = R/4 the sheet carries 1.6× (at
1.2 ℓ_curv) to 2.6× (at 2.5 ℓ_curv) the model's tension-field force 2πγR sin ψ(r), and the
liquid displaced inside R/2 is 1.4–2.1× the model's. The film is pulled into a deeper, wider
shape (U_gravity 2.2–4.2× the model's). What pulls it is read off the edge: the factorisation
F/F_geo = (2πWT/2πγR) × transmission is exact.

- **Edge pull (the liquid springs).** The edge tension is T/γ = 1.14, 1.43 and 2.38 at 0.86,
  1.47 and 2.5 ℓ_curv. The zero-rest-length springs are stretched as the film retracts (ΔR/R =
  0.3 at 2.5 ℓ_curv). The horizontal pull 2πWT is then 1.08, 1.25 and 1.64–1.69 × 2πγR. It is
  the same at ℓc/a = 3, 4, 6 and 12 (1.245, 1.245, 1.260, 1.268 at 1.47 ℓ_curv) and at every
  probe radius: it does not go away as a → 0 (linear extrapolation 1.28 ± 0.005 (fit) ± 0.014
  (form) at 1.47 ℓ_curv, 1.73 ± 0.02 ± 0.05 at 2.5).
  Swapping the sheet alone (tension-field + springs) leaves it unchanged (1.26, 1.65).
- **Transmission (the lattice sheet and the probe).** The vertical force the sheet makes of
  that pull, against the model's sin α, is 1.29 (1.47 ℓ_curv) and 1.41 (2.5) at ℓc/a = 3 with
  probe ℓc. It falls with a (1.27/1.33 at ℓc/a = 4, 1.22/1.22 at 6, 1.17 at 12) and
  extrapolates to 1.13 ± 0.01 ± 0.07 at 1.47 ℓ_curv and 1.03 ± 0.03 ± 0.21 at 2.5. It also falls with the probe
  radius. At ℓc/a = 6 it is 1.22/1.22, 1.14/1.07 and 1.06/0.98 for probes ℓc, 0.67 ℓc and
  0.33 ℓc, while the edge pull stays at 1.26/1.66–1.67. With the smallest probe the paper's
  model is F/F_geo = 1.31 at 1.37 ℓ_curv and 1.63 at 2.5, which is the edge-pull factor (1.26,
  1.66) times a transmission of ≈ 1. So the lattice sheet's and the wide probe's excess is a
  discretisation/probe effect that vanishes in the limit. The tension-field sheet has 1.16/1.13
  at ℓc/a = 3.
- **Shares.** In ln(F/F_geo) at ℓc/a = 3 and probe ℓc, the edge pull is 46 % of the excess at
  1.47 ℓ_curv and 59 % at 2.5; the lattice's transmission is the rest. At ℓc/a = 6 with the
  0.33 ℓc probe the edge pull is ≈ 100 %. As a → 0 and the probe shrinks, the transmission part
  vanishes and the springs' part stays. At fixed probe ℓc the paper's model extrapolates (a → 0)
  to F/F_geo ≈ 1.4 at δ_*** and ≈ 1.8 at 2.5 ℓ_curv; with a small probe it tends
  to the edge-pull factor, ≈ 1.26 at 1.47 ℓ_curv and 1.66 at 2.5, with no plateau. The springs'
  stretched edge is what keeps the force growing. R/ℓc = 16 (ℓc/a = 3, probe ℓc) has the same
  edge-pull factor (1.23 at 1.47, 1.64 at 2.5; T/γ = 1.33, 2.02) and F/F_geo 1.49 at 1.37 and
  2.13 at 2.5.

**Must-show 5 (the paper's model, a → 0).** F/F_geo at δ_*** = 1.37 ℓ_curv, probe ℓc:
1.565, 1.526, 1.490 and 1.445 at ℓc/a = 3, 4, 6 and 12. Linear in a, a → 0 gives **1.41 ± 0.004
(fit) ± 0.03 (form: quadratic 1.45, free power 1.39 with p = 0.79)**. The paper's model does not
approach the geometric model at δ_*** as the lattice is refined. At 2.5 ℓ_curv (ℓc/a ≤ 6) the
extrapolation is 1.79 ± 0.03, and the form is poorly determined (the quadratic gives 1.98). The
excess that survives is the springs' edge pull above.

**The single swaps.** The area liquid alone (lattice + area) keeps T/γ = 1.01–1.11. Its force
has a plateau: F/F_geo 1.31, 1.30, 1.27 at 1.37, 2.0 and 2.5 ℓ_curv (local exponent 0.71 at
1.4 ℓ_curv and falling), and it reached 2.5 ℓ_curv without sliding off.
Regime IV is found, with δ_*** = 1.50 ℓ_curv (1.09 × 1.37) and C_III/pred = 1.09. The plateau
sits about 30 % above the model because the lattice's transmission grows (1.27 → 1.91). The
tension-field sheet alone lowers F/F_geo by 10–20 %, but the springs' edge pull keeps it growing
(1.87 at 2.5 ℓ_curv).

**Both (must-show 4).** Tension-field sheet + area liquid at ℓc/a = 3, probe ℓc:

- C_III/pred = 1.017: yes, within 5 %.
- δ_*** (crossing of the III and IV fits) = 1.10 ℓ_curv = 0.80 ± 0.05 × 1.37 ℓ_curv: just at
  the 20 % limit.
- F/F_geo from δ_*** on: 1.117 (1.23 ℓ_curv), 1.053 (1.47), then 0.90 (1.75) and 0.62 (2.09).

So F ≤ 1.15 F_geo holds wherever there are data, but the force does not plateau. It peaks near
1.2 ℓ_curv and then falls 27 % between two recorded depths. Neither run reached 2.5 ℓ_curv: both
probes stopped at 2.42 ℓ_curv with "a particle moved 14 (17) a in 50 steps", and the film slid
off the probe. The 0.67 ℓc probe peaks lower and earlier: 1.05 at 1.0 ℓ_curv, 0.94 at 1.37. At ℓc/a = 4
(probe ℓc; stopped after 2.09 ℓ_curv, 30 min, one depth not converged) the result is the
same: C_III/pred = 1.019, δ_*** = 1.06 ℓ_curv (0.78 × 1.37: just outside 20 %), F/F_geo = 1.04
at 1.37 ℓ_curv and 0.60 at 2.09. Refining the lattice lowers the peak slightly (1.117 → 1.066)
and leaves the fall as it is.

The budget says why. From 1.47 ℓ_curv on, the contact radius is the probe radius (2.68–2.71 mm
against 2.709 mm): the sheet is vertical at the sphere's equator and hangs from it. The force is then the edge pull, F ≈
2πγW (F/2πγW = 0.96 at 2.09 ℓ_curv). This is the exact-area form of regime IV: the area liquid
pulls with γ per length of the actual edge W, not R. But W retracts faster than either model's
(13.5 mm at 2.09 ℓ_curv, against 16.2 mm in the paper's functional and 15.7 mm with the exact
area), because the sheet wraps the probe. So the plateau
2πγW falls with depth: this finite probe cannot hold the film. The geometric model is for a
point-like probe; the paper's was 0.04 ℓc, and ours is ℓc = 0.5 ℓ_curv. Must-show 4 is
therefore **not met** as stated: no plateau, and no data at 2.5 ℓ_curv. What blocks it is not
an excess force but probe wrapping and slide-off. The area liquid's edge tension, 1.01–1.03 γ
up to 1.47 ℓ_curv, rises to 1.06 γ (1.75) and 1.17 γ (2.09) once ΔR/R > 0.25 in the curved, retracting film.
That rise is not the liquid model's: splitting T on those frames
(`scripts/edge_tension_split.py`) into the exact-area part, the mixed-triangle edge term and
the κ regularisation gives 1.049 + 0.015 + 0.009 at ΔR/R = 0.24 and 1.132 + 0.022 + 0.018 at
0.38, and the exact-area part equals what an exact flat liquid pulls on that frame's own edge
outline (1.044, 1.130). The crumpled edge is 1.3-1.6× longer than 2πW and its angle-averaged
radius exceeds W (the mean radius of the edge particles the budget divides by): T/γ > 1 is the
normalisation, γ per length of the real boundary is right. On a flat hole the weighting's
ratio to an exact liquid is constant to 1e-4 up to ΔR/R = 0.5 (1.027 at R = 12a, 1.014 at 24a:
the jagged edge), and κ = 0.01 adds 0.9 % at ΔR/R = 0.3 (`scripts/edge_weighting_experiment.py`). On 1.2–1.5 ℓ_curv, where the models are comparable, the remaining excess is +5 to +12 %. It is buoyancy from a profile slightly deeper
than the model's, and the edge pull is 0.86–0.95 × 2πγR (W < R).

**R/ℓc = 16 (ℓ_curv = 2.52 ℓc, so probe ℓc = 0.40 ℓ_curv and 0.67 ℓc = 0.26 ℓ_curv).** The film
no longer slides off: both tension-field + area runs reach 2.5 ℓ_curv. Probe ℓc: C_III/pred =
1.004, δ_*** = 1.11 ℓ_curv (0.81 × 1.37), and F/F_geo from δ_*** to 2.5 ℓ_curv is 1.105 at most,
so the letter of must-show 4 (≤ 1.15, δ_*** within 20 %, C_III within 5 %) holds on this film.
But there is no plateau: F/F_geo is 1.07 at 1.37, 0.79 at 2.0 and 0.59 at 2.5 ℓ_curv (F falls
17 % between two recorded depths, 43 % from 1.47 to 2.5 ℓ_curv), and against the exact-area model
0.77 at 2.5. The 0.67 ℓc probe gives the same (0.98, 0.70, 0.60; C_III/pred 0.979, δ_*** 0.76 ×
1.37). The budget at 2.5 ℓ_curv: the deficit −0.41 F_geo is buoyancy −0.53 (a shallower lifted
volume than the model's) against +0.13 of surface pull; the sheet carries 0.22 F across the
edge circle (tension field), the edge pull is 0.79 × 2πγR (W/W_model = 0.92, T/γ = 1.11) and the
transmission 0.75. So with the consistent continuum models the force follows the retracting
edge, 2πγW sin ψ, and falls, as the exact-area model says it must (that model itself peaks at
0.75 × 2πγR); the paper's plateau 2πγR needs both the springs' growing edge tension and the
lattice's transmission. The single swaps at R/ℓc = 16 repeat R/ℓc = 8: tension-field + springs
keeps growing (1.33, 1.54, 1.72 at 1.37, 2.0, 2.5; T/γ = 2.04 at 2.5), lattice + area has a
plateau 26-42 % above the model (1.26, 1.42, 1.26; transmission 1.38 → 1.61), the paper's model
1.49, 1.86, 2.13.

**Solver for the new models.** A quickstart-sized tension-field + area film (4,736 particles,
probe 2a, 6 depths to 1 ℓ_curv) with `solver = "newton"` (the preconditioner now assembles
with these terms: each carries `hessian_sparse`): the first five depths took 21-274 force
evaluations against FIRE's 2,878-19,178 (30-140× fewer; forces within 0.1 %), about 2 s
against 13 s. The last depth ran > 6 min under Newton without finishing (stopped) and FIRE ended
it at 666,192 iterations, not converged (fmax 9.9 γa). Not yet a solver for the deep depths.

**What is left / next step.**

1. Smaller probes at finer lattices, so that the probe is ≪ ℓ_curv: the 2a floor needs ℓc/a ≥ 6
   for 0.33 ℓc. The tension-field + area runs at ℓc/a ≥ 6 need the Newton solver (FIRE: ~10⁵
   iterations per deep depth, ~30 min each here).
2. R/ℓc = 16 is run (above): the film no longer slides off, and the force still falls past
   1.5 ℓ_curv. R/ℓc = 32 at ℓc/a = 3 (~6 × 10⁴ particles) would put the probe at 0.3 ℓ_curv.
3. Compare against `geometric_model(exact_area=True)` as well. With the true-area liquid that
   is the consistent model. It has no plateau either: its force peaks at 0.75 × 2πγR near
   1.75 ℓ_curv and falls to 0.71 (2.09) and 0.61 (2.5) as W retracts. The paper's plateau
   2πγR comes from its approximation U_surface ≈ 2πγR(R − W). Against it, the tension-field +
   area force is 1.16–1.20 × F_exact at 1.0–1.37 ℓ_curv and 0.91 at 2.0 (the table above).
4. For the paper's claim: the a → 0 extrapolation of the paper's own model does not approach
   F_geo at δ_*** (≈ 1.4 with probe ℓc; 1.31 at ℓc/a = 6 with 0.33 ℓc). The part that survives
   is the springs' edge tension, a property of zero-rest-length springs that a finer lattice
   does not remove (a-independent from ℓc/a = 3 to 12). At R/ℓc = 8, and at 16 (ℓc/a = 3),
   coarse scene, the paper's plateau is not reproduced by its own model at the resolutions run
   here or in their a → 0 extrapolation. The paper's runs were larger (R/ℓc ≈ 16, ~10⁶
   particles): we did not run its exact setting.
"""


def _n(v, fmt="{:.3g}"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return fmt.format(v)


def _wall(v):
    if v is None:
        return "–"
    return f"{v:.0f} s" if v < 120 else f"{v / 60:.1f} min"


def _md_table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _write_csv(path, rows):
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in keys})


def figures(results, budgets, extra) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from matplotlib.ticker import FormatStrFormatter, NullFormatter

    made = []
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    for r in results:
        lab = f"{MODEL_LABEL[r.sc.model]}, ℓc/a={r.sc.lc_a:g}, probe {r.sc.probe_lc:.2f}ℓc" + \
              (" (trunc.)" if r.truncated else "")
        ls = {"lat_spr": "-", "tf_area": "--", "tf_spr": "-.", "lat_area": ":"}[r.sc.model]
        ax[0].plot(r.x, r.ratio, ls, marker="o", ms=3, label=lab)
        ax[1].loglog(r.x, r.F / r.s.plateau_IV, ls, marker="o", ms=3)
    if results:
        s = results[0].s
        xs = np.geomspace(0.2, 2.6, 60)
        from mdfilm import theory
        Fm = []
        for x in xs:
            try:
                Fm.append(float(theory.geometric_model(x * s.curvature_length, s).force[0]))
            except (RuntimeError, ValueError):
                Fm.append(np.nan)
        ax[1].loglog(xs, np.array(Fm) / s.plateau_IV, "k-", lw=2, label="geometric model")
        Fe = []
        for x in xs:
            try:
                Fe.append(float(theory.geometric_model(x * s.curvature_length, s,
                                                       exact_area=True).force[0]))
            except (RuntimeError, ValueError):
                Fe.append(np.nan)
        ax[1].loglog(xs, np.array(Fe) / s.plateau_IV, "k:", lw=2,
                     label="geometric model, exact area")
        ax[1].legend(fontsize=8)
    ax[0].axhline(1.0, color="k", lw=1)
    ax[0].axhline(1.15, color="gray", lw=1, ls=":")
    ax[0].axvline(D3_OVER_LCURV, color="gray", lw=1, ls=":")
    ax[0].set_xscale("log")
    for a_ in ax:
        a_.xaxis.set_major_formatter(FormatStrFormatter("%g"))
        a_.xaxis.set_minor_formatter(NullFormatter())
    ax[0].set_xlabel("δ / ℓ_curv")
    ax[0].set_ylabel("F / F_geo")
    ax[0].legend(fontsize=6)
    ax[1].set_xlabel("δ / ℓ_curv")
    ax[1].set_ylabel("F / 2πγR")
    fig.tight_layout()
    p = DOCS / "regime4_force.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    made.append(p)

    # excess split vs depth, one panel per scene with a budget
    show = [r for r in results if any("ex_excess" in b for b in budgets.get(r.sc.name, []))]
    if show:
        n = len(show)
        nc = min(4, n)
        nr = (n + nc - 1) // nc
        fig, axs = plt.subplots(nr, nc, figsize=(3.3 * nc, 2.8 * nr), squeeze=False)
        for k, r in enumerate(show):
            a = axs[k // nc][k % nc]
            b = [x for x in budgets[r.sc.name] if "ex_excess" in x]
            xx = [x["x"] for x in b]
            for key, lab in (("ratio", "F/F_geo"), ("edge_pull_over_model", "edge pull 2πWT/2πγR"),
                             ("transmission", "transmission"), ("tension_over_gamma", "T/γ")):
                a.plot(xx, [np.nan if x.get(key) is None else x[key] for x in b], marker="o",
                       ms=3, label=lab)
            a.axhline(1, color="k", lw=0.8)
            a.set_xscale("log")
            a.xaxis.set_major_formatter(FormatStrFormatter("%g"))
            a.xaxis.set_minor_formatter(NullFormatter())
            a.set_title(f"{r.sc.model} ℓc/a={r.sc.lc_a:g} p={r.sc.probe_lc:.2f}", fontsize=8)
            a.set_xlabel("δ/ℓ_curv", fontsize=8)
            if k == 0:
                a.legend(fontsize=6)
        for k in range(n, nr * nc):
            axs[k // nc][k % nc].axis("off")
        fig.tight_layout()
        p = DOCS / "regime4_excess.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        made.append(p)

    ex = extra.get("extrapolation", {})
    pts = [(k, v) for k, v in ex.items() if v.get("h")]
    if pts:
        fig, a = plt.subplots(figsize=(5, 3.8))
        for k, v in pts:
            h = np.asarray(v["h"])
            a.plot(h, v["y"], "o", label=k)
            hh = np.linspace(0, max(h) * 1.05, 50)
            for form, f in v["fits"].items():
                a.plot(hh, f["y0"] + f["c"] * hh ** f["p"], lw=0.8,
                       label=f"{k}: {form} → {f['y0']:.3g}")
        a.set_xlabel("a / ℓc")
        a.set_ylabel("F / F_geo")
        a.set_xlim(left=0)
        a.legend(fontsize=6)
        fig.tight_layout()
        p = DOCS / "regime4_extrapolation.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        made.append(p)
    return made


def report(log=print) -> None:
    results = collect(log)
    rows = [scene_row(r) for r in results]
    budgets = {r.sc.name: budget_rows(r) for r in results}
    DOCS.mkdir(exist_ok=True)
    _write_csv(DOCS / "regime4_table.csv", rows)
    _write_csv(DOCS / "regime4_budget.csv", [b for v in budgets.values() for b in v])
    # a -> 0 of the paper's model at fixed physical probe l_c, at delta_*** (1.37 l_curv)
    # and at 2.5 l_curv
    extra = {"extrapolation": {}}
    # (a truncated run counts at the depths it reached)
    for model in ("lat_spr", "tf_area"):
        pm = sorted([r for r in rows if r["model"] == model and abs(r["probe_lc"] - 1) < 1e-6
                     and r["R_lc"] == 8], key=lambda r: -r["lc_a"])
        for x0 in (0.8, 1.0, 1.37, 2.5):
            h = [1.0 / r["lc_a"] for r in pm if r[f"ratio_{x0:g}"] is not None]
            y = [r[f"ratio_{x0:g}"] for r in pm if r[f"ratio_{x0:g}"] is not None]
            if h:
                extra["extrapolation"][f"{model}, probe l_c, {x0:g} l_curv"] = \
                    extrapolate(h, y)
    # ... and of the two factors of F/F_geo (edge pull, transmission) at the frames nearest
    # 1.47 and 2.5 l_curv
    for model in ("lat_spr", "tf_area"):
        pm = [r for r in rows if r["model"] == model and abs(r["probe_lc"] - 1) < 1e-6
              and r["R_lc"] == 8]
        for x0 in (1.47, 2.5):
            for key, lab in (("edge_pull_over_model", "edge pull 2πWT/2πγR"),
                             ("transmission", "transmission")):
                h, y = [], []
                for r in pm:
                    b = [q for q in budgets[r["scene"]] if q.get(key) is not None]
                    if not b:
                        continue
                    q = min(b, key=lambda q: abs(math.log(q["x"] / x0)))
                    if abs(math.log(q["x"] / x0)) < 0.03:
                        h.append(1.0 / r["lc_a"])
                        y.append(q[key])
                if h:
                    extra["extrapolation"][f"{model}, probe l_c, {lab} at {x0:g} l_curv"] = \
                        extrapolate(h, y)
    (DOCS / "regime4_extrapolation.json").write_text(json.dumps(extra, indent=1))
    figs = figures(results, budgets, extra)
    write_doc(results, rows, budgets, extra, figs)
    log(f"wrote docs/REGIME_IV.md, {len(rows)} scenes")


def write_doc(results, rows, budgets, extra, figs) -> None:
    L = ["# Regime IV: where the force in excess of the geometric model comes from (issue #12)",
         "",
         "Generated by `scripts/regime4_study.py --report` from the runs in `runs/regime4/` "
         "(configs: `examples/regime4/`). Tables: `docs/regime4_table.csv` (per scene), "
         "`docs/regime4_budget.csv` (per depth: force budget and excess split), "
         "`docs/regime4_extrapolation.json`.", "",
         "## The scenes", "",
         "The R8_g1e-3 film of docs/VALIDATION.md: R/ℓc = 8, γ/Y = 1e-3, ε = 8e-4, "
         "domain R + 3 ℓc, quasi-static, depths log-spaced 0.25 → 2.5 ℓ_curv (14 planned), "
         "FIRE to max force < 1e-3 γa (relax_ftol; ≲ 0.02·F/√N needs ≲ 0.013 γa at the first "
         "depth, F ≈ 40 γa, N = 5,016) and |F − ρgV|/F < 1e-4, at most 60,000 iterations per "
         "depth; one numba thread per run, four to five runs side by side on the 2-core machine "
         "shared with other helpers (load 5–8): wall times are loaded-machine times. "
         "Models: film `lattice` (Seung–Nelson bonds) or `tension_field`; liquid `springs` or "
         "`area` (κ = 0.01, the default). Probe radius in ℓc (the contact sphere's floor is 2a).",
         ""]
    head = ["scene", "model", "ℓc/a", "probe/ℓc", "N", "depths", "δ_max/ℓ_curv", "wall",
            "evals/depth (median, max)", "not converged (at the cap)", "budget closes (worst res/F)"]
    L.append(_md_table(head, [[r["scene"], MODEL_LABEL[r["model"]], _n(r["lc_a"], "{:g}"),
                               _n(r["probe_lc"], "{:.2f}"), r["N"],
                               f"{r['depths_done']}/{r['depths_planned']}"
                               + (" (truncated)" if r["truncated"] else ""),
                               _n(r["x_max"], "{:.2f}"), _wall(r["wall_s"]),
                               f"{_n(r['evals_median'], '{:.0f}')}, {_n(r['evals_max'], '{:.0f}')}",
                               r["not_converged"],
                               f"{_n(r['budget_closes'])} ({_n(r['worst_residual'], '{:.2%}')})"]
                              for r in rows]))
    L += ["", "## F / F_geo", "",
          "F_geo: `mdfilm.theory.geometric_model` (the paper's functional) at the same depth. "
          "Interpolated in ln δ between recorded depths.", ""]
    head = ["scene", "0.3", "0.8", "1.0", "1.37", "2.0", "2.5", "d ln F/d ln δ at 1.4"]
    L.append(_md_table(head, [[r["scene"]] + [_n(r[f"ratio_{x:g}"], "{:.3f}")
                                              for x in (0.3, 0.8, 1.0, 1.37, 2.0, 2.5)]
                              + [_n(r["exp_local_1p16_1p4"], "{:.2f}")] for r in rows]))
    L += ["", "Against the geometric model with the exact exposed area π γ (R² − W²) "
          "(`geometric_model(exact_area=True)`: the edge pulls with 2πγW, so the force "
          "falls as the film retracts; the paper's functional keeps 2πγR):", ""]
    L.append(_md_table(["scene", "0.3", "0.8", "1.0", "1.37", "2.0", "2.5",
                        "largest drop of F between depths"],
                       [[r["scene"]] + [_n(r[f"ratio_exact_{x:g}"], "{:.3f}")
                                        for x in (0.3, 0.8, 1.0, 1.37, 2.0, 2.5)]
                        + [_n(r["largest_drop"], "{:.1%}")] for r in rows]))
    for p in figs:
        if p.name == "regime4_force.png":
            L += ["", f"![F/F_geo and F/2πγR]({p.name})"]
    L += ["", "## Must-show 4: regime IV with the tension-field sheet and the area liquid", "",
          "Fits by `mdfilm.analysis.regimes` (as `mdfilm analyze` does): C_III against "
          "4.58 (γR)^{2/3}(ρg)^{1/3}, δ_*** the crossing of the III and IV fits against "
          "1.37 ℓ_curv; max F/F_geo from δ_*** (fitted, else 1.37 ℓ_curv) to the deepest depth.",
          ""]
    head = ["scene", "C_III/pred", "δ_***/ℓ_curv (ratio to 1.37)",
            "F/F_geo beyond δ_*** (min–max)", "max F/F_geo,exact",
            "≤ 1.15?", "δ_*** within 20 %?", "C_III within 5 %?", "regime IV fit"]
    trows = []
    for r in rows:
        ok1 = r["max_ratio_beyond_d3"] is not None and r["max_ratio_beyond_d3"] <= 1.15 \
            and r["x_max"] >= 2.45
        trows.append([r["scene"], _n(r["C_III_ratio"], "{:.3f}"),
                      f"{_n(r['d3_over_lcurv'], '{:.2f}')} ({_n(r['d3_ratio'], '{:.2f}')})",
                      f"{_n(r['min_ratio_beyond_d3'], '{:.3f}')}–"
                      f"{_n(r['max_ratio_beyond_d3'], '{:.3f}')}",
                      _n(r["max_ratio_exact_beyond_d3"], "{:.3f}"),
                      ("yes" if ok1 else "no") + ("" if r["x_max"] >= 2.45 else
                                                  f" (data end at {r['x_max']:.2f} ℓ_curv)"),
                      _n(r["d3_ratio"] is not None and abs(r["d3_ratio"] - 1) <= 0.2),
                      _n(r["C_III_ratio"] is not None and abs(r["C_III_ratio"] - 1) <= 0.05),
                      "found" if r["IV_reason"] is None else r["IV_reason"][:90]])
    L.append(_md_table(head, trows))
    L += ["", "## The force budget: who carries the excess", "",
          "At the circle just inside the film's edge (radius W, the force budget's "
          "`at_edge_inside`), the simulation's force is F = P_sheet + P_liquid + G + res "
          "(surface pull across the circle, buoyancy of the liquid inside it, residual). The "
          "geometric model's is F_geo = P_model + G_model with P_model = 2πγR sin ψ_model(W) "
          "(`model_vertical_at_edge_over_force`). So F − F_geo = (P − P_model) + (G − G_model) "
          "+ res exactly. A second exact split: F/F_geo = (2πWT/2πγR) × transmission, where "
          "2πWT is the liquid's horizontal pull on the film's edge (T the edge tension; the "
          "model's is 2πγR) and transmission = (F/2πWT)/(F_geo/2πγR) how much vertical force "
          "the sheet makes of that pull against the model's sin α. Columns are in units of F_geo; 'sheet'/'liquid' are the vertical "
          "pulls across the circle by the sheet's and the liquid's terms (fractions of F), "
          "T/γ the edge tension, ψ the meniscus angle (force direction) against the model's "
          "at the same W, W/W_model the edge radius against the model's.", ""]
    head = ["scene", "δ/ℓ_curv", "F/F_geo", "excess", "pull − model", "buoyancy − model",
            "res", "sheet, liquid pull (/F)", "T/γ", "edge pull 2πWT/2πγR", "transmission",
            "F/2πγW", "ψ, ψ_model (deg)",
            "W/W_model",
            "U_s/model, U_g/model"]
    brows = []
    for r in rows:
        b = [x for x in budgets.get(r["scene"], []) if "ex_excess" in x]
        for x0 in (0.8, 1.4, 2.5):
            if not b:
                continue
            x = min(b, key=lambda q: abs(math.log(q["x"] / x0)))
            if abs(math.log(x["x"] / x0)) > 0.15:
                continue
            brows.append([r["scene"], _n(x["x"], "{:.2f}"), _n(x["ratio"], "{:.3f}"),
                          _n(x["ex_excess"], "{:+.3f}"), _n(x["ex_pull"], "{:+.3f}"),
                          _n(x["ex_gravity"], "{:+.3f}"), _n(x["ex_residual"], "{:+.3f}"),
                          f"{_n(x['ex_pull_sheet'] * x['F_geo'] / x['F'], '{:.2f}')}, "
                          f"{_n(x['ex_pull_liquid'] * x['F_geo'] / x['F'], '{:.2f}')}",
                          _n(x["tension_over_gamma"], "{:.3f}"),
                          _n(x["edge_pull_over_model"], "{:.3f}"),
                          _n(x["transmission"], "{:.3f}"), _n(x["F_over_2pi_gamma_W"], "{:.3f}"),
                          f"{_n(x['angle_deg'], '{:.1f}')}, {_n(x['model_angle_deg'], '{:.1f}')}",
                          _n(x["edge_radius"] / x["model_edge_radius"]
                             if x["edge_radius"] and x["model_edge_radius"] else None,
                             "{:.3f}"),
                          f"{_n(x['u_surface_over_model'], '{:.2f}')}, "
                          f"{_n(x['u_gravity_over_model'], '{:.2f}')}"])
    L.append(_md_table(head, brows))
    # by term at the edge
    L += ["", "Vertical force carried across the circle just inside the edge, by term "
          "(fractions of F):", ""]
    terms = []
    for v in budgets.values():
        for x in v:
            terms += [k[5:] for k in x if k.startswith("term_") and k[5:] not in terms]
    trow = []
    for r in rows:
        b = [x for x in budgets.get(r["scene"], []) if "ex_excess" in x]
        for x0 in (1.4, 2.5):
            if not b:
                continue
            x = min(b, key=lambda q: abs(math.log(q["x"] / x0)))
            if abs(math.log(x["x"] / x0)) > 0.15:
                continue
            trow.append([r["scene"], _n(x["x"], "{:.2f}")] +
                        [_n(x.get(f"term_{t}"), "{:+.3f}") for t in terms])
    L.append(_md_table(["scene", "δ/ℓ_curv"] + terms, trow))
    L += ["", "Across circles inside the film (the analysed frames' F(r) curves, deepest "
          "frame and the one nearest 1.4 ℓ_curv): the vertical force the sheet's in-plane term "
          "(stretch or tension_field) and bending carry across r, and the buoyancy inside r, "
          "against the model's tension-field sheet 2πγR sin ψ_model(r) and its buoyancy "
          "F_geo − 2πγR sin ψ_model(r); in units of F_geo.", ""]
    crow = []
    for res_ in results:
        for c in curve_rows(res_):
            crow.append([res_.sc.name, _n(c["x"], "{:.2f}"), _n(c["r_over_R"], "{:.2f}"),
                         _n(c["in_plane"], "{:.3f}"), _n(c["bending"], "{:+.3f}"),
                         _n(c["liquid"], "{:.3f}"), _n(c["model_sheet"], "{:.3f}"),
                         _n(c["gravity"], "{:.3f}"), _n(c["model_gravity"], "{:.3f}")])
    L.append(_md_table(["scene", "δ/ℓ_curv", "r/R", "in-plane", "bending", "liquid",
                        "model sheet", "buoyancy", "model buoyancy"], crow))
    for p in figs:
        if p.name == "regime4_excess.png":
            L += ["", "Per scene against depth: F/F_geo, its two factors (edge pull, "
                  "transmission) and the edge tension T/γ:", "",
                  f"![F/F_geo, edge pull, transmission]({p.name})"]
    L += ["", "## Must-show 5: the paper's model as a → 0", "",
          "F/F_geo of the paper's model (lattice + springs), probe radius ℓc fixed "
          "physically, against h = a/ℓc; fits y0 + c·h^p (linear p = 1, quadratic p = 2, "
          "p free). 'fit ±' is the 1-σ of y0 from the linear fit's covariance (when it has "
          "degrees of freedom); 'form ±' half the spread of y0 over the forms.", ""]
    erows = []
    for k, v in extra["extrapolation"].items():
        pts = ", ".join(f"{1 / h:.0f}: {y:.3f}" for h, y in zip(v["h"], v["y"]))
        fits = "; ".join(f"{f}: {d['y0']:.3f}" + (f" (p = {d['p']:.2f})" if f == "power"
                                                   else "")
                         for f, d in v["fits"].items())
        erows.append([k, pts or "–", fits or "–", _n(v.get("y0"), "{:.3f}"),
                      _n(v.get("fit_err"), "{:.3f}"), _n(v.get("form_spread"), "{:.3f}")])
    L.append(_md_table(["quantity", "ℓc/a: value", "a → 0 by form", "a → 0 (linear)",
                        "fit ±", "form ±"], erows))
    for p in figs:
        if p.name == "regime4_extrapolation.png":
            L += ["", f"![a -> 0]({p.name})"]
    L += ["", "## Discussion", "", NARRATIVE.strip(), ""]
    (DOCS / "REGIME_IV.md").write_text("\n".join(L))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write-configs", action="store_true")
    ap.add_argument("--worker", action="store_true")
    ap.add_argument("--only", default=None, help="comma-separated scene names")
    ap.add_argument("--budget-s", type=float, default=1800.0,
                    help="wall-time budget of one run before it is interrupted")
    ap.add_argument("--report", action="store_true")
    args = ap.parse_args(argv)
    only = set(args.only.split(",")) if args.only else None
    if args.write_configs:
        for p in write_configs():
            print(p.relative_to(ROOT))
    if args.worker:
        worker(only, args.budget_s, log=lambda s: print(s, flush=True))
    if args.report:
        report()
    return 0


if __name__ == "__main__":
    sys.exit(main())
