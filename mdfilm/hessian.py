"""Sparse, positive semi-definite approximation of the Hessian of the stiff terms: the
preconditioner of the Newton solver (:mod:`mdfilm.newton`).

Assembled analytically per term from the terms' public topology and parameters, as 3x3 blocks
(reduced units, ``gamma``, i.e. ``gamma a^2 / a^2``):

* stretch: the exact bond Hessian ``k e e^T + (k (1 - r0/r)) (I - e e^T)``, its transverse
  part clipped at zero (a compressed bond's negative transverse stiffness: the tension-field
  directions along which a wrinkle grows);
* liquid springs: exact, ``k I`` per spring (zero rest length);
* linear gravity: exact, ``k_g`` on each member's ``zz``;
* tilted gravity: the ``zz`` coupling ``rho g A / 9`` within each triangle (the part of
  ``1/2 rho g A z_bar^2`` that does not involve the in-plane motion);
* indenter: exact normal stiffness ``2 K p`` of each particle inside the sphere (the
  transverse ``-K p^2 / r`` is clipped at zero);
* contact: the pair's normal stiffness ``-U''`` clipped at zero (transverse parts dropped);
* bending: the flat hinge's rank-one out-of-plane stiffness ``C g g^T (n n^T)`` with
  ``g = (1, -1, -1, 1)/h`` on ``(i, j, k, l)`` (``h = sqrt(3)/2``): exact for a flat hinge.

Why analytic rather than term-agnostic central differences of the per-term forces coloured
over the interaction stencil: a hinge couples particles two bonds apart, so two columns share
a colour only if no particle's row touches both, which needs at least the 19 particles of a
2-ring in distinct colours; 19 colours x 3 directions x 2 (central) = at least 114 force
evaluations per assembly, against none here. The preconditioner only has to be close; the
Newton solver's Hessian-vector products are central differences of the full forces (exact
for every term, contact and tilted gravity included).

The matrix is returned as ``scipy.sparse.csr_matrix`` of shape ``(3N, 3N)``, dof ``3 i + c``.
"""
from __future__ import annotations

import numba as nb
import numpy as np
import scipy.sparse as sp

from .forces import (Bending, Contact, GravityLinear, Indenter, LiquidSprings, Stretch,
                     TiltedGravity)
from .forces._kernels import min_image

SQRT3 = float(np.sqrt(3.0))


@nb.njit(cache=True)
def _emit_pair(rows, cols, vals, at, i, j, B):
    """The 4 blocks of a two-body term with 3x3 block ``B``: +B on ii, jj; -B on ij, ji."""
    for a in range(3):
        for b in range(3):
            v = B[a, b]
            rows[at] = 3 * i + a
            cols[at] = 3 * i + b
            vals[at] = v
            rows[at + 1] = 3 * j + a
            cols[at + 1] = 3 * j + b
            vals[at + 1] = v
            rows[at + 2] = 3 * i + a
            cols[at + 2] = 3 * j + b
            vals[at + 2] = -v
            rows[at + 3] = 3 * j + a
            cols[at + 3] = 3 * i + b
            vals[at + 3] = -v
            at += 4
    return at


@nb.njit(cache=True)
def _separation(pos, box, i, j):
    """Minimum-image ``r_j - r_i`` as a unit vector (3,) and its length."""
    d = np.empty(3)
    d[0] = min_image(pos[j, 0] - pos[i, 0], box[0], 1.0 / box[0])
    d[1] = min_image(pos[j, 1] - pos[i, 1], box[1], 1.0 / box[1])
    d[2] = pos[j, 2] - pos[i, 2]
    r = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    if r > 0.0:
        d /= r
    return d, r


@nb.njit(cache=True)
def _central_block(B, e, kn, kt):
    """``B = kn e e^T + kt (I - e e^T)``: a central pair's 3x3 block."""
    for p in range(3):
        for q in range(3):
            B[p, q] = (kn - kt) * e[p] * e[q] + (kt if p == q else 0.0)


