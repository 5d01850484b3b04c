"""Figures (matplotlib, Agg backend): the sheet, the force curve, stresses, profiles, energies.

Every function takes SI arrays, writes one PNG and returns its path. Axes carry units (mm,
mN, mN/m, J); theory is drawn in black/grey, measurements in colour.

* :func:`sheet_top_view` -- height field of the sheet (tripcolor on the sheet triangles,
  colourbar in mm), paper Fig. 1b.
* :func:`sheet_side_view` -- x-z section through the axis with the indenter, paper Fig. S5a.
* :func:`force_plot` -- F and F/delta against delta on log-log axes with the regime I-IV
  lines, the predicted and measured transitions, the fit windows, and the local exponent
  (paper Fig. 9).
* :func:`stress_plot` -- sigma_rr(r), sigma_tt(r) at a few depths with the limits gamma and
  gamma R / r (paper Fig. 2a).
* :func:`profile_plot` -- zeta(r) against the geometric model (paper Fig. 3).
* :func:`energy_plot` -- V / l_curv^3 and U_surface, U_gravity against delta / l_curv with the
  geometric model (paper Fig. 8b, c), and every term's energy change against the work.
"""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.tri import Triangulation  # noqa: E402

__all__ = ["sheet_top_view", "sheet_side_view", "force_plot", "stress_plot", "profile_plot",
           "energy_plot", "STYLE"]

STYLE = {
    "font.size": 11,
    "axes.titlesize": 12,
    "axes.labelsize": 12,
    "legend.fontsize": 9,
    "xtick.labelsize": 10,
    "ytick.labelsize": 10,
    "figure.dpi": 110,
    "savefig.dpi": 130,
    "axes.grid": True,
    "grid.alpha": 0.25,
}

REGIME_COLOURS = {"I": "#1f77b4", "II": "#2ca02c", "III": "#d62728", "IV": "#9467bd"}
MM = 1e3


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def _depth_label(depth: float, lcurv: float | None = None) -> str:
    s = f"δ = {depth * MM:.3g} mm"
    if lcurv:
        s += f" ({depth / lcurv:.2g} ℓ_curv)"
    return s


def _colours(n: int):
    cmap = plt.get_cmap("viridis")
    return [cmap(x) for x in np.linspace(0.05, 0.9, max(n, 1))]


# ---------------------------------------------------------------------------------------------
# The sheet
# ---------------------------------------------------------------------------------------------

