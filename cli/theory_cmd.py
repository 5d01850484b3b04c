"""``mdfilm theory CONFIG [--json] [--probe]``: the theory's predictions for a config, in SI.

Prints the characteristic scales, the four regime laws and the transitions (main text
eqs. 1-11 of Ripp et al. 2020) as a table, or with ``--json`` one JSON object:
:func:`mdfilm.theory.to_json_dict` (``capillary_length``, ``curvature_length``,
``bendability``, ``delta_star`` [low, high], ``delta_2star``, ``delta_3star``, ``coeff_I``,
``coeff_II_at_delta_tilde_6``, ``coeff_III``, ``plateau_IV``, ... and ``geometric_model``:
equal-length arrays ``depth, force, volume, u_gravity, u_surface, edge_radius`` over the
config's depth schedule) plus ``coeff_I_cutoff``, ``units`` and ``depths_note``. A number the
theory cannot give for this film (e.g. ``delta_2star`` when R < l_c) is ``null``.

With ``--probe`` the geometric model is also solved with the sheet wrapping a sphere of the
indenter's radius (:func:`mdfilm.theory.geometric_model` with ``probe_radius``): the table gets
a section "geometric model, finite probe" (F_geo, F_geo_probe, their ratio, the contact
radius and angle at up to 8 depths) and the JSON ``probe_radius`` (m) and
``geometric_model_probe``: equal-length arrays ``depth, force, force_point, ratio,
contact_radius, contact_angle`` (``null`` where the finite-probe model has no solution, i.e.
past the closing of the sheet's neck above the sphere). Without ``--probe`` the output is
unchanged.

Exit status 2 with ``mdfilm: error: <one line>`` for a bad config.
"""
from __future__ import annotations

import json
import math
from types import SimpleNamespace

import click
import numpy as np

from ._errors import fail as _fail

UNITS = {
    "capillary_length": "m", "curvature_length": "m", "bending_length": "m",
    "bendability": "1", "gamma_over_Y": "1", "R_over_lc": "1", "Y": "N/m", "B": "J",
    "delta_star": "m", "delta_2star": "m", "delta_3star": "m", "delta_3star_exact": "m",
    "coeff_I": "N/m", "coeff_I_cutoff": "N/m", "coeff_II_at_delta_tilde_6": "N/m^2",
    "coeff_III": "N/m", "coeff_III_paper": "N/m", "plateau_IV": "N", "airy_c3": "1",
    "geometric_model": {"depth": "m", "force": "N", "volume": "m^3", "u_gravity": "J",
                        "u_surface": "J", "edge_radius": "m"},
}


def depth_schedule(cfg) -> np.ndarray:
    """The config's recorded depths (m), as the scene schedules them.

    Uses :meth:`mdfilm.scene.Scene.depth_schedule` on a stand-in that has only what it reads
    (the config, the reduced units and the maximum depth), so no lattice is built.
    """
    from mdfilm.scene import Scene

    u = cfg.units
    stand_in = SimpleNamespace(config=cfg, units=u, max_depth=cfg.indenter.depth / u.length)
    return np.asarray(Scene.depth_schedule(stand_in), float) * u.length


PROBE_UNITS = {
    "probe_radius": "m",
    "geometric_model_probe": {"depth": "m", "force": "N", "force_point": "N", "ratio": "1",
                              "contact_radius": "m", "contact_angle": "rad"},
}


def theory_record(cfg, probe: bool = False) -> dict:
    """The JSON record for a config (SI); with ``probe`` the finite-probe geometric model too."""
    from mdfilm import theory

    s = cfg.scales
    depths = depth_schedule(cfg)
    dmax = theory.DELTA_MAX * s.curvature_length
    kept = depths[depths <= dmax]
    rec = theory.to_json_dict(s, kept)
    rec["coeff_I_cutoff"] = float(theory.coeff_I_cutoff(s, cfg.domain.spacing))
    rec["units"] = UNITS
    if probe:
        rec.update(probe_record(cfg, kept, rec["geometric_model"]["force"]))
        rec["units"] = dict(UNITS, **PROBE_UNITS)
    note = (f"geometric model at the config's {len(depths)} scheduled depths "
            f"({cfg.protocol.spacing_rule} spacing from {depths[0]:.4g} m to {depths[-1]:.4g} m)")
    if len(kept) < len(depths):
        note += (f"; {len(depths) - len(kept)} depth(s) beyond the solver's range "
                 f"{theory.DELTA_MAX:g} l_curv = {dmax:.4g} m left out")
    rec["depths_note"] = note
    from mdfilm.analysis.regimes import _clean

    return _clean(rec)  # NaN (e.g. delta_** when R < l_c) -> null: strict JSON


