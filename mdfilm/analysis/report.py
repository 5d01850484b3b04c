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
5. figures (force.png, stress.png, profile.png, energies.png, sheet top and side views at the
   selected frames) and, on request, VTK / extended-XYZ exports.

All outputs are SI. The flat reference is the run's stored relaxed flat start
(``mdfilm/relaxed_position``) when present, else the analytic relaxed state of
:mod:`mdfilm.analysis.geometry`.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from .. import theory
from . import export as ex
from . import geometry as geo
from . import pictures as pic
from .reader import RunDir, parse_frames
from .regimes import Predictions, _clean, analyze_force_curve
from .stress import membrane_stress, radial_bins, stress_profile

__all__ = ["analyze_run", "SUMMARY", "ANALYSIS_DIR", "EXPORTS"]

SUMMARY = "summary.json"
ANALYSIS_DIR = "analysis"
EXPORTS = ("vtk", "xyz")
#: A wrinkled zone "reaches the edge" when its outer end is within this many spacings of the
#: outermost sheet bin.
EDGE_REACH_SPACINGS = 1.5


def _f(x):
    if x is None:
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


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


def _analyze(rd: RunDir, out, frames, export, log, pictures, threads, t0) -> dict:
    cfg = rd.config
    s = rd.scales
    sc = rd.scene
    u = rd.units
    lat = rd.lattice
    a = u.length
    gamma = u.tension
    R = cfg.film.radius
    lcurv = s.curvature_length
    out = Path(out) if out is not None else rd.path / ANALYSIS_DIR
    out.mkdir(parents=True, exist_ok=True)
    nframes = rd.n_frames
    sel = parse_frames(frames, nframes, rd.frame_depths)
    log(f"analysing {rd.path}: {len(rd.curve['depth'])} records, {nframes} frames; "
        f"selected frames {sel}")

    # ------------------------------------------------------------------ force curve
    curve = rd.curve
    load = rd.loading()
    d = np.asarray(curve["depth"][load], float)
    F = np.asarray(curve["force"][load], float)
    order = np.argsort(d, kind="stable")
    d, F = d[order], F[order]
    pred = Predictions.from_scales(s, spacing=a)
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

    # ------------------------------------------------------------------ system and reference
    system = sc.build_system(threads=threads)
    box_r = system.box
    tris = rd.triangles
    liq_tris = lat.triangles[~lat.triangle_is_sheet]
    sheet_tris = lat.triangles[lat.triangle_is_sheet]
    ring = lat.edge_ring
    rel_m = rd.relaxed_position
    if rel_m is not None:
        # the stored relaxed start carries the seeded z-imperfection of the sheet; the flat
        # relaxation itself keeps z = 0 exactly (nothing breaks the up-down symmetry), so the
        # flat equilibrium is that state with z = 0 (the imperfection's own energy, released
        # by the first relaxation, would otherwise offset every energy change)
        ref = rel_m / a
        ref[:, 2] = 0.0
        ref_source = ("the run's relaxed flat start (mdfilm/relaxed_position) with the seeded "
                      "z-imperfection removed (z = 0)")
        A_liq_ref = float(geo.projected_areas(ref, box_r, liq_tris).sum())
        W0 = geo.edge_radius(ref, ring, box=box_r)
        if system.has("indenter"):
            system.term("indenter").depth = 0.0
        system.compute(ref.copy())
        E_ref = {k: v * u.energy for k, v in system.energies.items()}
        A3_ref = geo.liquid_area_3d(ref, box_r, liq_tris)
    else:
        ref = None
        ref_source = ("the analytic relaxed flat state (sheet strained by (1 - 1/3) gamma/Y); "
                      "energies relative to the first record")
        A_liq_ref = geo.flat_liquid_area(lat, sc.youngs_2d)
        W0 = geo.flat_edge_radius(lat, sc.youngs_2d)
        E_ref = None
        A3_ref = A_liq_ref
    imperfection = cfg.protocol.imperfection

    # ------------------------------------------------------------------ per frame
    gname = sc.gravity_term
    frame_rows = []
    stress_profiles, zeta_profiles, fields_sel = [], [], {}
    sheet_edges = radial_bins(R / a * 1.02 + 1.0, 1.0)
    zeta_edges = radial_bins(0.5 * min(box_r), 1.0)
    for i in range(nframes):
        pos = rd.positions(i) / a
        depth = float(rd.frame_depths[i])
        dA = geo.exposed_area(pos, box_r, liq_tris, A_liq_ref)
        A3 = geo.liquid_area_3d(pos, box_r, liq_tris)
        V = geo.lifted_volume(system, pos)
        W = geo.edge_radius(pos, ring, box=box_r)
        ms = membrane_stress(system, pos, triangles=tris)
        sp = stress_profile(ms, sheet_edges, mask=lat.is_sheet)
        hoop = geo.wrinkle_zone_from_hoop(sp.r, sp.sigma_tt, sp.count)
        hz = geo.wrinkle_zone_from_height(pos, sheet_edges, depth / a, mask=lat.is_sheet,
                                          box=box_r, imperfection=imperfection)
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
            "liquid_area_3d_change": (A3 - A3_ref) * a * a,
            "volume": V * u.volume, "edge_radius": W * a, "retraction": (W0 - W) * a,
            "r_minus_w": R - W * a,
        }
        if E_ref is not None and "e_liquid_springs" in obs:
            row["u_liquid_springs"] = obs["e_liquid_springs"] - E_ref.get("liquid_springs", 0.0)
        if gname and f"e_{gname}" in obs:
            row["u_gravity"] = obs[f"e_{gname}"] - (E_ref.get(gname, 0.0) if E_ref else 0.0)
        for key, z in (("wrinkles_height", hz), ("wrinkles_hoop", hoop)):
            reach = (z["r_outer"] is not None and last_bin is not None and
                     z["r_outer"] >= last_bin - EDGE_REACH_SPACINGS)
            row[key] = {"r_inner": None if z["r_inner"] is None else z["r_inner"] * a,
                        "r_outer": None if z["r_outer"] is None else z["r_outer"] * a,
                        "filled_fraction": z["filled_fraction"],
                        "threshold": z["threshold"] * (a if key == "wrinkles_height"
                                                       else gamma),
                        "reaches_edge": bool(reach)}
        frame_rows.append(row)
        if i in sel:
            prof = sp.to_dict(length=a, tension=gamma)
            prof.update({"depth": depth, "frame": i})
            stress_profiles.append(prof)
            zp = geo.azimuthal_profile(pos, zeta_edges, box=box_r)
            m = zp.count > 0
            zrow = {"depth": depth, "frame": i, "r": (zp.r[m] * a).tolist(),
                    "zeta": (zp.zeta[m] * a).tolist(), "count": zp.count[m].tolist(),
                    "height_rms": [None if not np.isfinite(x) else x * a for x in hz["rms"]],
                    "height_rms_r": (hz["r"] * a).tolist()}
            mr = np.linspace(0.0, float(zp.r[m].max()) * a if m.any() else R, 120)
            mz = _model_profile(s, depth, mr)
            zrow["model_r"] = mr.tolist() if mz is not None else None
            zrow["model_zeta"] = mz.tolist() if mz is not None else None
            zeta_profiles.append(zrow)
            fields_sel[i] = ex.FrameFields(
                index=i, step=int(rd.frame_steps[i]), depth=depth,
                force=float(rd.frame_forces[i]), position=pos * a, height=pos[:, 2] * a,
                sigma_rr=ms.sigma_rr * gamma, sigma_tt=ms.sigma_tt * gamma,
                sheet=lat.is_sheet.astype(int))
    log(f"frames analysed ({time.perf_counter() - t0:.1f} s)")

    # ------------------------------------------------------------------ records: energies
    terms = [c[2:] for c in rd.energy_columns()]
    dU = {}
    base_note = None
    for t in terms:
        e = np.asarray(curve[f"e_{t}"][load], float)[order]
        if E_ref is not None:
            dU[t] = e - E_ref.get(t, 0.0)
        else:
            dU[t] = e - e[0] if len(e) else e
            base_note = "relative to the first record (no stored flat state)"
    work = _cumulative_work(d, F)
    total = sum(dU.values()) if dU else np.zeros_like(d)
    arch = np.asarray(curve.get("archimedes", np.full(len(load), np.nan))[load], float)
    fa = arch[np.isfinite(arch)]

    # ------------------------------------------------------------------ geometric model
    fr_depths = np.array([r["depth"] for r in frame_rows], float)
    gm_frames = _geometric(s, fr_depths)
    dmax_model = min(d.max() if len(d) else 0.0, theory.DELTA_MAX * lcurv)
    grid = (np.geomspace(max(d.min(), 1e-3 * dmax_model), dmax_model, 80)
            if len(d) and dmax_model > 0 else np.array([]))
    gm_grid = _geometric(s, grid)
    for k, r in enumerate(frame_rows):
        r["model"] = {"volume": _f(gm_frames["volume"][k]),
                      "u_surface": _f(gm_frames["u_surface"][k]),
                      "u_gravity": _f(gm_frames["u_gravity"][k]),
                      "retraction": _f(R - gm_frames["edge_radius"][k]),
                      "force": _f(gm_frames["force"][k])}

    # ------------------------------------------------------------------ summary
    load_frames = [r for r in frame_rows if r["phase"] != "unload"]
    deepest = max(load_frames or frame_rows, key=lambda r: r["depth"]) if frame_rows else None
    wr_first = {}
    for key in ("wrinkles_height", "wrinkles_hoop"):
        hit = [r["depth"] for r in sorted(load_frames, key=lambda r: r["depth"])
               if r[key]["reaches_edge"]]
        wr_first[key] = hit[0] if hit else None

    summary = {
        "mdfilm_analysis": 1,
        "run": {
            "directory": str(rd.path), "partial": rd.partial,
            "config_source": cfg.source, "n_records": int(len(curve["depth"])),
            "n_loading_records": int(load.sum()), "n_frames": nframes,
            "depth_range": [_f(d.min()) if len(d) else None, _f(d.max()) if len(d) else None],
            "active_terms": sc.active, "terms": [ln.strip() for ln in sc.describe()],
            "spacing": a, "film_radius": R, "indenter_radius": cfg.indenter.radius,
            "indenter_contact_radius": sc.indenter_radius * a,
            "flat_reference": ref_source,
        },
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
        "edge": {
            "flat_radius": W0 * a,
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
        },
        "energies": {
            "reference": base_note or ref_source,
            "depth": d.tolist(), "work": work.tolist(),
            "delta_u": {t: v.tolist() for t, v in dU.items()},
            "total_minus_work_at_max_depth": _f(total[-1] - work[-1]) if len(d) else None,
            "relative_mismatch_at_max_depth": _ratio(total[-1] - work[-1], work[-1])
            if len(d) else None,
            "note": "delta_u: each term's energy change from the flat state (J); their sum "
                    "equals the work int F d delta at quasi-static equilibrium up to the "
                    "trapezoidal error of the depth grid",
        },
        "surface": {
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
        },
        "wrinkles": {
            "height_threshold": f"rms height residual (axisymmetric profile to 2nd order and "
                                f"tilt removed) > max({geo.WRINKLE_RMS_FRACTION:g} delta, "
                                f"{geo.WRINKLE_RMS_FLOOR:g} a, 10 x imperfection)",
            "hoop_threshold": f"sigma_tt < {geo.HOOP_FRACTION:g} gamma",
            "first_depth_reaching_edge": wr_first,
            "delta_2star_measured": ra.transitions["delta_2star"].value,
            "delta_2star_predicted": _f(s.delta_2star),
        },
        "frames": frame_rows,
        "stress_profiles": stress_profiles,
        "profiles": zeta_profiles,
        "geometric_model": {k: [_f(x) for x in v] for k, v in gm_grid.items()},
        "selected_frames": sel,
        "files": {},
    }

    # ------------------------------------------------------------------ pictures
    files = summary["files"]
    problems = summary.setdefault("picture_problems", [])

    def picture(key, fn, *args, **kw):
        """Draw one figure; a figure that cannot be drawn is reported, not fatal."""
        try:
            return str(fn(*args, **kw))
        except Exception as e:  # noqa: BLE001
            problems.append(f"{key}: {type(e).__name__}: {e}")
            log(f"warning: figure {key} not drawn ({type(e).__name__}: {e})")
            return None

    if pictures:
        if len(d):
            files["force"] = picture(
                "force", pic.force_plot, out / "force.png", d, F, analysis=ra, scales=s,
                geometric=(gm_grid["depth"], gm_grid["force"]),
                coeff_I_cutoff=pred.coeff_I_cutoff)
        if stress_profiles:
            files["stress"] = picture("stress", pic.stress_plot, out / "stress.png",
                                      stress_profiles, gamma, R, lcurv)
            files["profile"] = picture("profile", pic.profile_plot, out / "profile.png",
                                       zeta_profiles, lcurv)
        fd = np.array([r["depth"] for r in load_frames])
        lf = [load_frames[k] for k in np.argsort(fd)]
        if lf and len(d):
            files["energies"] = picture(
                "energies", pic.energy_plot, out / "energies.png", lcurv,
                depth=np.array([r["depth"] for r in lf]),
                volume=np.array([r["volume"] for r in lf]),
                u_surface=np.array([r["u_surface"] for r in lf]),
                u_gravity=np.array([r.get("u_gravity", np.nan) for r in lf]),
                u_liquid=np.array([r.get("u_liquid_springs", np.nan) for r in lf]),
                model=gm_grid, record_depth=d, terms=dU, work=work)
        pics = []
        row0 = np.flatnonzero(np.abs(lat.positions[:, 1]) < 0.25)  # the lattice row y = 0
        section = row0[np.argsort(lat.positions[row0, 0])]
        for i, fld in fields_sel.items():
            pics.append(picture(f"sheet_top_{i}", pic.sheet_top_view,
                                out / f"sheet_top_{i:04d}.png", fld.position, sheet_tris,
                                fld.depth, R))
            pics.append(picture(f"sheet_side_{i}", pic.sheet_side_view,
                                out / f"sheet_side_{i:04d}.png", fld.position, lat.is_sheet,
                                fld.depth, sc.indenter_radius * a, a, R, section=section))
        files["sheet"] = [p for p in pics if p]
        for k in [k for k, v in files.items() if v is None]:
            del files[k]

    # ------------------------------------------------------------------ exports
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
        z_edge = 2.0 * (cfg.indenter.depth + cfg.indenter.radius)
        with open(xp, "w", encoding="utf-8") as fh:
            for i, fld in fields_sel.items():
                ex.write_extxyz_frame(fh, fld, rd.box, z_edge, 0.5 * a)
        files["xyz"] = str(xp)

    summary["wall_time"] = time.perf_counter() - t0
    clean = _clean(summary)
    (out / SUMMARY).write_text(json.dumps(clean, indent=1, allow_nan=False) + "\n",
                               encoding="utf-8")
    log(f"wrote {out / SUMMARY} ({summary['wall_time']:.1f} s)")
    return clean
