#!/usr/bin/env python
"""Validation study of issue #5: mdfilm beside the paper's four regimes (Ripp et al. 2020).

Runs a set of scenes spanning the paper's dimensionless groups (R/l_c, gamma/Y, eps, with rho
and gamma varied), measures the regime coefficients I-IV and the transitions with
:mod:`mdfilm.analysis`, and writes ``docs/VALIDATION.md`` with its tables and figures
(``docs/validation_*.png``, ``docs/validation_table.csv``).

The scenes are ordinary sweeps (:mod:`mdfilm.sweep`, manifest-based and resumable) described
by the sweep files in ``examples/validation/`` (SI units; one comment line per scene says what
it probes); they are generated from the table ``SCENES`` below by ``--write-configs``.

    .venv/bin/python scripts/validate_regimes.py --write-configs   # (re)write the TOMLs
    .venv/bin/python scripts/validate_regimes.py                   # run what is missing + report
    .venv/bin/python scripts/validate_regimes.py --only R4_g1e-3   # one scene (+ report)
    .venv/bin/python scripts/validate_regimes.py --quick           # 2 tiny scenes, smoke run (report in runs/validation/quick/report/)
    .venv/bin/python scripts/validate_regimes.py --report-only     # tables/plots/doc from runs

Outputs of the runs go to ``runs/validation/<group>/<scene>/`` (not committed). A finished
scene is skipped; an interrupted one resumes from its checkpoint. Every run uses one numba
thread; the machine load (``os.getloadavg``) before and after each scene and its wall time are
stored in ``runs/validation/<group>/<scene>/validation_meta.json``.
"""
from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import csv  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from mdfilm.scenes import Groups, annulus_pull, dotted  # noqa: E402
from mdfilm.units import film_moduli  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "validation"
RUNS = ROOT / "runs" / "validation"
DOCS = ROOT / "docs"
G = 9.81
NU = 1.0 / 3.0


# ---------------------------------------------------------------------------------------------
# The scenes (dimensionless groups -> SI configs)
# ---------------------------------------------------------------------------------------------

@dataclass
class SceneDef:
    """One scene by its dimensionless groups.

    R_lc = R/l_c, gY = gamma/Y, eps = B rho g/gamma^2, lc_a = l_c/a, margin = (half_width - R)
    in l_c, dmin = first depth in units of the lower delta_* (1.25 gamma/sqrt(Y rho g)),
    dmax = last depth in l_curv, per_decade = recorded depths per decade (log spacing).
    """

    name: str
    group: str
    probes: str
    R_lc: float
    gY: float
    eps: float
    rho: float = 1000.0
    gamma: float = 0.072
    lc_a: float = 3.0
    margin: float = 3.0
    dmin: float = 0.05
    dmax: float = 2.0
    per_decade: float = 8.0
    n_depths: int | None = None
    indenter_a: float = 2.0     # indenter radius in units of l_c/3 (physical; = 2a at l_c/a = 3)
    extra: dict = field(default_factory=dict)
    quick: bool = False
    round6: bool = False        # SI values rounded to 6 digits (how R4_g1e-5 was first run)

    # -------------------------------------------------------------- derived SI numbers
    @property
    def lc(self) -> float:
        return math.sqrt(self.gamma / (self.rho * G))

    def si(self) -> dict:
        gr = Groups(self.R_lc, self.lc_a, self.gY, self.eps, self.margin, gamma=self.gamma,
                    rho=self.rho, g=G)
        dmin = self.dmin * gr.delta_star_low
        dmax = self.dmax * gr.curvature_length
        n = self.n_depths or int(round(self.per_decade * math.log10(dmax / dmin))) + 1
        return {**dotted(gr.config(indenter_radius=self.indenter_a * gr.capillary_length / 3.0,
                                   depth=dmax, min_depth=dmin, n_depths=n)), **self.extra}


# Physical indenter radius 2 a at l_c/a = 3 (= 0.667 l_c) everywhere: the scene's floor for the
# contact sphere is 2 a (a smaller sphere slips through the mesh), and a convergence series must
# keep the physics (the probe) fixed while a shrinks.
_PAPER_Y, _PAPER_B = film_moduli(3.4e9, 213e-9, NU)
PAPER_FILM = dict(gY=0.072 / _PAPER_Y, eps=_PAPER_B * 1000 * G / 0.072 ** 2)

SCENES = [
    # ---- main: the dimensionless groups (l_c/a = 3, domain R + 3 l_c) ---------------------
    SceneDef("R4_g1e-3", "main", "reference: the quickstart film's groups (R/l_c = 4, "
             "gamma/Y = 1e-3, eps = 8e-4) at l_c/a = 3", 4, 1e-3, 8e-4),
    SceneDef("R4_g1e-4", "main", "gamma/Y = 1e-4 at R/l_c = 4: delta_*, delta_** move down by "
             "sqrt(10), III-IV unchanged", 4, 1e-4, 8e-4),
    SceneDef("R4_g1e-5", "main", "gamma/Y = 1e-5 (the stiffest sheet): a long regime II "
             "(first depth delta_*/5 only: ~20k FIRE iterations per depth)",
             4, 1e-5, 8e-4, dmin=0.2),
    SceneDef("R4_eps1e-5", "main", "bendability eps = 1e-5 at gamma/Y = 1e-3: regime I's "
             "ln(1/eps) against the lattice cut-off", 4, 1e-3, 1e-5),
    SceneDef("R6_g3e-4", "main", "R/l_c = 6, gamma/Y = 3e-4, eps = 1e-4", 6, 3e-4, 1e-4),
    SceneDef("R8_g1e-3", "main", "R/l_c = 8: regime IV with a smaller relative edge retraction "
             "(indenter 3a: with 2a the film slid off the probe at 1.9-2.5 l_curv)",
             8, 1e-3, 8e-4, dmax=2.5, per_decade=10.0, indenter_a=3.0),
    SceneDef("R10_paper", "main", "R/l_c = 10 with the paper's film (t = 213 nm PS, gamma/Y = "
             "9.9e-5, eps = 5.8e-6), to 2.5 l_curv: also the scaled Fig. 9 film",
             10, PAPER_FILM["gY"], PAPER_FILM["eps"], dmax=2.5, per_decade=10.0,
             indenter_a=3.0),
    SceneDef("rho2500_R5", "main", "denser liquid rho = 2500 kg/m^3 (l_c = 1.71 mm), R/l_c = 5, "
             "gamma/Y = 3e-4, eps = 3e-4", 5, 3e-4, 3e-4, rho=2500.0),
    SceneDef("gam036_R5", "main", "weaker surface tension gamma = 36 mN/m (l_c = 1.92 mm), "
             "R/l_c = 5, gamma/Y = 1e-4, eps = 1e-4", 5, 1e-4, 1e-4, gamma=0.036),
    SceneDef("rho1500_gam050_R6", "main", "rho = 1500 kg/m^3 and gamma = 50 mN/m together, "
             "R/l_c = 6, gamma/Y = 1e-5, eps = 1e-5", 6, 1e-5, 1e-5, rho=1500.0, gamma=0.050),
    # ---- convergence: the reference scene at finer lattices and wider domains -------------
    SceneDef("R4_g1e-3_lca4", "convergence", "reference scene at l_c/a = 4", 4, 1e-3, 8e-4,
             lc_a=4.0),
    SceneDef("R4_g1e-3_lca6", "convergence", "reference scene at l_c/a = 6 (with every 2nd "
             "depth only, the film slid off the probe at the last, 1.77x depth step)",
             4, 1e-3, 8e-4, lc_a=6.0),
    SceneDef("R4_g1e-3_m4", "convergence", "reference scene, domain R + 4 l_c", 4, 1e-3, 8e-4,
             margin=4.0),
    SceneDef("R4_g1e-3_m6", "convergence", "reference scene, domain R + 6 l_c", 4, 1e-3, 8e-4,
             margin=6.0),
    SceneDef("R8_g1e-3_m8", "convergence", "R8_g1e-3 in a domain R + 8 l_c (every 2nd depth): "
             "does the deep force depend on the box?", 8, 1e-3, 8e-4, dmax=2.5,
             per_decade=10.0, indenter_a=3.0, margin=8.0, n_depths=18),
    SceneDef("R8_g1e-3_lca4", "convergence", "R8_g1e-3 at l_c/a = 4: does the deep force "
             "depend on the lattice at R/l_c = 8?", 8, 1e-3, 8e-4, dmax=2.5, per_decade=10.0,
             indenter_a=3.0, lc_a=4.0),
    SceneDef("R8_g1e-3_lca6", "convergence", "R8_g1e-3 at l_c/a = 6", 8, 1e-3, 8e-4, dmax=2.5,
             per_decade=10.0, indenter_a=3.0, lc_a=6.0),
    # ---- the Fig. 9 film at its own R/l_c = 16, coarse lattice, III-IV only ---------------
    SceneDef("R16_paper_lca2", "fig9", "the Fig. 9 film (R = 44 mm, R/l_c = 16.2) at l_c/a = 2.05 "
             "(the coarsest the config allows), depths 0.05-3 l_curv: regimes III-IV",
             44e-3 / math.sqrt(0.072 / (1000 * G)), PAPER_FILM["gY"], PAPER_FILM["eps"],
             lc_a=2.05, margin=3.0, dmax=3.0, per_decade=10.0, indenter_a=3.0 * 3.0 / 2.05,
             extra={"protocol.min_depth": None}),
    SceneDef("R16_paper_full", "fig9", "the Fig. 9 film (R = 44 mm, t = 213 nm, E = 3.4 GPa) "
             "over the whole range, delta_*/20 to 3 l_curv, at l_c/a = 2.05, domain R + 3 l_c",
             44e-3 / math.sqrt(0.072 / (1000 * G)), PAPER_FILM["gY"], PAPER_FILM["eps"],
             lc_a=2.05, margin=3.0, dmax=3.0, per_decade=8.0, indenter_a=3.0 * 3.0 / 2.05),
    SceneDef("R16_g1e-3_lca2_m10", "fig9", "regime IV in a wide domain: R/l_c = 16.2 at "
             "l_c/a = 2.05, domain R + 10 l_c, gamma/Y = 1e-3 (cheaper; IV does not depend on "
             "it), depths 0.3-3 l_curv only", 44e-3 / math.sqrt(0.072 / (1000 * G)), 1e-3, 8e-4,
             lc_a=2.05, margin=10.0, dmax=3.0, per_decade=10.0, indenter_a=3.0 * 3.0 / 2.05,
             extra={"protocol.min_depth": None}),
    SceneDef("R16_g1e-3_lca2_m3", "fig9", "R16_g1e-3_lca2_m10 in the narrow domain R + 3 l_c: "
             "the box effect at R/l_c = 16", 44e-3 / math.sqrt(0.072 / (1000 * G)), 1e-3, 8e-4,
             lc_a=2.05, margin=3.0, dmax=3.0, per_decade=10.0, indenter_a=3.0 * 3.0 / 2.05,
             extra={"protocol.min_depth": None}),
    # ---- model limits: the paper's literal gravity (on the sheet particles only) ----------
    SceneDef("R8_g1e-3_gsheet", "limits", "R8_g1e-3 with gravity on the sheet only (the "
             "paper's choice; physics.gravity_on = sheet): the liquid outside is weightless",
             8, 1e-3, 8e-4, dmax=2.5, per_decade=10.0, indenter_a=3.0,
             extra={"physics.gravity_on": "sheet"}),
    # ---- quick: smoke scenes (tiny, few depths) -------------------------------------------
    SceneDef("quick_R4", "quick", "smoke: reference groups, 8 depths", 4, 1e-3, 8e-4,
             n_depths=8, quick=True),
    SceneDef("quick_R4_g1e-4", "quick", "smoke: gamma/Y = 1e-4, 6 depths", 4, 1e-4, 8e-4,
             n_depths=6, dmax=0.5, quick=True),
]
#: cheap scenes first, so that an interrupted study has the most scenes
RUN_ORDER = ["R4_g1e-3", "R4_g1e-4", "R4_eps1e-5", "R6_g3e-4", "rho2500_R5", "gam036_R5",
             "R8_g1e-3", "R4_g1e-3_lca4", "R4_g1e-3_m4", "R4_g1e-3_m6", "R4_g1e-3_lca6", "R8_g1e-3_m8",
             "R10_paper", "R16_paper_lca2", "rho1500_gam050_R6", "R8_g1e-3_gsheet", "R16_g1e-3_lca2_m10", "R16_g1e-3_lca2_m3", "R8_g1e-3_lca4", "R16_paper_full", "R8_g1e-3_lca6",
             "R4_g1e-5"]
