"""Theory of a floating thin film poked at its centre: scaling laws and the geometric model.

This module is the reference that simulations are set beside.  It holds

* the characteristic scales and the four force regimes of Ripp, Démery, Zhang & Paulsen,
  *Soft Matter* (2020), main text eqs. 1-11 (:func:`scales`, :func:`force_I` ...
  :func:`force_IV`, the transition depths, :func:`crossover_collapse`, and the lattice
  cut-off form of regime I, :func:`coeff_I_cutoff`);
* a solver for the paper's *geometric model* (SI, "Geometric approach: Energy functional"):
  the inextensible, bending-free sheet whose gross shape minimises gravity plus surface
  energy (:func:`solve_profile` in dimensionless units, :func:`geometric_model` in SI),
  including the variant that keeps the exact exposed area pi(R^2 - W^2)
  (``exact_area=True``, :func:`plateau_exact_area`);
* the same model with a spherical probe of finite radius, the sheet wrapping the sphere up to a
  free contact line (:func:`solve_profile_sphere`, ``geometric_model(..., probe_radius=r)``,
  and :func:`F_geo_finite_probe`, the vectorised force for the analysis;
  docs/THEORY_FINITE_PROBE.md);
* :func:`to_json_dict`, the JSON record the ``mdfilm theory`` command writes.

Everything is SI in and SI out (plain floats and NumPy arrays); the module imports neither
the config nor anything else from the package, so it can be used on its own.

Conventions as in the rest of mdfilm: z up, the flat interface at z = 0, depth delta > 0 the
distance of the probe's lowest point below z = 0, force F > 0 when the film pushes back.
The sheet height is zeta(r) <= 0 with zeta(0) = -delta.

Two exact properties of the geometric model worth knowing when comparing with simulations
(both are checked in tests/test_theory.py):

* vertical force balance (integrate the Euler-Lagrange equation once) gives
  F = rho g V: the probe carries exactly the weight of the lifted liquid, so V plateaus at
  2 pi R gamma / (rho g) = 2 pi l_curv^3;
* in the small-slope (Airy) regime a Derrick/virial scaling argument, zeta(r) -> zeta(r/lambda)
  at fixed zeta(0), gives U_surface = 2 U_gravity exactly; at large depth U_gravity saturates
  (at 1.7735 gamma R l_curv) while U_surface grows like 2 pi gamma R delta.  So U_surface is
  never below U_gravity in this model; "surface energy becomes dominant" (paper Fig. 8c)
  means the ratio grows from 2 to >> 1 (about 31 at delta = 10 l_curv).
"""

from __future__ import annotations

import math
import threading
import warnings
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.integrate import ode, solve_ivp
from scipy.interpolate import CubicSpline
from scipy.special import airy

from .units import film_moduli

__all__ = [
    "AIRY_C3",
    "COEFF_III_EXACT",
    "PAPER_COEFF_III",
    "PAPER_COEFF_II",
    "PAPER_DELTA_STAR_PREFACTORS",
    "PAPER_DELTA_2STAR_PREFACTOR",
    "PAPER_DELTA_3STAR_PREFACTOR",
    "DELTA_TILDE_FIG5",
    "DELTA_MAX",
    "Scales",
    "scales",
    "delta_tilde",
    "force_I",
    "coeff_I_cutoff",
    "coeff_II",
    "force_II",
    "force_III",
    "force_IV",
    "crossover_collapse",
    "stress_limits",
    "universal_shape",
    "GeometricProfile",
    "solve_profile",
    "PROBE_RADIUS_MAX",
    "SphereProfile",
    "solve_profile_sphere",
    "GeometricModel",
    "geometric_model",
    "F_geo_finite_probe",
    "plateau_exact_area",
    "to_json_dict",
]

# ---------------------------------------------------------------------------------------------
# Numerical constants of the theory
# ---------------------------------------------------------------------------------------------

_AI0, _AIP0, _BI0, _BIP0 = (float(v) for v in airy(0.0))

#: c3 = -Ai'(0)/Ai(0) = 0.729011...: the slope at the origin of the small-slope (Airy)
#: profile zeta = -delta Ai(r/l_curv)/Ai(0) is c3 delta / l_curv.
AIRY_C3 = -_AIP0 / _AI0

#: 2 pi c3 = 4.5805...: the exact regime-III prefactor (F = 2 pi R gamma zeta'(0)).
COEFF_III_EXACT = 2.0 * math.pi * AIRY_C3

#: The paper's rounded regime-III prefactor (main text eq. 3); differs from
#: :data:`COEFF_III_EXACT` by 1.2e-4 relative.
PAPER_COEFF_III = 4.58

#: Regime-II prefactor (main text eq. 2, from Vella et al.).
PAPER_COEFF_II = 2.26

#: Range of the I -> II prefactor c in delta_* = c gamma / sqrt(Y rho g) quoted for the
#: paper's parameters (it varies slowly with the bendability; main text Sec. 4.3).
PAPER_DELTA_STAR_PREFACTORS = (1.25, 1.6)

#: Prefactor of delta_** (main text eq. 5).
PAPER_DELTA_2STAR_PREFACTOR = 2.63

#: Prefactor of delta_*** = 1.37 l_curv (main text eq. 9); 1.37 ~ 1/c3 = 1.3717.
PAPER_DELTA_3STAR_PREFACTOR = 1.37

#: The paper evaluates the regime-II coefficient at delta_tilde = 6 (Fig. 5b), "in the middle
#: of the range of delta_tilde for the measurements".
DELTA_TILDE_FIG5 = 6.0

#: Largest delta / l_curv the geometric-model solver accepts.  The log-slope at the origin
#: grows like (2/3)(delta/l_curv)^(3/2) and tan(alpha) overflows a double near 100; by
#: delta/l_curv ~ 10 the origin angle is already pi/2 to double precision (the solver still
#: resolves pi/2 - alpha, see :class:`GeometricProfile`).
DELTA_MAX = 80.0


def _as_array(x):
    """Return (float array, was_scalar) so functions can echo the caller's shape."""
    arr = np.asarray(x, dtype=float)
    return arr, arr.ndim == 0


def _out(arr, scalar):
    return float(arr) if scalar else arr


def _require_positive(name, value):
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a positive finite number (SI); got {value!r}")
    return v


# ---------------------------------------------------------------------------------------------
# Scales
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scales:
    """Characteristic scales of one film/bath pair (all SI).

    Attributes
    ----------
    film_radius, thickness, youngs_modulus, poisson_ratio : float
        Inputs: R (m), t (m), E (Pa), nu (-).
    surface_tension, density, gravity : float
        Inputs: gamma (N/m), rho (kg/m^3), g (m/s^2).
    indenter_radius : float or None
        Probe radius (m), if given; only used by :func:`coeff_I_cutoff`.
    Y : float
        Stretching modulus E t (N/m).
    B : float
        Bending modulus E t^3 / (12 (1 - nu^2)) (J).
    capillary_length : float
        l_c = sqrt(gamma / (rho g)) (m).
    curvature_length : float
        l_curv = l_c^(2/3) R^(1/3) (m), the lateral scale of regimes III-IV.
    bending_length : float
        l_b = sqrt(B / gamma) (m); ln(1/eps) = 2 ln(l_c / l_b).
    bendability : float
        **eps** = B rho g / gamma^2 (-).  Note: this is what the paper calls the *inverse*
        bendability (the paper's bendability is 1/eps); the field keeps the project's name.
    gamma_over_Y : float
        gamma / Y (-); the theory needs it << 1.
    R_over_lc : float
        R / l_c (-); the theory needs it >> 1.
    delta_star : tuple of float
        (low, high) = (1.25, 1.6) gamma / sqrt(Y rho g) (m), the I -> II crossover band.
    delta_2star : float
        2.63 R^(2/3) l_c^(1/3) sqrt((gamma/Y) ln(R/l_c)) (m), II -> III.
    delta_3star : float
        1.37 l_curv (m), III -> IV as printed in the paper.
    delta_3star_exact : float
        plateau_IV / coeff_III = l_curv / c3 = 1.37172 l_curv (m): the depth at which the
        regime-III line meets the plateau, with the exact c3 (with the rounded 4.58 it would be
        1.37188 l_curv).  1.37 ~ 1 / 0.729.
    coeff_I : float
        4 pi gamma / ln(1/eps) (N/m), F = coeff_I delta in regime I.
    coeff_III : float
        2 pi c3 (gamma R)^(2/3) (rho g)^(1/3) (N/m) with c3 = -Ai'(0)/Ai(0) (2 pi c3 = 4.5805).
    coeff_III_paper : float
        Same with the paper's rounded 4.58 (N/m).
    plateau_IV : float
        2 pi R gamma (N), the regime-IV plateau.
    """

    film_radius: float
    thickness: float
    youngs_modulus: float
    poisson_ratio: float
    surface_tension: float
    density: float
    gravity: float
    indenter_radius: Optional[float]
    Y: float
    B: float
    capillary_length: float
    curvature_length: float
    bending_length: float
    bendability: float
    gamma_over_Y: float
    R_over_lc: float
    delta_star: tuple
    delta_2star: float
    delta_3star: float
    delta_3star_exact: float
    coeff_I: float
    coeff_III: float
    coeff_III_paper: float
    plateau_IV: float

    @property
    def rho_g(self) -> float:
        """rho g (N/m^3)."""
        return self.density * self.gravity


