"""``mdfilm analyze``: from a run directory to ``analysis/summary.json`` and the figures.

:func:`analyze_run` reads the run (:class:`~mdfilm.analysis.reader.RunDir`), rebuilds its scene
from the stored config, and

1. fits the loading force curve (:func:`~mdfilm.analysis.regimes.analyze_force_curve`) against
   the theory (:func:`mdfilm.theory.scales`): the four regime coefficients with their windows,
   the three transitions, every number with an uncertainty and its ratio to the prediction;
2. per trajectory frame: the exposed liquid area and ``U_surface = gamma Delta A_free``, the
   liquid springs' energy change, ``U_gravity``, the lifted volume, the edge radius ``W`` and
   the retraction, the membrane stress and the wrinkled zone (height variance and hoop stress);
3. per record of ``force.csv``: every term's energy change from the relaxed flat state and the
   work ``int F d delta`` (their sum must match it at equilibrium), the Archimedes residual;
4. the geometric model at the same depths;
5. the force budget of every frame (:mod:`~mdfilm.analysis.budget`, docs/FORCE_BUDGET.md):
   where the probe's force crosses circles of radius r (by term: sheet, liquid, buoyancy)
   and whether it closes, the liquid's tension and meniscus angle at the edge, the hoop
   stress's sign, U_surface, U_gravity and the profile against the geometric model;
6. figures (force.png, stress.png, profile.png, energies.png, force_budget.png,
   hoop_sign.png, budget_frames.png, sheet top and side views at the selected frames) and,
   on request, VTK / extended-XYZ exports.

All outputs are SI. The flat reference is the run's stored relaxed flat start
(``mdfilm/relaxed_position``) when present, else the analytic relaxed state of
:mod:`mdfilm.analysis.geometry`.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .. import theory
from . import budget as bud
from . import export as ex
from . import geometry as geo
from . import pictures as pic
from .reader import RunDir, parse_frames
from .regimes import Predictions, _clean, _f, analyze_force_curve
from .stress import membrane_stress, radial_bins, stress_profile

__all__ = ["analyze_run", "SUMMARY", "ANALYSIS_DIR", "EXPORTS"]

SUMMARY = "summary.json"
ANALYSIS_DIR = "analysis"
EXPORTS = ("vtk", "xyz")
#: A wrinkled zone "reaches the edge" when its outer end is within this many spacings of the
#: outermost sheet bin.
EDGE_REACH_SPACINGS = 1.5


def _ratio(a, b):
    a, b = _f(a), _f(b)
    if a is None or b is None or b == 0:
        return None
    return a / b


def _cumulative_work(d, F):
    """``int_0^delta F d delta'`` by the trapezoidal rule from (0, 0)."""
    dd = np.concatenate([[0.0], d])
    FF = np.concatenate([[0.0], F])
    return np.cumsum(0.5 * (FF[1:] + FF[:-1]) * np.diff(dd))


def _geometric(s, depths):
    """Geometric model at the given depths (m), skipping those beyond its range."""
    d = np.asarray(depths, float)
    ok = np.isfinite(d) & (d > 0) & (d / s.curvature_length <= theory.DELTA_MAX)
    out = {k: np.full(len(d), np.nan) for k in ("force", "volume", "u_gravity", "u_surface",
                                                 "edge_radius")}
    if ok.any():
        idx = np.flatnonzero(ok)
        order = idx[np.argsort(d[idx])]
        gm = theory.geometric_model(d[order], s)
        for k in out:
            out[k][order] = getattr(gm, k)
    out["depth"] = d
    return out


def _model_profile(s, depth, r_m):
    x = depth / s.curvature_length
    if not (0 < x <= theory.DELTA_MAX):
        return None
    try:
        p = theory.solve_profile(x, r_eval=np.asarray(r_m) / s.curvature_length)
    except (RuntimeError, ValueError):
        return None
    return p.zeta * s.curvature_length