GROUPS = ("main", "convergence", "fig9", "limits", "quick")
REFERENCE = "R4_g1e-3"


def _fix_fig9(sc: SceneDef, d: dict) -> dict:
    """The R/l_c = 16 scenes start deep (regimes III-IV only): 0.05 or 0.3 l_curv."""
    first = {"R16_paper_lca2": 0.05, "R16_g1e-3_lca2_m10": 0.3,
             "R16_g1e-3_lca2_m3": 0.3}.get(sc.name)
    if first:
        lcurv = sc.lc ** (2 / 3) * (sc.R_lc * sc.lc) ** (1 / 3)
        d["protocol.min_depth"] = first * lcurv
        d["protocol.n_depths"] = int(round(sc.per_decade * math.log10(sc.dmax / first))) + 1
    return d


def scene_overrides(sc: SceneDef) -> dict:
    d = _fix_fig9(sc, sc.si())
    if sc.round6:
        d = {k: float(f"{v:.6g}") if isinstance(v, float) else v for k, v in d.items()}
    return d


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(float(f"{v:.10g}"))
    return json.dumps(v)


BASE_HEADER = """\
# Validation study (issue #5, scripts/validate_regimes.py): the reference scene, also the base
# of the sweep files next to it. The film of examples/quickstart.toml (R/l_c = 4, gamma/Y =
# 1e-3, eps = 8e-4) on a coarser lattice, l_c/a = 3 (a = 0.903 mm), domain R + 3 l_c; depths
# from delta_*/5 to 2 l_curv, ~8 per decade. Generated by
#   .venv/bin/python scripts/validate_regimes.py --write-configs
"""


def write_configs() -> list:
    EXAMPLES.mkdir(parents=True, exist_ok=True)
    ref = next(s for s in SCENES if s.name == REFERENCE)
    d = scene_overrides(ref)
    tables: dict = {}
    for k, v in d.items():
        t, key = k.split(".")
        tables.setdefault(t, {})[key] = v
    tables.setdefault("protocol", {})["mode"] = "quasistatic"
    tables["run"] = {"threads": 1}
    lines = [BASE_HEADER]
    for t in ("film", "liquid", "domain", "indenter", "protocol", "run"):
        lines.append(f"[{t}]")
        for k, v in tables[t].items():
            lines.append(f"{k} = {_fmt(v)}")
        lines.append("")
    (EXAMPLES / "base.toml").write_text("\n".join(lines))
    written = [EXAMPLES / "base.toml"]
    for group in GROUPS:
        scs = [s for s in SCENES if s.group == group]
        out = [f"# Validation study (issue #5), group '{group}': run by "
               "scripts/validate_regimes.py", "# (or directly: mdfilm sweep "
               f"examples/validation/{group}.toml --workers 0 --threads 1).",
               "# Each scene overrides the physics, lattice and depths of base.toml "
               "(SI units).", "", "[sweep]", f'name = "validation_{group}"',
               'base = "base.toml"', f'out = "../../runs/validation/{group}"',
               "workers = 0", "threads = 1", "", ""]
        for s in scs:
            ov = scene_overrides(s)
            lc = s.lc
            out.append(f"# {s.name}: {s.probes}")
            out.append(f"#   R/l_c = {s.R_lc:.3g}, gamma/Y = {s.gY:.3g}, eps = {s.eps:.3g}, "
                       f"rho = {s.rho:g}, gamma = {s.gamma:g}, l_c = {lc * 1e3:.3f} mm, "
                       f"l_c/a = {s.lc_a:g}, margin {s.margin:g} l_c")
            out.append("[[scene]]")
            out.append(f'name = "{s.name}"')
            for k, v in ov.items():
                out.append(f'"{k}" = {_fmt(v)}')
            out.append("")
        p = EXAMPLES / f"{group}.toml"
        p.write_text("\n".join(out))
        written.append(p)
    return written


# ---------------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------------

def _uptime() -> str:
    try:
        return Path("/proc/loadavg").read_text().split()[:3]
    except OSError:
        return [f"{x:.2f}" for x in os.getloadavg()]


def run_scenes(groups, only=None, log=print) -> list:
    """Run the scenes of ``groups`` (in the order of ``SCENES``) that have not finished."""
    from mdfilm.sweep import load_sweep, run_complete, run_sweep, stored_config_matches

    sweeps = {g: load_sweep(EXAMPLES / f"{g}.toml") for g in groups}
    order = [s for s in SCENES if s.group in groups and (only is None or s.name in only)]
    order.sort(key=lambda s: RUN_ORDER.index(s.name) if s.name in RUN_ORDER else 99)
    done = []
    for sdef in order:
        group = sdef.group
        sw = sweeps[group]
        sc = next(s for s in sw.scenes if s.name == sdef.name)
        rd = Path(sw.out) / sc.name
        meta_p = rd / "validation_meta.json"
        meta = json.loads(meta_p.read_text()) if meta_p.exists() else {}
        if run_complete(rd) and meta and (rd / "analysis" / "summary.json").exists() and \
                meta.get("config_hash") is None and stored_config_matches(rd, sc.config):
            meta["config_hash"] = sc.config_hash  # an earlier run of this very config
            meta_p.write_text(json.dumps(meta, indent=1))
        if run_complete(rd) and meta and (rd / "analysis" / "summary.json").exists() and \
                meta.get("config_hash") == sc.config_hash:
            log(f"[{group}] {sc.name}: finished before, skipped")
            done.append((group, sc.name))
            continue
        load0 = _uptime()
        t0 = time.time()
        log(f"[{group}] {sc.name}: {sc.config.n_particles} particles, "
            f"{sc.config.protocol.n_depths} depths; load {' '.join(load0)} "
            f"({time.strftime('%H:%M:%S')})")
        sub = type(sw)(path=sw.path, name=sw.name, base=sw.base, scenes=[sc], out=sw.out,
                       workers=0, threads=1, analyze=True, pictures=False,
                       swept_keys=sw.swept_keys)
        res = run_sweep(sub, workers=0, threads=1, plots=False,
                        log=lambda s: log(f"    {s}"))
        wall = time.time() - t0
        ent = json.loads((Path(sw.out) / "sweep.json").read_text())["scenes"].get(sc.name, {})
        meta = {"scene": sc.name, "group": group, "status": ent.get("status"),
                "wall_time_s": ent.get("wall_time", wall),
                "run_wall_time_s": ent.get("run_wall_time"),
                "started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(t0)),
                "load_before": load0, "load_after": _uptime(),
                "n_particles": sc.config.n_particles,
                "n_depths": sc.config.protocol.n_depths, "threads": 1,
                "config_hash": sc.config_hash, "error": ent.get("error")}
        if rd.exists():
            meta_p.write_text(json.dumps(meta, indent=1))
        log(f"[{group}] {sc.name}: {meta['status']} in {wall:.0f} s; load "
            f"{' '.join(meta['load_after'])}" + (f"; {res.failed}" if res.failed else ""))
        done.append((group, sc.name))
    return done


# ---------------------------------------------------------------------------------------------
# Collecting the results
# ---------------------------------------------------------------------------------------------

def _f(x):
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


@dataclass
class SceneData:
    sdef: SceneDef
    dir: Path
    cfg: object
    s: object
    summary: dict
    cols: dict
    meta: dict
    geo: dict

    @property
    def name(self):
        return self.sdef.name

    def reg(self, k):
        return self.summary["regimes"].get(k, {})

    def tr(self, k):
        return self.summary["transitions"].get(k, {})


def _geo_cache_path() -> Path:
    return RUNS / "geometric_model_cache.json"