def scales(film_radius, thickness, youngs_modulus, poisson_ratio, surface_tension, density,
           gravity, indenter_radius=None) -> Scales:
    """Compute the characteristic scales of a film on a bath (all SI).

    Parameters
    ----------
    film_radius : float
        R (m).
    thickness : float
        t (m).
    youngs_modulus : float
        E (Pa).
    poisson_ratio : float
        nu (-), enters only B; must lie in (-1, 0.5].
    surface_tension : float
        gamma (N/m).
    density : float
        rho (kg/m^3).
    gravity : float
        g (m/s^2).
    indenter_radius : float, optional
        Probe radius (m), kept for :func:`coeff_I_cutoff`.

    Returns
    -------
    Scales

    Notes
    -----
    The scaling laws hold for eps << 1, gamma/Y << 1 and R >> l_c; nothing here checks that,
    the caller can read ``bendability``, ``gamma_over_Y`` and ``R_over_lc``.
    """
    R = _require_positive("film_radius", film_radius)
    t = _require_positive("thickness", thickness)
    E = _require_positive("youngs_modulus", youngs_modulus)
    nu = float(poisson_ratio)
    if not (-1.0 < nu <= 0.5):
        raise ValueError(f"poisson_ratio must lie in (-1, 0.5]; got {poisson_ratio!r}")
    gamma = _require_positive("surface_tension", surface_tension)
    rho = _require_positive("density", density)
    g = _require_positive("gravity", gravity)
    ri = None if indenter_radius is None else _require_positive("indenter_radius", indenter_radius)

    Y, B = film_moduli(E, t, nu)
    rho_g = rho * g
    lc = math.sqrt(gamma / rho_g)
    lcurv = lc ** (2.0 / 3.0) * R ** (1.0 / 3.0)
    lb = math.sqrt(B / gamma)
    eps = B * rho_g / gamma**2
    ds_unit = gamma / math.sqrt(Y * rho_g)
    lo, hi = PAPER_DELTA_STAR_PREFACTORS
    # ln(R/l_c) < 0 (R < l_c) makes delta_** meaningless: report NaN rather than raise.
    log_R = math.log(R / lc)
    d2 = (PAPER_DELTA_2STAR_PREFACTOR * R ** (2.0 / 3.0) * lc ** (1.0 / 3.0)
          * math.sqrt(gamma / Y * log_R)) if log_R > 0 else float("nan")
    # (gamma R)^(2/3) (rho g)^(1/3) = gamma R / l_curv: the regime-III force scale per depth.
    c3_scale = (gamma * R) ** (2.0 / 3.0) * rho_g ** (1.0 / 3.0)
    coeff_III = COEFF_III_EXACT * c3_scale
    plateau = 2.0 * math.pi * R * gamma
    # eps >= 1 puts the logarithm at or below zero: regime I has no meaning, report NaN.
    coeff_I = 4.0 * math.pi * gamma / math.log(1.0 / eps) if eps < 1.0 else float("nan")
    return Scales(
        film_radius=R, thickness=t, youngs_modulus=E, poisson_ratio=nu,
        surface_tension=gamma, density=rho, gravity=g, indenter_radius=ri,
        Y=Y, B=B, capillary_length=lc, curvature_length=lcurv, bending_length=lb,
        bendability=eps, gamma_over_Y=gamma / Y, R_over_lc=R / lc,
        delta_star=(lo * ds_unit, hi * ds_unit), delta_2star=d2,
        delta_3star=PAPER_DELTA_3STAR_PREFACTOR * lcurv,
        delta_3star_exact=plateau / coeff_III,
        coeff_I=coeff_I, coeff_III=coeff_III, coeff_III_paper=PAPER_COEFF_III * c3_scale,
        plateau_IV=plateau,
    )


# ---------------------------------------------------------------------------------------------
# Regimes I-IV
# ---------------------------------------------------------------------------------------------


def delta_tilde(delta, s: Scales):
    """Dimensionless depth delta_tilde = (delta / l_c) sqrt(Y / gamma) (-).

    Parameters
    ----------
    delta : float or array_like
        Depth (m).
    s : Scales
    """
    d, sc = _as_array(delta)
    return _out(d / s.capillary_length * math.sqrt(s.Y / s.surface_tension), sc)


def force_I(delta, s: Scales):
    """Regime I, F = 4 pi gamma delta / ln(1/eps) (N); ``delta`` in m."""
    d, sc = _as_array(delta)
    return _out(s.coeff_I * d, sc)


def coeff_I_cutoff(s: Scales, spacing: float) -> float:
    """Regime-I coefficient with the logarithm cut off by the lattice (N/m).

    In regime I the stretched core extends from an inner cut-off out to ~l_c and the force is
    F = 4 pi gamma delta / ln(l_c^2 / r_in^2).  For a continuous sheet on a point probe the
    inner cut-off is the bending length l_b = sqrt(B / gamma), and since
    ln(1/eps) = ln(gamma^2 / (B rho g)) = ln[(gamma / rho g) / (B / gamma)] = ln(l_c^2 / l_b^2)
    this is exactly eq. 1 of the paper.  A lattice model cannot resolve anything finer than
    its spacing ``a``, and a probe of finite radius spreads the load over its own radius, so
    the logarithm is cut at the largest of the three:

        r_cut = max(l_b, indenter_radius, spacing),
        coeff = 4 pi gamma / (2 ln(l_c / r_cut)).

    With ``r_cut = l_b`` this equals ``s.coeff_I``.  (The paper's footnote points to Vella et
    al. 2017 for the full finite-probe correction; this is its leading logarithm only.)

    Measured against the discrete model (docs/VALIDATION.md, "Regime I against the discrete
    linear response"): this form is 2-8x too stiff on the lattice. At small depth a sphere
    touches a single node, so its radius does not cut the logarithm, and with the bending
    length unresolved the lattice cuts it at ~0.13 a, not at a. Use
    :mod:`mdfilm.analysis.linear_response` for the discrete model's own regime-I stiffness.

    Parameters
    ----------
    s : Scales
        ``s.indenter_radius`` is used if it is set.
    spacing : float
        Lattice spacing a (m).

    Returns
    -------
    float
        F / delta in regime I (N/m); NaN if r_cut >= l_c (no logarithmic core left).
    """
    a = _require_positive("spacing", spacing)
    r_cut = max(s.bending_length, a, s.indenter_radius or 0.0)
    if r_cut >= s.capillary_length:
        return float("nan")
    return 4.0 * math.pi * s.surface_tension / (2.0 * math.log(s.capillary_length / r_cut))


def coeff_II(delta, s: Scales):
    """Regime-II coefficient 2.26 sqrt(Y rho g / ln delta_tilde) (N/m^2).

    ``delta`` in m.  NaN where delta_tilde <= 1 (the logarithm is not positive there and the
    formula has no meaning).
    """
    dt, sc = _as_array(delta_tilde(delta, s))
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.log(dt)
        c = np.where(dt > 1.0, PAPER_COEFF_II * np.sqrt(s.Y * s.rho_g / np.where(lg > 0, lg, 1.0)),
                     np.nan)
    return _out(c, sc)


def force_II(delta, s: Scales):
    """Regime II, F = 2.26 sqrt(Y rho g / ln delta_tilde) delta^2 (N).

    ``delta`` in m; NaN where delta_tilde <= 1.
    """
    d, sc = _as_array(delta)
    return _out(coeff_II(d, s) * d * d, sc)


def force_III(delta, s: Scales):
    """Regime III, F = 2 pi c3 (gamma R)^(2/3) (rho g)^(1/3) delta (N); ``delta`` in m."""
    d, sc = _as_array(delta)
    return _out(s.coeff_III * d, sc)


def force_IV(s: Scales, delta=None):
    """Regime IV plateau 2 pi R gamma (N); broadcast to the shape of ``delta`` if given."""
    if delta is None:
        return s.plateau_IV
    d, sc = _as_array(delta)
    return _out(np.full_like(d, s.plateau_IV), sc)


def crossover_collapse(delta, delta_star, F_star):
    """The paper's empirical I -> II collapse F = F_* [delta/delta_* + (delta/delta_*)^2] / 2.

    Parameters
    ----------
    delta, delta_star : float or array_like
        Depth and crossover depth (same units, e.g. m).
    F_star : float
        Force scale (N).

    Returns
    -------
    float or ndarray
        Force (units of ``F_star``).
    """
    d, sc = _as_array(delta)
    x = d / float(delta_star)
    return _out(float(F_star) * 0.5 * (x + x * x), sc)


def stress_limits(r, s: Scales) -> dict:
    """The two limiting membrane stress fields of main text Sec. 3.2 (N/m).

    Radial balance d(r sigma_rr)/dr = sigma_tt with sigma_rr(R) = gamma has the isotropic
    solution sigma_rr = sigma_tt = gamma (flat film, delta = 0) and, once radial wrinkles relax
    the hoop stress everywhere (regimes III-IV), sigma_tt = 0, sigma_rr = gamma R / r.

    Parameters
    ----------
    r : float or array_like
        Radius (m), > 0.
    s : Scales

    Returns
    -------
    dict
        ``sigma_rr_flat``, ``sigma_tt_flat``, ``sigma_rr_wrinkled``, ``sigma_tt_wrinkled``.
    """
    x, sc = _as_array(r)
    gamma = s.surface_tension
    with np.errstate(divide="ignore"):
        rr = gamma * s.film_radius / x
    return {"sigma_rr_flat": _out(np.full_like(x, gamma), sc),
            "sigma_tt_flat": _out(np.full_like(x, gamma), sc),
            "sigma_rr_wrinkled": _out(rr, sc),
            "sigma_tt_wrinkled": _out(np.zeros_like(x), sc)}


def universal_shape(r):
    """Limiting profile at infinite indentation, zeta = -[1.5 ln(1/r)]^(2/3) (SI "Limiting shape").

    Dimensionless: r and zeta in units of l_curv.  It is the r -> 0 asymptote (valid for
    r << 1 and away from the very tip, where the real profile is cut off at zeta = -delta);
    NaN for r >= 1.
    """
    x, sc = _as_array(r)
    with np.errstate(divide="ignore", invalid="ignore"):
        safe = np.where(x > 0, x, 1.0)
        z = np.where((x > 0) & (x < 1), -(1.5 * np.log(1.0 / safe)) ** (2.0 / 3.0), np.nan)
    return _out(z, sc)


# ---------------------------------------------------------------------------------------------
# Geometric model: dimensionless solver
# ---------------------------------------------------------------------------------------------
#
# Units: lengths in l_curv, so the Euler-Lagrange equation reads z'' = x z (1 + z'^2)^(3/2).
# Energies in gamma R l_curv (= rho g l_curv^4), forces in gamma R, volumes in l_curv^3:
#     U / (gamma R l_curv) = pi int [x z^2 + 2 (sqrt(1 + z'^2) - 1)] dx,
#     F / (gamma R)       = 2 pi sin(alpha) = dU/d(delta)   (exactly, in these units).
#
# Why not shoot in x from the origin: the far field carries the growing Airy mode Bi, so a
# shot from r = 0 is amplified by Bi/Ai ~ e^(4/3 x^1.5); and why not shoot inward from the
# far field: at large depth the profile near the origin sits on the slow manifold
# f f'^2 = -1 (f(u) = z(e^u), SI "Limiting shape"), from which deviations grow like e^(-2u)
# inward, so the far-field amplitude would have to be set to ~exp(-4/3 delta^1.5).  Each
# direction is stable on one side, so we shoot from both and match at x = 1:
#
#  * inner side, 0 < x <= 1, in u = ln x with f(u) = z, g = df/du = x z':
#        f' = g,  g' = g + f (x^2 + g^2)^(3/2).
#    Near the origin the sheet is straight, z = -delta + C x - delta (1+C^2)^(3/2) x^3/6 + ...,
#    with C = tan(alpha) = e^theta; the unknown is theta = ln tan(alpha), which grows like
#    (2/3) delta^(3/2) and keeps alpha resolvable long after sin(alpha) = 1 in double.
#  * outer side, 1 <= x <= x_max = 5, in x: start from z = -A Ai(x), z' = -A Ai'(x) at x_max
#    (the linearised decay condition; the nonlinear correction there is O(z'^2) < 1e-6 and
#    its effect on the interior is further suppressed by Ai/Bi(5) ~ 2e-7) and integrate
#    inward; the unknown is ln A.  Beyond x_max the Airy tail is integrated analytically.
#
# Newton on (theta, ln A) with the Jacobian from the variational equations, started from a
# tabulated guess, converges in 2-3 shots of ~2-4 ms each (scipy's Fortran DOP853).

