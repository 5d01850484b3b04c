"""Sparse, positive semi-definite approximation of the Hessian of the stiff terms: the
preconditioner of the Newton solver (:mod:`mdfilm.newton`).

Assembled from the terms themselves: each term's
:meth:`~mdfilm.forces.base.Term.hessian_sparse` gives COO triplets (reduced units, ``gamma``,
i.e. ``gamma a^2 / a^2``), exact where the term's true Hessian is positive semi-definite and
with its indefinite parts clipped (each term documents what it keeps): stretch (a compressed
bond's transverse stiffness clipped at zero), liquid springs and linear gravity (exact),
tilted gravity (the ``zz`` coupling ``rho g |A| / 9`` within each triangle), the indenter
(the normal stiffness ``2 K p``), contact (the normal ``U''`` clipped at zero) and bending
(the flat hinge's rank-one out-of-plane stiffness). A term without one raises
:class:`NotImplementedError` naming it: never silently skipped.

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

import numpy as np
import scipy.sparse as sp

from .forces._hessian import block_triplets


def stiff_hessian(system, pos=None, shift: float = 0.0) -> sp.csr_matrix:
    """The preconditioner matrix ``H_stiff + shift I`` (3N x 3N, CSR, symmetric PSD + shift)
    at ``pos`` (N, 3) (default ``system.pos``): the sum of the terms' ``hessian_sparse``.

    Raises ``NotImplementedError`` for a term without one (never silently skipped)."""
    pos = system.pos if pos is None else pos
    n = len(pos)
    parts = [t.hessian_sparse(pos, system.box) for t in system.terms]
    # the shift on the diagonal, within the full 3x3 block diagonal (zeros off the diagonal:
    # every particle's block is in the pattern, whatever the terms emit)
    blocks = np.zeros((n, 3, 3))
    blocks[:, [0, 1, 2], [0, 1, 2]] = shift
    parts.append(block_triplets(np.arange(n), blocks))
    rows, cols, vals = (np.concatenate([p[k] for p in parts]) for k in range(3))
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
