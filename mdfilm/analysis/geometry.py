"""Energies and geometry of an indented film: exposed liquid area, lifted volume, profile,
edge retraction and the extent of the wrinkled zone.

All functions take plain arrays in the engine's reduced units (lengths in ``a``, energies in
``gamma a^2``) unless they say otherwise; :mod:`mdfilm.analysis.report` converts to SI.

Surface energy
--------------
The paper's ``U_surface = gamma Delta A_free`` is the surface energy of the bath area exposed
when the film's edge retracts. Here it is measured on the lattice as the increase of the total
**xy-projected** area of the *liquid triangles* -- the triangles with at least one liquid vertex
(``~lattice.triangle_is_sheet``), which include the ring of mixed triangles at the edge -- over
the flat reference:

    Delta A_free = sum_{liquid t} A_xy,t  -  A_liquid,flat .

Signed projected areas of a periodic triangulation always add up to the box area ``Lx Ly``, so
this is exactly the decrease of the sheet triangles' projected area: what the film gives up in
plan view, the bath exposes. The flat reference is the relaxed flat film: its sheet triangles are
stretched isotropically by ``eps0 = (1 - nu) gamma / Y`` (``nu = 1/3``, the lattice's own
Poisson ratio; see ``tests/test_integrators.py``), so
``A_liquid,flat = Lx Ly - n_sheet_triangles (sqrt(3)/4) (1 + eps0)^2``; a measured flat
configuration can be passed instead. The projection is what the geometric model means by the
exposed area (a horizontal bath); the liquid springs' own energy change, which also pays for
the tilt of the meniscus and for the lattice liquid's shear stiffness, is reported beside it
(:func:`liquid_area_3d` gives the true 3D area of the same triangles).

Wrinkled zone
-------------
Two independent estimates, both reported:

* **height variance**: in radial bins of the sheet, fit ``z = c0 + c1 dr + c2 dr^2 + b1 cos theta
  + b2 sin theta`` (the axisymmetric profile to second order within the bin, plus a tilt) and
  take the rms residual: the azimuthal undulation that no axisymmetric (or tilted) shape
  explains. A bin is wrinkled when this exceeds :data:`WRINKLE_RMS_FRACTION` of the depth
  and :data:`WRINKLE_RMS_FLOOR` (see :func:`wrinkle_threshold` for why).
* **hoop stress**: bins where the azimuthally averaged ``sigma_tt`` has dropped below
  :data:`HOOP_FRACTION` ``gamma`` (at least 90 % of the flat hoop tension lost -- the tension
  field theory's ``sigma_tt = 0`` up to the small compression a finite bending stiffness
  sustains).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .stress import binned_mean, min_image, triangle_vector_areas

__all__ = [
    "LATTICE_POISSON",
    "WRINKLE_RMS_FRACTION",
    "WRINKLE_RMS_FLOOR",
    "HOOP_FRACTION",
    "projected_areas",
    "flat_strain",
    "flat_liquid_area",
    "exposed_area",
    "liquid_area_3d",
    "edge_radius",
    "flat_edge_radius",
    "lifted_volume",
    "azimuthal_profile",
    "AzimuthalProfile",
    "azimuthal_roughness",
    "wrinkle_threshold",
    "wrinkle_zone_from_height",
    "wrinkle_zone_from_hoop",
    "zone_extent",
]

LATTICE_POISSON = 1.0 / 3.0
#: A bin is wrinkled when its azimuthal rms height residual exceeds this fraction of the depth.
WRINKLE_RMS_FRACTION = 2e-3
#: ... and this absolute floor (``a``).
WRINKLE_RMS_FLOOR = 1e-3
#: Hoop-stress criterion: wrinkled where ``sigma_tt < HOOP_FRACTION * gamma``.
HOOP_FRACTION = 0.1
#: Fewest particles a bin needs for the five-parameter fit of :func:`azimuthal_roughness`.
MIN_BIN_PARTICLES = 12


def projected_areas(pos: np.ndarray, box, triangles: np.ndarray) -> np.ndarray:
    """Signed xy-projected area of each triangle (positive for the flat, CCW lattice)."""
    return triangle_vector_areas(pos, box, triangles)[:, 2]


def flat_strain(youngs_2d: float) -> float:
    """Isotropic strain of the relaxed flat sheet, ``(1 - nu) gamma / Y`` (``Y`` in ``gamma``)."""
    return (1.0 - LATTICE_POISSON) / float(youngs_2d) if youngs_2d > 0 else 0.0


def flat_liquid_area(lattice, youngs_2d: float) -> float:
    """Projected area of the liquid triangles in the relaxed flat state (``a^2``)."""
    eps0 = flat_strain(youngs_2d)
    if getattr(lattice, "uniform", True):
        n_sheet_tri = int(np.count_nonzero(lattice.triangle_is_sheet))
        sheet = n_sheet_tri * (np.sqrt(3.0) / 4.0) * (1.0 + eps0) ** 2
    else:  # any other mesh: the sheet triangles' own reference areas
        sheet = float(lattice.triangle_area[lattice.triangle_is_sheet].sum()) * (1.0 + eps0) ** 2
    return float(lattice.box[0] * lattice.box[1] - sheet)


def exposed_area(pos: np.ndarray, box, liquid_triangles: np.ndarray,
                 reference: float) -> float:
    """``Delta A_free``: total projected area of the liquid triangles minus ``reference``."""
    return float(projected_areas(pos, box, liquid_triangles).sum() - reference)


def liquid_area_3d(pos: np.ndarray, box, liquid_triangles: np.ndarray) -> float:
    """True (3D) area of the liquid triangles (``a^2``)."""
    return float(np.linalg.norm(triangle_vector_areas(pos, box, liquid_triangles), axis=1).sum())


def _rho(pos: np.ndarray, centre, box=None) -> np.ndarray:
    d = np.zeros((len(pos), 3))
    d[:, 0] = pos[:, 0] - centre[0]
    d[:, 1] = pos[:, 1] - centre[1]
    if box is not None:
        d = min_image(d, box)
    return d


def edge_radius(pos: np.ndarray, edge_ring: np.ndarray, centre=(0.0, 0.0), box=None) -> float:
    """Mean in-plane radius ``W`` of the sheet's perimeter particles."""
    if len(edge_ring) == 0:
        return float("nan")
    d = _rho(pos[edge_ring], centre, box)
    return float(np.hypot(d[:, 0], d[:, 1]).mean())


