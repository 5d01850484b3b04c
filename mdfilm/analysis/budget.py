"""Force budget of an indented film: where the indenter's force enters the film and leaves it.

Definitions (reduced units inside: lengths in ``a``, forces in ``gamma a``; see
docs/FORCE_BUDGET.md for the full write-up)
-----------------------------------------------------------------------------------------------
Take the disc ``D(r)`` of the particles whose current in-plane distance from the probe's axis is
below ``r``. The total force on each particle is ``f_i = sum_T f_i^T`` over the terms. Summing
the z components over ``D(r)`` and writing ``F_in(r) = -sum_{i in D} f_{i,z}^indenter`` (the
probe's push on the disc, ``F`` once the disc holds the whole contact):

    F_in(r) = sum_{T internal} P_T(r) + G(r) + res(r),
    P_T(r)  = sum_{i in D(r)} f_{i,z}^T        (the vertical force term T carries across the circle)
    G(r)    = sum_{i in D(r)} f_{i,z}^body     (buoyancy: gravity on the disc, up where z < 0)
    res(r)  = -sum_{i in D(r)} f_{i,z}^total   (the disc's unbalanced force; 0 at equilibrium).

This is an identity, so it holds for *any* set of terms: an internal (translation-invariant)
interaction with all its particles inside ``D`` or all outside adds nothing to ``P_T``, so
``P_T(r)`` is exactly the sum over the interactions of ``T`` that straddle the circle of the
force they exert on their inside particles. For a pair term that is the bonds cut by the
circle; for a many-body term (bending hinge, triangle) it is the force on the inside vertices of
each cut hinge or triangle -- well defined, since every particle is either inside or out.
Terms are computed one at a time through their own ``compute`` (never by name), and sorted by
what they act on: an internal term that exerts a force on some liquid particle is a *liquid*
term, one that acts on sheet particles only is a *sheet* term; external terms other than the
indenter are body forces (gravity). The budget *closes* when ``|res(r)| / F`` is small at
every ``r``: that measures how well the frame is equilibrated, not the bookkeeping (which is
exact).

Beside it, the continuum estimate from the membrane stress and the local slope
(:mod:`mdfilm.analysis.stress`): over an annulus ``[r, r + dr)``,

    P_sigma(r) = (1/dr) sum_{i in annulus} A_i e_rho . sigma_i . e_z = -(1/dr) sum W_i^{rho z},

(``e_rho`` the horizontal radial direction), which for an axisymmetric membrane under
meridional tension ``sigma_rr`` at slope angle ``psi`` is ``2 pi r sigma_rr sin(psi)``; it is
split into the sheet's and the liquid's particles. It is approximate (per-particle virials
spread each interaction over its particles) and is reported as a cross-check, not closed.

At the film's edge: the liquid terms' force on the sheet particles, resolved into its outward
horizontal part ``T_rho`` and its vertical part ``T_z``, gives the liquid's tension at the edge
``hypot(T_rho, T_z) / (2 pi W)`` (``W`` the perimeter's mean radius) and the meniscus angle
``atan2(T_z, T_rho)`` (positive when the liquid pulls the edge up); the geometric meniscus angle
is the slope of the liquid surface just outside the edge.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .stress import min_image

__all__ = ["TermRoles", "classify_terms", "term_forces", "FrameBudget", "frame_budget",
           "stress_flux", "edge_pull", "ring_slope", "compressive_zone", "CLOSURE_TOL"]

#: The budget closes when ``max_r |res(r)| / F`` is below this (issue 12: 2 %).
CLOSURE_TOL = 0.02
#: The budget's key of the probe's part (its role, and its name in the budget's outputs:
#: docs/FORCE_BUDGET.md); the probe itself is the term that says it is (``Term.is_probe``).
PROBE_ROLE = "indenter"
#: Jitter (in ``a``) of the lattice used to find which particles a term acts on.
PROBE_JITTER = 0.05


@dataclass
class TermRoles:
    """What each active term is in the budget (term names)."""

    sheet: list = field(default_factory=list)
    liquid: list = field(default_factory=list)
    body: list = field(default_factory=list)
    indenter: str | None = None

    @property
    def internal(self) -> list:
        return self.sheet + self.liquid

    def to_dict(self) -> dict:
        return {"sheet": self.sheet, "liquid": self.liquid, "body": self.body,
                PROBE_ROLE: self.indenter}


def term_forces(system, pos: np.ndarray, terms=None) -> dict:
    """Each term's per-particle forces at ``pos``: ``{name: (N, 3)}`` (``gamma a``).

    Every term is evaluated alone through its own ``compute`` into a one-chunk buffer (the
    reference scatter path), so any term with the :class:`~mdfilm.forces.base.Term`
    interface takes part, whatever it is.
    """
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    terms = system.terms if terms is None else terms
    n = len(pos)
    fbuf = np.zeros((1, n, 3))
    ebuf = np.zeros(1)
    out = {}
    for t in terms:
        fbuf[:] = 0.0
        t.compute(pos, system.box, fbuf, ebuf)
        out[t.name] = fbuf[0].copy()
    return out


def classify_terms(system, positions: np.ndarray, is_sheet: np.ndarray,
                   seed: int = 12) -> TermRoles:
    """Sort the system's terms into sheet, liquid, body and indenter (see the module doc).

    Which particles an internal term acts on is read off its forces on a reproducibly jittered
    copy of ``positions`` (the flat lattice): jitter gives every bonded or many-body
    interaction a non-zero force, so a term with any force on a liquid particle is a liquid
    term. A contact-like term, silent on the jittered lattice, acts on what it acts on at the
    frames: :func:`frame_budget` checks that a sheet term stays off the liquid.
    """
    rng = np.random.default_rng(seed)
    p = np.asarray(positions, float) + PROBE_JITTER * rng.standard_normal((len(positions), 3))
    liquid = ~np.asarray(is_sheet, bool)
    roles = TermRoles()
    internal = [t for t in system.terms if t.internal]
    forces = term_forces(system, p, internal)
    for t in system.terms:
        if t.is_probe:
            roles.indenter = t.name
        elif not t.internal:
            roles.body.append(t.name)
        elif np.any(forces[t.name][liquid] != 0.0):
            roles.liquid.append(t.name)
        else:
            roles.sheet.append(t.name)
    return roles


def _rho(pos: np.ndarray, box, centre=(0.0, 0.0)):
    """In-plane offset from the axis (minimum image), its length and the unit vector."""
    d = np.zeros((len(pos), 3))
    d[:, 0] = pos[:, 0] - centre[0]
    d[:, 1] = pos[:, 1] - centre[1]
    d = min_image(d, box)
    rho = np.hypot(d[:, 0], d[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        e = d / rho[:, None]
    e[~(rho > 0)] = 0.0
    return rho, e


def _disc_sums(rho: np.ndarray, values: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """``sum_{i: rho_i < r} values_i`` at each ``r`` of ``radii`` (values (N,) or (N, k))."""
    order = np.argsort(rho, kind="stable")
    v = np.asarray(values, float)[order]
    c = np.concatenate([np.zeros((1,) + v.shape[1:]), np.cumsum(v, axis=0)])
    return c[np.searchsorted(rho[order], radii, side="left")]


def _parts_factory(rho: np.ndarray, forces: dict, roles: TermRoles):
    """A function of the circle radii returning the budget's parts there (see module doc)."""
    names = list(forces)
    fz = np.stack([forces[n][:, 2] for n in names], axis=1)

    def parts(radii):
        sums = _disc_sums(rho, fz, np.asarray(radii, float))
        col = {n: sums[:, k] for k, n in enumerate(names)}
        zero = np.zeros(len(radii))
        return {"carried": {n: col[n] for n in roles.internal},
                "sheet": sum((col[n] for n in roles.sheet), zero),
                "liquid": sum((col[n] for n in roles.liquid), zero),
                "gravity": sum((col[n] for n in roles.body), zero),
                PROBE_ROLE: -col[roles.indenter] if roles.indenter else zero,
                "residual": -sums.sum(axis=1)}

    return parts


