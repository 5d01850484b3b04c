"""Bond stretch of the sheet: ``U = (sqrt(3)/4) Y sum_ij (r_ij - a)^2``.

Acts on every bond whose two ends are sheet particles (the perimeter included). Per bond this is
a harmonic spring ``k/2 (r - r0)^2`` with ``k = (sqrt(3)/2) Y`` and ``r0 = a = 1``; the
triangular lattice of such springs has 2D Young's modulus ``2k/sqrt(3) = Y`` and Poisson ratio
1/3 (Seung & Nelson 1988).
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from ._hessian import bond_hessian_blocks, bond_hessian_sparse
from ._kernels import SQRT3, chunk_bounds, pair_of, scatter_pair
from .base import LammpsPart, Term, replaceable, virial_args
from .liquid_springs import liquid_bond

#: The bath's spring constant ``gamma/sqrt(3)`` (reduced): the least transverse stiffness of a
#: sheet bond in the Hessian estimate (the bath's tension stretches the sheet to about that,
#: and a preconditioner built on the unstressed start would leave the out-of-plane direction
#: far too light)
TRANSVERSE_FLOOR = 1.0 / SQRT3


@nb.njit(inline="always", cache=True)
def stretch_bond(r2, inv_r, k, r0):
    """One bond ``k/2 (r - r0)^2`` from ``r^2`` and ``1/r``: (``c``, energy) with the force on
    the bond's first end ``c d`` (``d`` = second end minus first, ``c = k (r - r0) / r``).
    Shared by :func:`bond_kernel` and the fused stencil."""
    dr = r2 * inv_r - r0
    return k - k * r0 * inv_r, 0.5 * k * dr * dr


@nb.njit(parallel=True, cache=True, fastmath=False)
def bond_kernel(pos, box, bonds, k, r0, zero_rest, fbuf, ebuf, vbuf, want_virial):
    """Harmonic bonds ``k/2 (r - r0)^2`` (:func:`stretch_bond`) or, with ``zero_rest``, the
    liquid's zero-rest-length springs ``k/2 r^2``
    (:func:`~mdfilm.forces.liquid_springs.liquid_bond`: no square root); energy per chunk
    into ``ebuf``, forces into ``fbuf``. The scatter kernel of both bond terms."""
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
                s, en = liquid_bond(r2, k)
            else:
                s, en = stretch_bond(r2, 1.0 / np.sqrt(r2), k, r0)
            e += en
            scatter_pair(fbuf, vbuf, c, i, j, dx, dy, dz, -s * dx, -s * dy, -s * dz, want_virial)
        ebuf[c] = e


class Stretch(Term):
    """Sheet bond stretch.

    Parameters
    ----------
    bonds : (nb, 2) int64
        Sheet bonds.
    youngs_2d : float
        Stretching modulus ``Y = E t`` in units of ``gamma`` (i.e. ``Y / gamma``).
    rest_length : float
        ``r0`` in units of ``a`` (1 for the lattice spacing).
    """

    name = "stretch"
    internal = True

    def __init__(self, bonds: np.ndarray, youngs_2d: float, rest_length: float = 1.0):
        self.bonds = np.ascontiguousarray(bonds, dtype=np.int64)
        self.youngs_2d = float(youngs_2d)
        self.k = self.spring_constant(self.youngs_2d)
        self.rest_length = float(rest_length)

    @classmethod
    def decide(cls, scene):
        return replaceable(scene.has_sheet, "film.model", scene.config.film.model, "lattice",
                           "the sheet bonds", "the film's in-plane elasticity",
                           "no sheet particle")

    @classmethod
    def build(cls, scene):
        return cls(scene.lattice.sheet_bonds, scene.youngs_2d)

    @staticmethod
    def spring_constant(youngs_2d: float) -> float:
        """``k = (sqrt(3)/2) Y`` of one bond (reduced)."""
        return SQRT3 / 2.0 * youngs_2d

    @staticmethod
    def bound(k: float) -> float:
        # six springs per particle: omega_max^2 <= 6 k / m (DESIGN; the exact lattice maximum
        # is 4.5 k/m at the zone corner, so this carries a 1.33 margin)
        return 6.0 * k

    @classmethod
    def omega2_of(cls, params):
        if params.config.film.model != "lattice":
            return 0.0
        return cls.bound(cls.spring_constant(params.youngs_2d))

    @classmethod
    def lammps(cls, scene):
        # LAMMPS bond harmonic: E = K (r - r0)^2, so K = k/2
        return LammpsPart("bond_style harmonic (type 1)",
                          {"K": 0.5 * cls.spring_constant(scene.youngs_2d), "r0": 1.0},
                          "c_estretch")

    def compute(self, pos, box, fbuf, ebuf, vbuf=None):
        if len(self.bonds) == 0:
            return 0.0
        v, want = virial_args(vbuf)
        bond_kernel(pos, box, self.bonds, self.k, self.rest_length, False, fbuf, ebuf, v,
                    want)
        return float(ebuf.sum())

    def omega2_bound(self):
        return self.bound(self.k) if len(self.bonds) else 0.0

    def hessian_blocks(self, pos, box, H):
        bond_hessian_blocks(H, pos, box, self.bonds, self.k, self.rest_length, TRANSVERSE_FLOOR)

    def hessian_sparse(self, pos, box):
        # exact for tensile bonds; a compressed bond's transverse stiffness clipped at zero
        return bond_hessian_sparse(pos, box, self.bonds, self.k, self.rest_length)

    def params(self):
        return {"youngs_2d": self.youngs_2d, "k": self.k, "rest_length": self.rest_length,
                "n_bonds": len(self.bonds)}