def flat_edge_radius(lattice, youngs_2d: float) -> float:
    """``W`` of the relaxed flat film: the lattice perimeter's mean radius times ``1 + eps0``."""
    return edge_radius(lattice.positions, lattice.edge_ring) * (1.0 + flat_strain(youngs_2d))


def lifted_volume(system, pos: np.ndarray | None = None) -> float:
    """Lifted volume (``a^3``) as the active gravity term weighs it (its own ``volume``: signed
    projected triangles for tilted gravity, ``-sum A0 z`` for linear), else ``-sum A0 z``."""
    pos = system.pos if pos is None else pos
    from ..forces import gravity_of

    g = gravity_of(system.terms)
    if g is not None:
        return float(g.volume(pos, system.box))
    return float(-np.sqrt(3.0) / 2.0 * pos[:, 2].sum())


@dataclass
class AzimuthalProfile:
    """Azimuthally averaged height ``zeta(r)`` (reduced units).

    Attributes
    ----------
    r, zeta, std, count : (nbin,)
        Bin centres, mean height, azimuthal standard deviation (raw, includes the profile's
        own variation across the bin) and particles per bin.
    edges : (nbin + 1,)
    """

    r: np.ndarray
    zeta: np.ndarray
    std: np.ndarray
    count: np.ndarray
    edges: np.ndarray


def azimuthal_profile(pos: np.ndarray, edges: np.ndarray, centre=(0.0, 0.0), box=None,
                      mask=None) -> AzimuthalProfile:
    """Mean height of the particles (``mask``: e.g. the sheet, or everything) per radial bin
    of their current in-plane distance from the axis."""
    d = _rho(pos, centre, box)
    r = np.hypot(d[:, 0], d[:, 1])
    c, m, s, n = binned_mean(r, pos[:, 2], edges, mask)
    return AzimuthalProfile(r=c, zeta=m, std=s, count=n, edges=np.asarray(edges, float))


