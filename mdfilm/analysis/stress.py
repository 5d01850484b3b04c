"""Per-particle membrane stress, resolved into the sheet's local radial and azimuthal directions.

Definition
----------
For particle ``i`` with per-particle virial ``W_i`` (``System.virial``: the *internal* terms
only -- stretch, bending, liquid springs, contact -- never gravity or the indenter; a many-body
interaction's virial is split equally among its particles) the membrane stress is

    sigma_i = -W_i / A_i,

with ``A_i`` one third of the current (3D) area of the triangles that contain ``i``. In reduced
units (``W`` in ``gamma a^2``, ``A`` in ``a^2``) ``sigma`` is in units of ``gamma``, so its SI
value in N/m is ``gamma * sigma``. Tension is positive: a stretched bond pulls its ends
together, ``r_ij . f_ij < 0``, so ``W < 0`` and ``sigma > 0``. A uniform equilateral lattice of
zero-rest-length liquid springs ``k = gamma/sqrt(3)`` has ``sigma = gamma`` exactly.

Local frame
-----------
``n_i`` is the area-weighted mean of the unit normals of the particle's triangles (the sum of
their vector areas, normalised; triangles are counter-clockwise seen from +z when flat, so
``n`` points up). ``e_r`` is the in-plane radial direction from the indenter's axis,
``(x - x_c, y - y_c, 0)/rho``, projected onto the tangent plane and normalised;
``e_theta = n x e_r`` (so that ``(e_r, e_theta, n)`` is right-handed and ``e_theta`` is the
counter-clockwise azimuthal direction when flat). The resolved components are
``sigma_rr = e_r . sigma . e_r``, ``sigma_tt = e_theta . sigma . e_theta`` and
``sigma_rt = e_r . sigma . e_theta``. On the axis itself (``rho = 0``) the radial direction is
undefined and the components are NaN.

Radial profiles (paper Fig. 2a) are azimuthal averages in radial bins of the particles'
*current* in-plane distance from the axis, with the count per bin; the limits to compare with are
``sigma_rr = sigma_tt = gamma`` (flat) and ``sigma_rr = gamma R / r``, ``sigma_tt = 0``
(tension-field solution of regimes III-IV).

Everything here works on plain arrays in reduced units (lengths in ``a``); the ``System`` is
only needed to evaluate the virial.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "MembraneStress",
    "StressProfile",
    "min_image",
    "triangle_vector_areas",
    "vertex_areas",
    "vertex_normals",
    "stress_from_virial",
    "polar_basis",
    "contract",
    "resolve_polar",
    "membrane_stress",
    "radial_bins",
    "binned_mean",
    "stress_profile",
    "limit_flat",
    "limit_tension_field",
    "VOIGT",
]

#: Order of the six independent components, as :meth:`mdfilm.system.System.virial` returns them.
VOIGT = ("xx", "yy", "zz", "xy", "xz", "yz")


def min_image(d: np.ndarray, box) -> np.ndarray:
    """Minimum-image displacement vectors ``(..., 3)``: periodic in x and y, free in z."""
    d = np.array(d, dtype=float, copy=True)
    L = np.asarray(box, dtype=float)[:2]
    d[..., :2] -= L * np.floor(d[..., :2] / L + 0.5)
    return d


def triangle_vector_areas(pos: np.ndarray, box, triangles: np.ndarray) -> np.ndarray:
    """Vector area ``(1/2)(r_j - r_i) x (r_k - r_i)`` of each triangle ``(i, j, k)``, ``(nt, 3)``.

    Its norm is the triangle's area; its direction the unit normal (up for the flat,
    counter-clockwise lattice); its z component the signed xy-projected area.
    """
    tri = np.asarray(triangles, dtype=np.int64)
    p0 = pos[tri[:, 0]]
    a = min_image(pos[tri[:, 1]] - p0, box)
    b = min_image(pos[tri[:, 2]] - p0, box)
    return 0.5 * np.cross(a, b)


def _scatter3(tri: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Sum a per-triangle quantity (``(nt,)`` or ``(nt, k)``) onto its three vertices."""
    idx = np.asarray(tri, dtype=np.int64).T.ravel()  # vertex 0 of all, then 1, then 2
    v = np.asarray(values, dtype=float)
    if v.ndim == 1:
        return np.bincount(idx, np.tile(v, 3), minlength=n)[:n]
    vv = np.tile(v, (3, 1))
    return np.stack([np.bincount(idx, vv[:, k], minlength=n)[:n] for k in range(v.shape[1])],
                    axis=1)