_X_MATCH = 1.0
_X_MAX = 5.0
_EPS_START = 1e-6  # C x0 at the inner start: the cubic series there is exact to ~1e-20.
_RTOL = 1e-13

# Initial-guess table, generated by `_build_guess_table()` (continuation in delta with this
# solver).  Columns: log10(delta), theta - ln(c3 delta) - (2/3) delta^1.5,
# ln A - ln(delta / Ai(0)).  It only seeds Newton; a stale table costs iterations, not accuracy.
_GUESS_TABLE = (
    (-2.0000, -6.520392582772e-04, -1.619274454168e-05),
    (-1.9512, -7.707142616550e-04, -2.027202866639e-05),
    (-1.9024, -9.109188725662e-04, -2.537896063393e-05),
    (-1.8536, -1.076541144609e-03, -3.177241994345e-05),
    (-1.8048, -1.272166746876e-03, -3.977649921083e-05),
    (-1.7561, -1.503202972267e-03, -4.979693038365e-05),
    (-1.7073, -1.776024489518e-03, -6.234164769037e-05),
    (-1.6585, -2.098144572999e-03, -7.804652859678e-05),
    (-1.6097, -2.478416164765e-03, -9.770761623029e-05),
    (-1.5609, -2.927267840972e-03, -1.223214539330e-04),
    (-1.5121, -3.456980583185e-03, -1.531355726523e-04),
    (-1.4633, -4.082012209477e-03, -1.917116842263e-04),
    (-1.4145, -4.819377416718e-03, -2.400047739521e-04),
    (-1.3657, -5.689092640543e-03, -3.004620862872e-04),
    (-1.3170, -6.714696373240e-03, -3.761469969417e-04),
    (-1.2682, -7.923857207464e-03, -4.708940124072e-04),
    (-1.2194, -9.349083715627e-03, -5.895026937304e-04),
    (-1.1706, -1.102855234345e-02, -7.379802404190e-04),
    (-1.1218, -1.300707180278e-02, -9.238448831594e-04),
    (-1.0730, -1.533720499582e-02, -1.156505231932e-03),
    (-1.0242, -1.808057227600e-02, -1.447734444129e-03),
    (-0.9754, -2.130936281986e-02, -1.812262675652e-03),
    (-0.9267, -2.510808397910e-02, -2.268516947683e-03),
    (-0.8779, -2.957558158536e-02, -2.839544521485e-03),
    (-0.8291, -3.482736709513e-02, -3.554164370790e-03),
    (-0.7803, -4.099828987247e-02, -4.448401637591e-03),
    (-0.7315, -4.824559431611e-02, -5.567272310849e-03),
    (-0.6827, -5.675240118063e-02, -6.966999986664e-03),
    (-0.6339, -6.673164913473e-02, -8.717763532920e-03),
    (-0.5851, -7.843052454120e-02, -1.090709360463e-02),
    (-0.5363, -9.213539187664e-02, -1.364405654421e-02),
    (-0.4876, -1.081772099356e-01, -1.706438465183e-02),
    (-0.4388, -1.269373735928e-01, -2.133672893930e-02),
    (-0.3900, -1.488538477245e-01, -2.667021840585e-02),
    (-0.3412, -1.744273442206e-01, -3.332349818634e-02),
    (-0.2924, -2.042271127817e-01, -4.161536971185e-02),
    (-0.2436, -2.388956386213e-01, -5.193703910992e-02),
    (-0.1948, -2.791511177668e-01, -6.476574558061e-02),
    (-0.1460, -3.257859473087e-01, -8.067910882355e-02),
    (-0.0972, -3.796585392407e-01, -1.003687777315e-01),
    (-0.0485, -4.416744542009e-01, -1.246506951399e-01),
    (0.0003, -5.127511184550e-01, -1.544672687604e-01),
    (0.0491, -5.937584033636e-01, -1.908737110427e-01),
    (0.0979, -6.854258599787e-01, -2.349967788087e-01),
    (0.1467, -7.882084985279e-01, -2.879500248788e-01),
    (0.1955, -9.021112605674e-01, -3.506887740219e-01),
    (0.2443, -1.026495312295e+00, -4.237981921751e-01),
    (0.2931, -1.159933119184e+00, -5.072414111365e-01),
    (0.3419, -1.300231225214e+00, -6.001573972273e-01),
    (0.3906, -1.444740875137e+00, -7.008574793827e-01),
    (0.4394, -1.590940220190e+00, -8.071335005555e-01),
    (0.4882, -1.737025555634e+00, -9.167974357504e-01),
    (0.5370, -1.882151375270e+00, -1.028163709300e+00),
    (0.5858, -2.026214955161e+00, -1.140220181374e+00),
    (0.6346, -2.169440302075e+00, -1.252496390981e+00),
    (0.6834, -2.312073850593e+00, -1.364825741441e+00),
    (0.7322, -2.454283492411e+00, -1.477164460384e+00),
    (0.7810, -2.596171425113e+00, -1.589504324599e+00),
    (0.8297, -2.737804764850e+00, -1.701844280286e+00),
    (0.8785, -2.879232507470e+00, -1.814184240421e+00),
    (0.9273, -3.020492476357e+00, -1.926524200678e+00),
    (0.9761, -3.161614583616e+00, -2.038864160936e+00),
    (1.0249, -3.302622815100e+00, -2.151204121194e+00),
    (1.0737, -3.443536598225e+00, -2.263544081453e+00),
    (1.1225, -3.584371790582e+00, -2.375884041711e+00),
    (1.1713, -3.725141415404e+00, -2.488224001969e+00),
    (1.2200, -3.865856220856e+00, -2.600563962228e+00),
    (1.2688, -4.006525112900e+00, -2.712903922486e+00),
    (1.3176, -4.147155495120e+00, -2.825243882744e+00),
    (1.3664, -4.287753538678e+00, -2.937583843002e+00),
    (1.4152, -4.428324398869e+00, -3.049923803261e+00),
    (1.4640, -4.568872390270e+00, -3.162263763519e+00),
    (1.5128, -4.709401129371e+00, -3.274603723777e+00),
    (1.5616, -4.849913651388e+00, -3.386943684035e+00),
    (1.6104, -4.990412506419e+00, -3.499283644294e+00),
    (1.6591, -5.130899838889e+00, -3.611623604552e+00),
    (1.7079, -5.271377453440e+00, -3.723963564810e+00),
    (1.7567, -5.411846869726e+00, -3.836303525069e+00),
    (1.8055, -5.552309368095e+00, -3.948643485327e+00),
    (1.8543, -5.692766027754e+00, -4.060983445585e+00),
    (1.9031, -5.833217758708e+00, -4.173323405843e+00),
)

_AI_XMAX, _AIP_XMAX, _, _ = (float(v) for v in airy(_X_MAX))

# scipy documents its Fortran 'dop853' as not re-entrant: serialise calls across threads
# (processes, e.g. a dask sweep with worker processes, are unaffected).
_ODE_LOCK = threading.RLock()


def _rhs_inner(u, y):
    f, g, fs, gs = y[0], y[1], y[2], y[3]
    x = math.exp(u)
    h = math.hypot(x, g)  # = x sqrt(1 + z'^2)
    h3 = h * h * h
    # [f, g, df/dtheta, dg/dtheta, int x z^2 dx, int (sqrt(1+z'^2)-1) dx, int x(-z) dx]
    # (integrands written per du, i.e. times x; the surface one in cancellation-free form).
    return [g, g + f * h3, gs, gs + fs * h3 + 3.0 * f * h * g * gs,
            x * x * f * f, g * g / (h + x), -x * x * f]


def _rhs_outer(x, y):
    z, p, zs, ps = y[0], y[1], y[2], y[3]
    q = math.sqrt(1.0 + p * p)
    q3 = q * q * q
    # [z, z', dz/dlnA, dz'/dlnA, then the same three integrands as the inner side, per dx]
    return [p, x * z * q3, ps, x * zs * q3 + 3.0 * x * z * q * p * ps,
            x * z * z, p * p / (q + 1.0), -x * z]


def _integrate(rhs, y0, t0, t1, atol, record):
    """DOP853 (Fortran, via scipy.integrate.ode) from t0 to t1; optionally record the steps."""
    with _ODE_LOCK:
        return _integrate_locked(rhs, y0, t0, t1, atol, record)


def _integrate_locked(rhs, y0, t0, t1, atol, record):
    o = ode(rhs).set_integrator("dop853", rtol=_RTOL, atol=atol, nsteps=200000)
    pts = []
    if record:
        o.set_solout(lambda t, y: pts.append((t, y[0], y[1])))
    o.set_initial_value(y0, t0)
    with warnings.catch_warnings():
        # A Newton trial far from the root can blow up; we catch it via successful().
        warnings.simplefilter("ignore")
        y = o.integrate(t1)
    if not o.successful() or not np.all(np.isfinite(y)):
        raise FloatingPointError("integration failed")
    return np.asarray(y, dtype=float), pts


def _inner(theta, d, x0, atol, record=False):
    C = math.exp(theta)
    hc = math.hypot(1.0, C)
    kx3 = d * (x0 * hc) ** 3  # delta (1+C^2)^(3/2) x0^3, written to avoid overflow
    dk = 3.0 * d * (C * x0) ** 2 * (hc * x0)  # its theta-derivative
    y0 = [-d + C * x0 - kx3 / 6.0, C * x0 - kx3 / 2.0, C * x0 - dk / 6.0, C * x0 - dk / 2.0,
          # integrals over [0, x0] of the straight start
          d * d * x0 * x0 / 2.0, x0 * C * C / (hc + 1.0), d * x0 * x0 / 2.0]
    return _integrate(_rhs_inner, y0, math.log(x0), math.log(_X_MATCH), atol, record)


def _outer(lnA, atol, record=False, x_match=_X_MATCH):
    A = math.exp(lnA)
    y0 = [-A * _AI_XMAX, -A * _AIP_XMAX, -A * _AI_XMAX, -A * _AIP_XMAX, 0.0, 0.0, 0.0]
    return _integrate(_rhs_outer, y0, _X_MAX, x_match, atol, record)