def sheet_top_view(path, pos, sheet_triangles, depth: float, film_radius: float,
                   title: str | None = None) -> Path:
    """Top view of the sheet coloured by height (mm); ``pos`` (N, 3) and lengths in m."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6.4, 5.4), layout="constrained")
        tri = np.asarray(sheet_triangles)
        used = np.unique(tri)
        x, y, z = pos[:, 0] * MM, pos[:, 1] * MM, pos[:, 2] * MM
        t = Triangulation(x, y, tri)
        zs = z[used]
        vmin, vmax = float(zs.min()), float(zs.max())
        if vmax - vmin < 1e-12:
            vmin, vmax = vmin - 1e-3, vmax + 1e-3
        tc = ax.tripcolor(t, z, shading="gouraud", cmap="viridis", vmin=vmin, vmax=vmax)
        cb = fig.colorbar(tc, ax=ax, shrink=0.9)
        cb.set_label("height ζ (mm)")
        lim = 1.08 * film_radius * MM
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.grid(False)
        ax.set_title(title or f"sheet, top view, {_depth_label(depth)}")
        return _save(fig, path)


def sheet_side_view(path, pos, is_sheet, depth: float, indenter_radius: float,
                    spacing: float, film_radius: float, section=None,
                    title: str | None = None) -> Path:
    """Side view (x-z): every sheet particle in projection (light), the section through the
    axis (sheet and liquid) and the indenter (m in, mm on the axes).

    ``section``: indices of the particles of the section in their order along it, best taken
    from the *flat* lattice (the lattice row y = 0 sorted by x), so that the line follows
    material points even through folds; default: the current ``|y| < a/4`` sorted by x.
    """
    with plt.rc_context(STYLE):
        sh = np.asarray(is_sheet, bool)
        x, y, z = pos[:, 0] * MM, pos[:, 1] * MM, pos[:, 2] * MM
        if section is None:
            cand = np.flatnonzero(np.abs(y) < 0.25 * spacing * MM)
            section = cand[np.argsort(x[cand])]
        sec = np.asarray(section, dtype=np.int64)
        xl = 1.3 * film_radius * MM
        zmin = min(float(z.min()), -depth * MM)
        pad = 0.1 * max(abs(zmin), 1e-3)
        zlo, zhi = zmin - pad, max(float(z.max()), 0.0) + 3 * pad
        exag = (2 * xl) / max(zhi - zlo, 1e-12) / 3.0  # the axes box is ~3:1
        equal = exag <= 1.0
        fig, ax = plt.subplots(figsize=(9.0, 3.6) if not equal else
                               (9.0, max(2.5, 9.0 * (zhi - zlo) / (2 * xl) + 1.0)),
                               layout="constrained")
        ax.scatter(x[sh], z[sh], s=2, c="0.75", lw=0, label="sheet (all, projected)",
                   rasterized=True)
        ax.plot(x[sec], z[sec], "-", lw=0.8, color="0.4")
        ss = sec[sh[sec]]
        ax.plot(x[ss], z[ss], ".", ms=5, color="C0", label="sheet, section y = 0")
        ll = sec[~sh[sec]]
        ax.plot(x[ll], z[ll], ".", ms=4, color="C9", label="liquid, section y = 0")
        zc = (indenter_radius - depth) * MM
        th = np.linspace(0, 2 * np.pi, 200)
        ri = indenter_radius * MM
        ax.fill(ri * np.cos(th), zc + ri * np.sin(th), color="0.3", alpha=0.6,
                label="indenter")
        ax.set_xlim(-xl, xl)
        ax.set_ylim(zlo, zhi)
        if equal:
            ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("z (mm)")
        extra = "" if equal else f" (vertical exaggeration ×{exag:.3g})"
        ax.set_title(title or f"side view, {_depth_label(depth)}{extra}")
        ax.legend(loc="lower right", framealpha=0.9, fontsize=8)
        return _save(fig, path)


# ---------------------------------------------------------------------------------------------
# The force curve
# ---------------------------------------------------------------------------------------------

def _theory_lines(s, dgrid):
    """(name, delta, F) of the four regime laws over generous ranges (SI)."""
    from .. import theory

    lines = []
    ds_lo, ds_hi = s.delta_star
    d2, d3 = s.delta_2star, s.delta_3star
    g = dgrid
    if np.isfinite(s.coeff_I):
        m = g <= 3 * ds_hi
        lines.append(("I", g[m], theory.force_I(g[m], s)))
    if np.isfinite(d2):
        # the formula's 1/sqrt(ln delta_tilde) diverges at delta_tilde = 1: draw it from
        # delta_tilde = e (ln = 1) or delta_*/3, whichever is deeper
        m = (g >= ds_lo / 3) & (g <= 3 * d2) & (np.asarray(theory.delta_tilde(g, s)) >= math.e)
        F = np.asarray(theory.force_II(g[m], s), float)
        lines.append(("II", g[m], F))
        m = (g >= d2 / 3) & (g <= 3 * d3)
    else:
        m = g <= 3 * d3
    lines.append(("III", g[m], theory.force_III(g[m], s)))
    m = g >= d3 / 3
    lines.append(("IV", g[m], np.full(m.sum(), s.plateau_IV)))
    return lines


#: Legend of each regime's law.
THEORY_LABELS = {"I": r"I: $4\pi\gamma\delta/\ln(1/\epsilon)$",
                 "II": r"II: $2.26\sqrt{Y\rho g/\ln\tilde\delta}\,\delta^2$",
                 "III": r"III: $4.58\,(\gamma R)^{2/3}(\rho g)^{1/3}\delta$",
                 "IV": r"IV: $2\pi R\gamma$"}


def force_plot(path, depth, force, analysis=None, scales=None, geometric=None,
               coeff_I_cutoff: float | None = None, title: str | None = None) -> Path:
    """F(δ), F/δ and the local exponent, with the theory (SI in; mm, mN, N/m on the axes).

    Parameters
    ----------
    depth, force : arrays (m, N)
        The loading curve.
    analysis : mdfilm.analysis.regimes.RegimeAnalysis, optional
        Adds the fitted regimes (over their windows) and the measured transitions.
    scales : mdfilm.theory.Scales, optional
        Adds the regime I-IV laws and the predicted transitions.
    geometric : (depth, force) arrays, optional
        The geometric model's force.
    coeff_I_cutoff : float, optional
        Regime I with the lattice cut-off of the logarithm (N/m).
    """
    d = np.asarray(depth, float)
    F = np.asarray(force, float)
    ok = (d > 0) & (F > 0) & np.isfinite(d) & np.isfinite(F)
    d, F = d[ok], F[ok]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(3, 1, figsize=(7.5, 11.0), sharex=True,
                                 gridspec_kw={"height_ratios": [3, 3, 1.6]},
                                 layout="constrained")
        axF, axK, axP = axes
        lo = d.min() if len(d) else 1e-6
        hi = d.max() if len(d) else 1e-2
        if scales is not None:
            _draw_theory(axes, scales, np.geomspace(lo / 2, hi * 2, 400), coeff_I_cutoff)
        if geometric is not None:
            gd, gF = (np.asarray(a, float) for a in geometric)
            m = gd > 0
            _plot_force(axF, axK, gd[m], gF[m], "-", label="geometric model", color="0.55",
                        lw=2.0, alpha=0.6)
        _plot_force(axF, axK, d, F, "o-", label="simulation", color="k", ms=3.5, lw=1.0)
        if analysis is not None:
            _draw_analysis(axes, analysis)
        if scales is not None:
            _annotate_predicted_transitions(axF, axK, scales, lo / 2, hi * 2)
        _format_force_axes(axes, d, F, lo, hi)
        axF.set_title(title or "force curve (grey band: predicted δ*; dashed: δ**, δ***; "
                      "dotted orange: fitted)", fontsize=10)
        return _save(fig, path)


def _plot_force(axF, axK, depth, force, fmt: str, label=None, stiffness=None, **style):
    """One curve as F (mN, labelled) on ``axF`` and F/δ (N/m; or ``stiffness``) on ``axK``,
    against δ (mm); ``depth``, ``force`` in m, N."""
    axF.plot(depth * MM, force * 1e3, fmt, label=label, **style)
    axK.plot(depth * MM, force / depth if stiffness is None else stiffness, fmt, **style)


def _draw_theory(axes, scales, grid, coeff_I_cutoff) -> None:
    """The regime I-IV laws over ``grid`` (m), regime I with the lattice cut-off, the predicted
    δ* band and the δ**, δ*** lines."""
    axF, axK, _ = axes
    for name, g, Fl in _theory_lines(scales, grid):
        _plot_force(axF, axK, g, Fl, "--", label=THEORY_LABELS[name],
                    color=REGIME_COLOURS[name], lw=1.3, alpha=0.9)
    if coeff_I_cutoff and np.isfinite(coeff_I_cutoff):
        m = grid <= 3 * scales.delta_star[1]
        _plot_force(axF, axK, grid[m], coeff_I_cutoff * grid[m], ":",
                    label="I, lattice cut-off of the log",
                    stiffness=np.full(m.sum(), coeff_I_cutoff), color="C0", lw=1.3)
    for ax in axes:
        ax.axvspan(scales.delta_star[0] * MM, scales.delta_star[1] * MM,
                   color="0.6", alpha=0.25, lw=0)
        for v in (scales.delta_2star, scales.delta_3star):
            if np.isfinite(v):
                ax.axvline(v * MM, color="0.35", ls="--", lw=1.0)


def _draw_analysis(axes, analysis) -> None:
    """The fitted regimes over their windows (F, F/δ and their exponent), the measured
    transitions and the local exponent with its error bars."""
    axF, axK, axP = axes
    for name, fit in analysis.regimes.items():
        if fit.value is None:
            continue
        g = np.geomspace(*fit.window, 30)
        c = REGIME_COLOURS[name]
        _plot_force(axF, axK, g, fit.value * g ** fit.exponent, "-",
                    label=f"fit {name}" + (f" (×{fit.ratio:.2f} theory)" if fit.ratio else ""),
                    color=c, lw=6, alpha=0.35)
        axP.plot(g * MM, np.full_like(g, fit.exponent), "-", color=c, lw=6, alpha=0.35)
    for key, lab in (("delta_star", "δ*"), ("delta_2star", "δ**"), ("delta_3star", "δ***")):
        t = analysis.transitions.get(key)
        if t is not None and t.value is not None:
            for ax in axes:
                ax.axvline(t.value * MM, color="C1", ls=":", lw=1.8)
            axK.annotate(f"{lab} (fit)", (t.value * MM, 0.97), xycoords=("data",
                         "axes fraction"), color="C1", rotation=90, va="top",
                         ha="right", fontsize=9)
    p = analysis.local_exponent
    m = np.isfinite(p) & (analysis.depth > 0)
    axP.errorbar(analysis.depth[m] * MM, p[m], yerr=analysis.local_exponent_err[m],
                 fmt="o-", color="k", ms=3, lw=1, capsize=0)


def _annotate_predicted_transitions(axF, axK, scales, lo: float, hi: float) -> None:
    """Name the predicted δ*, δ**, δ*** that lie in [lo, hi] (m), keeping axK's limits."""
    ymax = axK.get_ylim()
    for v, lab in ((math.sqrt(scales.delta_star[0] * scales.delta_star[1]), "δ* (pred.)"),
                   (scales.delta_2star, "δ** (pred.)"),
                   (scales.delta_3star, "δ*** (pred.)")):
        if np.isfinite(v) and lo <= v <= hi:
            axF.annotate(lab, (v * MM, 0.03), xycoords=("data", "axes fraction"),
                         rotation=90, va="bottom", ha="right", fontsize=9, color="0.3")
    axK.set_ylim(ymax)