def vertex_areas(pos: np.ndarray, box, triangles: np.ndarray, n: int | None = None) -> np.ndarray:
    """One third of the current area of each particle's triangles, ``(N,)`` (``a^2``)."""
    n = len(pos) if n is None else n
    va = triangle_vector_areas(pos, box, triangles)
    return _scatter3(np.asarray(triangles), np.linalg.norm(va, axis=1), n) / 3.0


def vertex_normals(pos: np.ndarray, box, triangles: np.ndarray, n: int | None = None) -> np.ndarray:
    """Area-weighted mean unit normal of each particle's triangles, ``(N, 3)``.

    Particles in no triangle get ``(0, 0, 1)``.
    """
    n = len(pos) if n is None else n
    s = _scatter3(np.asarray(triangles), triangle_vector_areas(pos, box, triangles), n)
    norm = np.linalg.norm(s, axis=1)
    out = np.zeros((n, 3))
    out[:, 2] = 1.0
    ok = norm > 0
    out[ok] = s[ok] / norm[ok, None]
    return out


def stress_from_virial(virial: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """``sigma = -W / A`` per particle, ``(N, 6)`` in the :data:`VOIGT` order (units of the
    virial over those of the area, i.e. ``gamma`` for reduced inputs). NaN where ``A = 0``."""
    a = np.asarray(areas, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -np.asarray(virial, dtype=float) / a[:, None]
    s[~(a > 0)] = np.nan
    return s


def _full(s6: np.ndarray) -> np.ndarray:
    """(N, 6) Voigt -> (N, 3, 3) symmetric tensors."""
    s = np.empty(s6.shape[:-1] + (3, 3))
    s[..., 0, 0], s[..., 1, 1], s[..., 2, 2] = s6[..., 0], s6[..., 1], s6[..., 2]
    s[..., 0, 1] = s[..., 1, 0] = s6[..., 3]
    s[..., 0, 2] = s[..., 2, 0] = s6[..., 4]
    s[..., 1, 2] = s[..., 2, 1] = s6[..., 5]
    return s


def contract(s6: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``u . sigma . v`` per particle for Voigt tensors ``s6`` (N, 6) and vectors (N, 3)."""
    return np.einsum("ni,nij,nj->n", u, _full(np.asarray(s6, dtype=float)), v)


def polar_basis(pos: np.ndarray, normals: np.ndarray, centre=(0.0, 0.0), box=None):
    """Local radial and azimuthal unit vectors in each particle's tangent plane.

    Parameters
    ----------
    pos : (N, 3)
        Positions.
    normals : (N, 3)
        Unit normals of the tangent planes.
    centre : (2,)
        The axis ``(x_c, y_c)``.
    box : (2,), optional
        Periodic lengths: the in-plane offset from the axis is then taken as a minimum image.

    Returns
    -------
    e_r, e_t : (N, 3)
        ``e_r`` = the in-plane radial direction projected on the tangent plane, normalised;
        ``e_t = n x e_r``. NaN on the axis (and where the normal is horizontal and radial).
    rho : (N,)
        In-plane distance from the axis.
    """
    d = np.zeros((len(pos), 3))
    d[:, 0] = pos[:, 0] - centre[0]
    d[:, 1] = pos[:, 1] - centre[1]
    if box is not None:
        d = min_image(d, box)
    rho = np.hypot(d[:, 0], d[:, 1])
    n = np.asarray(normals, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        radial = d / rho[:, None]
        er = radial - np.einsum("ni,ni->n", radial, n)[:, None] * n
        er /= np.linalg.norm(er, axis=1)[:, None]
    er[~(rho > 0)] = np.nan
    et = np.cross(n, er)
    return er, et, rho


def resolve_polar(s6: np.ndarray, pos: np.ndarray, normals: np.ndarray, centre=(0.0, 0.0),
                  box=None) -> dict:
    """``sigma_rr``, ``sigma_tt``, ``sigma_rt`` in the local tangent-plane frame (see module doc),
    plus the frame (``e_r``, ``e_t``) and the in-plane radius ``rho``."""
    er, et, rho = polar_basis(pos, normals, centre, box)
    return {"sigma_rr": contract(s6, er, er), "sigma_tt": contract(s6, et, et),
            "sigma_rt": contract(s6, er, et), "e_r": er, "e_t": et, "rho": rho}


@dataclass
class MembraneStress:
    """Per-particle membrane stress of one configuration (reduced units: ``gamma``, ``a``).

    Attributes
    ----------
    sigma : (N, 6)
        Cartesian stress ``-W/A`` (xx, yy, zz, xy, xz, yz).
    sigma_rr, sigma_tt, sigma_rt : (N,)
        Resolved in the local tangent-plane frame.
    area : (N,)
        One third of the area of each particle's triangles.
    normal, e_r, e_t : (N, 3)
        Local frame.
    r : (N,)
        Current in-plane distance from the axis.
    """

    sigma: np.ndarray
    sigma_rr: np.ndarray
    sigma_tt: np.ndarray
    sigma_rt: np.ndarray
    area: np.ndarray
    normal: np.ndarray
    e_r: np.ndarray
    e_t: np.ndarray
    r: np.ndarray

    @property
    def mean_tension(self) -> np.ndarray:
        """``(sigma_rr + sigma_tt)/2`` per particle."""
        return 0.5 * (self.sigma_rr + self.sigma_tt)


def membrane_stress(system, pos: np.ndarray | None = None, triangles: np.ndarray | None = None,
                    centre=(0.0, 0.0), terms=None, virial: np.ndarray | None = None
                    ) -> MembraneStress:
    """Membrane stress of ``system`` at ``pos`` (default its current positions).

    Parameters
    ----------
    system : mdfilm.system.System
        Supplies the internal-term virial (and the box).
    pos : (N, 3), optional
        Reduced positions.
    triangles : (nt, 3)
        All triangles of the lattice (sheet and liquid); required.
    centre : (2,)
        The indenter's axis.
    terms : list of Term, optional
        Restrict the virial to these terms (default: the system's internal terms).
    virial : (N, 6), optional
        A precomputed virial (skips the evaluation).
    """
    if triangles is None:
        raise ValueError("membrane_stress needs the lattice triangles")
    pos = system.pos if pos is None else np.asarray(pos, dtype=float)
    box = system.box
    if virial is None:
        virial = system.virial(pos, terms=terms)
    area = vertex_areas(pos, box, triangles, len(pos))
    normal = vertex_normals(pos, box, triangles, len(pos))
    sigma = stress_from_virial(virial, area)
    res = resolve_polar(sigma, pos, normal, centre, box)
    return MembraneStress(sigma=sigma, sigma_rr=res["sigma_rr"], sigma_tt=res["sigma_tt"],
                          sigma_rt=res["sigma_rt"], area=area, normal=normal, e_r=res["e_r"],
                          e_t=res["e_t"], r=res["rho"])


# ---------------------------------------------------------------------------------------------
# Radial profiles
# ---------------------------------------------------------------------------------------------

def radial_bins(r_max: float, width: float = 1.0, r_min: float = 0.0) -> np.ndarray:
    """Bin edges from ``r_min`` to ``r_max`` (at least one bin) of about ``width``."""
    n = max(1, int(np.ceil((r_max - r_min) / width - 1e-9)))
    return np.linspace(r_min, r_min + n * width, n + 1)


def binned_mean(r: np.ndarray, values: np.ndarray, edges: np.ndarray, mask=None):
    """Azimuthal averages: per radial bin the mean, standard deviation and count of ``values``.

    NaN values are ignored; empty bins have NaN mean and zero count.

    Returns
    -------
    centres, mean, std, count : (nbin,)
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v) & np.isfinite(r)
    if mask is not None:
        ok &= np.asarray(mask, bool)
    idx = np.digitize(r[ok], edges) - 1
    nb = len(edges) - 1
    good = (idx >= 0) & (idx < nb)
    idx = idx[good]
    vv = v[ok][good]
    count = np.bincount(idx, minlength=nb).astype(np.int64)
    s1 = np.bincount(idx, vv, minlength=nb)
    s2 = np.bincount(idx, vv * vv, minlength=nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s1 / count
        var = np.maximum(s2 / count - mean * mean, 0.0)
    mean[count == 0] = np.nan
    std = np.sqrt(var)
    std[count == 0] = np.nan
    centres = 0.5 * (edges[1:] + edges[:-1])
    return centres, mean, std, count


@dataclass
class StressProfile:
    """Azimuthally averaged stresses in radial bins (reduced: ``r`` in ``a``, stresses in
    ``gamma``).

    Attributes
    ----------
    r : (nbin,)
        Bin centres.
    edges : (nbin + 1,)
    sigma_rr, sigma_tt : (nbin,)
        Bin means.
    sigma_rr_std, sigma_tt_std : (nbin,)
        Azimuthal standard deviation within the bin.
    count : (nbin,)
        Particles per bin.
    """

    r: np.ndarray
    edges: np.ndarray
    sigma_rr: np.ndarray
    sigma_tt: np.ndarray
    sigma_rr_std: np.ndarray
    sigma_tt_std: np.ndarray
    count: np.ndarray

    def to_dict(self, length: float = 1.0, tension: float = 1.0) -> dict:
        """Plain lists, scaled to SI by ``length`` (m per a) and ``tension`` (N/m per gamma)."""
        f = lambda a, s: [None if not np.isfinite(x) else float(x * s) for x in a]  # noqa: E731
        return {"r": f(self.r, length), "sigma_rr": f(self.sigma_rr, tension),
                "sigma_tt": f(self.sigma_tt, tension),
                "sigma_rr_std": f(self.sigma_rr_std, tension),
                "sigma_tt_std": f(self.sigma_tt_std, tension),
                "count": [int(c) for c in self.count]}


def stress_profile(ms: MembraneStress, edges: np.ndarray, mask=None) -> StressProfile:
    """Bin :class:`MembraneStress` by radius (``mask`` selects particles, e.g. the sheet)."""
    c, srr, srr_s, n = binned_mean(ms.r, ms.sigma_rr, edges, mask)
    _, stt, stt_s, _ = binned_mean(ms.r, ms.sigma_tt, edges, mask)
    return StressProfile(r=c, edges=np.asarray(edges, float), sigma_rr=srr, sigma_tt=stt,
                         sigma_rr_std=srr_s, sigma_tt_std=stt_s, count=n)


def limit_flat(r, gamma: float = 1.0):
    """The flat state: ``sigma_rr = sigma_tt = gamma`` at every ``r``; returns (rr, tt)."""
    r = np.asarray(r, dtype=float)
    return np.full_like(r, gamma), np.full_like(r, gamma)


def limit_tension_field(r, film_radius: float, gamma: float = 1.0):
    """Regimes III-IV (wrinkles everywhere): ``sigma_rr = gamma R / r``, ``sigma_tt = 0``."""
    r = np.asarray(r, dtype=float)
    with np.errstate(divide="ignore"):
        return gamma * film_radius / r, np.zeros_like(r)