def analyze_run(path, out=None, frames: str | None = None, export=(), log=None,
                pictures: bool = True, threads: int | None = None) -> dict:
    """Analyse a run directory; write ``<out>/summary.json`` (default ``<path>/analysis``).

    Parameters
    ----------
    path : path
        The run directory.
    out : path, optional
        Output folder.
    frames : str, optional
        Frames for the stress/profile plots, sheet pictures and exports
        (:func:`~mdfilm.analysis.reader.parse_frames`; default ``auto``: four frames spread
        in log depth, including the deepest).
    export : iterable of {"vtk", "xyz"}
        Exports of the selected frames.
    log : callable, optional
        Progress lines.
    pictures : bool
        Write the PNGs.
    threads : int, optional
        Threads for the virial evaluation (default: the run's).

    Returns
    -------
    dict
        The summary (as written to JSON).

    Raises
    ------
    mdfilm.analysis.reader.NotARunDirectory
        ``path`` is not a run directory.
    ValueError
        A bad ``frames`` or ``export`` value.
    """
    log = log or (lambda s: None)
    t0 = time.perf_counter()
    export = [e.strip().lower() for e in (export or ()) if e and e.strip()]
    bad = [e for e in export if e not in EXPORTS]
    if bad:
        raise ValueError(f"--export {','.join(bad)}: expected a comma list of "
                         f"{', '.join(EXPORTS)}")
    with RunDir(path) as rd:
        return _analyze(rd, out, frames, export, log, pictures, threads, t0)


@dataclass
class _Context:
    """What every step of the analysis reads: the run, its scene and the output choices.
    Filled in on the way: ``system`` (the run's terms), ``budget_roles``
    (:func:`~mdfilm.analysis.budget.classify_terms`) and ``gm_frames`` (the geometric model at
    the frames' depths)."""

    rd: RunDir
    out: Path
    sel: list
    log: object
    t0: float
    system: object = None

    def __post_init__(self):
        rd = self.rd
        self.cfg, self.s, self.sc, self.u, self.lat = (rd.config, rd.scales, rd.scene,
                                                       rd.units, rd.lattice)
        self.a, self.gamma = self.u.length, self.u.tension
        self.R = self.cfg.film.radius
        self.lcurv = self.s.curvature_length


def _analyze(rd: RunDir, out, frames, export, log, pictures, threads, t0) -> dict:
    out = Path(out) if out is not None else rd.path / ANALYSIS_DIR
    out.mkdir(parents=True, exist_ok=True)
    sel = parse_frames(frames, rd.n_frames, rd.frame_depths)
    log(f"analysing {rd.path}: {len(rd.curve['depth'])} records, {rd.n_frames} frames; "
        f"selected frames {sel}")
    cx = _Context(rd=rd, out=out, sel=sel, log=log, t0=t0)
    fit = _fit_force_curve(cx)
    cx.system = cx.sc.build_system(threads=threads)
    ref = _flat_reference(cx)
    fr = _analyze_frames(cx, ref)
    log(f"frames analysed ({time.perf_counter() - t0:.1f} s)")
    en = _record_energies(cx, fit, ref)
    gm_grid = _attach_model(cx, fit, fr.rows)
    summary = _summary(cx, fit, ref, fr, en, gm_grid)
    summary["force_budget"] = fb = bud.run_section(cx.budget_roles, fr.budget_rows,
                                                   fr.budget_curves)
    if fb["worst_frame"] is not None:
        n_ok = sum(r["closes"] for r in fr.budget_rows)
        n_on = len(fr.budget_rows) - len(fb["frames_without_contact"])
        log(f"force budget closes within {bud.CLOSURE_TOL:.0%} on {n_ok}/{n_on} frames in "
            f"contact (worst |res|/F = {fb['worst_frame']['max_residual_over_force']:.2g} at "
            f"frame {fb['worst_frame']['frame']}; docs/FORCE_BUDGET.md)")
    files = summary["files"]
    if pictures:
        _pictures(cx, summary, fit, fr, en, gm_grid)
    _exports(cx, export, fr.fields_sel, files)
    summary["wall_time"] = time.perf_counter() - t0
    clean = _clean(summary)
    (out / SUMMARY).write_text(json.dumps(clean, indent=1, allow_nan=False) + "\n",
                               encoding="utf-8")
    log(f"wrote {out / SUMMARY} ({summary['wall_time']:.1f} s)")
    return clean