def _format_force_axes(axes, d, F, lo: float, hi: float) -> None:
    """Log axes, labels, the exponent axis's reference lines 0, 1, 2, limits around the data
    (``d``, ``F`` in m, N; ``lo``, ``hi`` its depth range) and the legend."""
    axF, axK, axP = axes
    for ax in (axF, axK):
        ax.set_xscale("log")
        ax.set_yscale("log")
    axP.set_xscale("log")
    axF.set_ylabel("force F (mN)")
    axK.set_ylabel("stiffness F/δ (N/m)")
    axP.set_ylabel("d ln F / d ln δ")
    axP.set_xlabel("depth δ (mm)")
    for yv in (0, 1, 2):
        axP.axhline(yv, color="0.6", lw=0.8)
    axP.set_ylim(-0.5, 2.7)
    axF.set_xlim(lo / 1.5 * MM, hi * 1.5 * MM)
    if len(F):
        axF.set_ylim(F.min() / 3 * 1e3, F.max() * 3 * 1e3)
        k = F / d
        axK.set_ylim(k.min() / 3, k.max() * 3)
    axF.legend(loc="upper left", ncol=2, framealpha=0.9)


# ---------------------------------------------------------------------------------------------
# Stresses, profiles, energies
# ---------------------------------------------------------------------------------------------