def _geometric(name, s, depths, cache) -> dict:
    """Geometric model (paper and exact-area variants) at the recorded depths >= 0.1 l_curv."""
    from mdfilm import theory

    key = f"{name}:{s.film_radius:.9g}:{s.capillary_length:.9g}:{len(depths)}:" \
          f"{depths[0]:.6g}:{depths[-1]:.6g}"
    if key in cache:
        return {k: np.array([np.nan if v is None else v for v in vals], float)
                for k, vals in cache[key].items()}
    n = len(depths)
    out = {k: np.full(n, np.nan) for k in ("force", "volume", "u_surface", "u_gravity",
                                            "edge_radius", "force_exact", "edge_radius_exact")}
    lcurv = s.curvature_length
    for i, d in enumerate(depths):
        if not (d >= 0.1 * lcurv and d / lcurv <= theory.DELTA_MAX):
            continue
        try:
            gm = theory.geometric_model(d, s)
            for k in ("force", "volume", "u_surface", "u_gravity", "edge_radius"):
                out[k][i] = float(getattr(gm, k)[0])
        except (RuntimeError, ValueError):
            pass
        try:
            ge = theory.geometric_model(d, s, exact_area=True)
            out["force_exact"][i] = float(ge.force[0])
            out["edge_radius_exact"][i] = float(ge.edge_radius[0])
        except (RuntimeError, ValueError):
            pass
    cache[key] = {k: [_f(x) for x in v] for k, v in out.items()}
    return out


def collect(quick=False, log=print) -> list:
    from mdfilm.analysis.reader import RunDir
    from mdfilm.io.runfiles import read_force_csv
    from mdfilm.sweep import run_complete

    cache = {}
    if _geo_cache_path().exists():
        try:
            cache = json.loads(_geo_cache_path().read_text())
        except (OSError, json.JSONDecodeError):
            cache = {}
    out = []
    for sd in SCENES:
        if (sd.group == "quick") != bool(quick):
            continue
        rd = RUNS / sd.group / sd.name
        sp = rd / "analysis" / "summary.json"
        if not (run_complete(rd) and sp.exists()):
            log(f"report: {sd.name}: no finished run in {rd.relative_to(ROOT)}")
            continue
        with RunDir(rd) as r:
            cfg = r.config
        s = cfg.scales
        cols = read_force_csv(rd / "force.csv")
        load = cols["phase"] != "unload"
        cols = {k: np.asarray(v)[load] for k, v in cols.items()}
        meta = json.loads((rd / "validation_meta.json").read_text()) \
            if (rd / "validation_meta.json").exists() else {}
        geo = _geometric(sd.name, s, np.asarray(cols["depth"], float), cache)
        out.append(SceneData(sd, rd, cfg, s, json.loads(sp.read_text()), cols, meta, geo))
    RUNS.mkdir(parents=True, exist_ok=True)
    _geo_cache_path().write_text(json.dumps(cache))
    return out


def scene_row(d: SceneData) -> dict:
    """Every number of the main table for one scene (SI; ratios measured/predicted)."""
    s, cfg, su = d.s, d.cfg, d.summary
    R, gamma = s.film_radius, s.surface_tension
    lcurv = s.curvature_length
    a = cfg.domain.spacing
    depth = np.asarray(d.cols["depth"], float)
    F = np.asarray(d.cols["force"], float)
    W = np.asarray(d.cols["edge_radius"], float)
    W0 = su["edge"]["flat_radius"]
    retr = (W0 - W) / R
    row = {"scene": d.name, "group": d.sdef.group, "probes": d.sdef.probes,
           "R_over_lc": s.R_over_lc, "gamma_over_Y": s.gamma_over_Y, "eps": s.bendability,
           "rho": s.density, "gamma": gamma, "l_c": s.capillary_length, "l_curv": lcurv,
           "lc_over_a": s.capillary_length / a, "spacing": a,
           "indenter_radius": cfg.indenter.radius,
           "margin_lc": (cfg.domain.half_width - R) / s.capillary_length,
           "n_particles": cfg.n_particles, "n_depths": int(len(depth)),
           "depth_min": float(depth.min()), "depth_max": float(depth.max()),
           "wall_time_s": _f(d.meta.get("wall_time_s")),
           "run_wall_time_s": _f(d.meta.get("run_wall_time_s")),
           "load_before": " ".join(d.meta.get("load_before", [])),
           "load_after": " ".join(d.meta.get("load_after", [])),
           "started": d.meta.get("started")}
    for k, q in (("I", "C_I"), ("II", "C_II"), ("III", "C_III"), ("IV", "F_IV")):
        f = d.reg(k)
        row[q] = _f(f.get("value"))
        row[f"{q}_err"] = _f(f.get("uncertainty"))
        row[f"{q}_pred"] = _f(f.get("prediction"))
        row[f"{q}_ratio"] = _f(f.get("ratio"))
        row[f"{q}_exponent"] = _f(f.get("mean_local_exponent"))
        row[f"{q}_window"] = f.get("window")
        row[f"{q}_reason"] = f.get("reason")
    fI = d.reg("I")
    row["C_I_pred"] = _f(s.coeff_I)
    row["C_I_pred_cutoff"] = _f(fI.get("extra", {}).get("prediction_cutoff"))
    row["C_I_ratio_cutoff"] = _f(fI.get("extra", {}).get("ratio_cutoff"))
    coll = fI.get("extra", {}).get("from_collapse", {})
    row["C_I_collapse_ratio"] = _f(coll.get("ratio"))
    row["C_III_pred"] = _f(s.coeff_III)
    # regime III again, with the window kept inside the unbroadened predicted range
    # [delta_**, delta_***] (the module widens it by 2 on each side, and where regime IV does
    # not come out its best window can slide beyond delta_***)
    from mdfilm.analysis.regimes import Predictions, choose_window, fit_regime

    pexp = np.asarray(su["local_exponent"]["exponent"], dtype=float)
    w, info = choose_window(depth, pexp, 1.0, s.delta_2star, s.delta_3star, broaden=1.0)
    if w is not None:
        f3 = fit_regime("III", depth, F, pexp, w, Predictions.from_scales(s, spacing=a))
        row["C_III_in"] = f3.value
        row["C_III_in_ratio"] = f3.ratio
        row["C_III_in_exponent"] = f3.mean_local_exponent
        row["C_III_in_window"] = f3.window
    else:
        row["C_III_in"] = row["C_III_in_ratio"] = row["C_III_in_exponent"] = None
        row["C_III_in_window"] = None
    row["C_III_in_pass"] = (abs(row["C_III_in_ratio"] - 1) <= 0.10) \
        if row["C_III_in_ratio"] else None
    row["C_III_pass"] = (abs(row["C_III_ratio"] - 1) <= 0.10) if row["C_III_ratio"] else None
    for k, q in (("delta_star", "delta_star"), ("delta_2star", "delta_2star"),
                 ("delta_3star", "delta_3star")):
        t = d.tr(k)
        row[q] = _f(t.get("value"))
        row[f"{q}_err"] = _f(t.get("uncertainty"))
        row[f"{q}_ratio"] = _f(t.get("ratio"))
        row[f"{q}_reason"] = t.get("reason")
    row["delta_star_pred"] = math.sqrt(s.delta_star[0] * s.delta_star[1])
    row["delta_star_c"] = _f(d.tr("delta_star").get("extra", {}).get("prefactor_c"))
    row["delta_2star_pred"] = _f(s.delta_2star)
    row["delta_3star_pred"] = _f(s.delta_3star)
    row["delta_3star_pass"] = (abs(row["delta_3star_ratio"] - 1) <= 0.20) \
        if row["delta_3star_ratio"] else None
    # the deep end: force against 2 pi R gamma and the geometric model, edge retraction
    k = int(np.argmax(depth))
    row["deepest_over_lcurv"] = float(depth[k] / lcurv)
    row["F_max_over_2piRg"] = float(F[k] / s.plateau_IV)
    row["F_max_over_geo"] = _f(F[k] / d.geo["force"][k])
    row["F_max_over_geo_exact"] = _f(F[k] / d.geo["force_exact"][k])
    row["retraction_max_over_R"] = float(retr[k])
    row["retraction_model_max_over_R"] = _f((R - d.geo["edge_radius"][k]) / R)
    # where the stiffness F/delta peaks beyond delta_** (the onset of softening); None when
    # it still grows at the deepest record
    m2 = depth >= s.delta_2star
    row["stiffness_peak_over_d3"] = None
    row["stiffness_peak_over_2piRg"] = None
    if m2.sum() >= 3:
        kk = np.flatnonzero(m2)[int(np.argmax(F[m2] / depth[m2]))]
        if kk < len(depth) - 1:
            row["stiffness_peak_over_d3"] = float(depth[kk] / s.delta_3star)
            row["stiffness_peak_over_2piRg"] = float(F[kk] / s.plateau_IV)
    deep = (depth >= s.delta_3star) & (retr < 0.10) & np.isfinite(d.geo["force"])
    row["n_IV_small_retraction"] = int(deep.sum())
    if deep.any():
        r_ = F[deep] / d.geo["force"][deep]
        row["IV_geo_ratio_small_retraction"] = [float(r_.min()), float(r_.max())]
    else:
        row["IV_geo_ratio_small_retraction"] = None
    p = np.asarray(su["local_exponent"]["exponent"], dtype=float)
    row["min_local_exponent_deep"] = _f(np.nanmin(p[depth >= 0.5 * s.delta_3star])) \
        if (depth >= 0.5 * s.delta_3star).any() else None
    # the lattice liquid's energy against the surface energy of the same liquid surface
    fr = [r_ for r_ in su["frames"] if r_.get("phase") != "unload"]
    for tag, pick in (("d3", lambda r_: r_["depth"] >= s.delta_3star), ("max", None)):
        cand = [r_ for r_ in fr if pick is None or pick(r_)]
        f_ = (cand[0] if pick is not None else max(fr, key=lambda r_: r_["depth"])) \
            if cand else None
        if f_ is None or f_.get("u_liquid_springs") is None:
            row[f"springs_over_area3d_{tag}"] = None
            row[f"springs_over_usurf_{tag}"] = None
            row[f"frame_depth_{tag}"] = None
            continue
        row[f"springs_over_area3d_{tag}"] = _f(f_["u_liquid_springs"]
                                               / (gamma * f_["liquid_area_3d_change"]))
        row[f"springs_over_usurf_{tag}"] = _f(f_["u_liquid_springs"] / f_["u_surface"])
        row[f"frame_depth_{tag}"] = f_["depth"] / lcurv
        row[f"frame_retraction_{tag}"] = (W0 - f_["edge_radius"]) / R
    # the pull of the liquid on the sheet edge, from the radial membrane stress near the edge of
    # the deepest stress profile: tension-field balance d(r sigma_rr)/dr = sigma_tt ~ 0 makes
    # r sigma_rr constant = (edge pull per unit length) x W
    sp_ = max(su.get("stress_profiles", []), key=lambda q: q["depth"], default=None)
    row["edge_pull_over_gamma"] = None
    if sp_ is not None:
        Wd = float(W[k])
        rr = np.asarray(sp_["r"], float)
        srr = np.array([np.nan if v is None else v for v in sp_["sigma_rr"]], float)
        cnt = np.asarray(sp_["count"], float)
        m = (rr >= 0.6 * Wd) & (rr <= 0.95 * Wd) & (cnt >= 6) & np.isfinite(srr)
        if m.any():
            row["edge_pull_over_gamma"] = _f(np.mean(srr[m] * rr[m] / Wd) / gamma)
            row["edge_pull_depth_over_lcurv"] = sp_["depth"] / lcurv
    # marginal: what the lattice liquid charges for exposing more bath area, over the last
    # two frames (a real liquid: exactly gamma per unit of new area)
    deep_fr = sorted((r_ for r_ in fr if r_.get("u_liquid_springs") is not None),
                     key=lambda r_: r_["depth"])[-2:]
    if len(deep_fr) == 2:
        f1, f2 = deep_fr
        dA = f2["exposed_area"] - f1["exposed_area"]
        dA3 = f2["liquid_area_3d_change"] - f1["liquid_area_3d_change"]
        dUs = f2["u_liquid_springs"] - f1["u_liquid_springs"]
        row["marginal_springs_over_free"] = _f(dUs / (gamma * dA)) if dA > 0 else None
        row["marginal_springs_over_3d"] = _f(dUs / (gamma * dA3)) if dA3 > 0 else None
        row["volume_over_model_max"] = _f(f2["volume"] / f2["model"]["volume"]) \
            if f2["model"].get("volume") else None
        row["ugrav_over_model_max"] = _f(f2.get("u_gravity", np.nan) / f2["model"]["u_gravity"]) \
            if f2["model"].get("u_gravity") else None
    arch = np.asarray(d.cols["archimedes"], float)
    row["archimedes_max"] = _f(np.nanmax(arch)) if np.isfinite(arch).any() else None
    row["converged_fraction"] = float(np.mean(np.asarray(d.cols["converged"]) == 1))
    ec = d.cols.get("e_contact")
    work = su["energies"]["work"]
    row["contact_energy_over_work"] = _f(float(ec[k]) / work[-1]) if ec is not None and \
        work else None
    return row


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