def _fit_force_curve(cx: _Context) -> SimpleNamespace:
    """The loading curve, sorted by depth, and its regime fits (with the delta_* collapse's
    coefficients added to regimes I and II)."""
    s, curve, load = cx.s, cx.rd.curve, cx.rd.loading()
    d = np.asarray(curve["depth"][load], float)
    F = np.asarray(curve["force"][load], float)
    order = np.argsort(d, kind="stable")
    d, F = d[order], F[order]
    pred = Predictions.from_scales(s, spacing=cx.a)
    ra = analyze_force_curve(d, F, pred)
    ds = ra.transitions["delta_star"]
    if ds.value is not None:
        Fs = ds.extra["F_star"]
        rel = (ds.uncertainty or 0) / ds.value
        c1 = Fs / (2 * ds.value)
        c2 = Fs / (2 * ds.value ** 2)
        ra.regimes["I"].extra["from_collapse"] = {
            "value": c1, "uncertainty": c1 * rel, "ratio": _ratio(c1, s.coeff_I),
            "ratio_cutoff": _ratio(c1, pred.coeff_I_cutoff),
            "note": "F_*/(2 delta_*) of the delta_* collapse fit"}
        c2p = pred.coefficient("II", [ds.value])
        ra.regimes["II"].extra["from_collapse"] = {
            "value": c2, "uncertainty": c2 * 2 * rel, "prediction_at_delta_star": c2p,
            "ratio": _ratio(c2, c2p), "note": "F_*/(2 delta_*^2) of the delta_* collapse fit"}
    return SimpleNamespace(d=d, F=F, order=order, load=load, pred=pred, ra=ra)


def _flat_reference(cx: _Context) -> SimpleNamespace:
    """The flat state energies and areas are measured from (see the module doc)."""
    system, lat, rd, u = cx.system, cx.lat, cx.rd, cx.u
    box_r = system.box
    liq_tris = lat.triangles[~lat.triangle_is_sheet]
    rel_m = rd.relaxed_position
    if rel_m is None:
        return SimpleNamespace(
            source=("the analytic relaxed flat state (sheet strained by (1 - 1/3) gamma/Y); "
                    "energies relative to the first record"),
            A_liq=geo.flat_liquid_area(lat, cx.sc.youngs_2d),
            W0=geo.flat_edge_radius(lat, cx.sc.youngs_2d), E=None,
            A3=geo.flat_liquid_area(lat, cx.sc.youngs_2d), liq_tris=liq_tris)
    # the stored relaxed start carries the seeded z-imperfection of the sheet; the flat
    # relaxation itself keeps z = 0 exactly (nothing breaks the up-down symmetry), so the
    # flat equilibrium is that state with z = 0 (the imperfection's own energy, released
    # by the first relaxation, would otherwise offset every energy change)
    ref = rel_m / cx.a
    ref[:, 2] = 0.0
    A_liq = float(geo.projected_areas(ref, box_r, liq_tris).sum())
    W0 = geo.edge_radius(ref, lat.edge_ring, box=box_r)
    from ..forces import probe_of

    probe = probe_of(system.terms)
    if probe is not None:
        probe.depth = 0.0
    system.compute(ref.copy())
    E = {k: v * u.energy for k, v in system.energies.items()}
    return SimpleNamespace(
        source=("the run's relaxed flat start (mdfilm/relaxed_position) with the seeded "
                "z-imperfection removed (z = 0)"),
        A_liq=A_liq, W0=W0, E=E, A3=geo.liquid_area_3d(ref, box_r, liq_tris),
        liq_tris=liq_tris)