def stress_plot(path, profiles, gamma: float, film_radius: float, lcurv: float | None = None,
                title: str | None = None) -> Path:
    """σ_rr(r) and σ_θθ(r) (mN/m) at a few depths with the limits γ and γR/r.

    ``profiles``: list of dicts with ``depth`` (m), ``r`` (m), ``sigma_rr``, ``sigma_tt``
    (N/m) and ``count``; bins with fewer than 3 particles are not drawn.
    """
    with plt.rc_context(STYLE):
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.0, 8.0), sharex=True, layout="constrained")
        cols = _colours(len(profiles))
        rmax = film_radius
        for c, p in zip(cols, profiles):
            r = np.asarray(p["r"], float)
            m = np.asarray(p["count"]) >= 3
            srr = np.asarray(p["sigma_rr"], float)
            stt = np.asarray(p["sigma_tt"], float)
            lab = _depth_label(p["depth"], lcurv)
            a1.plot(r[m] * MM, srr[m] * 1e3, "o-", ms=3, color=c, label=lab)
            # the hoop stress next to the probe can be many gamma (contact, folds): the axis
            # shows [-1, 2] gamma, values beyond it are drawn on its edge as triangles
            lo_, hi_ = -1.0 * gamma, 2.0 * gamma
            a2.plot(r[m] * MM, np.clip(stt[m], lo_, hi_) * 1e3, "o-", ms=3, color=c,
                    label=lab)
            for sel, mk, v in ((stt > hi_, "^", hi_), (stt < lo_, "v", lo_)):
                sel = sel & m
                if sel.any():
                    a2.plot(r[sel] * MM, np.full(sel.sum(), v * 1e3), mk, ms=7, color=c,
                            mec="k", mew=0.5)
            if m.any():
                rmax = max(rmax, float(r[m].max()))
        rr = np.linspace(film_radius / 40, rmax, 300)
        a1.plot(rr * MM, gamma * film_radius / rr * 1e3, "k--", lw=1.3, label="γR/r (δ → ∞)")
        a1.axhline(gamma * 1e3, color="k", lw=1.3, label="γ (δ = 0)")
        a2.axhline(gamma * 1e3, color="k", lw=1.3, label="γ (δ = 0)")
        a2.axhline(0.0, color="k", ls="--", lw=1.3, label="0 (δ → ∞)")
        a2.set_ylim(-1.05 * gamma * 1e3, 2.05 * gamma * 1e3)
        a1.set_yscale("log")
        allrr = np.concatenate([np.asarray(p["sigma_rr"], float) for p in profiles]) \
            if profiles else np.array([gamma])
        allrr = allrr[np.isfinite(allrr) & (allrr > 0)]
        top = max(float(allrr.max()) if len(allrr) else gamma, 3 * gamma)
        bot = min(float(allrr.min()) if len(allrr) else gamma, 0.5 * gamma)
        a1.set_ylim(bot * 0.8 * 1e3, top * 1.5 * 1e3)
        a1.set_xlim(0, rmax * 1.02 * MM)
        a1.axvline(film_radius * MM, color="0.6", lw=0.8)
        a2.axvline(film_radius * MM, color="0.6", lw=0.8)
        a1.set_ylabel("radial stress σ_rr (mN/m)")
        a2.set_ylabel("hoop stress σ_θθ (mN/m)\n(▲▼: beyond the axis)")
        a2.set_xlabel("distance from the axis r (mm)")
        a1.legend(loc="upper right", framealpha=0.9)
        h, lab = a2.get_legend_handles_labels()
        a2.legend(h[-2:], lab[-2:], loc="best", framealpha=0.9)
        a1.set_title(title or "membrane stress of the sheet, azimuthal averages")
        return _save(fig, path)