def stress_flux(rho: np.ndarray, e_rho: np.ndarray, virial: np.ndarray, edges: np.ndarray,
                mask=None) -> np.ndarray:
    """Continuum estimate ``P_sigma`` per annulus: ``-(1/dr) sum W_i^{rho z}`` (see module doc).

    Parameters
    ----------
    rho, e_rho : (N,), (N, 3)
        In-plane distance from the axis and horizontal radial unit vector.
    virial : (N, 6)
        Per-particle internal virial (``gamma a^2``, xx yy zz xy xz yz).
    edges : (nb + 1,)
        Annulus edges (``a``).
    mask : (N,) bool, optional
        Particles taken (e.g. the sheet's).

    Returns
    -------
    (nb,) vertical force across the annuli' mid-radii (``gamma a``).
    """
    w = virial[:, 4] * e_rho[:, 0] + virial[:, 5] * e_rho[:, 1]
    ok = np.isfinite(w) if mask is None else np.isfinite(w) & np.asarray(mask, bool)
    idx = np.digitize(rho[ok], edges) - 1
    nb = len(edges) - 1
    good = (idx >= 0) & (idx < nb)
    s = np.bincount(idx[good], w[ok][good], minlength=nb)[:nb]
    return -s / np.diff(edges)


def edge_pull(f_liquid_on_sheet: np.ndarray, e_rho: np.ndarray, sheet: np.ndarray,
              edge_radius: float) -> dict:
    """The liquid's pull on the sheet: outward and vertical totals, tension and angle.

    ``f_liquid_on_sheet`` (N, 3) is the sum of the liquid terms' forces; only the sheet's rows
    are taken. Returns ``t_rho``, ``t_z`` (``gamma a``), ``tension`` (``gamma``: their
    magnitude per unit length of the circle of radius ``edge_radius``) and ``angle`` (rad,
    ``atan2(t_z, t_rho)``).
    """
    f = f_liquid_on_sheet[sheet]
    t_rho = float(np.einsum("ij,ij->", f[:, :2], e_rho[sheet, :2]))
    t_z = float(f[:, 2].sum())
    per_length = 2.0 * np.pi * edge_radius
    return {"t_rho": t_rho, "t_z": t_z, "tension": float(np.hypot(t_rho, t_z) / per_length),
            "angle": float(np.arctan2(t_z, t_rho))}