def _analyze_frames(cx: _Context, ref) -> SimpleNamespace:
    """Every trajectory frame: geometry, stress, wrinkles and the force budget; the selected
    frames' profiles and fields besides."""
    rd, lat, a = cx.rd, cx.lat, cx.a
    box_r = cx.system.box
    fr = SimpleNamespace(rows=[], stress_profiles=[], zeta_profiles=[], fields_sel={},
                         budget_rows=[], budget_curves=[])
    bins = SimpleNamespace(sheet=radial_bins(cx.R / a * 1.02 + 1.0, 1.0),
                           zeta=radial_bins(0.5 * min(box_r), 1.0))
    cx.budget_roles = bud.classify_terms(cx.system, lat.positions, lat.is_sheet)
    cx.gm_frames = _geometric(cx.s, np.asarray(rd.frame_depths[:rd.n_frames], float))
    for i in range(rd.n_frames):
        pos = rd.positions(i) / a
        depth = float(rd.frame_depths[i])
        ms = membrane_stress(cx.system, pos, triangles=rd.triangles)
        sp = stress_profile(ms, bins.sheet, mask=lat.is_sheet)
        hz = geo.wrinkle_zone_from_height(pos, bins.sheet, depth / a, mask=lat.is_sheet,
                                          box=box_r, imperfection=cx.cfg.protocol.imperfection)
        row = _frame_row(cx, ref, i, pos, depth, sp, hz)
        fr.rows.append(row)
        _frame_budget(cx, fr, i, pos, depth, ms, row, bins)
        if i in cx.sel:
            _selected_frame(cx, fr, i, pos, depth, ms, sp, hz, bins)
    return fr


def _frame_row(cx: _Context, ref, i, pos, depth, sp, hz) -> dict:
    """One frame's summary row (SI): areas, energies, volume, edge, wrinkled zones."""
    rd, a, gamma, u = cx.rd, cx.a, cx.gamma, cx.u
    box_r = cx.system.box
    dA = geo.exposed_area(pos, box_r, ref.liq_tris, ref.A_liq)
    A3 = geo.liquid_area_3d(pos, box_r, ref.liq_tris)
    W = geo.edge_radius(pos, cx.lat.edge_ring, box=box_r)
    hoop = geo.wrinkle_zone_from_hoop(sp.r, sp.sigma_tt, sp.count)
    last_bin = sp.r[np.flatnonzero(sp.count >= 6)[-1]] if (sp.count >= 6).any() else None
    obs = {}
    for col in rd.energy_columns():
        v = rd.observable(col)
        if v is not None and len(v) > i:
            obs[col] = float(v[i])
    row = {
        "frame": i, "step": int(rd.frame_steps[i]), "depth": depth,
        "force": float(rd.frame_forces[i]), "phase": str(rd.frame_phases[i]),
        "exposed_area": dA * a * a, "u_surface": gamma * dA * a * a,
        "liquid_area_3d_change": (A3 - ref.A3) * a * a,
        "volume": geo.lifted_volume(cx.system, pos) * u.volume, "edge_radius": W * a,
        "retraction": (ref.W0 - W) * a, "r_minus_w": cx.R - W * a,
    }
    E_ref, gname = ref.E, cx.sc.gravity_term
    # the bath's springs: the term that says it is (Term.bath_stiffness); its energy change is
    # reported under the report's key u_liquid_springs
    springs = next((t.name for t in cx.system.terms if t.bath_stiffness is not None), None)
    if E_ref is not None and springs and f"e_{springs}" in obs:
        row["u_liquid_springs"] = obs[f"e_{springs}"] - E_ref.get(springs, 0.0)
    if gname and f"e_{gname}" in obs:
        row["u_gravity"] = obs[f"e_{gname}"] - (E_ref.get(gname, 0.0) if E_ref else 0.0)
    for key, z in (("wrinkles_height", hz), ("wrinkles_hoop", hoop)):
        reach = (z["r_outer"] is not None and last_bin is not None and
                 z["r_outer"] >= last_bin - EDGE_REACH_SPACINGS)
        row[key] = {"r_inner": None if z["r_inner"] is None else z["r_inner"] * a,
                    "r_outer": None if z["r_outer"] is None else z["r_outer"] * a,
                    "filled_fraction": z["filled_fraction"],
                    "threshold": z["threshold"] * (a if key == "wrinkles_height" else gamma),
                    "reaches_edge": bool(reach)}
    return row