def profile_plot(path, profiles, lcurv: float, title: str | None = None) -> Path:
    """ζ(r) at a few depths, each with its geometric-model profile (dashed): (a) the shapes,
    ζ/δ against r/ℓ_curv; (b) the heights in mm.

    ``profiles``: list of dicts with ``depth`` (m), ``r``, ``zeta`` (m, simulation), and
    optionally ``model_r``, ``model_zeta`` (m).
    """
    with plt.rc_context(STYLE):
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.0, 8.5), layout="constrained")
        cols = _colours(len(profiles))
        for c, p in zip(cols, profiles):
            r = np.asarray(p["r"], float)
            z = np.asarray(p["zeta"], float)
            d = float(p["depth"])
            m = np.isfinite(z)
            lab = f"simulation, {_depth_label(d, lcurv)}"
            a1.plot(r[m] / lcurv, z[m] / d, "o", ms=3, color=c, label=lab)
            a2.plot(r[m] * MM, z[m] * MM, "o", ms=3, color=c, label=lab)
            if p.get("model_r") is not None:
                mr = np.asarray(p["model_r"], float)
                mz = np.asarray(p["model_zeta"], float)
                a1.plot(mr / lcurv, mz / d, "--", color=c, lw=1.4)
                a2.plot(mr * MM, mz * MM, "--", color=c, lw=1.4)
        for ax in (a1, a2):
            ax.plot([], [], "k--", lw=1.4, label="geometric model")
        a1.set_xlabel("r / ℓ_curv")
        a1.set_ylabel("ζ / δ")
        a1.set_ylim(-1.1, 0.15)
        a2.set_xlabel("distance from the axis r (mm)")
        a2.set_ylabel("height ζ (mm)")
        a1.legend(loc="lower right", framealpha=0.9, fontsize=8)
        a1.set_title(title or "azimuthally averaged profile ζ(r) and the geometric model")
        return _save(fig, path)