def _guess(d):
    """(theta, ln A) initial guess for delta/l_curv = d."""
    lg = math.log10(d)
    tab = _guess_splines()
    if lg < tab[0]:
        # Below the table: theta - ln(c3 d) = O(d^2), so the tabulated residual is dominated
        # by the -(2/3) d^1.5 of its definition; scale the first row accordingly.
        w = (d / 10.0 ** tab[0]) ** 1.5
        gt, gh = float(tab[1](tab[0])) * w, float(tab[2](tab[0])) * w
    else:
        gt, gh = float(tab[1](lg)), float(tab[2](lg))
    return math.log(AIRY_C3 * d) + (2.0 / 3.0) * d**1.5 + gt, math.log(d / _AI0) + gh


_SPLINES = None


def _guess_splines():
    global _SPLINES
    if _SPLINES is None:
        t = np.asarray(_GUESS_TABLE, dtype=float)
        _SPLINES = (t[0, 0], CubicSpline(t[:, 0], t[:, 1]), CubicSpline(t[:, 0], t[:, 2]))
    return _SPLINES


@dataclass(frozen=True)
class _SheetSolution:
    """The quantities every geometric-model solution carries, whatever the probe: the lifted
    volume, the two energies, the edge retraction, the far-field amplitude and the Newton shots
    used (units and meaning as in :class:`GeometricProfile`)."""

    volume: float
    u_gravity: float
    u_surface: float
    retraction: float
    amplitude: float
    iterations: int

    @property
    def energy(self) -> float:
        """u_gravity + u_surface (units gamma R l_curv)."""
        return self.u_gravity + self.u_surface


@dataclass(frozen=True)
class GeometricProfile(_SheetSolution):
    """Solution of the geometric model in dimensionless units.

    Units: lengths in l_curv, forces in gamma R, energies in gamma R l_curv (= rho g l_curv^4),
    volumes in l_curv^3.  With these, ``force`` = d(``energy``)/d(``delta``) exactly.

    Attributes
    ----------
    delta : float
        Depth delta / l_curv.
    r, zeta : ndarray
        Profile zeta(r) <= 0 (zeta(0) = -delta), at the solver's step points (denser where the
        profile varies, log-spaced near the origin) or at the requested ``r_eval``; beyond
        x_max = 5 the analytic tail -A Ai(r).
    slope0 : float
        zeta'(0) = tan(alpha) (may be astronomically large at large delta).
    log_slope0 : float
        ln tan(alpha), the solver's unknown.
    alpha : float
        Angle of the sheet at the origin (rad).
    complement_angle : float
        pi/2 - alpha (rad), resolved to full relative precision even when alpha rounds to pi/2.
    force : float
        2 pi sin(alpha) (units gamma R).
    volume : float
        Lifted volume 2 pi int r (-zeta) dr (units l_curv^3).
    u_gravity : float
        pi int r zeta^2 dr (units gamma R l_curv).
    u_surface : float
        2 pi int (sqrt(1 + zeta'^2) - 1) dr (units gamma R l_curv), the paper's approximation
        2 pi gamma R (R - W) of the exposed area.
    retraction : float
        (R - W) / l_curv = int (sqrt(1 + zeta'^2) - 1) dr, the inward motion of the edge.
    amplitude : float
        A in the far field zeta ~ -A Ai(r).
    iterations : int
        Newton shots used.
    """

    delta: float
    r: np.ndarray
    zeta: np.ndarray
    slope0: float
    log_slope0: float
    alpha: float
    complement_angle: float
    force: float


def solve_profile(delta_over_lcurv, *, r_eval=None, guess=None, max_iter=40) -> GeometricProfile:
    """Solve the geometric model for one depth, in units of l_curv.

    Minimises U[zeta] = pi int_0^inf [x zeta^2 + 2 (sqrt(1 + zeta'^2) - 1)] dx with
    zeta(0) = -delta, zeta(inf) = 0 (SI "Geometric approach: Energy functional", lengths in
    l_curv), i.e. solves zeta'' = x zeta (1 + zeta'^2)^(3/2).

    Parameters
    ----------
    delta_over_lcurv : float
        delta / l_curv, in (0, DELTA_MAX].  At 1e-2 the solution is the Airy profile to
        ~5e-6 delta;
        by ~10 the origin angle is pi/2 to double precision (the solver works in
        ln tan(alpha), so it still converges, up to DELTA_MAX = 80 where tan(alpha) ~ e^477).
    r_eval : array_like, optional
        Radii (units l_curv, >= 0) at which to report zeta; default: the solver's step points.
    guess : (float, float), optional
        (ln tan(alpha), ln A) to start Newton from, e.g. a neighbouring solution's
        ``(log_slope0, log(amplitude))``; default: an interpolated table.
    max_iter : int
        Newton shots before giving up.

    Returns
    -------
    GeometricProfile

    Raises
    ------
    ValueError
        ``delta_over_lcurv`` outside (0, DELTA_MAX].
    RuntimeError
        Newton did not converge.

    Notes
    -----
    Method: matched shooting (see the comment above ``_X_MATCH`` in the source).  The inner
    side integrates from r0 = 1e-6 / max(tan alpha, 1) out to r = 1 in u = ln r; the outer side
    from r = 5 in to r = 1; Newton on (ln tan alpha, ln A) with variational-equation
    Jacobians, DOP853 at rtol 1e-13.  Converged when the Newton step is below 1e-11; the force
    then agrees with dU/d(delta) by finite differences to ~1e-9 or better.  One solve takes
    ~5-15 ms for delta <= 10 (more at very large delta, where the inner range grows like
    delta^1.5).
    """
    d = float(delta_over_lcurv)
    if not (math.isfinite(d) and 0.0 < d <= DELTA_MAX):
        raise ValueError(f"delta_over_lcurv must lie in (0, {DELTA_MAX}]; got {delta_over_lcurv!r}")
    shoot = _MatchedShot(d, record=r_eval is None)
    theta, lnA, shot = shoot.first(guess)
    theta, lnA, shot = _newton(shoot, theta, lnA, shot, max_iter)
    _, _, yi, yo, pin, pout = shot

    A = math.exp(lnA)
    q_g, q_s, q_v = _integrals_with_tail(yi, yo, A)
    C = math.exp(theta)
    hc = math.hypot(1.0, C)
    if r_eval is None:
        r, z = _step_points(pin, pout, d, A)
    else:
        r, z = _profile_at(np.asarray(r_eval, dtype=float), d, theta, lnA, shoot.x0)

    return GeometricProfile(
        delta=d, r=np.asarray(r, dtype=float), zeta=np.asarray(z, dtype=float),
        slope0=C, log_slope0=theta, alpha=math.atan(C), complement_angle=math.atan2(1.0, C),
        force=2.0 * math.pi * C / hc, volume=2.0 * math.pi * q_v,
        u_gravity=math.pi * q_g, u_surface=2.0 * math.pi * q_s, retraction=q_s,
        amplitude=A, iterations=shoot.count,
    )


class _MatchedShot:
    """Shots of the inner and outer sides at one depth ``d`` (units l_curv), counted.

    Calling it with ``(theta, ln A)`` gives ``(res, jac, yi, yo, inner_steps, outer_steps)``:
    the mismatch of (zeta, zeta') at the matching point and its Jacobian, both in units of the
    profile's own size, the two sides' end states and (with ``record``) their step points.
    """

    def __init__(self, d: float, record: bool):
        self.d = d
        self.record = record
        self.scale = min(d, 1.0)  # residuals in units of the profile's own size
        self.atol = 1e-20 * self.scale
        self.x0 = None  # the inner start, set from the starting angle by start()
        self.count = 0  # shots tried, failed ones included

    def start(self, theta: float) -> None:
        self.x0 = _EPS_START / max(math.exp(theta), 1.0)

    def __call__(self, th: float, la: float):
        self.count += 1
        yi, pi_ = _inner(th, self.d, self.x0, self.atol, record=self.record)
        yo, po_ = _outer(la, self.atol, record=self.record)
        res = np.array([yi[0] - yo[0], yi[1] - yo[1]]) / self.scale
        jac = np.array([[yi[2], -yo[2]], [yi[3], -yo[3]]]) / self.scale
        return res, jac, yi, yo, pi_, po_

    def first(self, guess):
        """``(theta, ln A, shot)`` of the first shot, from ``guess`` or the table."""
        theta, lnA = guess if guess is not None else _guess(self.d)
        theta, lnA = float(theta), float(lnA)
        self.start(theta)
        try:
            return theta, lnA, self(theta, lnA)
        except (FloatingPointError, OverflowError):
            if guess is None:
                raise
        # A caller's guess too far off for the first shot: restart from the table.
        theta, lnA = _guess(self.d)
        self.start(theta)
        return theta, lnA, self(theta, lnA)


def _newton(shoot: _MatchedShot, theta: float, lnA: float, shot, max_iter: int):
    """Newton on (theta, ln A) from a first shot until the step is below 1e-11; returns the
    converged ``(theta, ln A)`` (the last, sub-1e-11 step included) and the last shot."""
    for _ in range(max_iter):
        res, jac = shot[0], shot[1]
        step = np.linalg.solve(jac, -res)
        if np.max(np.abs(step)) < 1e-11:
            break
        lam, shot = _line_search(shoot, theta, lnA, step, res)
        theta += lam * step[0]
        lnA += lam * step[1]
    else:
        raise RuntimeError(f"geometric model: Newton did not converge at delta/l_curv = "
                           f"{shoot.d}")
    # the last (sub-1e-11) step, so the angle is as accurate as possible
    return theta + step[0], lnA + step[1], shot


def _line_search(shoot: _MatchedShot, theta: float, lnA: float, step, res):
    """Backtracking: a full step from a poor guess can send a trial shot into blow-up. Returns
    the accepted fraction of the step and its shot."""
    lam, nr = 1.0, float(np.linalg.norm(res))
    while True:
        try:
            trial = shoot(theta + lam * step[0], lnA + lam * step[1])
            r_new = trial[0]
            if np.all(np.isfinite(r_new)) and np.linalg.norm(r_new) < (1 - 1e-4 * lam) * nr:
                return lam, trial
        except (FloatingPointError, OverflowError, np.linalg.LinAlgError):
            pass
        lam *= 0.5
        if lam < 1e-8:
            raise RuntimeError(f"geometric model: line search failed at delta/l_curv = "
                               f"{shoot.d}")


def _integrals_with_tail(yi, yo, A: float):
    """(int x zeta^2, int (sqrt(1 + zeta'^2) - 1), int x (-zeta)) over [0, inf): the two sides'
    integrals and the Airy tail beyond x_max."""
    xm = _X_MAX
    ai, aip = _AI_XMAX, _AIP_XMAX
    # Airy tail beyond x_max (z = -A Ai): int x Ai^2 = (x^2 Ai^2 - x Ai'^2 + Ai Ai')/3,
    # int Ai'^2 = Ai Ai' - int x Ai^2 (by parts, Ai'' = x Ai), int x Ai = Ai'.
    xai2 = -(xm * xm * ai * ai - xm * aip * aip + ai * aip) / 3.0
    aip2 = -ai * aip - xai2
    # The outer side ran from x = 5 down to 1, so its integrals carry a minus sign.
    q_g = yi[4] - yo[4] + A * A * xai2
    q_s = yi[5] - yo[5] + 0.5 * A * A * aip2
    q_v = yi[6] - yo[6] - A * aip
    return q_g, q_s, q_v