def _frame_budget(cx: _Context, fr, i, pos, depth, ms, row, bins) -> None:
    """The frame's force budget (:mod:`mdfilm.analysis.budget`): its SI row, and its curves
    when the frame is selected. The model's energies are filled in by :func:`_attach_model`."""
    a, lat = cx.a, cx.lat
    virial = -ms.sigma * ms.area[:, None]  # sigma = -W/A, so this is the internal virial
    virial[~np.isfinite(virial)] = 0.0
    fb = bud.frame_budget(cx.system, cx.budget_roles, pos, depth / a, lat.is_sheet,
                          lat.edge_ring, virial=virial)
    hoop = bud.compressive_zone(ms.r, ms.sigma_tt, lat.is_sheet, bins.sheet)
    zp = geo.azimuthal_profile(pos, bins.zeta, box=cx.system.box)
    W = fb.edge.get("radius", cx.R / a)
    m = (zp.count > 0) & (zp.r <= W)
    mz = _model_profile(cx.s, depth, zp.r[m] * a)
    rms = (float(np.sqrt(np.mean((zp.zeta[m] * a - mz) ** 2))) / depth
           if mz is not None and m.any() and depth > 0 else None)
    energies = {"u_surface": row["u_surface"], "u_gravity": row.get("u_gravity"),
                "model_u_surface": _f(cx.gm_frames["u_surface"][i]),
                "model_u_gravity": _f(cx.gm_frames["u_gravity"][i])}
    brow = bud.frame_summary(fb, depth, cx.u, cx.s, energies, rms, hoop)
    brow.update({"frame": i, "depth": depth, "force_stored": row["force"]})
    fr.budget_rows.append(brow)
    if i in cx.sel:
        c = bud.frame_curves(fb, depth, cx.u, cx.s)
        c["frame"] = i
        fr.budget_curves.append(c)


def _selected_frame(cx: _Context, fr, i, pos, depth, ms, sp, hz, bins) -> None:
    """Profiles and fields of a selected frame (for the plots and exports)."""
    rd, a, gamma, lat = cx.rd, cx.a, cx.gamma, cx.lat
    prof = sp.to_dict(length=a, tension=gamma)
    prof.update({"depth": depth, "frame": i})
    fr.stress_profiles.append(prof)
    zp = geo.azimuthal_profile(pos, bins.zeta, box=cx.system.box)
    m = zp.count > 0
    zrow = {"depth": depth, "frame": i, "r": (zp.r[m] * a).tolist(),
            "zeta": (zp.zeta[m] * a).tolist(), "count": zp.count[m].tolist(),
            "height_rms": [None if not np.isfinite(x) else x * a for x in hz["rms"]],
            "height_rms_r": (hz["r"] * a).tolist()}
    mr = np.linspace(0.0, float(zp.r[m].max()) * a if m.any() else cx.R, 120)
    mz = _model_profile(cx.s, depth, mr)
    zrow["model_r"] = mr.tolist() if mz is not None else None
    zrow["model_zeta"] = mz.tolist() if mz is not None else None
    fr.zeta_profiles.append(zrow)
    fr.fields_sel[i] = ex.FrameFields(
        index=i, step=int(rd.frame_steps[i]), depth=depth,
        force=float(rd.frame_forces[i]), position=pos * a, height=pos[:, 2] * a,
        sigma_rr=ms.sigma_rr * gamma, sigma_tt=ms.sigma_tt * gamma,
        sheet=lat.is_sheet.astype(int))


def _record_energies(cx: _Context, fit, ref) -> SimpleNamespace:
    """Every term's energy change per loading record, and the work ``int F d delta``."""
    curve, d = cx.rd.curve, fit.d
    dU, base_note = {}, None
    for t in [c[2:] for c in cx.rd.energy_columns()]:
        e = np.asarray(curve[f"e_{t}"][fit.load], float)[fit.order]
        if ref.E is not None:
            dU[t] = e - ref.E.get(t, 0.0)
        else:
            dU[t] = e - e[0] if len(e) else e
            base_note = "relative to the first record (no stored flat state)"
    work = _cumulative_work(d, fit.F)
    total = sum(dU.values()) if dU else np.zeros_like(d)
    arch = np.asarray(curve.get("archimedes", np.full(len(fit.load), np.nan))[fit.load], float)
    return SimpleNamespace(dU=dU, base_note=base_note, work=work, total=total,
                           archimedes=arch[np.isfinite(arch)])