def energy_plot(path, lcurv: float, depth=None, volume=None, u_surface=None, u_gravity=None,
                u_liquid=None, model=None, record_depth=None, terms: dict | None = None,
                work=None, title: str | None = None) -> Path:
    """(b) V/ℓ_curv³ and (c) U_surface, U_gravity against δ/ℓ_curv with the geometric model,
    (d) every term's energy change against the work ∫F dδ (all SI in: m, m^3, J).

    ``depth`` with ``volume``, ``u_surface``, ``u_gravity``, ``u_liquid`` (the liquid
    springs' energy change, drawn beside U_surface): per trajectory frame. ``model``: dict of
    the geometric model with ``depth``, ``volume``, ``u_surface``, ``u_gravity`` arrays.
    ``record_depth`` with ``terms`` (name -> ΔU) and ``work``: per record.
    """
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(3, 1, figsize=(7.0, 12.5), layout="constrained")
        aV, aU, aT = axes
        if model is not None:
            md = np.asarray(model["depth"], float)
            mx = md / lcurv
            aV.plot(mx, np.asarray(model["volume"]) / lcurv**3, "k-", lw=1.5,
                    label="geometric model")
            aU.plot(mx, np.asarray(model["u_surface"]), "k-", lw=1.5,
                    label="U_surface, geometric model")
            aU.plot(mx, np.asarray(model["u_gravity"]), "k--", lw=1.5,
                    label="U_gravity, geometric model")
        if depth is not None:
            x = np.asarray(depth, float) / lcurv
            if volume is not None:
                aV.plot(x, np.asarray(volume) / lcurv**3, "o-", color="C0", ms=3.5,
                        label="simulation (gravity term's volume)")
            for y, st, c, lab in ((u_surface, "o-", "C3", "U_surface = γ ΔA_free"),
                                  (u_liquid, "s:", "C1", "ΔU liquid springs"),
                                  (u_gravity, "o-", "C0", "U_gravity")):
                if y is None:
                    continue
                y = np.asarray(y, float)
                m = np.isfinite(y) & (y > 0)
                aU.plot(x[m], y[m], st, color=c, ms=3.5, label=lab)
        aV.set_xlabel("δ / ℓ_curv")
        aV.set_ylabel("lifted volume V / ℓ_curv³")
        aU.set_xscale("log")
        aU.set_yscale("log")
        aU.set_xlabel("δ / ℓ_curv")
        aU.set_ylabel("energy (J)")
        if record_depth is not None:
            xr = np.asarray(record_depth, float) / lcurv
            for k, (name, v) in enumerate((terms or {}).items()):
                v = np.asarray(v, float)
                m = v > 0
                if m.any():
                    aT.plot(xr[m], v[m], "o-", ms=3, color=f"C{k}", label=f"ΔU {name}")
                if (v < 0).any():
                    mm = v < 0
                    aT.plot(xr[mm], -v[mm], "x", ms=5, color=f"C{k}",
                            label=f"−ΔU {name} (< 0)")
            if work is not None:
                w = np.asarray(work, float)
                m = w > 0
                aT.plot(xr[m], w[m], "k-", lw=2.5, alpha=0.5, label="work ∫F dδ")
        aT.set_xscale("log")
        aT.set_yscale("log")
        aT.set_xlabel("δ / ℓ_curv")
        aT.set_ylabel("energy change from the flat state (J)")
        for ax in axes:
            if ax.get_legend_handles_labels()[0]:
                ax.legend(loc="upper left", framealpha=0.9, fontsize=8,
                          ncol=2 if ax is aT else 1)
        aV.set_title(title or "lifted volume and energies (cf. paper Fig. 8b, c)")
        return _save(fig, path)


# ---------------------------------------------------------------------------------------------
# The force budget (mdfilm.analysis.budget)
# ---------------------------------------------------------------------------------------------

__all__ += ["budget_plot", "hoop_sign_map", "budget_frames_plot"]


def _budget_panel(ax, c, lcurv: float) -> None:
    """One frame's F(r)/F: what the sheet, the liquid and buoyancy carry, and the residual."""
    F = float(c["force"])
    r = np.asarray(c["r"], float) / lcurv
    g = lambda k: np.asarray(c[k], float) / F  # noqa: E731
    total = g("sheet") + g("liquid") + g("gravity")
    ax.plot(r, g("indenter_in"), color="k", lw=2.2, label="probe's push inside r, F_in(r)")
    ax.plot(r, g("sheet"), color="#1f77b4", lw=1.6, label="carried by the sheet terms")
    ax.plot(r, g("liquid"), color="#17becf", lw=1.6, label="carried by the liquid terms")
    ax.plot(r, g("gravity"), color="#2ca02c", lw=1.6, label="buoyancy inside r, G(r)")
    ax.plot(r, total, ":", color="#ff7f0e", lw=2.0, label="sheet + liquid + buoyancy")
    ax.plot(r, g("residual"), color="#d62728", lw=1.2, label="residual res(r)")
    fr = np.asarray(c["flux_r"], float) / lcurv
    fs, fl = g("flux_sheet"), g("flux_liquid")
    ms = np.abs(fs) > 0
    ml = np.abs(fl) > 0
    ax.plot(fr[ms], fs[ms], "o", ms=3.5, mfc="none", color="#1f77b4",
            label="sheet, from σ and the slope")
    ax.plot(fr[ml], fl[ml], "s", ms=3.5, mfc="none", color="#17becf",
            label="liquid, from σ and the slope")
    if c.get("model_r") is not None:
        # normalised by the model's own force: where the force leaves, not how large it is
        ax.plot(np.asarray(c["model_r"]) / lcurv,
                np.asarray(c["model_carried"]) / float(c["model_force"]), "--", color="0.35",
                lw=1.3, label="geometric model: 2πγR sin ψ(r) / F_model")
    W = c.get("edge_radius")
    if W is not None and np.isfinite(W):
        ax.axvline(W / lcurv, color="0.5", lw=0.9, ls="-.")
        ax.text(W / lcurv, 1.12, " edge", color="0.4", fontsize=8, va="top")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_ylim(-0.15, 1.2)
    ax.set_xlim(0.0, float(np.nanmax(r)) if len(r) else 1.0)
    ax.set_xlabel("circle radius r / ℓ_curv")
    ax.set_title(f"{_depth_label(float(c['depth']), lcurv)}, F = {F * 1e3:.3g} mN", fontsize=10)