def azimuthal_roughness(pos: np.ndarray, edges: np.ndarray, centre=(0.0, 0.0), box=None,
                        mask=None):
    """Per radial bin, the rms height residual after removing the axisymmetric profile (to
    second order in ``r`` within the bin) and a tilt (``cos theta``, ``sin theta``).

    Returns
    -------
    centres, rms, count : (nbin,)
        ``rms`` is NaN for bins with fewer than :data:`MIN_BIN_PARTICLES` particles.
    """
    d = _rho(pos, centre, box)
    r = np.hypot(d[:, 0], d[:, 1])
    th = np.arctan2(d[:, 1], d[:, 0])
    z = pos[:, 2]
    sel = np.ones(len(pos), bool) if mask is None else np.asarray(mask, bool)
    nb = len(edges) - 1
    idx = np.digitize(r, edges) - 1
    keep = np.flatnonzero(sel & (idx >= 0) & (idx < nb))
    keep = keep[np.argsort(idx[keep], kind="stable")]  # particles grouped by bin
    count = np.bincount(idx[keep], minlength=nb).astype(np.int64)[:nb]
    starts = np.concatenate([[0], np.cumsum(count)])
    rms = np.full(nb, np.nan)
    for b in range(nb):
        k = int(count[b])
        if k < MIN_BIN_PARTICLES:
            continue
        m = keep[starts[b]:starts[b + 1]]
        rc = 0.5 * (edges[b] + edges[b + 1])
        dr = r[m] - rc
        A = np.stack([np.ones(k), dr, dr * dr, np.cos(th[m]), np.sin(th[m])], 1)
        coef, *_ = np.linalg.lstsq(A, z[m], rcond=None)
        res = z[m] - A @ coef
        rms[b] = float(np.sqrt(np.mean(res * res) * k / max(k - 5, 1)))
    return 0.5 * (edges[1:] + edges[:-1]), rms, count


def wrinkle_threshold(depth: float, imperfection: float = 0.0) -> float:
    """rms height residual (``a``) above which a bin counts as wrinkled.

    ``max(WRINKLE_RMS_FRACTION * depth, WRINKLE_RMS_FLOOR, 10 * imperfection)``. Why: an
    unwrinkled, relaxed sheet has no azimuthal structure beyond what the relaxation tolerance
    leaves and the seeded imperfection (amplitude ``imperfection``, which tension flattens);
    the second-order fit leaves a curvature residual of order ``zeta''' dr^3`` that grows with
    the depth -- a few 1e-4 of ``delta`` for bins of one spacing across ``l_curv`` of a few
    spacings. Wrinkles (and crumples) are coherent undulations well above both: the threshold
    sits a factor of several above the largest of these floors.
    """
    return max(WRINKLE_RMS_FRACTION * abs(depth), WRINKLE_RMS_FLOOR, 10.0 * imperfection)


def zone_extent(r: np.ndarray, flag: np.ndarray, valid=None) -> dict:
    """Extent of the flagged bins: the innermost and outermost flagged bin centres and the
    fraction of valid bins between them that are flagged (1 for a contiguous zone)."""
    r = np.asarray(r, float)
    flag = np.asarray(flag, bool)
    valid = np.isfinite(r) if valid is None else np.asarray(valid, bool)
    f = flag & valid
    if not f.any():
        return {"r_inner": None, "r_outer": None, "filled_fraction": None, "n_bins": 0}
    i = np.flatnonzero(f)
    lo, hi = i[0], i[-1]
    between = valid[lo:hi + 1]
    return {"r_inner": float(r[lo]), "r_outer": float(r[hi]),
            "filled_fraction": float(f[lo:hi + 1].sum() / max(between.sum(), 1)),
            "n_bins": int(f.sum())}


def wrinkle_zone_from_height(pos: np.ndarray, edges: np.ndarray, depth: float, mask=None,
                             centre=(0.0, 0.0), box=None, imperfection: float = 0.0,
                             threshold: float | None = None) -> dict:
    """Wrinkled zone from the azimuthal height variance (see the module doc).

    Returns a dict with ``r_inner``, ``r_outer`` (``a``; None when nothing is wrinkled),
    ``filled_fraction``, ``threshold`` and the per-bin ``r``, ``rms``, ``count``.
    """
    thr = wrinkle_threshold(depth, imperfection) if threshold is None else float(threshold)
    r, rms, count = azimuthal_roughness(pos, edges, centre, box, mask)
    valid = np.isfinite(rms)
    out = zone_extent(r, valid & (np.nan_to_num(rms) > thr), valid)
    out.update({"method": "height_variance", "threshold": thr, "r": r, "rms": rms,
                "count": count})
    return out


def wrinkle_zone_from_hoop(r: np.ndarray, sigma_tt: np.ndarray, count=None,
                           gamma: float = 1.0, fraction: float = HOOP_FRACTION,
                           min_count: int = 6) -> dict:
    """Wrinkled zone from the azimuthally averaged hoop stress: bins with
    ``sigma_tt < fraction * gamma`` (and at least ``min_count`` particles)."""
    s = np.asarray(sigma_tt, float)
    valid = np.isfinite(s)
    if count is not None:
        valid &= np.asarray(count) >= min_count
    out = zone_extent(r, valid & (np.nan_to_num(s, nan=np.inf) < fraction * gamma), valid)
    out.update({"method": "hoop_stress", "threshold": fraction * gamma})
    return out