def _attach_model(cx: _Context, fit, rows) -> dict:
    """The geometric model at the frames' depths (into each row) and on a grid over the
    loading curve (returned)."""
    d, lcurv, gm = fit.d, cx.lcurv, cx.gm_frames
    dmax_model = min(d.max() if len(d) else 0.0, theory.DELTA_MAX * lcurv)
    grid = (np.geomspace(max(d.min(), 1e-3 * dmax_model), dmax_model, 80)
            if len(d) and dmax_model > 0 else np.array([]))
    for k, r in enumerate(rows):
        r["model"] = {"volume": _f(gm["volume"][k]), "u_surface": _f(gm["u_surface"][k]),
                      "u_gravity": _f(gm["u_gravity"][k]),
                      "retraction": _f(cx.R - gm["edge_radius"][k]),
                      "force": _f(gm["force"][k])}
    return _geometric(cx.s, grid)


def _summary(cx: _Context, fit, ref, fr, en, gm_grid) -> dict:
    """The summary dict (before cleaning): run, theory, fits, checks, per-frame rows."""
    rows = fr.rows
    load_frames = [r for r in rows if r["phase"] != "unload"]
    deepest = max(load_frames or rows, key=lambda r: r["depth"]) if rows else None
    wr_first = {}
    for key in ("wrinkles_height", "wrinkles_hoop"):
        hit = [r["depth"] for r in sorted(load_frames, key=lambda r: r["depth"])
               if r[key]["reaches_edge"]]
        wr_first[key] = hit[0] if hit else None
    s, ra, d, fa = cx.s, fit.ra, fit.d, en.archimedes
    return {
        "mdfilm_analysis": 1,
        "run": _summary_run(cx, fit, ref),
        "theory": {k: v for k, v in theory.to_json_dict(s, []).items()
                   if k != "geometric_model"},
        "regimes": ra.to_dict()["regimes"],
        "transitions": ra.to_dict()["transitions"],
        "local_exponent": {"depth": d.tolist(), "exponent": ra.local_exponent.tolist(),
                           "stderr": ra.local_exponent_err.tolist()},
        "archimedes": {
            "n": int(len(fa)), "median": _f(np.median(fa)) if len(fa) else None,
            "mean": _f(fa.mean()) if len(fa) else None,
            "max": _f(fa.max()) if len(fa) else None,
            "fraction_below_1e-3": _f((fa < 1e-3).mean()) if len(fa) else None,
            "note": "|F - rho g V| / F over the loading records (0 at equilibrium with gravity "
                    "on the whole interface; nan when gravity is on the sheet only)",
        },
        "edge": _summary_edge(ref.W0 * cx.a, deepest),
        "energies": {
            "reference": en.base_note or ref.source,
            "depth": d.tolist(), "work": en.work.tolist(),
            "delta_u": {t: v.tolist() for t, v in en.dU.items()},
            "total_minus_work_at_max_depth": _f(en.total[-1] - en.work[-1]) if len(d) else None,
            "relative_mismatch_at_max_depth": _ratio(en.total[-1] - en.work[-1], en.work[-1])
            if len(d) else None,
            "note": "delta_u: each term's energy change from the flat state (J); their sum "
                    "equals the work int F d delta at quasi-static equilibrium up to the "
                    "trapezoidal error of the depth grid",
        },
        "surface": _summary_surface(deepest, cx.lcurv),
        "wrinkles": {
            "height_threshold": f"rms height residual (axisymmetric profile to 2nd order and "
                                f"tilt removed) > max({geo.WRINKLE_RMS_FRACTION:g} delta, "
                                f"{geo.WRINKLE_RMS_FLOOR:g} a, 10 x imperfection)",
            "hoop_threshold": f"sigma_tt < {geo.HOOP_FRACTION:g} gamma",
            "first_depth_reaching_edge": wr_first,
            "delta_2star_measured": ra.transitions["delta_2star"].value,
            "delta_2star_predicted": _f(s.delta_2star),
        },
        "frames": rows,
        "stress_profiles": fr.stress_profiles,
        "profiles": fr.zeta_profiles,
        "geometric_model": {k: [_f(x) for x in v] for k, v in gm_grid.items()},
        "selected_frames": cx.sel,
        "files": {},
    }