def budget_plot(path, curves, profiles=None, lcurv: float = 1.0) -> Path:
    """The force budget at a few frames: top row F(r)/F (see :mod:`mdfilm.analysis.budget`),
    bottom row the azimuthal profile ζ(r) with the geometric model's (dashed).

    ``curves``: :func:`mdfilm.analysis.budget.frame_curves` dicts (SI) with ``frame``;
    ``profiles``: ``{frame: profile dict}`` as for :func:`profile_plot`.
    """
    curves = [c for c in curves if float(c["force"]) > 0]
    if not curves:
        raise ValueError("no frame in contact with the probe")
    n = len(curves)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, n, figsize=(4.6 * n + 0.6, 8.8), layout="constrained",
                                 squeeze=False, sharex=True)
        for k, c in enumerate(curves):
            _budget_panel(axes[0, k], c, lcurv)
            p = (profiles or {}).get(c.get("frame"))
            ax = axes[1, k]
            if p is not None:
                r = np.asarray(p["r"], float)
                z = np.asarray(p["zeta"], float)
                ax.plot(r / lcurv, z * MM, "o", ms=3, color="#1f77b4", label="simulation")
                if p.get("model_r") is not None:
                    ax.plot(np.asarray(p["model_r"]) / lcurv,
                            np.asarray(p["model_zeta"], float) * MM, "k--", lw=1.3,
                            label="geometric model")
            W = c.get("edge_radius")
            if W is not None and np.isfinite(W):
                ax.axvline(W / lcurv, color="0.5", lw=0.9, ls="-.")
            ax.set_xlabel("r / ℓ_curv")
            ax.set_ylabel("ζ (mm)" if k == 0 else "")
            ax.legend(loc="lower right", fontsize=8)
        axes[0, 0].set_ylabel("vertical force across r / F")
        h, lab = axes[0, 0].get_legend_handles_labels()
        fig.legend(h, lab, loc="outside lower center", ncol=min(5, len(h)), fontsize=8)
        fig.suptitle("force budget: where the probe's force goes, across circles of radius r")
        return _save(fig, path)


def hoop_sign_map(path, fields, sheet_triangles, film_radius: float, gamma: float,
                  lcurv: float | None = None) -> Path:
    """Sign of the hoop stress σ_θθ on the sheet, top view, at a few frames: compressive
    (σ_θθ < 0, where the film wrinkles) in blue, tensile in red; the shade is |σ_θθ|/γ
    (saturating at 1). ``fields``: :class:`~mdfilm.analysis.export.FrameFields` (SI)."""
    fields = list(fields)
    n = len(fields)
    tri = np.asarray(sheet_triangles)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, n, figsize=(4.3 * n + 1.2, 4.6), layout="constrained",
                                 squeeze=False)
        tc = None
        for ax, f in zip(axes[0], fields):
            x, y = f.position[:, 0] * MM, f.position[:, 1] * MM
            s = np.asarray(f.sigma_tt, float) / gamma
            # per triangle: the mean of its vertices' sigma_tt (the axis vertex, NaN, skipped)
            st = np.nanmean(np.where(np.isfinite(s[tri]), s[tri], np.nan), axis=1)
            neg = np.nan_to_num(st, nan=0.0) < 0
            frac = float(neg.mean()) if len(st) else 0.0
            tc = ax.tripcolor(Triangulation(x, y, tri), facecolors=np.nan_to_num(st),
                              cmap="RdBu_r", vmin=-1.0, vmax=1.0, edgecolors="none")
            lim = 1.08 * film_radius * MM
            ax.set_xlim(-lim, lim)
            ax.set_ylim(-lim, lim)
            ax.set_aspect("equal")
            ax.grid(False)
            ax.set_xlabel("x (mm)")
            ax.set_title(f"{_depth_label(f.depth, lcurv)}\ncompressive: {100 * frac:.0f} % of "
                         "the sheet", fontsize=10)
        axes[0, 0].set_ylabel("y (mm)")
        cb = fig.colorbar(tc, ax=axes[0].tolist(), shrink=0.85)
        cb.set_label("σ_θθ / γ  (blue: compressive, red: tensile)")
        return _save(fig, path)


