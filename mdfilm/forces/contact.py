"""Contact repulsion between non-bonded sheet particles (paper SI).

``f = K_c sin(pi r / r_c)`` for ``r < r_c``, i.e. ``U = (K_c r_c / pi)(1 + cos(pi r / r_c))``
(LAMMPS ``pair soft`` with ``A = K_c r_c / pi``). Pairs come from a
:class:`~mdfilm.neighbors.NeighborList` over the sheet particles.

Excluded pairs, exactly: the pairs joined by a sheet bond. (Two sheet particles that share a
triangle are always joined by one of its edges, so "sharing a triangle" adds nothing.) The two
wing vertices of a hinge (``i`` and ``l``, ``sqrt(3) a`` apart when flat) are *not* excluded:
their repulsion is what stops a crease folding completely flat. The cut-off must lie in
``(a/sqrt(3), sqrt(3) a)``: below, a particle can pass through a triangle (whose vertices are
``a/sqrt(3)`` from its centroid); above, second neighbours of the flat sheet repel.
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from ..neighbors import NeighborList, build_pairs
from ._hessian import central_diagonal, central_triplets, pair_directions
from ._kernels import chunk_bounds, pair_of, scatter_pair
from .base import Decision, LammpsPart, Term, lammps_number, virial_args

#: ``[physics] contact = "auto"`` runs contact when ``delta_max >= CONTACT_DEPTH l_curv``:
#: slopes of order one, regime IV's folds, where the sheet can touch itself; below, wrinkles
#: have amplitudes far below the spacing and self-contact cannot happen
CONTACT_DEPTH = 1.0
#: A record with two non-bonded sheet particles closer than this fraction of the cut-off stops
#: the run (self-penetration); below half the cut-off it is warned about (once).
SELF_CONTACT_STOP = 0.25


@nb.njit(cache=True)
def contact_stiffness(r, Kc, rc):
    """Normal stiffness (n,) ``U'' = -K_c (pi/r_c) cos(pi r / r_c)`` of pairs at distances
    ``r`` (n,), clipped at zero (the soft potential's ``U''`` is negative inside
    ``r_c / 2``); zero outside ``(0, r_c)``. ``gamma``."""
    kn = np.zeros(r.shape[0])
    for b in range(r.shape[0]):
        if 0.0 < r[b] < rc:
            kn[b] = max(-Kc * np.pi / rc * np.cos(np.pi * r[b] / rc), 0.0)
    return kn


@nb.njit(parallel=True, cache=True)
def contact_kernel(pos, box, pairs, Kc, rc, fbuf, ebuf, vbuf, want_virial):
    nchunk = fbuf.shape[0]
    npair = pairs.shape[0]
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    rc2 = rc * rc
    w = np.pi / rc
    A = Kc / w
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, npair)
        e = 0.0
        for b in range(lo, hi):
            i, j, dx, dy, dz, r2 = pair_of(pos, pairs, b, Lx, Ly, iLx, iLy)
            if r2 >= rc2:
                continue
            r = np.sqrt(r2)
            e += A * (1.0 + np.cos(w * r))
            s = Kc * np.sin(w * r) / r if r > 0.0 else 0.0  # repulsive: along +d on j
            scatter_pair(fbuf, vbuf, c, i, j, dx, dy, dz, s * dx, s * dy, s * dz, want_virial)
        ebuf[c] = e


class Contact(Term):
    """Sheet self-contact.

    Parameters
    ----------
    members : (n,) int64
        Sheet particles.
    excluded_bonds : (nb, 2) int64
        Sheet bonds (their pairs are excluded).
    box : (2,) float64
        Periodic lengths.
    strength : float
        ``K_c`` in ``gamma a``.
    cutoff : float
        ``r_c`` in ``a``.
    skin : float
        Verlet skin in ``a``.
    """

    name = "contact"
    label = "contact"
    internal = True

    def __init__(self, members, excluded_bonds, box, strength: float, cutoff: float,
                 skin: float = 0.3, n_particles: int | None = None):
        self.strength = float(strength)
        self.cutoff = float(cutoff)
        self.nlist = NeighborList(members, excluded_bonds, box, cutoff, skin,
                                  n_particles=n_particles)

    @classmethod
    def enabled(cls, config):
        c = config.physics.contact
        return None if c == "auto" else Decision(c == "on", f"[physics] contact = {c!r}")

    @classmethod
    def decide(cls, scene):
        if not getattr(scene.mesh, "uniform", True):
            # the cut-off is one length in a; a graded mesh would need it per pair from the
            # local element size (config validation refuses contact = "on" there)
            return Decision(False, "graded mesh: self-contact not implemented (its cut-off "
                                   "would have to follow the local element size)")
        forced = cls.enabled(scene.config)
        if forced is not None:
            return forced
        ratio = scene.max_depth / scene.curvature_length
        deep = ratio >= CONTACT_DEPTH
        return Decision(bool(deep and scene.has_sheet),
                        f"delta_max/l_curv = {ratio:.2f} {'>=' if deep else '<'} "
                        f"{CONTACT_DEPTH}: self-contact {'possible' if deep else 'cannot happen'}")

    @classmethod
    def build(cls, scene):
        lat, phy = scene.lattice, scene.config.physics
        return cls(np.flatnonzero(lat.is_sheet), lat.sheet_bonds, lat.box, phy.contact_strength,
                   phy.contact_cutoff, phy.contact_skin, n_particles=lat.n)

    @staticmethod
    def bound(strength: float, cutoff: float) -> float:
        # |df/dr| <= pi K_c / r_c per pair; allow six simultaneous contacts per particle
        return 6.0 * np.pi * strength / cutoff

    @classmethod
    def omega2_of(cls, params):
        phy = params.config.physics
        return cls.bound(phy.contact_strength, phy.contact_cutoff)

    @classmethod
    def lammps(cls, scene):
        # pair soft: E = A [1 + cos(pi r / rc)], A = K_c rc / pi, between sheet atoms only
        from ..export_lammps import TYPE_LIQUID as L, TYPE_SHEET as S

        phy = scene.config.physics
        A, rc, skin = (phy.contact_strength * phy.contact_cutoff / np.pi, phy.contact_cutoff,
                       phy.contact_skin)
        g = lammps_number

        def lines(acting):
            if not acting:
                return []
            return ["# contact between non-bonded sheet atoms: E = A [1 + cos(pi r/rc)], "
                    "A = K_c rc/pi",
                    f"pair_style      soft {g(rc)}",
                    f"pair_coeff      {S} {S} {g(A)} {g(rc)}",
                    f"pair_coeff      {S} {L} 0.0 {g(rc)}",
                    f"pair_coeff      {L} {L} 0.0 {g(rc)}",
                    f"neighbor        {g(skin)} bin",
                    f"neigh_modify    delay 0 every 1 check yes exclude type {S} {L} "
                    f"exclude type {L} {L}"]

        return LammpsPart("pair_style soft", {"A": A, "rc": rc, "skin": skin}, "epair",
                          section="pair", lines=lines, comm=rc + skin + 1.0,
                          idle=("# no contact term: no pair interactions",
                                "pair_style      none",
                                "neighbor        0.3 bin",
                                "neigh_modify    delay 0 every 1 check yes"))

    def compute(self, pos, box, fbuf, ebuf, vbuf=None):
        self.nlist.update(pos)
        pairs = self.nlist.pairs
        if len(pairs) == 0:
            return 0.0
        v, want = virial_args(vbuf)
        contact_kernel(pos, box, pairs, self.strength, self.cutoff, fbuf, ebuf, v, want)
        return float(ebuf.sum())

    def omega2_bound(self):
        return self.bound(self.strength, self.cutoff)

    def hessian_blocks(self, pos, box, H):
        # the largest normal stiffness pi K_c / r_c on every listed pair (inside the cut-off
        # or not: it may come into contact before the next rebuild)
        self.nlist.update(pos)
        pairs = self.nlist.pairs
        E, _ = pair_directions(pos, box, pairs)
        central_diagonal(H, pairs, E, np.full(len(pairs), np.pi * self.strength / self.cutoff),
                         np.zeros(len(pairs)))

    def hessian_sparse(self, pos, box):
        # the pairs' normal stiffness clipped at zero; the transverse U'/r (< 0) dropped
        self.nlist.update(pos)
        pairs = self.nlist.pairs
        E, r = pair_directions(pos, box, pairs)
        return central_triplets(pairs, E, contact_stiffness(r, self.strength, self.cutoff),
                                np.zeros(len(pairs)))

    def params(self):
        return {"strength": self.strength, "cutoff": self.cutoff, "skin": self.nlist.skin}

    def stiffness_key(self, pos, box):
        # the pairs change only when the neighbour list is rebuilt
        return self.nlist.n_builds

    # -- the hooks: the neighbour list's state, the fold guards -------------------------
    def save_state(self):
        return {f"nlist_{k}": v for k, v in self.nlist.state().items()}

    def restore_state(self, st):
        self.nlist.restore({k[6:]: v for k, v in st.items() if k.startswith("nlist_")})

    def touched(self):
        return np.asarray(self.nlist.members, np.int64)

    def closest_pair(self, pos: np.ndarray) -> float:
        """Distance of the closest non-bonded pair of sheet particles within the cut-off
        (a); inf when there is none."""
        nl = self.nlist
        pairs = build_pairs(pos, nl.members, nl.excl_ptr, nl.excl_idx, nl.box, nl.cutoff)
        if len(pairs) == 0:
            return float("inf")
        d = pos[pairs[:, 1]] - pos[pairs[:, 0]]
        d[:, :2] -= nl.box * np.round(d[:, :2] / nl.box)
        return float(np.sqrt(np.einsum("ij,ij->i", d, d).min()))

    def check(self, pos, depth):
        # the sine repulsion K_c sin(pi r / r_c) has a finite barrier (K_c at r_c / 2) and
        # vanishes at r = 0: layers of a fold pressed harder than K_c pass through it
        rc, kc = self.cutoff, self.strength
        d = self.closest_pair(pos)
        if d < SELF_CONTACT_STOP * rc:
            return (f"self-penetration at depth {depth:.4g} a: two sheet particles of a fold "
                    f"are {d:.3g} a apart (contact cut-off {rc:g} a): the layers were pressed "
                    f"through the contact barrier; raise [physics] contact_strength "
                    f"(now {kc:g} gamma a)"), None
        if d < 0.5 * rc:
            return None, (f"warning: at depth {depth:.4g} a two sheet particles of a fold are "
                          f"{d:.3g} a apart, inside half the contact cut-off ({rc:g} a): the "
                          f"fold is pressed against the contact barrier; consider a larger "
                          f"[physics] contact_strength (now {kc:g} gamma a)")
        return None, None

    def accepts_prediction(self, pred, pos):
        # folds: extrapolating two layers of a fold can carry them through each other, and
        # the repulsion vanishes at r = 0, so a pair predicted closer than r_c / 2 may never
        # be pushed back
        d_pred = self.closest_pair(pred)
        return not (d_pred < 0.5 * self.cutoff and d_pred < self.closest_pair(pos))

    def pending_bytes(self):
        # the neighbour list, once built (about 12 pairs of 16 bytes per member)
        return 0 if len(self.nlist.pairs) else 12 * len(self.nlist.members) * 16