def _summary_run(cx: _Context, fit, ref) -> dict:
    rd, cfg, sc, d = cx.rd, cx.cfg, cx.sc, fit.d
    return {
        "directory": str(rd.path), "partial": rd.partial,
        "config_source": cfg.source, "n_records": int(len(rd.curve["depth"])),
        "n_loading_records": int(fit.load.sum()), "n_frames": rd.n_frames,
        "depth_range": [_f(d.min()) if len(d) else None, _f(d.max()) if len(d) else None],
        "active_terms": sc.active, "terms": [ln.strip() for ln in sc.describe()],
        "spacing": cx.a, "film_radius": cx.R, "indenter_radius": cfg.indenter.radius,
        "indenter_contact_radius": sc.indenter_radius * cx.a,
        "flat_reference": ref.source,
    }


def _summary_edge(flat_radius, deepest) -> dict:
    return {
        "flat_radius": flat_radius,
        "deepest": None if deepest is None else {
            "depth": deepest["depth"], "edge_radius": deepest["edge_radius"],
            "retraction": deepest["retraction"],
            "model_retraction": deepest["model"]["retraction"],
            "ratio": _ratio(deepest["retraction"], deepest["model"]["retraction"])},
        "note": "W = mean radius of the sheet's perimeter particles; retraction = W_flat - "
                "W (W_flat: the relaxed flat film's, below the nominal R by about half a "
                "spacing since the perimeter particles lie inside the disc; per frame "
                "r_minus_w = R - W as well); model: R - W of the geometric model "
                "(inextensible sheet)",
    }


def _summary_surface(deepest, lcurv) -> dict:
    return {
        "method": "U_surface = gamma * Delta A_free, Delta A_free = increase of the total "
                  "xy-projected area of the liquid triangles (>= 1 liquid vertex) over the "
                  "flat reference; compared with the liquid springs' energy change, which "
                  "also pays for the meniscus tilt and the lattice liquid's shear",
        "deepest": None if deepest is None else {
            "depth": deepest["depth"], "u_surface": deepest["u_surface"],
            "u_liquid_springs": deepest.get("u_liquid_springs"),
            "ratio_liquid_springs_to_u_surface": _ratio(deepest.get("u_liquid_springs"),
                                                        deepest["u_surface"]),
            "model_u_surface": deepest["model"]["u_surface"],
            "ratio_to_model": _ratio(deepest["u_surface"], deepest["model"]["u_surface"]),
            "u_gravity": deepest.get("u_gravity"),
            "model_u_gravity": deepest["model"]["u_gravity"],
            "ratio_gravity_to_model": _ratio(deepest.get("u_gravity"),
                                             deepest["model"]["u_gravity"]),
            "volume": deepest["volume"], "model_volume": deepest["model"]["volume"],
            "ratio_volume_to_model": _ratio(deepest["volume"], deepest["model"]["volume"]),
            "volume_over_lcurv3": deepest["volume"] / lcurv ** 3},
    }


def _picture(cx: _Context, problems: list, key, fn, *args, **kw):
    """Draw one figure; a figure that cannot be drawn is reported, not fatal."""
    try:
        return str(fn(*args, **kw))
    except Exception as e:  # noqa: BLE001
        problems.append(f"{key}: {type(e).__name__}: {e}")
        cx.log(f"warning: figure {key} not drawn ({type(e).__name__}: {e})")
        return None