def _step_points(pin, pout, d: float, A: float):
    """The profile (r, zeta) at the solver's step points of both sides (inner in u = ln r,
    outer from x_max in) and 20 points of the Airy tail out to 2 x_max."""
    r_in = [math.exp(t) for t, _, _ in pin]
    z_in = [f for _, f, _ in pin]
    r_far, z_far = _outer_points(pout, A)
    r = np.concatenate([[0.0], r_in, r_far])
    z = np.concatenate([[-d], z_in, z_far])
    return r, z


def _outer_points(pout, A: float):
    """(r, zeta) of the outer side's step points from the matching point out (the matching
    point itself left out) and 20 points of the Airy tail from x_max out to 2 x_max."""
    xm = _X_MAX
    r_out = [t for t, _, _ in reversed(pout)]
    z_out = [z for _, z, _ in reversed(pout)]
    r_tail = np.linspace(xm, 2.0 * xm, 21)[1:]
    return (np.concatenate([r_out[1:], r_tail]),
            np.concatenate([z_out[1:], -A * airy(r_tail)[0]]))


def _profile_at(r, d, theta, lnA, x0):
    """Dense re-integration of a converged solution at the radii ``r`` (units l_curv)."""
    if np.any(r < 0) or not np.all(np.isfinite(r)):
        raise ValueError("r_eval must hold finite radii >= 0")
    z = np.empty_like(r)
    C = math.exp(theta)
    hc = math.hypot(1.0, C)
    small = r <= x0
    z[small] = -d + C * r[small] - d * (r[small] * hc) ** 3 / 6.0
    mid = (r > x0) & (r < _X_MATCH)
    if np.any(mid):
        kx3 = d * (x0 * hc) ** 3
        y0 = [-d + C * x0 - kx3 / 6.0, C * x0 - kx3 / 2.0]
        sol = solve_ivp(lambda u, y: _rhs_inner(u, [y[0], y[1], 0.0, 0.0])[:2],
                        (math.log(x0), math.log(_X_MATCH)), y0, method="DOP853",
                        rtol=1e-12, atol=1e-20 * min(d, 1.0), dense_output=True)
        z[mid] = sol.sol(np.log(r[mid]))[0]
    far = r > _X_MAX
    z[far] = -math.exp(lnA) * airy(r[far])[0]
    out_ = (r >= _X_MATCH) & (r <= _X_MAX)
    if np.any(out_):
        A = math.exp(lnA)
        sol = solve_ivp(lambda x, y: _rhs_outer(x, [y[0], y[1], 0.0, 0.0])[:2],
                        (_X_MAX, _X_MATCH), [-A * _AI_XMAX, -A * _AIP_XMAX], method="DOP853",
                        rtol=1e-12, atol=1e-20 * min(d, 1.0), dense_output=True)
        z[out_] = sol.sol(r[out_])[0]
    return r, z


def _build_guess_table(n=81, d_min=1e-2, d_max=DELTA_MAX):
    """Regenerate ``_GUESS_TABLE`` by continuation in delta (used once, offline)."""
    lgs = np.linspace(math.log10(d_min), math.log10(d_max), n)
    rows, prev = [], []
    for lg in lgs:
        d = 10.0**lg
        if len(prev) >= 2:  # extrapolate theta in d^1.5 and ln A in d from the last two
            (d1, t1, a1), (d2, t2, a2) = prev[-2], prev[-1]
            g = (t2 + (t2 - t1) / (d2**1.5 - d1**1.5) * (d**1.5 - d2**1.5),
                 a2 + (a2 - a1) / (d2 - d1) * (d - d2))
        else:
            g = (math.log(AIRY_C3 * d), math.log(d / _AI0))
        p = solve_profile(d, guess=g, max_iter=200)
        prev.append((d, p.log_slope0, math.log(p.amplitude)))
        rows.append((lg, p.log_slope0 - math.log(AIRY_C3 * d) - (2.0 / 3.0) * d**1.5,
                     math.log(p.amplitude) - math.log(d / _AI0)))
    return rows


# ---------------------------------------------------------------------------------------------
# Geometric model: a spherical probe of finite radius
# ---------------------------------------------------------------------------------------------
#
# Same functional and units as above (lengths l_curv, forces gamma R, energies gamma R l_curv),
# with the probe a sphere of radius rho whose lowest point is at depth delta.  The sheet lies on
# the sphere from its lowest point up to the polar angle beta (measured at the sphere's centre
# from the downward vertical, which is also the sheet's angle to the horizontal there):
#     x = rho sin(psi), zeta = -delta + rho (1 - cos psi),  0 <= psi <= beta,
# so the contact radius is c = rho sin(beta) and for beta < pi/2 the cap is the graph
# zeta = -delta + rho - sqrt(rho^2 - x^2) of the brief.  Beyond the contact line the sheet is
# free and obeys the Euler-Lagrange equation.  Minimising over the contact point as well makes
# the free sheet leave the sphere tangentially (slope continuity: the natural boundary condition
# of the free boundary), which is built in here by starting the free sheet at the contact point
# with the sphere's own angle beta.  The unknowns are then (beta, ln A), found by the same
# matched shooting and the same Newton as the point probe; the contact circle is not a separate
# unknown.
#
# The sheet may wrap past the sphere's equator (beta > pi/2; at delta ~ 2.5 l_curv already for
# rho ~ 0.17 l_curv).  It then overhangs, x is not monotone along it, and zeta(x) is no graph;
# the functional is still the paper's, read as line integrals along the sheet with the signed dx
# (Green's theorem: pi int x zeta^2 dx is then still the weight energy of the air cavity the
# sheet encloses, and int (ds - dx) still the edge's retraction R - W).  So the steep part of the
# free sheet, from the contact angle beta down to phi = pi/4, is integrated with the tangent
# angle phi as the independent variable (phi falls monotonically along the free sheet, since
# d phi / ds = x zeta < 0): dx/dphi = cos(phi) / (x zeta), dzeta/dphi = sin(phi) / (x zeta).
# From phi = pi/4 on (or from the contact point if beta <= pi/4) the point probe's inner side
# takes over (u = ln x, the same right-hand side), then the same outer side and Airy tail.
#
# Force.  With the contact region moving rigidly with the probe and the free part stationary,
# the first variation of U at fixed rho gives (the boundary terms at the contact line cancel
# by tangency)
#     F = dU/d(delta) = 2 pi sin(beta) + 2 pi int_cap x (-zeta) dx,
# the pull of the free sheet at the contact line plus the weight of the liquid displaced under
# the cap.  Integrating the free Euler-Lagrange equation once, 2 pi sin(beta) is the liquid
# displaced under the free sheet, so F = rho g V (Archimedes) holds here too.  Both identities
# are checked by the tests (dU/d(delta) by finite differences of the energy).

#: Largest rho / l_curv the finite-probe solver accepts: the contact circle (radius <= rho)
#: has to stay inside the matching radius x = 1 of the shooting.
PROBE_RADIUS_MAX = 1.0

_PHI_SWITCH = math.pi / 4  # the steep (overhang-capable) inner part ends at this sheet angle


def _rhs_wrap(phi, y):
    x, z, xb, zb = y[0], y[1], y[2], y[3]
    c, s = math.cos(phi), math.sin(phi)
    k = 1.0 / (x * z)  # ds/dphi (negative: phi falls along the sheet)
    w = xb / x + zb / z
    # [x, zeta, dx/dbeta, dzeta/dbeta, then per dphi: x zeta^2 dx, ds - dx, x (-zeta) dx]
    return [c * k, s * k, -c * k * w, -s * k * w, z * c, (1.0 - c) * k, -c]


def _sphere_cap(beta: float, d: float, rho: float):
    """Exact integrals over the wrapped cap 0 <= psi <= beta, with signed dx:
    (int x zeta^2 dx, int (ds - dx), int x (-zeta) dx)."""
    sb = math.sin(beta)
    v = 2.0 * math.sin(0.5 * beta) ** 2  # 1 - cos(beta) without cancellation
    c2 = (rho * sb) ** 2
    # With w = rho (1 - cos psi) = zeta + delta and t = 1 - cos psi: x dx = rho^2 (1 - t) dt,
    # int x w dx = rho^3 v^2 (1/2 - v/3), int x w^2 dx = rho^4 v^3 (1/3 - v/4).
    k1 = rho**3 * v * v * (0.5 - v / 3.0)
    k2 = rho**4 * v**3 * (1.0 / 3.0 - 0.25 * v)
    return (d * d * c2 / 2.0 - 2.0 * d * k1 + k2, rho * (beta - sb), d * c2 / 2.0 - k1)


def _sphere_inner(beta, d, rho, atol, record=False, x_match=_X_MATCH):
    """The free sheet from the contact point to ``x_match``: the steep part in phi (if beta > pi/4),
    then the point probe's inner side in u = ln x.  Returns the end state (as ``_inner``, the
    unknown now beta) and the step points of the two parts."""
    if not (0.0 < beta < math.pi):
        raise FloatingPointError("contact angle outside (0, pi)")
    sb, cb = math.sin(beta), math.cos(beta)
    c = rho * sb
    zc = -d + rho * 2.0 * math.sin(0.5 * beta) ** 2
    if zc >= 0.0:
        raise FloatingPointError("contact line above the bath")
    q = [0.0, 0.0, 0.0]
    pts_wrap = []
    if beta > _PHI_SWITCH:
        # The start moves with beta: d(state)/dbeta = d(start)/dbeta - rhs * d(phi_start)/dbeta.
        k = 1.0 / (c * zc)
        y0 = [c, zc, rho * cb - cb * k, rho * sb - sb * k, 0.0, 0.0, 0.0]
        yw, pts_wrap = _integrate(_rhs_wrap, y0, beta, _PHI_SWITCH, atol, record)
        x1, z1, dx1, dz1 = yw[0], yw[1], yw[2], yw[3]
        t = math.tan(_PHI_SWITCH)
        g1, dg1 = x1 * t, dx1 * t
        q = [yw[4], yw[5], yw[6]]
    else:
        x1, z1, dx1, dz1 = c, zc, rho * cb, rho * sb
        g1, dg1 = c * sb / cb, rho * sb * (1.0 + 1.0 / (cb * cb))
    if not (0.0 < x1 < x_match):
        raise FloatingPointError("the free sheet leaves the inner range")
    du = dx1 / x1
    h = math.hypot(x1, g1)
    y0 = [z1, g1, dz1 - g1 * du, dg1 - (g1 + z1 * h**3) * du] + q
    yi, pin = _integrate(_rhs_inner, y0, math.log(x1), math.log(x_match), atol, record)
    return yi, (pts_wrap, pin)