def budget_frames_plot(path, rows, lcurv: float, tol: float = 0.02) -> Path:
    """The force budget's per-frame numbers against depth: (a) the residual |res|/F with the
    closure tolerance, (b) the vertical force carried across the edge by the liquid, (c) the
    liquid's tension at the edge over γ, (d) the meniscus angle against the model's, (e)
    U_surface and U_gravity over the model's, (f) the profile's rms distance from the model's.
    ``rows``: the ``force_budget.frames`` of ``summary.json``."""
    rows = sorted([r for r in rows if r["force"] > 0 and r["depth"] > 0],
                  key=lambda r: r["depth"])
    if not rows:
        raise ValueError("no frame in contact with the probe")
    d = np.array([r["depth"] for r in rows]) / lcurv

    def col(*keys):
        out = []
        for r in rows:
            v = r
            for k in keys:
                v = v.get(k) if isinstance(v, dict) else None
            out.append(np.nan if v is None else float(v))
        return np.array(out)

    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(2, 3, figsize=(14.0, 7.8), layout="constrained", sharex=True)
        a = ax[0, 0]
        a.semilogy(d, col("max_residual_over_force"), "o-", color="#d62728",
                   label="max over r of |res(r)| / F")
        a.axhline(tol, color="k", ls="--", lw=1, label=f"closure tolerance {tol:g}")
        a.set_ylabel("budget residual / F")
        a.set_title("(a) does the budget close?", fontsize=10)
        b = ax[0, 1]
        b.plot(d, col("at_edge_outside", "liquid"), "s-", color="#17becf",
               label="liquid, just outside the sheet")
        b.plot(d, col("at_edge_inside", "sheet"), "o-", color="#1f77b4",
               label="sheet, just inside the perimeter")
        b.plot(d, col("edge", "model_vertical_at_edge_over_force"), "k--",
               label="model: 2πγR sin ψ(W) / F")
        b.set_ylabel("vertical force across the edge / F")
        b.set_title("(b) force leaving through the edge", fontsize=10)
        c = ax[0, 2]
        c.plot(d, col("edge", "tension_over_gamma"), "o-", color="#9467bd",
               label="liquid's pull on the sheet / 2πW")
        c.axhline(1.0, color="k", ls="--", lw=1, label="γ")
        c.set_ylabel("liquid's tension at the edge / γ")
        c.set_title("(c) edge tension", fontsize=10)
        e = ax[1, 0]
        e.plot(d, col("edge", "meniscus_angle_force_deg"), "o-", label="from the liquid's pull")
        e.plot(d, col("edge", "meniscus_angle_liquid_slope_deg"), "s-", ms=4,
               label="liquid surface slope at W")
        e.plot(d, col("edge", "sheet_angle_deg"), "^-", ms=4, label="sheet slope at W")
        e.plot(d, col("edge", "model_angle_deg"), "k--", label="geometric model at W")
        e.set_ylabel("angle at the edge (deg)")
        e.set_title("(d) meniscus angle", fontsize=10)
        g = ax[1, 1]
        g.plot(d, col("energies", "u_surface_over_model"), "o-", label="U_surface / model")
        g.plot(d, col("energies", "u_gravity_over_model"), "s-", label="U_gravity / model")
        g.axhline(1.0, color="k", ls="--", lw=1)
        g.set_ylabel("energy / geometric model")
        g.set_title("(e) energies", fontsize=10)
        h = ax[1, 2]
        h.plot(d, col("profile_rms_minus_model_over_depth"), "o-", color="#8c564b",
               label="rms(ζ - ζ_model) over the sheet / δ")
        h.set_ylabel("profile distance from the model / δ")
        h.set_title("(f) profile", fontsize=10)
        for x in ax.ravel():
            x.set_xscale("log")
            x.legend(fontsize=8, loc="best")
        for x in ax[1]:
            x.set_xlabel("depth δ / ℓ_curv")
        fig.suptitle("force budget per frame")
        return _save(fig, path)