def _pictures(cx: _Context, summary, fit, fr, en, gm_grid) -> None:
    """force.png, stress.png, profile.png, energies.png, the force budget's figures and the
    sheet views of the selected frames (paths into ``summary["files"]``)."""
    files, out, d, s = summary["files"], cx.out, fit.d, cx.s
    problems = summary.setdefault("picture_problems", [])
    pic_ = lambda key, fn, *a, **k: _picture(cx, problems, key, fn, *a, **k)  # noqa: E731
    if len(d):
        files["force"] = pic_("force", pic.force_plot, out / "force.png", d, fit.F,
                              analysis=fit.ra, scales=s,
                              geometric=(gm_grid["depth"], gm_grid["force"]),
                              coeff_I_cutoff=fit.pred.coeff_I_cutoff)
    if fr.stress_profiles:
        files["stress"] = pic_("stress", pic.stress_plot, out / "stress.png",
                               fr.stress_profiles, cx.gamma, cx.R, cx.lcurv)
        files["profile"] = pic_("profile", pic.profile_plot, out / "profile.png",
                                fr.zeta_profiles, cx.lcurv)
    lf = sorted([r for r in fr.rows if r["phase"] != "unload"], key=lambda r: r["depth"])
    if lf and len(d):
        files["energies"] = pic_(
            "energies", pic.energy_plot, out / "energies.png", cx.lcurv,
            depth=np.array([r["depth"] for r in lf]),
            volume=np.array([r["volume"] for r in lf]),
            u_surface=np.array([r["u_surface"] for r in lf]),
            u_gravity=np.array([r.get("u_gravity", np.nan) for r in lf]),
            u_liquid=np.array([r.get("u_liquid_springs", np.nan) for r in lf]),
            model=gm_grid, record_depth=d, terms=en.dU, work=en.work)
    _budget_pictures(cx, summary, fr, pic_)
    _sheet_pictures(cx, fr, files, pic_)
    for k in [k for k, v in files.items() if v is None]:
        del files[k]


def _budget_pictures(cx: _Context, summary, fr, pic_) -> None:
    """force_budget.png (F(r) and the profiles), hoop_sign.png, budget_frames.png."""
    files, out = summary["files"], cx.out
    if fr.budget_curves:
        prof = {p["frame"]: p for p in fr.zeta_profiles}
        files["force_budget"] = pic_("force_budget", pic.budget_plot, out / "force_budget.png",
                                     fr.budget_curves, prof, cx.lcurv)
    if fr.fields_sel:
        tris = cx.lat.triangles[cx.lat.triangle_is_sheet]
        files["hoop_sign"] = pic_("hoop_sign", pic.hoop_sign_map, out / "hoop_sign.png",
                                  list(fr.fields_sel.values()), tris, cx.R, cx.gamma,
                                  cx.lcurv)
    rows = summary["force_budget"]["frames"]
    if rows:
        files["budget_frames"] = pic_("budget_frames", pic.budget_frames_plot,
                                      out / "budget_frames.png", rows, cx.lcurv,
                                      bud.CLOSURE_TOL)


def _sheet_pictures(cx: _Context, fr, files, pic_) -> None:
    lat, a, R = cx.lat, cx.a, cx.R
    sheet_tris = lat.triangles[lat.triangle_is_sheet]
    pics = []
    row0 = np.flatnonzero(np.abs(lat.positions[:, 1]) < 0.25)  # the lattice row y = 0
    section = row0[np.argsort(lat.positions[row0, 0])]
    for i, fld in fr.fields_sel.items():
        pics.append(pic_(f"sheet_top_{i}", pic.sheet_top_view, cx.out / f"sheet_top_{i:04d}.png",
                         fld.position, sheet_tris, fld.depth, R))
        pics.append(pic_(f"sheet_side_{i}", pic.sheet_side_view,
                         cx.out / f"sheet_side_{i:04d}.png", fld.position, lat.is_sheet,
                         fld.depth, cx.sc.indenter_radius * a, a, R, section=section))
    files["sheet"] = [p for p in pics if p]


def _exports(cx: _Context, export, fields_sel, files) -> None:
    """VTK (one .vtu per selected frame and a .pvd series) and extended XYZ."""
    lat, rd, out = cx.lat, cx.rd, cx.out
    if "vtk" in export:
        vdir = out / "vtk"
        entries = []
        for i, fld in fields_sel.items():
            p = ex.write_vtu(vdir / f"frame_{i:04d}.vtu", fld, lat.triangles, rd.box,
                             lat.triangle_is_sheet)
            entries.append((fld.depth, p.name))
        files["vtk"] = str(ex.write_pvd(vdir / "series.pvd", entries))
    if "xyz" in export:
        xp = out / "frames.extxyz"
        z_edge = 2.0 * (cx.cfg.indenter.depth + cx.cfg.indenter.radius)
        with open(xp, "w", encoding="utf-8") as fh:
            for i, fld in fields_sel.items():
                ex.write_extxyz_frame(fh, fld, rd.box, z_edge, 0.5 * cx.a)
        files["xyz"] = str(xp)