class _SphereShot(_MatchedShot):
    """Shots of the finite-probe model at depth ``d`` and probe radius ``rho`` (units l_curv);
    the first unknown is the contact angle beta instead of ln tan(alpha)."""

    def __init__(self, d: float, rho: float, record: bool):
        super().__init__(d, record)
        self.rho = rho
        self.x_match = _sphere_match(rho)

    def __call__(self, beta: float, la: float):
        self.count += 1
        yi, pi_ = _sphere_inner(beta, self.d, self.rho, self.atol, self.record, self.x_match)
        yo, po_ = _outer(la, self.atol, self.record, self.x_match)
        xm = self.x_match  # the inner side carries g = x zeta', the outer zeta'
        res = np.array([yi[0] - yo[0], yi[1] / xm - yo[1]]) / self.scale
        jac = np.array([[yi[2], -yo[2]], [yi[3] / xm, -yo[3]]]) / self.scale
        return res, jac, yi, yo, pi_, po_


def _sphere_match(rho: float) -> float:
    """Matching radius: the point probe's x = 1, pushed out to 2 rho for a large probe so the
    steep part of the free sheet stays inside it (the outer side is stable inward to any
    radius, the inner side outward)."""
    return max(_X_MATCH, 2.0 * rho)


def _sphere_guess(d: float):
    """(beta, ln A) of the point probe at the same depth, from the table."""
    theta, lnA = _guess(d)
    return math.atan(math.exp(min(theta, 700.0))), lnA


@dataclass(frozen=True)
class SphereProfile(_SheetSolution):
    """Solution of the geometric model with a spherical probe, in dimensionless units.

    Units as :class:`GeometricProfile`: lengths in l_curv, forces in gamma R, energies in
    gamma R l_curv, volumes in l_curv^3; ``force`` = d(``energy``)/d(``delta``) at fixed
    ``probe_radius``.

    Attributes
    ----------
    delta : float
        Depth of the sphere's lowest point, delta / l_curv.
    probe_radius : float
        rho / l_curv.
    r, zeta : ndarray
        The sheet in order along it, from the bottom of the sphere (r = 0, zeta = -delta): 33
        points on the wrapped cap, the solver's step points on the free sheet, the Airy tail
        out to r = 10.  Once the sheet wraps past the equator (``wrapped``) r is not monotone.
    contact_angle : float
        beta (rad): polar angle of the contact line on the sphere, from its lowest point, equal
        to the sheet's angle to the horizontal there; in (0, pi), > pi/2 when wrapped.
    contact_radius : float
        c = rho sin(beta), the radius of the contact circle (<= rho).
    contact_height : float
        zeta at the contact line, -delta + rho (1 - cos beta).
    force : float
        2 pi sin(beta) + 2 pi int_cap x (-zeta) dx (units gamma R).
    force_contact_line : float
        2 pi sin(beta): the free sheet's vertical pull at the contact line.
    volume : float
        Lifted volume (cap and free sheet; = ``force`` by Archimedes).
    u_gravity, u_surface, retraction : float
        As in :class:`GeometricProfile`, over the whole sheet, the wrapped cap included.
    amplitude : float
        A in the far field zeta ~ -A Ai(r).
    iterations : int
        Newton shots used.
    """

    delta: float
    probe_radius: float
    r: np.ndarray
    zeta: np.ndarray
    contact_angle: float
    contact_radius: float
    contact_height: float
    force: float
    force_contact_line: float

    @property
    def wrapped(self) -> bool:
        """True if the sheet wraps past the sphere's equator (beta > pi/2)."""
        return self.contact_angle > 0.5 * math.pi


def solve_profile_sphere(delta_over_lcurv, probe_radius_over_lcurv, *, guess=None,
                         max_iter=40) -> SphereProfile:
    """Solve the geometric model for a spherical probe of finite radius, in units of l_curv.

    Minimises the point probe's functional (:func:`solve_profile`),
    U[zeta] = pi int [x zeta^2 + 2 (sqrt(1 + zeta'^2) - 1)] dx over the whole sheet, with the
    sheet lying on a sphere of radius rho whose lowest point is at depth delta,
    zeta = -delta + rho - sqrt(rho^2 - x^2) for x < c, free beyond, and the contact radius c
    free (fixed by the tangency of the free sheet to the sphere, the natural condition of the
    minimisation over c).  The sheet may wrap past the sphere's equator; the profile is then
    solved along the sheet (see the comment above ``PROBE_RADIUS_MAX`` in the source).

    Parameters
    ----------
    delta_over_lcurv : float
        delta / l_curv, > 0.
    probe_radius_over_lcurv : float
        rho / l_curv in [0, PROBE_RADIUS_MAX]; 0 solves the point probe
        (:func:`solve_profile`) and returns it in this form (c = 0, beta = alpha).
    guess : (float, float), optional
        (contact angle beta, ln A) to start Newton from, e.g. a neighbouring solution's
        ``(contact_angle, log(amplitude))``; default: the point probe's tabulated solution at
        the same depth, then (if Newton fails from there) continuation in rho from it.
    max_iter : int
        Newton shots per solve before giving up.

    Returns
    -------
    SphereProfile

    Raises
    ------
    ValueError
        An argument out of range.
    RuntimeError
        No solution found: Newton failed, or the sheet would have to reach the axis above the
        sphere (it wraps the sphere ever further as delta grows; see the docs,
        docs/THEORY_FINITE_PROBE.md, for the range covered).

    Notes
    -----
    Accuracy as :func:`solve_profile` (DOP853 at rtol 1e-13, Newton step below 1e-11): the
    force agrees with dU/d(delta) by finite differences to ~1e-9, and with the point probe's
    at rho -> 0 to O(rho).  3-7 Newton shots at delta <= 2.5 l_curv, each about half a
    point-probe shot (the inner side starts at the contact radius, not at 1e-6).
    """
    d = float(delta_over_lcurv)
    rho = float(probe_radius_over_lcurv)
    if not (math.isfinite(d) and 0.0 < d <= DELTA_MAX):
        raise ValueError(f"delta_over_lcurv must lie in (0, {DELTA_MAX}]; got {delta_over_lcurv!r}")
    if not (math.isfinite(rho) and 0.0 <= rho <= PROBE_RADIUS_MAX):
        raise ValueError(f"probe_radius_over_lcurv must lie in [0, {PROBE_RADIUS_MAX}]; "
                         f"got {probe_radius_over_lcurv!r}")
    if rho == 0.0:
        return _point_as_sphere(solve_profile(d))
    if guess is not None:
        return _solve_sphere(d, rho, guess, max_iter)
    try:
        return _solve_sphere(d, rho, _sphere_guess(d), max_iter)
    except RuntimeError:
        pass
    # Deep, with the sheet wrapped far past where the point probe's angle would put it:
    # continuation in delta along the solution branch, from a depth where the point probe's
    # angle is a good guess.
    steps = np.append(np.arange(_BRANCH_START, d, _BRANCH_STEP), d)
    try:
        return _sphere_branch(steps, rho, max_iter)[-1]
    except RuntimeError as e:
        raise RuntimeError(f"finite-probe model: no solution found at delta/l_curv = {d:g}, "
                           f"rho/l_curv = {rho:g} (continuation in depth from "
                           f"{_BRANCH_START:g} stopped: {e}; the solution branch ends where "
                           f"the sheet's neck above the sphere closes)") from None


#: Continuation in depth (units l_curv) for the finite-probe solver: start and step.
_BRANCH_START, _BRANCH_STEP = 0.5, 0.25


def _sphere_branch(ds, rho: float, max_iter: int = 40, prev=()) -> list:
    """Solutions at the increasing depths ``ds`` (units l_curv), each started from the last
    two (``prev`` and the ones solved so far) extrapolated linearly in delta, or from the last
    one, or from the point probe, if that fails.  Raises RuntimeError at the first depth that
    cannot be solved.  Returns the new solutions only."""
    out = list(prev)
    for d in ds:
        tries = []
        if len(out) >= 2 and out[-1].delta != out[-2].delta:
            (p1, p2) = out[-2], out[-1]
            w = (d - p2.delta) / (p2.delta - p1.delta)
        if len(out) >= 2 and out[-1].delta != out[-2].delta and abs(w) <= 2.0:
            tries.append((p2.contact_angle + w * (p2.contact_angle - p1.contact_angle),
                          math.log(p2.amplitude) + w * math.log(p2.amplitude / p1.amplitude)))
        if out:
            tries.append((out[-1].contact_angle, math.log(out[-1].amplitude)))
        tries.append(_sphere_guess(d))
        err = None
        for g in tries:
            try:
                out.append(_solve_sphere(float(d), rho, g, max_iter))
                break
            except RuntimeError as e:
                err = e
        else:
            raise err
    return out[len(prev):]


def _solve_sphere(d: float, rho: float, guess, max_iter: int) -> SphereProfile:
    shoot = _SphereShot(d, rho, record=True)
    beta, lnA, shot = _first_sphere_shot(shoot, guess)
    beta, lnA, shot = _newton(shoot, beta, lnA, shot, max_iter)
    if not (0.0 < beta < math.pi):
        raise RuntimeError(f"finite-probe model: contact angle {beta} outside (0, pi) at "
                           f"delta/l_curv = {d}, rho/l_curv = {rho}")
    _, _, yi, yo, (pwrap, pin), pout = shot
    A = math.exp(lnA)
    q_g, q_s, q_v = _integrals_with_tail(yi, yo, A)
    cap_g, cap_s, cap_v = _sphere_cap(beta, d, rho)
    sb = math.sin(beta)

    psi = np.linspace(0.0, beta, 33)
    r_far, z_far = _outer_points(pout, A)
    r = np.concatenate([rho * np.sin(psi), [x for _, x, _ in pwrap[1:]],
                        [math.exp(t) for t, _, _ in pin[1:]], r_far])
    z = np.concatenate([-d + rho * 2.0 * np.sin(0.5 * psi) ** 2, [y for _, _, y in pwrap[1:]],
                        [f for _, f, _ in pin[1:]], z_far])
    return SphereProfile(
        delta=d, probe_radius=rho, r=r, zeta=z, contact_angle=beta, contact_radius=rho * sb,
        contact_height=float(z[32]), force=2.0 * math.pi * (sb + cap_v),
        force_contact_line=2.0 * math.pi * sb, volume=2.0 * math.pi * (q_v + cap_v),
        u_gravity=math.pi * (q_g + cap_g), u_surface=2.0 * math.pi * (q_s + cap_s),
        retraction=q_s + cap_s, amplitude=A, iterations=shoot.count,
    )