MARKERS = "os^vD<>ph*XP8"


def _style(i):
    import matplotlib

    return dict(marker=MARKERS[i % len(MARKERS)],
                color=matplotlib.colormaps["tab20"]((2 * i) % 20 + (i // 10) % 2))


def fig_collapse(data, path) -> Path:
    """Paper Fig. 4c-e: F/F_* vs delta/delta_* (fitted), F/F_** vs delta/delta_**,
    F/(2 pi R gamma) vs delta/delta_*** (predicted scales)."""
    plt = _plt()
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.8), layout="constrained")
    x = np.geomspace(1e-2, 1e2, 200)
    ax[0].plot(x, 0.5 * (x + x * x), "k-", lw=1.5, label=r"$\frac{1}{2}[x + x^2]$")
    for i, d in enumerate(data):
        s = d.s
        dd = np.asarray(d.cols["depth"], float)
        F = np.asarray(d.cols["force"], float)
        st = _style(i)
        t = d.tr("delta_star")
        if t.get("value"):
            ax[0].plot(dd / t["value"], F / t["extra"]["F_star"], ls="-", lw=0.8, ms=3.5,
                       mfc="none", label=d.name, **st)
        F2 = s.coeff_III * s.delta_2star
        ax[1].plot(dd / s.delta_2star, F / F2, ls="-", lw=0.8, ms=3.5, mfc="none",
                   label=d.name, **st)
        ax[2].plot(dd / s.delta_3star, F / s.plateau_IV, ls="-", lw=0.8, ms=3.5, mfc="none",
                   label=d.name, **st)
    xx = np.geomspace(1e-2, 1e1, 100)
    ax[1].plot(xx, xx, "k--", lw=1, label=r"III: $F = 4.58(\gamma R)^{2/3}(\rho g)^{1/3}\delta$")
    ax[2].plot(xx, xx * 1.37 / (1 / 0.729011), "k--", lw=1, label="III")
    ax[2].axhline(1.0, color="k", lw=1.2, label=r"IV: $2\pi R\gamma$")
    ax[0].set_xlabel(r"$\delta/\delta_*$ (fitted)")
    ax[0].set_ylabel(r"$F/F_*$ (fitted)")
    ax[1].set_xlabel(r"$\delta/\delta_{**}$ (predicted)")
    ax[1].set_ylabel(r"$F/F_{**}$, $F_{**} = 4.58(\gamma R)^{2/3}(\rho g)^{1/3}\delta_{**}$")
    ax[2].set_xlabel(r"$\delta/\delta_{***}$, $\delta_{***} = 1.37\,\ell_{curv}$")
    ax[2].set_ylabel(r"$F/2\pi R\gamma$")
    for a_ in ax:
        a_.set_xscale("log")
        a_.set_yscale("log")
        a_.grid(alpha=0.3, which="both")
    ax[0].set_xlim(1e-2, 1e2)
    ax[0].set_ylim(1e-3, 1e4)
    ax[1].set_xlim(5e-3, 3e1)
    ax[1].set_ylim(1e-4, 3e1)
    ax[2].set_xlim(1e-2, 3)
    ax[2].set_ylim(1e-3, 4)
    ax[0].set_title("(c) regimes I-II: collapse by the fitted δ*, F*", fontsize=10)
    ax[1].set_title("(d) regimes II-III: predicted δ**, F** (no free parameter)", fontsize=10)
    ax[2].set_title("(e) regimes III-IV: predicted δ***, 2πRγ (no free parameter)", fontsize=10)
    ax[2].legend(fontsize=7, ncol=2, loc="lower right")
    ax[0].legend(fontsize=7, ncol=1, loc="upper left")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_measured_vs_predicted(rows, path) -> Path:
    """Paper Fig. 5: measured against predicted for every coefficient and transition."""
    plt = _plt()
    panels = [("C_I", "C_I_pred", r"(a) regime I $F/\delta$ vs $4\pi\gamma/\ln(1/\epsilon)$",
               "N/m"),
              ("C_I", "C_I_pred_cutoff", "(a') regime I vs the lattice cut-off form", "N/m"),
              ("C_II", "C_II_pred", r"(b) regime II $F/\delta^2$ vs $2.26\sqrt{Y\rho g/\ln\tilde\delta}$",
               "N/m²"),
              ("C_III", "C_III_pred", r"(c) regime III vs $4.58(\gamma R)^{2/3}(\rho g)^{1/3}$",
               "N/m"),
              ("F_IV", "F_IV_pred", r"(d) regime IV plateau vs $2\pi R\gamma$", "N"),
              ("delta_star", "delta_star_pred", r"(e) $\delta_*$ vs $1.42\,\gamma/\sqrt{Y\rho g}$",
               "m"),
              ("delta_2star", "delta_2star_pred", r"(f) $\delta_{**}$", "m"),
              ("delta_3star", "delta_3star_pred", r"(g) $\delta_{***}$ vs $1.37\,\ell_{curv}$",
               "m")]
    fig, axes = plt.subplots(2, 4, figsize=(17, 8.4), layout="constrained")
    for ax, (q, qp, title, unit) in zip(axes.ravel(), panels):
        pts = []
        for i, r in enumerate(rows):
            m, pr = r.get(q), r.get(qp)
            if q == "F_IV" and m is None:
                continue
            if m and pr:
                pts.append((pr, m, r.get(f"{q}_err") or 0.0, r["scene"], i))
        for pr, m, e, nm, i in pts:
            ax.errorbar([pr], [m], yerr=[e], ms=6, capsize=2, ls="none", label=nm, **_style(i))
        vals = [v for p in pts for v in (p[0], p[1])]
        if q == "C_III":
            for i, r in enumerate(rows):
                if r.get("C_III_in") and r.get("C_III_pred"):
                    ax.plot([r["C_III_pred"]], [r["C_III_in"]], ls="none", mfc="none", ms=8,
                            **_style(i))
                    vals += [r["C_III_pred"], r["C_III_in"]]
            ax.text(0.03, 0.94, "filled: module's window; open: window inside [δ**, δ***]",
                    transform=ax.transAxes, fontsize=7, color="0.3")
        if q == "delta_3star":
            for i, r in enumerate(rows):
                if r.get("stiffness_peak_over_d3"):
                    pr = r["delta_3star_pred"]
                    ax.plot([pr], [pr * r["stiffness_peak_over_d3"]], ls="none", mfc="none",
                            ms=7, **_style(i))
                    vals += [pr, pr * r["stiffness_peak_over_d3"]]
            ax.text(0.03, 0.03, "open: depth of the F/δ maximum (onset of softening),\n"
                    "not a δ*** fit (regime IV not found)", transform=ax.transAxes, fontsize=7,
                    color="0.3")
        if q == "F_IV":
            # deepest force over 2 pi R gamma, for the scenes without a fitted plateau
            for i, r in enumerate(rows):
                if r.get("F_IV") is None and r.get("F_max_over_2piRg"):
                    pr = 2 * math.pi * r["R_over_lc"] * r["l_c"] * r["gamma"]
                    ax.plot([pr], [pr * r["F_max_over_2piRg"]], ls="none", mfc="none", ms=7,
                            **_style(i))
                    vals += [pr, pr * r["F_max_over_2piRg"]]
            ax.text(0.03, 0.03, "open: force at the deepest record (no plateau found)",
                    transform=ax.transAxes, fontsize=7, color="0.3")
        if vals:
            lo, hi = min(vals) / 2, max(vals) * 2
            g = np.array([lo, hi])
            ax.plot(g, g, "k-", lw=1)
            for f_ in (0.9, 1.1) if q == "C_III" else (0.8, 1.2) if q == "delta_3star" else ():
                ax.plot(g, f_ * g, "k:", lw=0.8)
            ax.set_xlim(lo, hi)
            ax.set_ylim(lo, hi)
        else:
            ax.text(0.5, 0.5, "not measured in any scene", transform=ax.transAxes,
                    ha="center")
        ax.set_xscale("log")
        ax.set_yscale("log")
        from matplotlib.ticker import NullFormatter

        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(f"predicted ({unit})")
        ax.set_ylabel(f"measured ({unit})")
        ax.grid(alpha=0.3, which="both")
    from matplotlib.lines import Line2D

    h = [Line2D([], [], ls="none", ms=6, **_style(i)) for i in range(len(rows))]
    fig.legend(h, [r["scene"] for r in rows], loc="outside right center", fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _theory_curves(s, g):
    from mdfilm import theory

    out = {"I": theory.force_I(g, s), "III": theory.force_III(g, s),
           "IV": np.full_like(g, s.plateau_IV)}
    with np.errstate(invalid="ignore"):
        f2 = np.asarray(theory.force_II(g, s), float)
    f2[np.asarray(theory.delta_tilde(g, s)) < math.e] = np.nan
    out["II"] = f2
    return out


def fig_stiffness(data, path, names) -> Path | None:
    """Paper Fig. 9: F/delta against delta with the regime I-IV lines, and the local exponent."""
    sel = [d for d in data if d.name in names]
    if not sel:
        return None
    plt = _plt()
    fig, axes = plt.subplots(2, len(sel), figsize=(7.2 * len(sel), 8.5), squeeze=False,
                             gridspec_kw={"height_ratios": [3, 1.3]}, layout="constrained")
    for j, d in enumerate(sel):
        s = d.s
        axK, axP = axes[0, j], axes[1, j]
        dd = np.asarray(d.cols["depth"], float)
        F = np.asarray(d.cols["force"], float)
        g = np.geomspace(dd.min() / 2, dd.max() * 2, 300)
        th = _theory_curves(s, g)
        cols = {"I": "C0", "II": "C2", "III": "C3", "IV": "C4"}
        labs = {"I": r"I: $4\pi\gamma/\ln(1/\epsilon)$",
                "II": r"II: $2.26\sqrt{Y\rho g/\ln\tilde\delta}\,\delta$",
                "III": r"III: $4.58(\gamma R)^{2/3}(\rho g)^{1/3}$",
                "IV": r"IV: $2\pi R\gamma/\delta$"}
        for k in ("I", "II", "III", "IV"):
            axK.plot(g, th[k] / g, "--", color=cols[k], lw=1.4, label=labs[k])
        cI = d.reg("I").get("extra", {}).get("prediction_cutoff")
        if cI:
            axK.axhline(cI, color="C0", ls=":", lw=1.2, label="I, lattice cut-off form")
        m = np.isfinite(d.geo["force"])
        axK.plot(dd[m], d.geo["force"][m] / dd[m], "-", color="0.5", lw=2, alpha=0.6,
                 label="geometric model")
        m = np.isfinite(d.geo["force_exact"])
        axK.plot(dd[m], d.geo["force_exact"][m] / dd[m], "-.", color="0.3", lw=1.2,
                 label="geometric model, exact area")
        axK.plot(dd, F / dd, "ko-", ms=3.5, lw=1, label="mdfilm")
        for v, lab in ((math.sqrt(s.delta_star[0] * s.delta_star[1]), "δ*"),
                       (s.delta_2star, "δ**"), (s.delta_3star, "δ***")):
            for ax in (axK, axP):
                ax.axvline(v, color="0.4", lw=0.9, ls=(0, (4, 3)))
            axK.annotate(lab + " (pred.)", (v, 0.02), xycoords=("data", "axes fraction"),
                         rotation=90, fontsize=8, ha="right", va="bottom")
        p = np.asarray(d.summary["local_exponent"]["exponent"], float)
        axP.plot(dd, p, "ko-", ms=3, lw=1)
        for yv in (0, 1, 2):
            axP.axhline(yv, color="0.6", lw=0.8)
        axK.set_xscale("log")
        axK.set_yscale("log")
        axP.set_xscale("log")
        axP.set_ylim(-0.6, 2.4)
        axK.set_ylim((F / dd).min() / 3, (F / dd).max() * 3)
        axP.set_xlabel("depth δ (m)")
        axK.set_ylabel("stiffness F/δ (N/m)")
        axP.set_ylabel("d ln F / d ln δ")
        axK.set_title(f"{d.name}: R/ℓc = {s.R_over_lc:.3g}, γ/Y = {s.gamma_over_Y:.2g}, "
                      f"ε = {s.bendability:.2g}, ℓc/a = {s.capillary_length / d.cfg.domain.spacing:.3g}",
                      fontsize=10)
        axK.legend(fontsize=8, loc="upper left")
    fig.savefig(path, dpi=105)
    plt.close(fig)
    return path


def fig_volume_energy(data, path, names) -> Path | None:
    """Paper Fig. 8b,c: V/l_curv^3 and U_surface, U_gravity against delta/l_curv."""
    from mdfilm import theory

    sel = [d for d in data if d.name in names]
    if not sel:
        return None
    plt = _plt()
    fig, (aV, aU) = plt.subplots(1, 2, figsize=(13, 5), layout="constrained")
    xm = np.geomspace(0.05, 4.0, 60)
    # the dimensionless geometric model is the same for every film (lengths in l_curv,
    # energies in gamma R l_curv)
    s0 = sel[0].s
    gm = theory.geometric_model(xm * s0.curvature_length, s0)
    aV.plot(xm, gm.volume / s0.curvature_length ** 3, "k-", lw=2, label="geometric model")
    scale0 = s0.surface_tension * s0.film_radius * s0.curvature_length
    aU.plot(xm, gm.u_surface / scale0, "k-", lw=2, label="U_surface, geometric model")
    aU.plot(xm, gm.u_gravity / scale0, "k--", lw=2, label="U_gravity, geometric model")
    aV.axhline(2 * math.pi, color="0.5", lw=0.8, ls=":")
    for i, d in enumerate(sel):
        s = d.s
        lc3 = s.curvature_length ** 3
        dd = np.asarray(d.cols["depth"], float)
        st = _style(i)
        aV.plot(dd / s.curvature_length, np.asarray(d.cols["volume"], float) / lc3, ls="-",
                ms=3.5, lw=1, mfc="none", label=f"{d.name} (gravity term's V)", **st)
        fr = [r for r in d.summary["frames"] if r.get("phase") != "unload"]
        x = np.array([r["depth"] for r in fr]) / s.curvature_length
        sc = s.surface_tension * s.film_radius * s.curvature_length
        us = np.array([r["u_surface"] for r in fr]) / sc
        ug = np.array([r.get("u_gravity", np.nan) for r in fr], float) / sc
        ul = np.array([r.get("u_liquid_springs", np.nan) for r in fr], float) / sc
        aU.plot(x, us, ls="-", ms=3.5, lw=1, label=f"{d.name}: γΔA_free", **st)
        aU.plot(x, ug, ls="--", ms=3.5, lw=1, mfc="none", label=f"{d.name}: U_gravity", **st)
        aU.plot(x, ul, ls=":", lw=1.2, color=st["color"], label=f"{d.name}: ΔU liquid springs")
    aV.set_xlabel("δ / ℓ_curv")
    aV.set_ylabel("V / ℓ_curv³")
    aU.set_xlabel("δ / ℓ_curv")
    aU.set_ylabel("energy / (γ R ℓ_curv)")
    aU.set_xscale("log")
    aU.set_yscale("log")
    aU.set_xlim(0.05, 4)
    aU.set_ylim(1e-3, 30)
    aV.set_xlim(0, 4)
    aV.set_title("(b) lifted volume (dotted: the plateau 2π of the geometric model)",
                 fontsize=10)
    aU.set_title("(c) surface and gravitational energy", fontsize=10)
    aV.legend(fontsize=8)
    aU.legend(fontsize=7, ncol=2)
    fig.savefig(path, dpi=105)
    plt.close(fig)
    return path


def _box_radius(cfg):
    """Radius of the circle with the periodic box's area (the annulus' outer edge)."""
    nx, ny = cfg.lattice_shape
    a = cfg.domain.spacing
    return math.sqrt(nx * a * ny * a * math.sqrt(3) / 2 / math.pi)


def fig_liquid_shear(data, path) -> tuple:
    """Model limit 1: the pull of a retracting edge against 2 pi R gamma and the geometric
    model, against the measured edge retraction (W_flat - W)/R; records beyond l_curv."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 5), layout="constrained")
    pts = []
    for i, d in enumerate(data):
        s = d.s
        dd = np.asarray(d.cols["depth"], float)
        F = np.asarray(d.cols["force"], float)
        W = np.asarray(d.cols["edge_radius"], float)
        retr = (d.summary["edge"]["flat_radius"] - W) / s.film_radius
        m = (dd >= s.curvature_length) & np.isfinite(d.geo["force"])
        if not m.any():
            continue
        st = _style(i)
        lab = f"{d.name} (R/ℓc = {s.R_over_lc:.3g})"
        a1.plot(retr[m], F[m] / s.plateau_IV, ls="-", ms=4, lw=1, label=lab, **st)
        a2.plot(retr[m], F[m] / d.geo["force"][m], ls="-", ms=4, lw=1, label=lab, **st)
        L = _box_radius(d.cfg)
        q = np.linspace(0, max(retr[m].max(), 1e-3), 50)
        a2.plot(q, annulus_pull(q, s.film_radius, L), ":", color=st["color"], lw=1.5)
        est = annulus_pull(retr[m], s.film_radius, L)
        for dd_, r_, f_, g_, e_ in zip(dd[m], retr[m], F[m] / s.plateau_IV,
                                       F[m] / d.geo["force"][m], est):
            pts.append((d.name, s.R_over_lc, float(r_), float(f_), float(g_), float(e_),
                        float(dd_ / s.curvature_length), L / s.film_radius))
    a1.axhline(1.0, color="k", lw=1)
    a2.axhline(1.0, color="k", lw=1)
    a1.set_xlabel("edge retraction ΔR/R (measured)")
    a2.set_xlabel("edge retraction ΔR/R (measured)")
    a1.set_ylabel("F / 2πRγ")
    a2.set_ylabel("F / F_geometric model (paper's variant)")
    a1.set_title("force against the plateau 2πRγ, records with δ ≥ ℓ_curv", fontsize=10)
    a2.set_title("against the geometric model at the same depth\n(dotted: annulus estimate of "
                 "the lattice liquid's pull)", fontsize=9)
    a1.legend(fontsize=8)
    for a_ in (a1, a2):
        a_.grid(alpha=0.3)
    fig.savefig(path, dpi=105)
    plt.close(fig)
    return path, pts


def _ref_of(name):
    """The scene a convergence variant is compared with."""
    if name == "R16_g1e-3_lca2_m3":
        return "R16_g1e-3_lca2_m10"
    return "R8_g1e-3" if name.startswith("R8_") else REFERENCE


def fig_convergence(data, path) -> tuple:
    """F(delta) of the resolution/box variants divided by their reference's at common depths."""
    plt = _plt()
    byname = {d.name: d for d in data}
    variants = [d for d in data if (d.sdef.group == "convergence" or
                                    d.name == "R16_g1e-3_lca2_m3") and _ref_of(d.name) in byname]
    if not variants:
        return None, []
    fig, ax = plt.subplots(figsize=(8, 5), layout="constrained")
    rows = []
    for i, d in enumerate(variants):
        ref = byname[_ref_of(d.name)]
        dr = np.asarray(ref.cols["depth"], float)
        Fr = np.asarray(ref.cols["force"], float)
        dv = np.asarray(d.cols["depth"], float)
        Fv = np.asarray(d.cols["force"], float)
        idx = np.array([int(np.argmin(abs(dr - x))) for x in dv])
        ok = np.array([abs(dr[j] / x - 1) < 1e-6 for j, x in zip(idx, dv)])
        if not ok.any():
            continue
        dv, Fv = dv[ok], Fv[ok]
        Fref = Fr[idx[ok]]
        ax.plot(dv / ref.s.curvature_length, Fv / Fref, ls="-", ms=4, lw=1,
                label=f"{d.name} / {ref.name}", **_style(i))
        rows.append((d.name, ref.name, dv, Fv / Fref))
    ref = byname.get(REFERENCE) or variants[0]
    ax.axhline(1, color="k", lw=1)
    for v, lab in ((math.sqrt(ref.s.delta_star[0] * ref.s.delta_star[1]), "δ*"),
                   (ref.s.delta_2star, "δ**"), (ref.s.delta_3star, "δ***")):
        ax.axvline(v / ref.s.curvature_length, color="0.5", ls="--", lw=0.8)
        ax.annotate(lab + f" ({REFERENCE})", (v / ref.s.curvature_length, 0.02),
                    xycoords=("data", "axes fraction"), fontsize=7, rotation=90)
    ax.set_xscale("log")
    ax.set_xlabel("δ / ℓ_curv")
    ax.set_ylabel("F / F(reference) at the same depth")
    ax.set_title("convergence: force at the same depths, finer lattice / wider domain "
                 "(reference: ℓc/a = 3, R + 3 ℓc)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.savefig(path, dpi=105)
    plt.close(fig)
    return path, rows


# ---------------------------------------------------------------------------------------------
# The document
# ---------------------------------------------------------------------------------------------

def _n(x, fmt="{:.3g}", none="–"):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return none
    return fmt.format(x)


def _r(x, none="–"):
    return _n(x, "{:.2f}", none)


def _md_table(header, rows) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for r in rows:
        out.append("| " + " | ".join(str(c) for c in r) + " |")
    return "\n".join(out)


NOTE_RE = re.compile(r"<!-- note:(?P<name>[\w-]+) -->\n(?P<body>.*?)<!-- /note -->", re.S)


def _notes(path: Path) -> dict:
    if not path.exists():
        return {}
    return {m["name"]: m["body"] for m in NOTE_RE.finditer(path.read_text())}


def _note(notes, name, default="") -> str:
    body = notes.get(name, default.strip() + "\n" if default.strip() else "")
    return f"<!-- note:{name} -->\n{body}<!-- /note -->"


TABLE_COLUMNS = [
    "scene", "group", "R_over_lc", "gamma_over_Y", "eps", "rho", "gamma", "lc_over_a",
    "margin_lc", "spacing", "n_particles", "n_depths", "depth_min", "depth_max",
    "wall_time_s", "run_wall_time_s", "load_before", "load_after", "started",
    "C_I", "C_I_err", "C_I_pred", "C_I_ratio", "C_I_pred_cutoff", "C_I_ratio_cutoff",
    "C_I_collapse_ratio", "C_I_exponent",
    "C_II", "C_II_err", "C_II_pred", "C_II_ratio", "C_II_exponent",
    "C_III", "C_III_err", "C_III_pred", "C_III_ratio", "C_III_exponent", "C_III_pass",
    "C_III_in", "C_III_in_ratio", "C_III_in_exponent", "C_III_in_window", "C_III_in_pass",
    "F_IV", "F_IV_err", "F_IV_pred", "F_IV_ratio", "F_IV_reason",
    "deepest_over_lcurv", "F_max_over_2piRg", "F_max_over_geo", "F_max_over_geo_exact",
    "retraction_max_over_R", "retraction_model_max_over_R", "n_IV_small_retraction",
    "IV_geo_ratio_small_retraction", "min_local_exponent_deep", "stiffness_peak_over_d3",
    "stiffness_peak_over_2piRg",
    "delta_star", "delta_star_err", "delta_star_pred", "delta_star_ratio", "delta_star_c",
    "delta_2star", "delta_2star_err", "delta_2star_pred", "delta_2star_ratio",
    "delta_3star", "delta_3star_err", "delta_3star_pred", "delta_3star_ratio",
    "delta_3star_pass", "delta_3star_reason",
    "frame_depth_d3", "frame_retraction_d3", "springs_over_area3d_d3", "springs_over_usurf_d3",
    "frame_depth_max", "frame_retraction_max", "springs_over_area3d_max",
    "springs_over_usurf_max", "marginal_springs_over_free", "marginal_springs_over_3d",
    "volume_over_model_max", "ugrav_over_model_max", "edge_pull_over_gamma",
    "archimedes_max", "converged_fraction", "contact_energy_over_work"]


def write_csv(rows, path) -> Path:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(TABLE_COLUMNS)
        for r in rows:
            out = []
            for c in TABLE_COLUMNS:
                v = r.get(c)
                if v is None:
                    out.append("")
                elif isinstance(v, float):
                    out.append(f"{v:.6g}")
                elif isinstance(v, list):
                    out.append(";".join(f"{x:.4g}" for x in v))
                else:
                    out.append(str(v))
            w.writerow(out)
    return path


def _wall(r):
    w = r.get("wall_time_s")
    return "–" if w is None else (f"{w:.0f} s" if w < 120 else f"{w / 60:.1f} min")


def report(quick=False, log=print) -> Path:
    data = collect(quick=quick, log=log)
    rows = [scene_row(d) for d in data]
    out = DOCS if not quick else RUNS / "quick" / "report"  # the smoke run keeps docs/ clean
    out.mkdir(parents=True, exist_ok=True)
    csv_p = write_csv(rows, out / "validation_table.csv")
    figs = {}
    main = [d for d in data if d.sdef.group in ("main", "fig9", "quick")]
    main_rows = [r for r in rows if r["group"] in ("main", "fig9", "quick")]
    if main:
        figs["collapse"] = fig_collapse(main, out / "validation_collapse.png")
        figs["mvp"] = fig_measured_vs_predicted(main_rows,
                                                out / "validation_measured_vs_predicted.png")
        figs["shear"], shear_pts = fig_liquid_shear(main, out / "validation_liquid_shear.png")
    else:
        shear_pts = []
    fig9_names = ["R10_paper", "R16_paper_full"] if not quick else [d.name for d in data[:1]]
    figs["fig9"] = fig_stiffness(data, out / "validation_fig9.png", fig9_names)
    fig8_names = ["R8_g1e-3", "R10_paper", "R16_paper_full", "R16_g1e-3_lca2_m10"] \
        if not quick else \
        [d.name for d in data[:1]]
    figs["fig8"] = fig_volume_energy(data, out / "validation_fig8.png", fig8_names)
    figs["conv"], conv_rows = fig_convergence(data, out / "validation_convergence.png")
    doc = out / "VALIDATION.md"
    text = render(rows, data, figs, shear_pts, conv_rows, _notes(doc), quick)
    doc.write_text(text)
    log(f"report: {len(rows)} scenes -> {doc.relative_to(ROOT)}, {csv_p.relative_to(ROOT)}, "
        f"{sum(1 for p in figs.values() if p)} figures")
    return doc


def _img(figs, key, alt):
    p = figs.get(key)
    return f"![{alt}]({p.name})" if p else f"*({alt}: no data)*"


def render(rows, data, figs, shear_pts, conv_rows, notes, quick) -> str:
    by = {r["scene"]: r for r in rows}
    L = []
    L.append("# Validation: mdfilm against the paper's four regimes (issue #5)\n")
    L.append("Generated by `scripts/validate_regimes.py` from the runs in `runs/validation/` "
             "(configs: `examples/validation/`); the numbers of every table are in "
             "[validation_table.csv](validation_table.csv). Text between `note` markers is "
             "written by hand and kept when the script regenerates this file.\n")
    L.append(_note(notes, "summary", "*(summary: to be written)*"))
    L.append("\n## Scenes\n")
    L.append("Each scene is an ordinary quasi-static mdfilm run (FIRE to max force < 1e-5 γa "
             "and |F − ρgV|/F < 1e-4 at every depth; tilted-triangle gravity on the whole "
             "interface; contact on), log-spaced depths (8 per decade, 10 for R/ℓc ≥ 8) from "
             "δ_*/20 (δ_*/5 for R4_g1e-5; 0.05 or 0.3 ℓ_curv for the R/ℓc = 16 runs marked "
             "III–IV) to 2–3 ℓ_curv; indenter radius 0.667 ℓc (2a at ℓc/a = 3, the contact "
             "sphere's floor; kept physically fixed in the ℓc/a series), 3a = ℓc for R/ℓc = 8 "
             "and 10 and 3a = 1.46 ℓc for R/ℓc = 16 (a 2a probe lost the film at large depth). "
             "One numba thread per run; wall time is the whole scene (run + "
             "`analyze_run`) on a 2-core machine shared with other jobs; load = 1/5/15-min "
             "load averages when the scene finished.\n")
    hdr = ["scene", "what it probes", "R/ℓc", "γ/Y", "ε", "ρ", "γ", "ℓc/a", "box", "N",
           "depths", "wall", "load"]
    L.append(_md_table(hdr, [[r["scene"], r["probes"], _n(r["R_over_lc"]),
                             _n(r["gamma_over_Y"], "{:.2g}"), _n(r["eps"], "{:.2g}"),
                             _n(r["rho"], "{:g}"), _n(r["gamma"], "{:g}"),
                             _n(r["lc_over_a"], "{:.3g}"), f"R + {r['margin_lc']:.3g} ℓc",
                             r["n_particles"], r["n_depths"], _wall(r), r["load_after"]]
                            for r in rows]))
    tot = sum(r["wall_time_s"] or 0 for r in rows)
    L.append(f"\nTotal wall time of these runs: {tot / 60:.1f} min (single-threaded; on the "
             "shared machine a run got between a third of a core and a whole one, so at most "
             "as many core-minutes; failed and interrupted attempts are not included, see "
             "below).\n")
    # ------------------------------------------------------------- main table
    L.append("\n## Regime coefficients and transitions: measured / predicted\n")
    L.append("Ratios measured/predicted from `mdfilm.analysis.regimes.analyze_force_curve` "
             "(the windows, fits and uncertainties of `analysis/summary.json`). C_I: against "
             "4πγ/ln(1/ε) and against `theory.coeff_I_cutoff` (log cut at max(ℓ_b, R_i, a)); "
             "C_II pointwise against 2.26√(Yρg/ln δ̃); C_III against 2πc₃(γR)^{2/3}(ρg)^{1/3} "
             "= 4.58…; δ_* against the middle of the band (1.25–1.6)γ/√(Yρg) (c = δ_*√(Yρg)/γ "
             "given too); δ_** against 2.63 R^{2/3}ℓc^{1/3}√((γ/Y)ln(R/ℓc)); δ_*** against "
             "1.37 ℓ_curv. p̄ = mean local exponent d ln F/d ln δ over the fit window "
             "(target 1, 2, 1, 0). ✓/✗: the issue's targets (C_III within 10 %, δ_*** within "
             "20 %).\n")
    hdr = ["scene", "C_I/4πγ/ln(1/ε)", "C_I/cut-off", "p̄_I", "C_II/pred", "p̄_II",
           "C_III/pred", "p̄_III", "C_III/pred in [δ**, δ***]", "δ_*/pred (c)", "δ_**/pred",
           "δ_***/pred"]
    body = []
    for r in rows:
        c3 = _r(r["C_III_ratio"])
        if r["C_III_pass"] is not None:
            c3 += " ✓" if r["C_III_pass"] else " ✗"
        d3 = _r(r["delta_3star_ratio"])
        if r["delta_3star_pass"] is not None:
            d3 += " ✓" if r["delta_3star_pass"] else " ✗"
        body.append([r["scene"], _r(r["C_I_ratio"]), _r(r["C_I_ratio_cutoff"]),
                     _r(r["C_I_exponent"]), _r(r["C_II_ratio"]), _r(r["C_II_exponent"]),
                     c3, _r(r["C_III_exponent"]),
                     (_r(r["C_III_in_ratio"]) + (" ✓" if r["C_III_in_pass"] else " ✗")
                      if r["C_III_in_ratio"] else "–") +
                     (f" (p̄ {r['C_III_in_exponent']:.2f})" if r["C_III_in_exponent"] else ""),
                     f"{_r(r['delta_star_ratio'])} ({_r(r['delta_star_c'])})",
                     _r(r["delta_2star_ratio"]), d3])
    L.append(_md_table(hdr, body))
    L.append("\nAbsolute values (SI):\n")
    hdr = ["scene", "C_I (N/m)", "pred", "cut-off", "C_II (N/m²)", "pred", "C_III (N/m)",
           "pred", "δ_* (m)", "pred", "δ_** (m)", "pred", "δ_*** (m)", "pred"]
    L.append(_md_table(hdr, [[r["scene"], _n(r["C_I"]), _n(r["C_I_pred"]),
                             _n(r["C_I_pred_cutoff"]), _n(r["C_II"]), _n(r["C_II_pred"]),
                             _n(r["C_III"]), _n(r["C_III_pred"]), _n(r["delta_star"]),
                             _n(r["delta_star_pred"]), _n(r["delta_2star"]),
                             _n(r["delta_2star_pred"]), _n(r["delta_3star"]),
                             _n(r["delta_3star_pred"])] for r in rows]))
    L.append("\n### Regime IV and the deep end\n")
    L.append("F_IV: the analysis module's plateau fit (window with local exponents near 0), "
             "against 2πRγ. At the deepest record: the force against 2πRγ and against the "
             "geometric model at that depth (`theory.geometric_model`, the paper's functional, "
             "and its exact-area variant), the measured edge retraction ΔR/R = (W_flat − W)/R "
             "beside the model's. 'IV, ΔR < 0.1R': F/F_geo over the records with δ ≥ δ_*** "
             "and retraction below 10 % of R (the issue's 15 % target applies there). "
             "p_min: the smallest local exponent beyond δ_***/2. 'F/δ peak': where the stiffness, "
             "after regime III, reaches its maximum and starts to fall (the onset of softening; "
             "the geometric model's F/δ is 5 % below regime III at 0.4 δ_*** and falls from there), and the force there.\n")
    hdr = ["scene", "F_IV/2πRγ", "δ_max/ℓcurv", "F/2πRγ", "F/F_geo", "F/F_geo,exact",
           "ΔR/R", "ΔR/R model", "IV, ΔR<0.1R: F/F_geo", "p_min", "F/δ peak at δ/δ_***",
           "F/2πRγ there"]
    body = []
    for r in rows:
        iv = r["IV_geo_ratio_small_retraction"]
        ivs = "no such record" if iv is None else \
            (f"{iv[0]:.2f}–{iv[1]:.2f} ({r['n_IV_small_retraction']} rec.)")
        body.append([r["scene"], _r(r["F_IV_ratio"]) if r["F_IV"] else "not found",
                     _r(r["deepest_over_lcurv"]), _r(r["F_max_over_2piRg"]),
                     _r(r["F_max_over_geo"]), _r(r["F_max_over_geo_exact"]),
                     _r(r["retraction_max_over_R"]), _r(r["retraction_model_max_over_R"]),
                     ivs, _r(r["min_local_exponent_deep"]),
                     _r(r["stiffness_peak_over_d3"], "still rising"),
                     _r(r["stiffness_peak_over_2piRg"])])
    L.append(_md_table(hdr, body))
    L.append("")
    L.append(_note(notes, "regimes", "*(discussion: to be written)*"))
    L.append("\n### Why a regime was not measured\n")
    miss = []
    for r in rows:
        for q, lab in (("C_I", "I"), ("C_II", "II"), ("C_III", "III"), ("F_IV", "IV")):
            if r[q] is None and r.get(f"{q}_reason"):
                miss.append(f"- {r['scene']}, regime {lab}: {r[f'{q}_reason']}")
        for q, lab in (("delta_star", "δ_*"), ("delta_2star", "δ_**"),
                       ("delta_3star", "δ_***")):
            if r[q] is None and r.get(f"{q}_reason"):
                miss.append(f"- {r['scene']}, {lab}: {r[f'{q}_reason']}")
    L.append("\n".join(miss) if miss else "Every regime and transition was measured.")
    L.append("\n\n## Fig. 4: collapses\n")
    L.append(_img(figs, "collapse", "collapses"))
    L.append("\n\n## Fig. 5: measured against predicted\n")
    L.append(_img(figs, "mvp", "measured vs predicted"))
    L.append("\n\n## Regime I against the discrete linear response\n")
    L.append(_note(notes, "linear-response",
                   "**Placeholder for the lead:** `mdfilm/analysis/linear_response.py` and "
                   "`tests/test_validation.py` (another helper) compare the small-depth "
                   "stiffness with the lattice's own linear response and check the "
                   "Archimedes identity; their table goes here. The continuum ratios of the "
                   "measured C_I are in the table above (C_I/4πγ/ln(1/ε) and C_I/cut-off)."))
    L.append("\n\n## Fig. 9: the stiffness of the paper's film (regimes I–III come out, IV does not)\n")
    L.append(_img(figs, "fig9", "stiffness F/delta"))
    L.append("")
    L.append(_note(notes, "fig9", "*(discussion: to be written)*"))
    L.append("\n\n## Fig. 8b,c: lifted volume and energies\n")
    L.append(_img(figs, "fig8", "volume and energies"))
    L.append("")
    L.append(_note(notes, "fig8", "*(discussion: to be written)*"))
    # ------------------------------------------------------------- convergence
    L.append("\n\n## Convergence: lattice spacing and domain size\n")
    conv = [by.get(REFERENCE), by.get("R8_g1e-3"), by.get("R16_g1e-3_lca2_m10")] + \
        [r for r in rows if r["group"] == "convergence" or r["scene"] == "R16_g1e-3_lca2_m3"]
    conv = [r for r in conv if r]
    if conv:
        def rel(r, q):
            ref = by.get(_ref_of(r["scene"]))
            if ref is None or r is ref or r.get(q) is None or ref.get(q) is None or \
                    r["group"] != "convergence" and r["scene"] != "R16_g1e-3_lca2_m3":
                return _n(r.get(q))
            return f"{_n(r[q])} ({r[q] / ref[q]:.3f})"
        hdr = ["scene", "ℓc/a", "box", "N", "wall", "C_I (N/m)", "C_II (N/m²)",
               "C_III (N/m)", "δ_* (m)", "δ_** (m)", "F(δ_max)/2πRγ", "ΔR/R at δ_max"]
        L.append("The reference scene (R4_g1e-3: R/ℓc = 4, γ/Y = 1e-3) at finer lattices and "
                 "in wider domains, R8_g1e-3 in a wider domain (R8_g1e-3_m8, every second "
                 "depth), and the R/ℓc = 16 film at γ/Y = 1e-3 in domains R + 10 ℓc and R + 3 ℓc "
                 "(reference: the wide one). In brackets: the ratio to the reference.\n")
        L.append(_md_table(hdr, [[r["scene"], _n(r["lc_over_a"]), f"R + {r['margin_lc']:.3g} ℓc",
                                 r["n_particles"], _wall(r), rel(r, "C_I"), rel(r, "C_II"),
                                 rel(r, "C_III"), rel(r, "delta_star"), rel(r, "delta_2star"),
                                 rel(r, "F_max_over_2piRg"), rel(r, "retraction_max_over_R")]
                                for r in conv]))
        if conv_rows:
            L.append("\nForce at the common depths, variant / reference, by regime (min–max "
                     "over the depths inside each predicted range):\n")
            hdr = ["variant", "reference", "I (δ < δ_*)", "II", "III", "IV (δ > δ_***)"]
            body = []
            for nm, rn, dv, ratio in conv_rows:
                s = next(d for d in data if d.name == rn).s
                edges = [0, s.delta_star[0], s.delta_2star, s.delta_3star, np.inf]
                cells = []
                for lo, hi in zip(edges[:-1], edges[1:]):
                    m = (dv >= lo) & (dv < hi)
                    cells.append(f"{ratio[m].min():.3f}–{ratio[m].max():.3f}" if m.any()
                                 else "–")
                body.append([nm, rn] + cells)
            L.append(_md_table(hdr, body))
        L.append("\n" + _img(figs, "conv", "convergence"))
    L.append("")
    L.append(_note(notes, "convergence", "*(discussion: to be written)*"))
    # ------------------------------------------------------------- model limits
    L.append("\n\n## Model limits\n")
    L.append("### 1. Zero-rest-length liquid springs: a liquid with a shear modulus\n")
    L.append(_img(figs, "shear", "liquid shear"))
    if shear_pts:
        L.append("\nForce against 2πRγ and against the geometric model, with the measured "
                 "edge retraction, at δ ≈ δ_*** (the first record at or beyond 1.37 ℓ_curv) "
                 "and at the deepest record; 'annulus' is the pull the lattice liquid exerts "
                 "by the estimate below, at the measured ΔR/R (L = radius of the circle with "
                 "the box's area):\n")
        hdr = ["scene", "R/ℓc", "L/R", "δ/ℓcurv", "ΔR/R", "F/2πRγ", "F/F_geo",
               "annulus f'(R)"]
        body = []
        for nm in dict.fromkeys(p[0] for p in shear_pts):
            ps = [p for p in shear_pts if p[0] == nm]
            near = [p for p in ps if p[6] >= 1.37 - 1e-9]
            pick = ([near[0]] if near else []) + [ps[-1]]
            for p in dict.fromkeys(pick):
                body.append([p[0], _n(p[1]), _r(p[7]), _r(p[6]), f"{p[2]:.3f}", _r(p[3]),
                             _r(p[4]), _r(p[5])])
        L.append(_md_table(hdr, body))
    L.append("\nThe same excess seen in the energy: ΔU of the liquid springs against γ times the "
             "change of the liquid surface's true (3-D) area (a real liquid stores exactly "
             "that) and against U_surface = γΔA_free (the exposed bath area, the geometric "
             "model's surface energy), at the first frame beyond δ_*** and at the deepest "
             "frame:\n")
    hdr = ["scene", "δ/ℓcurv", "ΔR/R", "ΔU_springs/γΔA_3D", "ΔU_springs/γΔA_free",
           "δ/ℓcurv", "ΔR/R", "ΔU_springs/γΔA_3D", "ΔU_springs/γΔA_free",
           "marginal, /γΔA_free", "marginal, /γΔA_3D", "V/V_geo", "U_grav/U_grav,geo",
           "edge pull /γ"]
    L.append(_md_table(hdr, [[r["scene"], _r(r.get("frame_depth_d3")),
                             _r(r.get("frame_retraction_d3")),
                             _r(r.get("springs_over_area3d_d3")),
                             _r(r.get("springs_over_usurf_d3")),
                             _r(r.get("frame_depth_max")), _r(r.get("frame_retraction_max")),
                             _r(r.get("springs_over_area3d_max")),
                             _r(r.get("springs_over_usurf_max")),
                             _r(r.get("marginal_springs_over_free")),
                             _r(r.get("marginal_springs_over_3d")),
                             _r(r.get("volume_over_model_max")),
                             _r(r.get("ugrav_over_model_max")),
                             _r(r.get("edge_pull_over_gamma"))] for r in rows]))
    L.append("\n'marginal': the liquid springs' energy increase between the two deepest frames "
             "over γ times the increase of the exposed bath area (resp. of the liquid's 3-D "
             "area) — what the lattice liquid charges per unit of newly exposed bath, where a "
             "real liquid charges exactly γ. V/V_geo, U_grav/U_grav,geo: the lifted volume and "
             "the gravitational energy at the deepest frame over the geometric model's. 'edge pull': "
             "r σ_rr / (W γ) averaged over 0.6–0.95 W in the deepest stress profile (σ_rr "
             "the sheet's azimuthally averaged radial membrane stress, W the edge radius): with "
             "the hoop stress relaxed by wrinkles r σ_rr is constant and equals the edge's pull "
             "per unit length times W, which is γ for a real liquid.\n")
    L.append("")
    L.append(_note(notes, "limit-shear", "*(discussion: to be written)*"))
    L.append("\n### 2. The lattice cuts the regime I logarithm off\n")
    L.append("r_in = ℓc exp(−2πγ/C_I): the inner cut-off the measured C_I implies, "
             "C_I = 2πγ/ln(ℓc/r_in) (the continuum has r_in = ℓ_b = √(B/γ)); 'cut-off form' "
             "is `theory.coeff_I_cutoff` (r_cut = max(ℓ_b, R_i, a); n/a when R_i ≥ ℓc).\n")
    hdr = ["scene", "ε", "ℓc/a", "R_i/a", "C_I/γ", "4π/ln(1/ε)", "ratio",
           "cut-off form /γ", "ratio", "ℓ_b/a", "r_in/a", "F_*/2δ_* ratio"]
    body = []
    for r in rows:
        ci = r["C_I"]
        rin = r["l_c"] * math.exp(-2 * math.pi * r["gamma"] / ci) / r["spacing"] if ci else None
        lb = math.sqrt(r["eps"]) * r["l_c"] / r["spacing"]
        body.append([r["scene"], _n(r["eps"], "{:.2g}"), _n(r["lc_over_a"]),
                     _n(r["indenter_radius"] / r["spacing"]),
                     _n(ci / r["gamma"] if ci else None), _n(r["C_I_pred"] / r["gamma"]),
                     _r(r["C_I_ratio"]),
                     _n(r["C_I_pred_cutoff"] / r["gamma"] if r["C_I_pred_cutoff"] else None,
                        none="n/a"),
                     _r(r["C_I_ratio_cutoff"]), _n(lb, "{:.2g}"), _n(rin, "{:.2g}"),
                     _r(r["C_I_collapse_ratio"])])
    L.append(_md_table(hdr, body))
    L.append("")
    L.append(_note(notes, "limit-log", "*(discussion: to be written)*"))
    L.append("\n### 3. No adhesion in folds\n")
    hdr = ["scene", "δ_max/ℓcurv", "contact energy / work at δ_max"]
    L.append(_md_table(hdr, [[r["scene"], _r(r["deepest_over_lcurv"]),
                             _n(r["contact_energy_over_work"], "{:.2g}")] for r in rows]))
    L.append("")
    L.append(_note(notes, "limit-folds", "*(discussion: to be written)*"))
    L.append("\n\n## Equilibrium checks\n")
    hdr = ["scene", "max |F − ρgV|/F", "converged records"]
    L.append(_md_table(hdr, [[r["scene"], _n(r["archimedes_max"], "{:.2g}"),
                             f"{r['converged_fraction'] * 100:.0f} %"] for r in rows]))
    L.append("")
    L.append(_note(notes, "reproduce", ""))
    return "\n".join(L) + "\n"

# ---------------------------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write-configs", action="store_true",
                    help="(re)write examples/validation/*.toml from SCENES and stop")
    ap.add_argument("--quick", action="store_true", help="only the tiny smoke scenes")
    ap.add_argument("--only", action="append", metavar="NAME",
                    help="run only this scene (repeatable); the report covers every "
                         "finished scene")
    ap.add_argument("--groups", default="main,convergence,fig9,limits",
                    help="comma list of groups to run (default main,convergence,fig9,limits)")
    ap.add_argument("--report-only", action="store_true", help="do not run, only report")
    ap.add_argument("--no-report", action="store_true", help="run, do not report")
    args = ap.parse_args(argv)
    if args.write_configs:
        for p in write_configs():
            print(f"wrote {p.relative_to(ROOT)}")
        return 0
    if not (EXAMPLES / "main.toml").exists():
        write_configs()
    groups = ["quick"] if args.quick else [g.strip() for g in args.groups.split(",") if g]
    if args.only:
        groups = [g for g in GROUPS if any(s.group == g and s.name in args.only
                                           for s in SCENES)]
    if not args.report_only:
        run_scenes(groups, only=set(args.only) if args.only else None)
    if not args.no_report:
        report(quick=args.quick, log=print)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(main())
