"""Helpers shared by the terms' Hessians: :meth:`~mdfilm.forces.base.Term.hessian_sparse`
(COO triplets, the Newton solver's preconditioner) and :meth:`Term.hessian_blocks` (3x3
diagonal blocks, the block-Jacobi preconditioner) of central pairs and of per-particle blocks.

A central pair ``(i, j)`` along the unit vector ``e`` (from ``i`` to ``j``) with normal
stiffness ``kn`` and transverse stiffness ``kt`` has the 3x3 block
``B = kn e e^T + kt (I - e e^T)`` (``gamma``): ``+B`` on ``ii`` and ``jj``, ``-B`` on ``ij``
and ``ji``. Triplets use the dof index ``3 i + c``.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from ._kernels import add_bond_block, pair_of


@nb.njit(cache=True)
def pair_directions(pos, box, pairs):
    """(``E`` (n, 3), ``r`` (n,)): unit vector from the first particle of each pair to the
    second (minimum image in x and y; zero for coincident particles) and the distance
    (``a``). ``pos`` (N, 3), ``box`` (2,), ``pairs`` (n, 2) int64."""
    n = pairs.shape[0]
    E = np.zeros((n, 3))
    r = np.empty(n)
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    for b in range(n):
        _, _, dx, dy, dz, r2 = pair_of(pos, pairs, b, Lx, Ly, iLx, iLy)
        rb = np.sqrt(r2)
        r[b] = rb
        if rb > 0.0:
            E[b, 0] = dx / rb
            E[b, 1] = dy / rb
            E[b, 2] = dz / rb
    return E, r


@nb.njit(cache=True)
def central_triplets(pairs, E, kn, kt):
    """(rows, cols, vals) of central pairs, 36 a pair (see the module docstring): ``pairs``
    (n, 2) int64, ``E`` (n, 3) unit vectors, ``kn``/``kt`` (n,) stiffnesses (``gamma``)."""
    n = pairs.shape[0]
    rows = np.empty(36 * n, np.int64)
    cols = np.empty(36 * n, np.int64)
    vals = np.empty(36 * n)
    at = 0
    for b in range(n):
        i = pairs[b, 0]
        j = pairs[b, 1]
        for a in range(3):
            for c in range(3):
                v = (kn[b] - kt[b]) * E[b, a] * E[b, c] + (kt[b] if a == c else 0.0)
                for s, (p, q) in enumerate(((i, i), (j, j), (i, j), (j, i))):
                    rows[at + s] = 3 * p + a
                    cols[at + s] = 3 * q + c
                    vals[at + s] = v if s < 2 else -v
                at += 4
    return rows, cols, vals


@nb.njit(cache=True)
def central_diagonal(H, pairs, E, kn, kt):
    """Add each central pair's block ``B`` (see the module docstring) to ``H[i]`` and
    ``H[j]`` (``H`` (N, 3, 3), ``gamma``): its diagonal blocks."""
    for b in range(pairs.shape[0]):
        for p in (pairs[b, 0], pairs[b, 1]):
            add_bond_block(H, p, kn[b], kt[b], E[b, 0], E[b, 1], E[b, 2])


def bond_stiffness(r: np.ndarray, k, r0, kt_floor: float) -> np.ndarray:
    """Transverse stiffness (n,) of harmonic bonds ``k/2 (r - r0)^2`` at lengths ``r`` (n,):
    the tension ``k (1 - r0/r)``, at least ``kt_floor``; ``k`` for a zero rest length (or a
    zero length, whose direction is undefined). ``k``, ``r0``: scalars or (n,) per bond."""
    k = np.broadcast_to(np.asarray(k, float), r.shape)
    r0 = np.broadcast_to(np.asarray(r0, float), r.shape)
    kt = k.copy()
    m = (r > 0.0) & (r0 > 0.0)
    kt[m] = np.maximum(k[m] * (1.0 - r0[m] / r[m]), kt_floor)
    return kt


def bond_hessian_blocks(H, pos, box, bonds, k, r0, kt_floor: float) -> None:
    """Diagonal Hessian blocks of harmonic bonds ``k/2 (r - r0)^2`` into ``H`` (N, 3, 3):
    ``k`` along the bond, :func:`bond_stiffness` across it (``bonds`` (n, 2) int64; ``k``,
    ``r0`` scalars or per bond)."""
    E, r = pair_directions(pos, box, bonds)
    central_diagonal(H, bonds, E, np.array(np.broadcast_to(k, r.shape), dtype=np.float64),
                     bond_stiffness(r, k, r0, kt_floor))


def bond_hessian_sparse(pos, box, bonds, k, r0):
    """Triplets of harmonic bonds ``k/2 (r - r0)^2``: the exact bond Hessian
    ``k e e^T + k (1 - r0/r) (I - e e^T)``, its transverse part clipped at zero (a compressed
    bond's negative transverse stiffness); ``k I`` for a zero rest length (``k``, ``r0``
    scalars or per bond)."""
    E, r = pair_directions(pos, box, bonds)
    return central_triplets(bonds, E, np.array(np.broadcast_to(k, r.shape), dtype=np.float64),
                            bond_stiffness(r, k, r0, 0.0))


def block_triplets(idx: np.ndarray, blocks: np.ndarray):
    """(rows, cols, vals) of the 3x3 blocks ``blocks`` (m, 3, 3) on the diagonal of the
    particles ``idx`` (m,) int64."""
    a = np.arange(3)
    rows = (3 * idx[:, None, None] + a[None, :, None]).repeat(3, axis=2)
    cols = (3 * idx[:, None, None] + a[None, None, :]).repeat(3, axis=1)
    return (rows.ravel().astype(np.int64), cols.ravel().astype(np.int64),
            np.ascontiguousarray(blocks, dtype=np.float64).ravel())


EMPTY = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