def _first_sphere_shot(shoot: _SphereShot, guess):
    """``(beta, ln A, shot)`` of the first shot that integrates, from ``guess`` pulled in
    steps towards the point probe's angle at the same depth (a guess past the solution branch
    can send the free sheet into the axis)."""
    b0, l0 = float(guess[0]), float(guess[1])
    b1, l1 = _sphere_guess(shoot.d)
    for t in (0.0, 0.5, 0.75, 0.875, 0.9375, 1.0):
        b, la = b0 + t * (b1 - b0), l0 + t * (l1 - l0)
        try:
            return b, la, shoot(b, la)
        except (FloatingPointError, OverflowError, ZeroDivisionError):
            pass
    raise RuntimeError(f"finite-probe model: no first shot integrates at delta/l_curv = "
                       f"{shoot.d}, rho/l_curv = {shoot.rho}")


def _point_as_sphere(p: GeometricProfile) -> SphereProfile:
    """The point probe's solution in the finite-probe form (rho = 0)."""
    return SphereProfile(
        delta=p.delta, probe_radius=0.0, r=p.r, zeta=p.zeta, contact_angle=p.alpha,
        contact_radius=0.0, contact_height=-p.delta, force=p.force, force_contact_line=p.force,
        volume=p.volume, u_gravity=p.u_gravity, u_surface=p.u_surface,
        retraction=p.retraction, amplitude=p.amplitude, iterations=p.iterations,
    )


# ---------------------------------------------------------------------------------------------
# Geometric model: SI wrapper and the exact-area variant
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GeometricModel:
    """Geometric-model predictions over a set of depths (all SI, arrays of equal length).

    Attributes
    ----------
    depth : ndarray
        delta (m).
    force : ndarray
        F (N): 2 pi gamma R sin(alpha), or 2 pi gamma W sin(alpha) with ``exact_area``; with a
        probe of finite radius, 2 pi gamma R' sin(beta) plus the weight of the liquid displaced
        under the wrapped cap (:class:`SphereProfile`).
    volume : ndarray
        Lifted volume 2 pi int r (-zeta) dr (m^3).  Vertical force balance makes it
        F / (rho g) exactly (Archimedes), so it plateaus at 2 pi R l_c^2 = 2 pi l_curv^3.
    u_gravity : ndarray
        pi rho g int r zeta^2 dr (J).
    u_surface : ndarray
        gamma Delta A_free (J): 2 pi gamma R (R - W) (paper) or pi gamma (R^2 - W^2) (exact).
    edge_radius : ndarray
        W = R - int (sqrt(1 + zeta'^2) - 1) dr (m), the radius of the film's edge.  In the
        paper's model nothing stops it going negative once delta ~ R: a sign that the model
        (which assumes the deformation is localised well inside the film) no longer applies.
    alpha : ndarray
        Angle of the sheet at the probe (rad); with a probe of finite radius, the contact angle
        beta (the sheet's angle at the contact line, > pi/2 once it wraps past the equator).
    exact_area : bool
        Which surface energy was minimised.
    probe_radius : float
        Radius of the spherical probe (m); 0 for the paper's point probe.
    contact_radius : ndarray or None
        With a probe: the radius of the contact circle, probe_radius sin(beta) (m); None for
        the point probe.
    """

    depth: np.ndarray
    force: np.ndarray
    volume: np.ndarray
    u_gravity: np.ndarray
    u_surface: np.ndarray
    edge_radius: np.ndarray
    alpha: np.ndarray
    exact_area: bool
    probe_radius: float = 0.0
    contact_radius: Optional[np.ndarray] = None

    def as_dict(self) -> dict:
        """Plain-list dict (JSON-serialisable) of the per-depth arrays (``contact_radius`` too
        with a probe)."""
        keys = ("depth", "force", "volume", "u_gravity", "u_surface", "edge_radius")
        if self.contact_radius is not None:
            keys += ("contact_radius",)
        return {k: [float(v) for v in getattr(self, k)] for k in keys}


def _lcurv_for(s: Scales, radius: float) -> float:
    return s.capillary_length ** (2.0 / 3.0) * radius ** (1.0 / 3.0)


_PAST_CENTRE = "exact-area model: the film retracts past its centre at delta = {} m"


def _solve_exact_area(delta: float, s: Scales, guess=None, tol=1e-13, max_iter=50,
                      probe_radius: float = 0.0):
    """Self-consistent edge radius W for the exact exposed area (returns W, profile, l_W).

    With U_surface = pi gamma (R^2 - W^2) and R - W = L[zeta] = int (sqrt(1 + zeta'^2) - 1) dr,
    the first variation is dU_surface = -2 pi gamma W dW = 2 pi gamma W dL: the edge pulls
    with 2 pi gamma W instead of the paper's 2 pi gamma R.  So the Euler-Lagrange equation is
    the paper's with R -> W, i.e. length scale l_W = l_c^(2/3) W^(1/3), and W must satisfy
    W = R - l_W L(delta / l_W), L the dimensionless retraction.  With d = delta / l_W,
    d(l_W L)/dW = (l_W / 3W)(L - d L'(d)) = O(l_W / W) (the bracket tends to -1.13 at large
    d), so the plain fixed-point iteration W <- R - l_W L already contracts by O(l_W / W) per
    step; secant steps on phi(W) = R - l_W L - W make it converge in ~3-5 solves.

    With ``probe_radius`` > 0 (m) the same holds for the finite-probe model (the contact
    conditions at the sphere are scale-free, only rho / l_W changes with W): the profile is
    :func:`solve_profile_sphere` at (delta / l_W, probe_radius / l_W), and ``guess`` its
    (beta, ln A).
    """
    R = s.film_radius

    def retract(W, g):
        lw = _lcurv_for(s, W)
        if probe_radius > 0.0:
            p = _sphere_from(delta / lw, probe_radius / lw, g)
        else:
            p = solve_profile(delta / lw, guess=g)
        return R - lw * p.retraction - W, p, lw

    W0 = R
    phi0, p0, l0 = retract(W0, guess)
    W1 = W0 + phi0
    if W1 <= 0:
        raise ValueError(_PAST_CENTRE.format(delta))
    for _ in range(max_iter):
        phi1, p1, l1 = retract(W1, _guess_from(p0))
        if abs(phi1) <= tol * R:
            return W1, p1, l1
        W2 = W1 - phi1 * (W1 - W0) / (phi1 - phi0) if phi1 != phi0 else W1 + phi1
        if not (0.0 < W2 < R):
            W2 = W1 + phi1  # fall back to the fixed-point step
        if W2 <= 0:
            raise ValueError(_PAST_CENTRE.format(delta))
        W0, phi0, p0 = W1, phi1, p1
        W1 = W2
    raise RuntimeError(f"exact-area model: W iteration did not converge at delta = {delta} m")


def _guess_from(p):
    """A solution's unknowns, as the solvers take them for a guess."""
    if isinstance(p, SphereProfile):
        return (p.contact_angle, math.log(p.amplitude))
    return (p.log_slope0, math.log(p.amplitude))


def _sphere_from(d: float, rho: float, guess=None, prev=()) -> SphereProfile:
    """:func:`solve_profile_sphere` from ``guess``, or continuing the branch ``prev`` if its
    last depth is within a continuation step of ``d``; falling back to the default start
    (which also covers the far-apart depths of a log-spaced schedule: a linear extrapolation
    over a factor of several in depth is a worse start than the point probe's angle)."""
    if prev and abs(d - prev[-1].delta) <= _BRANCH_STEP:
        try:
            return _sphere_branch([d], rho, _TRY_ITER, prev=prev[-2:])[-1]
        except RuntimeError:
            pass
    if guess is not None:
        try:
            return solve_profile_sphere(d, rho, guess=guess, max_iter=_TRY_ITER)
        except RuntimeError:
            pass
    return solve_profile_sphere(d, rho)


_TRY_ITER = 15  # Newton shots for a start that may be poor, before the fallback


def geometric_model(delta, s: Scales, exact_area: bool = False, probe_radius: float = 0.0,
                    nan_on_failure: bool = False) -> GeometricModel:
    """Geometric-model force, lifted volume and energies at the depths ``delta`` (SI).

    Parameters
    ----------
    delta : float or array_like
        Depths (m), >= 0 and <= DELTA_MAX l_curv.  delta = 0 gives the flat state (zeros).
    s : Scales
    exact_area : bool
        False (default): the paper's functional, U_surface ~ 2 pi gamma R (R - W), force
        2 pi gamma R sin(alpha), plateau 2 pi gamma R.  True: keep the exact exposed area
        U_surface = pi gamma (R^2 - W^2); the edge then pulls with 2 pi gamma W, the profile
        scale is l_W = l_c^(2/3) W^(1/3) with W solved self-consistently (see
        ``_solve_exact_area``), and the force 2 pi gamma W sin(alpha) = dU/d(delta) slowly falls
        with depth instead of sitting on a plateau, since W ~ R - delta at large delta.  The
        model keeps the paper's other approximation, zeta(W) = 0 (deformation localised well
        inside the film), so it is only meaningful while l_curv << W.

    probe_radius : float
        Radius of the spherical probe (m), >= 0 and <= PROBE_RADIUS_MAX l_curv.  0 (default):
        the paper's point probe.  > 0: the sheet wraps the sphere up to a free contact line
        (:func:`solve_profile_sphere`); ``alpha`` is then the contact angle beta, which may
        exceed pi/2 (the sheet wrapped past the equator), and ``contact_radius`` is filled.
        Combines with ``exact_area`` (the profile at (delta / l_W, probe_radius / l_W)).
    nan_on_failure : bool
        False (default): a depth without a solution raises (see Raises).  True: it gives NaN
        in every per-depth array instead (so does a depth beyond DELTA_MAX l_curv).

    Returns
    -------
    GeometricModel
        Arrays of the same length as ``delta`` (a scalar gives length-1 arrays).

    Raises
    ------
    ValueError
        A depth or radius out of range.
    RuntimeError
        No solution at some depth (with a probe: past the depth where the sheet's neck above
        the sphere closes, see docs/THEORY_FINITE_PROBE.md), unless ``nan_on_failure``.

    Notes
    -----
    Units of the dimensionless solver (:func:`solve_profile`): lengths l, forces gamma R',
    energies gamma R' l, volumes l^3, with (R', l) = (R, l_curv) or (W, l_W); rho g l^3 =
    gamma R' makes these consistent.  Point probe: depths are solved independently (each from
    the interpolated initial-guess table, 2-3 Newton shots), so they need not be sorted.  With
    a probe they are solved in increasing order, each from the previous ones (continuation);
    the results do not depend on the order given, to the solver's tolerance.
    """
    d = np.atleast_1d(np.asarray(delta, dtype=float))
    if d.ndim != 1:
        raise ValueError("delta must be a scalar or a 1-D array of depths (m)")
    if np.any(~np.isfinite(d)) or np.any(d < 0):
        raise ValueError("depths must be finite and >= 0 (m)")
    return _geometric_arrays(d, s, exact_area, _probe_radius_arg(probe_radius, s),
                             strict=not nan_on_failure)