@nb.njit(cache=True)
def _bond_blocks(pos, box, bonds, k, r0, rows, cols, vals, at):
    """Harmonic bonds ``k/2 (r - r0)^2`` (r0 = 0: zero rest length, ``k I``), the transverse
    stiffness ``k (1 - r0/r)`` clipped at zero."""
    B = np.empty((3, 3))
    for b in range(bonds.shape[0]):
        e, r = _separation(pos, box, bonds[b, 0], bonds[b, 1])
        kt = k if r0 == 0.0 else max(k * (1.0 - r0 / r), 0.0)
        _central_block(B, e, k, kt)
        at = _emit_pair(rows, cols, vals, at, bonds[b, 0], bonds[b, 1], B)
    return at


@nb.njit(cache=True)
def _contact_blocks(pos, box, pairs, Kc, rc, rows, cols, vals, at):
    """Normal stiffness ``U'' = -K_c (pi/r_c) cos(pi r / r_c)`` (>= 0) of pairs inside r_c."""
    B = np.empty((3, 3))
    for b in range(pairs.shape[0]):
        e, r = _separation(pos, box, pairs[b, 0], pairs[b, 1])
        kn = 0.0
        if 0.0 < r < rc:
            kn = max(-Kc * np.pi / rc * np.cos(np.pi * r / rc), 0.0)
        _central_block(B, e, kn, 0.0)
        at = _emit_pair(rows, cols, vals, at, pairs[b, 0], pairs[b, 1], B)
    return at


@nb.njit(cache=True)
def _hinge_blocks(pos, box, hinges, C, rows, cols, vals, at):
    """Rank-one flat-hinge stiffness ``C (4/3) g g^T n n^T``, g = (1, -1, -1, 1)."""
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    sign = np.array([1.0, -1.0, -1.0, 1.0])
    c = C * 4.0 / 3.0
    for h in range(hinges.shape[0]):
        i = hinges[h, 0]
        j = hinges[h, 1]
        k = hinges[h, 2]
        ax = min_image(pos[j, 0] - pos[i, 0], Lx, iLx)
        ay = min_image(pos[j, 1] - pos[i, 1], Ly, iLy)
        az = pos[j, 2] - pos[i, 2]
        bx = min_image(pos[k, 0] - pos[i, 0], Lx, iLx)
        by = min_image(pos[k, 1] - pos[i, 1], Ly, iLy)
        bz = pos[k, 2] - pos[i, 2]
        n = np.array([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])
        nn = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        n /= nn
        for p in range(4):
            for q in range(4):
                s = c * sign[p] * sign[q]
                for a in range(3):
                    for b in range(3):
                        rows[at] = 3 * hinges[h, p] + a
                        cols[at] = 3 * hinges[h, q] + b
                        vals[at] = s * n[a] * n[b]
                        at += 1
    return at


@nb.njit(cache=True)
def _tri_zz_blocks(pos, box, tris, rg, rows, cols, vals, at):
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    for t in range(tris.shape[0]):
        p1 = tris[t, 0]
        x2 = min_image(pos[tris[t, 1], 0] - pos[p1, 0], Lx, iLx)
        y2 = min_image(pos[tris[t, 1], 1] - pos[p1, 1], Ly, iLy)
        x3 = min_image(pos[tris[t, 2], 0] - pos[p1, 0], Lx, iLx)
        y3 = min_image(pos[tris[t, 2], 1] - pos[p1, 1], Ly, iLy)
        A = abs(0.5 * (x2 * y3 - x3 * y2))
        for p in range(3):
            for q in range(3):
                rows[at] = 3 * tris[t, p] + 2
                cols[at] = 3 * tris[t, q] + 2
                vals[at] = rg * A / 9.0
                at += 1
    return at