def ring_slope(rho: np.ndarray, z: np.ndarray, mask: np.ndarray, r_lo: float, r_hi: float,
               at: float) -> float | None:
    """Slope ``dz/drho`` at ``rho = at`` of a least-squares quadratic through the particles in
    ``mask`` with ``r_lo <= rho < r_hi`` (a straight line with fewer than 8 of them; None with
    fewer than 3)."""
    m = np.asarray(mask, bool) & (rho >= r_lo) & (rho < r_hi)
    if m.sum() < 3 or np.ptp(rho[m]) <= 0:
        return None
    x = rho[m] - at
    c = np.polyfit(x, z[m], 2 if m.sum() >= 8 else 1)
    return float(c[-2])


def compressive_zone(rho: np.ndarray, sigma_tt: np.ndarray, mask: np.ndarray, edges,
                     majority: float = 0.5) -> dict:
    """Where the hoop stress is compressive: the fraction of the masked particles with
    ``sigma_tt < 0``, and the innermost/outermost bin centre where more than ``majority`` of
    them are."""
    m = np.asarray(mask, bool) & np.isfinite(sigma_tt)
    neg = m & (sigma_tt < 0)
    nb = len(edges) - 1
    cnt = np.bincount(np.clip(np.digitize(rho[m], edges) - 1, 0, nb - 1), minlength=nb)
    cneg = np.bincount(np.clip(np.digitize(rho[neg], edges) - 1, 0, nb - 1), minlength=nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = cneg / cnt
    hit = np.flatnonzero((cnt >= 6) & (frac > majority))
    centres = 0.5 * (np.asarray(edges)[1:] + np.asarray(edges)[:-1])
    return {"fraction": float(neg.sum() / max(m.sum(), 1)),
            "r_inner": float(centres[hit[0]]) if len(hit) else None,
            "r_outer": float(centres[hit[-1]]) if len(hit) else None,
            "bin_fraction": frac, "bin_r": centres}


@dataclass
class FrameBudget:
    """The budget of one frame (reduced units: ``a``, ``gamma a``, ``gamma``).

    Attributes
    ----------
    force : float
        The indenter's force ``F`` recomputed at the frame (``gamma a``).
    radii : (nr,)
        Circle radii.
    carried : dict[str, (nr,)]
        ``P_T(r)`` per internal term.
    sheet, liquid, gravity, indenter_in, residual : (nr,)
        Sums of the sheet and liquid terms' ``P_T``, ``G(r)``, ``F_in(r)``, ``res(r)``.
    flux_r, flux_sheet, flux_liquid : (nb,)
        Annulus mid-radii and the membrane-stress estimates.
    edge : dict
        :func:`edge_pull` plus the perimeter's radius range and the ring slopes.
    residual_total : float
        ``res`` over every particle (``-sum_i f_{i,z}^total``: the Archimedes residual).
    contact_radius : float
        Largest in-plane radius of a particle the probe touches.
    roles_violated : list[str]
        Sheet terms found acting on liquid particles at this frame (should be empty).
    """

    force: float
    radii: np.ndarray
    carried: dict
    sheet: np.ndarray
    liquid: np.ndarray
    gravity: np.ndarray
    indenter_in: np.ndarray
    residual: np.ndarray
    flux_r: np.ndarray
    flux_sheet: np.ndarray
    flux_liquid: np.ndarray
    edge: dict
    residual_total: float
    contact_radius: float
    roles_violated: list

    @property
    def max_residual(self) -> float:
        """``max_r |res(r)| / F`` (inf when F = 0)."""
        return float(np.max(np.abs(self.residual)) / abs(self.force)) if self.force else np.inf


def frame_budget(system, roles: TermRoles, pos: np.ndarray, depth: float, is_sheet,
                 edge_ring, virial: np.ndarray | None = None, dr: float = 0.25,
                 flux_width: float = 1.0, centre=(0.0, 0.0)) -> FrameBudget:
    """The force budget of one configuration (see the module doc).

    Parameters
    ----------
    system : mdfilm.system.System
        The run's system (its terms are evaluated one at a time; state is not touched except
        the indenter's depth, set to ``depth``).
    roles : TermRoles
        From :func:`classify_terms`.
    pos : (N, 3)
        Reduced positions.
    depth : float
        The probe's depth (``a``).
    is_sheet : (N,) bool
    edge_ring : (ne,) int
        The sheet's perimeter particles.
    virial : (N, 6), optional
        Per-particle internal virial for the membrane-stress estimate (computed if omitted).
    dr : float
        Spacing of the circle radii (``a``).
    flux_width : float
        Annulus width of the stress estimate (``a``).
    """
    sheet = np.asarray(is_sheet, bool)
    box = system.box
    if roles.indenter is not None:
        system.term(roles.indenter).depth = float(depth)
    forces = term_forces(system, pos)
    rho, e_rho = _rho(pos, box, centre)
    r_max = 0.5 * float(min(box[:2]))
    radii = np.arange(0.0, r_max + 0.5 * dr, dr)
    parts = _parts_factory(rho, forces, roles)
    grid = parts(radii)
    force = float(-forces[roles.indenter][:, 2].sum()) if roles.indenter else 0.0
    if virial is None:
        virial = system.virial(pos)
    edges = np.arange(0.0, r_max + flux_width, flux_width)
    flux_r = 0.5 * (edges[1:] + edges[:-1])
    fs = stress_flux(rho, e_rho, virial, edges, sheet)
    fl = stress_flux(rho, e_rho, virial, edges, ~sheet)
    edge = _edge_numbers(rho, e_rho, pos[:, 2], sheet, np.asarray(edge_ring, np.int64),
                         forces, roles, parts)
    touched = forces[roles.indenter][:, 2] != 0 if roles.indenter else np.zeros(len(pos), bool)
    violated = [n for n in roles.sheet if np.any(forces[n][~sheet] != 0.0)]
    return FrameBudget(force=force, radii=radii, carried=grid["carried"],
                       sheet=grid["sheet"], liquid=grid["liquid"], gravity=grid["gravity"],
                       indenter_in=grid[PROBE_ROLE], residual=grid["residual"],
                       flux_r=flux_r, flux_sheet=fs, flux_liquid=fl, edge=edge,
                       residual_total=float(-sum(f[:, 2].sum() for f in forces.values())),
                       contact_radius=float(rho[touched].max()) if touched.any() else 0.0,
                       roles_violated=violated)


def _edge_numbers(rho, e_rho, z, sheet, ring, forces, roles, parts) -> dict:
    """The edge: the liquid's pull on the sheet (:func:`edge_pull`), the perimeter's radii,
    the slopes either side, and the budget's parts on a circle just inside the perimeter
    (through the sheet alone) and just outside the outermost sheet particle (the whole sheet
    inside: only liquid terms cross it). Empty without a sheet."""
    if len(ring) == 0:
        return {}
    W = float(rho[ring].mean())
    f_liq = sum((forces[n] for n in roles.liquid), np.zeros((len(rho), 3)))
    edge = edge_pull(f_liq, e_rho, sheet, W)
    edge.update({"radius": W, "r_min": float(rho[ring].min()),
                 "r_max": float(rho[sheet].max()),
                 "liquid_slope": ring_slope(rho, z, ~sheet, W, W + 3.0, W),
                 "sheet_slope": ring_slope(rho, z, sheet, W - 3.0, W + 0.5, W)})
    tiny = 1e-9
    ends = parts(np.array([edge["r_min"] - tiny, edge["r_max"] + tiny]))
    for k, side in enumerate(("inside", "outside")):
        edge[side] = {key: (v[k] if key != "carried" else {n: c[k] for n, c in v.items()})
                      for key, v in ends.items()}
    return edge


# ---------------------------------------------------------------------------------------------
# The geometric model's side, and the SI summary
# ---------------------------------------------------------------------------------------------

def model_slope(scales, depth: float, r) -> np.ndarray | None:
    """The geometric model's slope ``d zeta / dr`` at the radii ``r`` (m) for the depth
    ``depth`` (m), by central differences of :func:`mdfilm.theory.solve_profile`; None outside
    its range."""
    from .. import theory

    lc = scales.curvature_length
    x = depth / lc
    if not (0 < x <= theory.DELTA_MAX):
        return None
    r = np.atleast_1d(np.asarray(r, float)) / lc
    h = 1e-5
    pts = np.concatenate([np.maximum(r - h, 0.0), r + h])
    try:
        z = theory.solve_profile(x, r_eval=pts).zeta
    except (RuntimeError, ValueError):
        return None
    n = len(r)
    return (z[n:] - z[:n]) / (pts[n:] - pts[:n])


def _frac(x, F):
    return None if x is None or not F else float(x) / F


def _deg(x):
    return None if x is None else float(np.degrees(x))


def frame_summary(fb: FrameBudget, depth: float, units, scales, energies: dict,
                  profile_rms: float | None, hoop: dict) -> dict:
    """The SI per-frame numbers of ``fb`` for ``summary.json``.

    ``energies``: ``u_surface``, ``u_gravity`` and the model's (J; None when absent);
    ``profile_rms``: rms of the azimuthal profile minus the model's over the sheet, over the
    depth; ``hoop``: :func:`compressive_zone` (reduced radii).
    """
    a, fu, gamma = units.length, units.force, units.tension
    F = fb.force
    e = fb.edge
    row = {"force": F * fu, "max_residual_over_force": fb.max_residual if F else None,
           "total_residual_over_force": _frac(fb.residual_total, F),
           "closes": bool(F > 0 and fb.max_residual <= CLOSURE_TOL),
           "contact_radius": fb.contact_radius * a, "sheet_terms_on_liquid": fb.roles_violated}
    if e:
        W = e["radius"] * a
        ms = model_slope(scales, depth, [W])
        row["edge"] = {
            "radius": W, "tension": e["tension"] * gamma, "tension_over_gamma": e["tension"],
            "pull_outward": e["t_rho"] * fu, "pull_up": e["t_z"] * fu,
            "meniscus_angle_force_deg": _deg(e["angle"]),
            "meniscus_angle_liquid_slope_deg": _deg(None if e["liquid_slope"] is None
                                                    else np.arctan(e["liquid_slope"])),
            "sheet_angle_deg": _deg(None if e["sheet_slope"] is None
                                    else np.arctan(e["sheet_slope"])),
            "model_angle_deg": None if ms is None else _deg(np.arctan(ms[0])),
        }
        for side in ("inside", "outside"):
            p = e[side]
            row[f"at_edge_{side}"] = {
                "radius": (e["r_min"] if side == "inside" else e["r_max"]) * a,
                **{k: _frac(p[k], F) for k in ("sheet", "liquid", "gravity", PROBE_ROLE,
                                                "residual")},
                "by_term": {n: _frac(v, F) for n, v in p["carried"].items()}}
        if ms is not None:
            # tension-field model: 2 pi r sigma_rr sin(psi) with sigma_rr = gamma R / r
            Fm = 2 * np.pi * gamma * scales.film_radius * np.sin(np.arctan(ms[0]))
            row["edge"]["model_vertical_at_edge_over_force"] = _frac(Fm / fu, F)
    us, ug = energies.get("u_surface"), energies.get("u_gravity")
    mus, mug = energies.get("model_u_surface"), energies.get("model_u_gravity")
    row["energies"] = {"u_surface": us, "model_u_surface": mus,
                       "u_surface_over_model": us / mus if us is not None and mus else None,
                       "u_gravity": ug, "model_u_gravity": mug,
                       "u_gravity_over_model": ug / mug if ug is not None and mug else None}
    row["profile_rms_minus_model_over_depth"] = profile_rms
    row["hoop"] = {"compressive_fraction": hoop["fraction"],
                   "r_inner": None if hoop["r_inner"] is None else hoop["r_inner"] * a,
                   "r_outer": None if hoop["r_outer"] is None else hoop["r_outer"] * a}
    return row


def frame_curves(fb: FrameBudget, depth: float, units, scales) -> dict:
    """The SI ``F(r)`` curves of ``fb`` (for the plots and ``summary.json``), with the model's
    ``2 pi gamma R sin(psi(r))`` (the tension-field sheet's vertical force across ``r``) and
    its force ``model_force``."""
    a, fu = units.length, units.force
    out = {"depth": depth, "force": fb.force * fu, "r": (fb.radii * a).tolist(),
           **{k: (getattr(fb, k) * fu).tolist() for k in ("sheet", "liquid", "gravity",
                                                          "indenter_in", "residual")},
           "carried": {n: (v * fu).tolist() for n, v in fb.carried.items()},
           "flux_r": (fb.flux_r * a).tolist(),
           "flux_sheet": (fb.flux_sheet * fu).tolist(),
           "flux_liquid": (fb.flux_liquid * fu).tolist(),
           "edge_radius": fb.edge.get("radius", np.nan) * a,
           "contact_radius": fb.contact_radius * a}
    rm = fb.radii[1:] * a
    ms = model_slope(scales, depth, rm)
    if ms is not None:
        from .. import theory

        gR = scales.surface_tension * scales.film_radius
        out["model_r"] = rm.tolist()
        out["model_carried"] = (2 * np.pi * gR * np.sin(np.arctan(ms))).tolist()
        out["model_force"] = gR * theory.solve_profile(depth / scales.curvature_length).force
    return out


def run_section(roles: TermRoles, rows: list, curves: list) -> dict:
    """The ``force_budget`` section of ``summary.json``: definitions, per-frame rows, the
    selected frames' curves, and whether the budget closed on every frame in contact."""
    contact = [r for r in rows if r["force"] > 0]
    worst = max(contact, key=lambda r: r["max_residual_over_force"]) if contact else None
    return {
        "definition": "F_in(r) = sum_T P_T(r) + G(r) + res(r) over the disc of particles "
                      "within r of the axis: P_T = the vertical force internal term T carries "
                      "across the circle (sum of its z forces on the disc), G = gravity on "
                      "the disc (buoyancy, > 0 where the surface is below z = 0), res = the "
                      "disc's unbalanced force; fractions are of the indenter's force F",
        "terms": roles.to_dict(),
        "closure_tolerance": CLOSURE_TOL,
        "closes_on_every_frame": bool(contact) and all(r["closes"] for r in contact),
        "frames_without_contact": [r["frame"] for r in rows if not r["force"] > 0],
        "worst_frame": None if worst is None else {
            "frame": worst["frame"], "depth": worst["depth"],
            "max_residual_over_force": worst["max_residual_over_force"]},
        "frames": rows,
        "curves": curves,
        "docs": "docs/FORCE_BUDGET.md",
    }