def probe_record(cfg, depths: np.ndarray, force_point) -> dict:
    """``probe_radius`` and ``geometric_model_probe`` (see the module docstring) for a config,
    at ``depths`` (m) where the point probe gave ``force_point`` (N)."""
    from mdfilm import theory

    s, rp = cfg.scales, float(cfg.indenter.radius)
    if rp > theory.PROBE_RADIUS_MAX * s.curvature_length:
        raise ValueError(f"--probe: indenter radius {rp:.4g} m is above the finite-probe "
                         f"model's range {theory.PROBE_RADIUS_MAX:g} l_curv = "
                         f"{theory.PROBE_RADIUS_MAX * s.curvature_length:.4g} m")
    gm = theory.geometric_model(depths, s, probe_radius=rp, nan_on_failure=True)
    fp = np.asarray(force_point, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(fp > 0, gm.force / np.where(fp > 0, fp, 1.0), np.nan)
    return {"probe_radius": rp, "geometric_model_probe": {
        "depth": [float(v) for v in depths], "force": [float(v) for v in gm.force],
        "force_point": [float(v) for v in fp], "ratio": [float(v) for v in ratio],
        "contact_radius": [float(v) for v in gm.contact_radius],
        "contact_angle": [float(v) for v in gm.alpha]}}


def _fmt(x, unit="") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.4g} {unit}".rstrip()


class _Table:
    """Rows of (name, value, note) under section titles, printed in aligned columns."""

    def __init__(self):
        self.rows: list[tuple[str, str, str]] = []

    def section(self, title: str) -> None:
        self.rows.append(("", "", ""))
        self.rows.append((title, "", ""))

    def row(self, name: str, value: str, note: str = "") -> None:
        self.rows.append(("  " + name, value, note))

    def lines(self) -> list[str]:
        w0 = max(len(r[0]) for r in self.rows)
        w1 = max(len(r[1]) for r in self.rows)
        out = []
        for a, b, c in self.rows:
            if not a and not b:
                out.append("")
            elif not b and not c:
                out.append(a)
            else:
                out.append(f"{a:<{w0}}  {b:<{w1}}  {c}".rstrip())
        return out


def theory_table(cfg, rec: dict) -> str:
    """A readable table of the predictions (SI units named)."""
    t = _Table()
    _film_rows(t, cfg)
    _scale_rows(t, cfg.scales)
    _regime_rows(t, cfg.scales, rec)
    _transition_rows(t, cfg.scales)
    depths = np.asarray(rec["geometric_model"]["depth"], float)
    if len(depths):
        _depth_range_rows(t, cfg.scales, depths, rec["depths_note"])
        _geometric_rows(t, rec["geometric_model"])
        if rec.get("geometric_model_probe"):
            _probe_rows(t, cfg.scales, rec["probe_radius"], rec["geometric_model_probe"])
    head = f"mdfilm theory: {cfg.source or 'config'} (Ripp et al. 2020; SI units)"
    return "\n".join([head] + t.lines() + [f"warning: {w}" for w in cfg.warnings])


def _film_rows(t: _Table, cfg) -> None:
    s, f, q, ind = cfg.scales, cfg.film, cfg.liquid, cfg.indenter
    t.section("film and bath")
    t.row("film radius R", _fmt(f.radius, "m"))
    t.row("thickness t", _fmt(f.thickness, "m"))
    t.row("Young's modulus E", _fmt(f.youngs_modulus, "Pa"))
    t.row("stretching modulus Y = E t", _fmt(s.Y, "N/m"))
    t.row("bending modulus B", _fmt(s.B, "J"), f"nu = {f.poisson_ratio:.4g}")
    t.row("surface tension gamma", _fmt(q.surface_tension, "N/m"))
    t.row("rho g", _fmt(s.rho_g, "N/m^3"),
          f"rho = {q.density:.4g} kg/m^3, g = {q.gravity:.4g} m/s^2")
    t.row("indenter radius", _fmt(ind.radius, "m"), f"max depth {ind.depth:.4g} m")


def _scale_rows(t: _Table, s) -> None:
    t.section("scales")
    t.row("capillary length l_c", _fmt(s.capillary_length, "m"), "sqrt(gamma / rho g)")
    t.row("curvature length l_curv", _fmt(s.curvature_length, "m"), "l_c^(2/3) R^(1/3)")
    t.row("bending length l_b", _fmt(s.bending_length, "m"), "sqrt(B / gamma)")
    t.row("bendability eps", _fmt(s.bendability), "B rho g / gamma^2 (theory needs << 1)")
    t.row("gamma / Y", _fmt(s.gamma_over_Y), "(theory needs << 1)")
    t.row("R / l_c", _fmt(s.R_over_lc), "(theory needs >> 1)")


def _regime_rows(t: _Table, s, rec: dict) -> None:
    t.section("force regimes")
    t.row("I    F/delta", _fmt(s.coeff_I, "N/m"), "4 pi gamma / ln(1/eps)")
    t.row("I    F/delta, lattice cut-off", _fmt(rec["coeff_I_cutoff"], "N/m"),
          "4 pi gamma / (2 ln(l_c / max(l_b, a, R_i)))")
    t.row("II   F/delta^2 at delta~ = 6", _fmt(rec["coeff_II_at_delta_tilde_6"], "N/m^2"),
          "2.26 sqrt(Y rho g / ln delta~)")
    t.row("III  F/delta", _fmt(s.coeff_III, "N/m"), "4.58 (gamma R)^(2/3) (rho g)^(1/3)")
    t.row("IV   plateau F", _fmt(s.plateau_IV, "N"), "2 pi R gamma")