def _probe_radius_arg(probe_radius, s: Scales) -> float:
    rp = float(probe_radius)
    if not (math.isfinite(rp) and rp >= 0.0):
        raise ValueError(f"probe_radius must be a finite radius >= 0 (m); got {probe_radius!r}")
    if rp > PROBE_RADIUS_MAX * s.curvature_length:
        raise ValueError(f"probe_radius {rp} m exceeds PROBE_RADIUS_MAX l_curv = "
                         f"{PROBE_RADIUS_MAX * s.curvature_length} m")
    return rp


def _geometric_arrays(d: np.ndarray, s: Scales, exact_area: bool, rp: float,
                      strict: bool) -> GeometricModel:
    """:func:`geometric_model` on validated depths ``d`` and probe radius ``rp`` (m); with
    ``strict`` False a depth without a solution gives NaN instead of raising."""
    gamma, R = s.surface_tension, s.film_radius
    out = {k: np.zeros_like(d) for k in ("force", "volume", "u_gravity", "u_surface", "alpha")}
    W_arr = np.full_like(d, R)
    contact = np.zeros_like(d) if rp > 0.0 else None
    prev = []  # finite probe: the solutions so far, continued in increasing depth
    order = np.argsort(d, kind="stable") if rp > 0.0 else range(len(d))
    for i in order:
        di = d[i]
        if di == 0.0:
            continue
        try:
            if exact_area:
                g = _guess_from(prev[-1]) if prev else None
                W, p, lw = (_solve_exact_area(di, s, guess=g, probe_radius=rp) if rp > 0.0
                            else _solve_exact_area(di, s))
                Rp = W
                u_surface = math.pi * gamma * (R * R - W * W)
            else:
                lw = s.curvature_length
                if di / lw > DELTA_MAX:
                    raise ValueError(f"depth {di} m exceeds DELTA_MAX l_curv = {DELTA_MAX * lw} m")
                p = _sphere_from(di / lw, rp / lw, prev=prev) if rp > 0.0 else solve_profile(di / lw)
                Rp = R
                W = R - lw * p.retraction
                u_surface = gamma * R * lw * p.u_surface
        except (RuntimeError, ValueError):
            if strict:
                raise
            for k in out:
                out[k][i] = math.nan
            W_arr[i] = math.nan
            if contact is not None:
                contact[i] = math.nan
            continue
        out["u_surface"][i] = u_surface
        out["force"][i] = gamma * Rp * p.force
        out["volume"][i] = lw**3 * p.volume
        out["u_gravity"][i] = gamma * Rp * lw * p.u_gravity
        if rp > 0.0:
            out["alpha"][i] = p.contact_angle
            contact[i] = lw * p.contact_radius
            prev = (prev + [p])[-2:]
        else:
            out["alpha"][i] = p.alpha
        W_arr[i] = W
    return GeometricModel(depth=d, force=out["force"], volume=out["volume"],
                          u_gravity=out["u_gravity"], u_surface=out["u_surface"],
                          edge_radius=W_arr, alpha=out["alpha"], exact_area=bool(exact_area),
                          probe_radius=rp, contact_radius=contact)


def F_geo_finite_probe(depths, scales: Scales, probe_radius, exact_area: bool = False):
    """Geometric-model force with a spherical probe of radius ``probe_radius``, for the analysis.

    Vectorised over ``depths``: the hook an analysis calls to set the finite-probe geometric
    model beside a measured force curve (and :func:`geometric_model`'s point probe).

    Parameters
    ----------
    depths : float or array_like
        Depths of the probe's lowest point (m), any shape, any order.  A negative or non-finite
        depth gives NaN; 0 gives 0.
    scales : Scales
    probe_radius : float
        Sphere radius (m), 0 <= probe_radius <= PROBE_RADIUS_MAX l_curv (0: the point probe).
    exact_area : bool
        Use the exact exposed area (see :func:`geometric_model`).

    Returns
    -------
    float or ndarray
        F (N), the shape of ``depths``.  NaN where the model has no solution: with a probe,
        past the depth at which the sheet's neck above the wrapped sphere closes (about
        5-7 l_curv for rho / l_curv in 1e-3 .. 0.7; docs/THEORY_FINITE_PROBE.md), or beyond
        DELTA_MAX l_curv.

    Raises
    ------
    ValueError
        ``probe_radius`` negative, non-finite or above PROBE_RADIUS_MAX l_curv.

    Notes
    -----
    Cost: the depths are solved in increasing order by continuation, ~3-6 Newton shots each
    (~20-60 ms a depth on an idle core), so an 80-depth curve takes a few seconds.
    """
    dd, scalar = _as_array(depths)
    flat = dd.ravel()
    rp = _probe_radius_arg(probe_radius, scales)
    res = np.full(flat.shape, math.nan)
    ok = np.isfinite(flat) & (flat >= 0.0)
    if np.any(ok):
        res[ok] = _geometric_arrays(flat[ok], scales, exact_area, rp, strict=False).force
    return _out(res.reshape(dd.shape), scalar)


def plateau_exact_area(s: Scales, delta) -> dict:
    """How much keeping the exact exposed area changes the large-depth force, at ``delta``.

    The paper linearises U_surface = pi gamma (R^2 - W^2) ~ 2 pi gamma R (R - W), which turns
    the edge pull 2 pi gamma W into 2 pi gamma R and gives the flat plateau 2 pi R gamma.  With
    the exact area the pull is 2 pi gamma W, and since at large depth the sheet hangs nearly
    vertically in the core, R - W -> delta - 1.13 l_W (the solver's large-depth limit of the
    retraction): the "plateau" sags by ~ 2 pi gamma per metre of depth, i.e. relatively by
    -(R - W)/R.  For the paper's Fig. 9 film (R = 44 mm) this is -6 % in force at delta_***
    and -27 % at 2 delta_***; the paper's own model keeps W only as a diagnostic.

    Parameters
    ----------
    s : Scales
    delta : float
        Depth (m) at which to compare, > 0.

    Returns
    -------
    dict of float (SI)
        ``delta``; ``plateau_IV`` = 2 pi R gamma (N); ``force_paper`` (N), the paper's
        geometric model at delta; ``force_exact`` (N), the exact-area model;
        ``plateau_exact`` = 2 pi gamma W (N), the pull of the retracted edge (the exact-area
        force once sin(alpha) = 1); ``edge_radius_paper`` and ``edge_radius_exact`` W (m);
        ``relative_change`` = force_exact / force_paper - 1 (-); ``relative_change_plateau`` =
        plateau_exact / plateau_IV - 1 = -(R - W)/R (-).
    """
    dl = float(delta)
    if not (math.isfinite(dl) and dl > 0):
        raise ValueError(f"delta must be a positive depth (m); got {delta!r}")
    paper = geometric_model(dl, s)
    exact = geometric_model(dl, s, exact_area=True)
    W = float(exact.edge_radius[0])
    plateau_exact = 2.0 * math.pi * s.surface_tension * W
    return {
        "delta": dl,
        "plateau_IV": s.plateau_IV,
        "force_paper": float(paper.force[0]),
        "force_exact": float(exact.force[0]),
        "plateau_exact": plateau_exact,
        "edge_radius_paper": float(paper.edge_radius[0]),
        "edge_radius_exact": W,
        "relative_change": float(exact.force[0] / paper.force[0] - 1.0),
        "relative_change_plateau": plateau_exact / s.plateau_IV - 1.0,
    }


# ---------------------------------------------------------------------------------------------
# JSON record
# ---------------------------------------------------------------------------------------------


def to_json_dict(s: Scales, depths, exact_area: bool = False) -> dict:
    """JSON-serialisable summary of the theory for one film (all SI floats / lists of floats).

    Parameters
    ----------
    s : Scales
    depths : array_like
        Depths (m) at which to evaluate the geometric model.
    exact_area : bool
        Use the exact-area variant for ``geometric_model``.

    Returns
    -------
    dict
        Scalars: ``capillary_length``, ``curvature_length``, ``bending_length`` (m),
        ``bendability`` (eps, -), ``gamma_over_Y``, ``R_over_lc`` (-), ``Y`` (N/m), ``B`` (J),
        ``delta_star`` ([low, high], m), ``delta_2star``, ``delta_3star``,
        ``delta_3star_exact`` (m), ``coeff_I``, ``coeff_III``, ``coeff_III_paper`` (N/m),
        ``coeff_II_at_delta_tilde_6`` = 2.26 sqrt(Y rho g / ln 6) (N/m^2), ``plateau_IV`` (N),
        ``airy_c3`` (-); and ``geometric_model``: equal-length lists ``depth`` (m), ``force``
        (N), ``volume`` (m^3), ``u_gravity``, ``u_surface`` (J), ``edge_radius`` (m).
        A scalar whose formula does not apply (NaN, e.g. delta_2star when R < l_c, coeff_I
        when eps >= 1) is stored as None, so the record stays strict JSON.
    """
    gm = geometric_model(np.asarray(depths, dtype=float).ravel(), s, exact_area=exact_area)
    c2 = PAPER_COEFF_II * math.sqrt(s.Y * s.rho_g / math.log(DELTA_TILDE_FIG5))

    def num(v):
        # NaN (a formula outside its range, e.g. delta_** for R < l_c) is not valid JSON.
        v = float(v)
        return v if math.isfinite(v) else None

    return {
        "capillary_length": num(s.capillary_length),
        "curvature_length": num(s.curvature_length),
        "bending_length": num(s.bending_length),
        "bendability": num(s.bendability),
        "gamma_over_Y": num(s.gamma_over_Y),
        "R_over_lc": num(s.R_over_lc),
        "Y": num(s.Y),
        "B": num(s.B),
        "delta_star": [num(s.delta_star[0]), num(s.delta_star[1])],
        "delta_2star": num(s.delta_2star),
        "delta_3star": num(s.delta_3star),
        "delta_3star_exact": num(s.delta_3star_exact),
        "coeff_I": num(s.coeff_I),
        "coeff_II_at_delta_tilde_6": num(c2),
        "coeff_III": num(s.coeff_III),
        "coeff_III_paper": num(s.coeff_III_paper),
        "plateau_IV": num(s.plateau_IV),
        "airy_c3": num(AIRY_C3),
        "geometric_model": gm.as_dict(),
    }