@nb.njit(cache=True)
def _indenter_diag(diag, pos, box, cx, cy, cz, R, K):
    """Exact normal stiffness ``2 K p`` of particles inside the sphere (transverse clipped)."""
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    for i in range(pos.shape[0]):
        dz = pos[i, 2] - cz
        if dz * dz >= R * R:
            continue
        dx = min_image(pos[i, 0] - cx, Lx, iLx)
        dy = min_image(pos[i, 1] - cy, Ly, iLy)
        r = np.sqrt(dx * dx + dy * dy + dz * dz)
        if r >= R or r == 0.0:
            continue
        kn = 2.0 * K * (R - r)
        e = (dx / r, dy / r, dz / r)
        for a in range(3):
            for b in range(3):
                diag[i, a, b] += kn * e[a] * e[b]


def stiff_hessian(system, pos=None, shift: float = 0.0) -> sp.csr_matrix:
    """The preconditioner matrix ``H_stiff + shift I`` (3N x 3N, CSR, symmetric PSD + shift).

    Raises ``NotImplementedError`` for a term it does not know (never silently skipped)."""
    pos = system.pos if pos is None else pos
    box = system.box
    n = len(pos)
    size = 0
    for t in system.terms:
        if isinstance(t, (Stretch, LiquidSprings)):
            size += 36 * len(t.bonds)
        elif isinstance(t, Bending):
            size += 144 * len(t.hinges)
        elif isinstance(t, TiltedGravity):
            size += 9 * len(t.triangles)
        elif isinstance(t, Contact):
            t.nlist.update(pos)
            size += 36 * len(t.nlist.pairs)
        elif not isinstance(t, (GravityLinear, Indenter)):
            raise NotImplementedError(f"stiff_hessian: no Hessian for term {t.name!r}")
    rows = np.empty(size, np.int64)
    cols = np.empty(size, np.int64)
    vals = np.empty(size)
    diag = np.zeros((n, 3, 3))
    at = 0
    for t in system.terms:
        if isinstance(t, Stretch):
            at = _bond_blocks(pos, box, t.bonds, t.k, t.rest_length, rows, cols, vals, at)
        elif isinstance(t, LiquidSprings):
            at = _bond_blocks(pos, box, t.bonds, t.k, 0.0, rows, cols, vals, at)
        elif isinstance(t, Bending):
            if t.C > 0:
                at = _hinge_blocks(pos, box, t.hinges, t.C, rows, cols, vals, at)
        elif isinstance(t, TiltedGravity):
            at = _tri_zz_blocks(pos, box, t.triangles, t.weight_density, rows, cols, vals, at)
        elif isinstance(t, Contact):
            at = _contact_blocks(pos, box, t.nlist.pairs, t.strength, t.cutoff, rows, cols,
                                 vals, at)
        elif isinstance(t, GravityLinear):
            diag[t.members, 2, 2] += t.kg
        elif isinstance(t, Indenter):
            _indenter_diag(diag, pos, box, t.cx, t.cy, t.cz, t.radius, t.stiffness)
    diag[:, 0, 0] += shift
    diag[:, 1, 1] += shift
    diag[:, 2, 2] += shift
    ii = np.arange(n)
    dr = (3 * ii[:, None, None] + np.arange(3)[None, :, None]).repeat(3, axis=2)
    dc = (3 * ii[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1)
    rows = np.concatenate([rows[:at], dr.ravel()])
    cols = np.concatenate([cols[:at], dc.ravel()])
    vals = np.concatenate([vals[:at], diag.ravel()])
    H = sp.coo_matrix((vals, (rows, cols)), shape=(3 * n, 3 * n)).tocsr()
    H.sum_duplicates()
    return H


def rigid_modes(pos: np.ndarray) -> np.ndarray:
    """Near-null space for smoothed aggregation, (3N, 4): translations in x, y, z and the
    in-plane rotation about the z axis (the in-plane rigid modes of the sheet's stretching
    energy, plus the z translation that only the weak gravity restrains)."""
    n = len(pos)
    B = np.zeros((3 * n, 4))
    B[0::3, 0] = 1.0
    B[1::3, 1] = 1.0
    B[2::3, 2] = 1.0
    x = pos[:, 0] - pos[:, 0].mean()
    y = pos[:, 1] - pos[:, 1].mean()
    B[0::3, 3] = -y
    B[1::3, 3] = x
    return B