def _transition_rows(t: _Table, s) -> None:
    t.section("transitions")
    t.row("delta_*   (I -> II)", f"{s.delta_star[0]:.4g} .. {s.delta_star[1]:.4g} m",
          "(1.25 .. 1.6) gamma / sqrt(Y rho g)")
    t.row("delta_**  (II -> III)", _fmt(s.delta_2star, "m"),
          "2.63 R^(2/3) l_c^(1/3) sqrt((gamma/Y) ln(R/l_c))")
    t.row("delta_*** (III -> IV)", _fmt(s.delta_3star, "m"), "1.37 l_curv")


def _depth_range_rows(t: _Table, s, d: np.ndarray, depths_note: str) -> None:
    from mdfilm import theory

    dmin, dmax = float(d.min()), float(d.max())
    t.section("this config's depth range")
    t.row("depths", f"{dmin:.4g} .. {dmax:.4g} m", depths_note.split(" (")[0])
    t.row("delta~ = (delta/l_c) sqrt(Y/gamma)",
          f"{theory.delta_tilde(dmin, s):.3g} .. {theory.delta_tilde(dmax, s):.3g}")
    t.row("delta / l_curv", f"{dmin / s.curvature_length:.3g} .. "
          f"{dmax / s.curvature_length:.3g}")
    t.row("regimes reached", ", ".join(_regimes_reached(s, dmin, dmax)) or "none")


def _regimes_reached(s, dmin: float, dmax: float) -> list[str]:
    """The regimes whose predicted ranges overlap [dmin, dmax]."""
    d2 = s.delta_2star if math.isfinite(s.delta_2star) else None  # NaN when R < l_c
    bounds = [(None, s.delta_star[0], "I"), (s.delta_star[1], d2, "II"),
              (d2, s.delta_3star, "III"), (s.delta_3star, None, "IV")]
    return [name for lo, hi, name in bounds
            if (lo is None or dmax > lo) and (hi is None or dmin < hi)]


def _geometric_rows(t: _Table, gm: dict) -> None:
    """The geometric model at (at most) 8 of the config's depths, spread evenly."""
    d = np.asarray(gm["depth"], float)
    t.section("geometric model (SI)")
    t.row("depth (m)", "force (N)", "volume (m^3)   U_gravity (J)   U_surface (J)")
    pick = np.unique(np.linspace(0, len(d) - 1, min(8, len(d))).round().astype(int))
    for k in pick:
        t.row(f"{d[k]:.4g}", f"{gm['force'][k]:.4g}",
              f"{gm['volume'][k]:<14.4g} {gm['u_gravity'][k]:<15.4g} {gm['u_surface'][k]:.4g}")


def _probe_rows(t: _Table, s, rp: float, gp: dict) -> None:
    """The finite-probe geometric model beside the point probe, at the same (at most 8)
    depths as the point-probe rows."""
    d = np.asarray(gp["depth"], float)
    t.section("geometric model, finite probe (SI)")
    t.row("probe radius", _fmt(rp, "m"), f"{rp / s.curvature_length:.3g} l_curv; the sheet "
          "wraps a sphere of this radius")
    t.row("depth (m)", "F_geo (N)",
          "F_geo_probe (N)  ratio     contact radius (m)  contact angle (deg)")
    pick = np.unique(np.linspace(0, len(d) - 1, min(8, len(d))).round().astype(int))

    def num(v, f):
        return "n/a" if v is None or not math.isfinite(v) else format(v, f)

    for k in pick:
        ang = gp["contact_angle"][k]
        ang = None if ang is None else math.degrees(ang)
        t.row(f"{d[k]:.4g}", f"{gp['force_point'][k]:.4g}",
              f"{num(gp['force'][k], '.4g'):<16} {num(gp['ratio'][k], '.4f'):<9} "
              f"{num(gp['contact_radius'][k], '.4g'):<19} {num(ang, '.1f')}")


@click.command("theory")
@click.argument("config", metavar="CONFIG")
@click.option("--json", "as_json", is_flag=True,
              help="Print one JSON object (SI) instead of the table.")
@click.option("--probe", is_flag=True,
              help="Also solve the geometric model with the sheet wrapping a sphere of the "
                   "indenter's radius, beside the point probe (F_geo_probe and the ratio).")
def theory(config, as_json, probe):
    """Print the theory's predictions for CONFIG (scales, regimes I-IV, transitions,
    geometric model over the config's depths), in SI units."""
    from mdfilm.config import ConfigError, load_config

    try:
        cfg = load_config(config)
    except ConfigError as e:
        _fail(str(e))
    try:
        rec = theory_record(cfg, probe=probe)
    except (ValueError, RuntimeError) as e:
        _fail(f"theory: {e}", 1)
    if as_json:
        click.echo(json.dumps(rec, allow_nan=False, default=_json_default))
    else:
        click.echo(theory_table(cfg, rec))


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)
