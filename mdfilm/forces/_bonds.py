"""The pair formulas, the scatter kernel and the term plumbing shared by the two bond terms.

:func:`stretch_bond` (the sheet's harmonic bond, :mod:`mdfilm.forces.stretch`) and
:func:`liquid_bond` (the liquid's zero-rest-length spring, :mod:`mdfilm.forces.liquid_springs`)
are each one inline formula, used both by :func:`bond_kernel` and by the fused stencil
(:mod:`mdfilm.forces.stencil.kernels`). They live here, not in either term's module, so that
neither term imports the other. :class:`BondTerm` is the two terms' common
:meth:`~mdfilm.forces.base.Term.compute` on :func:`bond_kernel`, :func:`bond_lammps` their
common LAMMPS translation (``bond_style harmonic``, one bond type each).
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

#: The LAMMPS bond section's comment formula and style, shared by the two bond terms
#: (``bond_style harmonic``, :attr:`~mdfilm.forces.base.LammpsPart.head`)
BOND_HEAD = ("E = K (r - r0)^2, K = k/2", "bond_style      harmonic")

from ._kernels import chunk_bounds, pair_of, scatter_pair
from .base import LammpsPart, Term, lammps_number, virial_args


@nb.njit(inline="always", cache=True)
def stretch_bond(r2, inv_r, k, r0):
    """One bond ``k/2 (r - r0)^2`` from ``r^2`` and ``1/r``: (``c``, energy) with the force on
    the bond's first end ``c d`` (``d`` = second end minus first, ``c = k (r - r0) / r``)."""
    dr = r2 * inv_r - r0
    return k - k * r0 * inv_r, 0.5 * k * dr * dr


@nb.njit(inline="always", cache=True)
def liquid_bond(r2, k):
    """One zero-rest-length spring ``k/2 r^2``: (``c``, energy) with the force on the bond's
    first end ``c d`` (``c = k``, whatever the length). The fused stencil's all-liquid kernel
    uses it factored: ``f_p = k sum_s d_s``, ``U = (k/2) sum r^2``."""
    return k, 0.5 * k * r2


@nb.njit(parallel=True, cache=True, fastmath=False)
def bond_kernel(pos, box, bonds, k, w, r0, zero_rest, fbuf, ebuf, vbuf, want_virial):
    """Harmonic bonds ``k_b/2 (r - r0_b)^2`` (:func:`stretch_bond`) or, with ``zero_rest``,
    zero-rest-length springs ``k_b/2 r^2`` (:func:`liquid_bond`: no square root; ``r0``
    unused), ``k_b = k w_b``. ``bonds`` (nb, 2) int64; ``k`` float (reduced units); ``w``
    (nb,) the bonds' relative stiffness (1 on the uniform lattice, so ``k_b = k`` exactly);
    ``r0`` (nb,) rest lengths (``a``). Energy per chunk into ``ebuf``, forces into ``fbuf``."""
    nchunk = fbuf.shape[0]
    nbond = bonds.shape[0]
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, nbond)
        e = 0.0
        for b in range(lo, hi):
            i, j, dx, dy, dz, r2 = pair_of(pos, bonds, b, Lx, Ly, iLx, iLy)
            if zero_rest:
                s, en = liquid_bond(r2, k * w[b])
            else:
                s, en = stretch_bond(r2, 1.0 / np.sqrt(r2), k * w[b], r0[b])
            e += en
            scatter_pair(fbuf, vbuf, c, i, j, dx, dy, dz, -s * dx, -s * dy, -s * dz, want_virial)
        ebuf[c] = e


class BondTerm(Term):
    """A term whose energy is :func:`bond_kernel` over its ``bonds`` with spring constant
    ``k``: harmonic bonds, or with :attr:`zero_rest` zero-rest-length springs. A subclass sets
    ``bonds``, ``k`` and :meth:`kernel_arrays`."""

    #: the kernel's ``zero_rest``: springs ``k_b/2 r^2`` (no rest length, no square root)
    zero_rest = False

    @staticmethod
    def bound(k: float) -> float:
        """omega^2 bound of a lattice of springs ``k``: six per particle, ``omega_max^2 <=
        6 k / m`` (DESIGN; the exact lattice maximum is 4.5 k/m at the zone corner, so this
        carries a 1.33 margin)."""
        return 6.0 * k

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(``w``, ``r0``) for :func:`bond_kernel`: (nb,) relative stiffnesses and rest
        lengths (``r0`` unused with :attr:`zero_rest`)."""
        raise NotImplementedError(f"{type(self).__name__}.kernel_arrays")

    def compute(self, pos, box, fbuf, ebuf, vbuf=None):
        if len(self.bonds) == 0:
            return 0.0
        v, want = virial_args(vbuf)
        w, r0 = self.kernel_arrays()
        bond_kernel(pos, box, self.bonds, self.k, w, r0, self.zero_rest, fbuf, ebuf, v, want)
        return float(ebuf.sum())


def bond_lammps(bond_type: int, K: float, r0: float, energy: str, label: str) -> LammpsPart:
    """A bond term in stock LAMMPS: ``bond_style harmonic`` (``E = K (r - r0)^2``) on the data
    file's bonds of ``bond_type``, coefficient ``K`` when the term acts, 0 when it is switched
    off; ``energy`` the thermo expression of its energy."""
    return LammpsPart(
        f"bond_style harmonic (type {bond_type})", {"K": K, "r0": r0}, energy, section="bond",
        label=label, head=BOND_HEAD,
        lines=lambda acting: [f"bond_coeff      {bond_type} "
                              f"{lammps_number(K if acting else 0.0)} {lammps_number(r0)}"])
