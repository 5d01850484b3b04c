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

from ._kernels import SQRT3, add_virial, bond_hessian, chunk_bounds, min_image
from .base import Decision, LammpsPart, Term, virial_args

#: The bath's spring constant ``gamma/sqrt(3)`` (reduced): the least transverse stiffness of a
#: sheet bond in the Hessian estimate (the bath's tension stretches the sheet to about that,
#: and a preconditioner built on the unstressed start would leave the out-of-plane direction
#: far too light)
TRANSVERSE_FLOOR = 1.0 / SQRT3


@nb.njit(parallel=True, cache=True, fastmath=False)
def stretch_kernel(pos, box, bonds, k, r0, fbuf, ebuf, vbuf, want_virial):
    """Harmonic bonds ``k/2 (r - r0)^2``; energy per chunk into ``ebuf``, forces into ``fbuf``."""
    nchunk = fbuf.shape[0]
    nbond = bonds.shape[0]
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, nbond)
        e = 0.0
        for b in range(lo, hi):
            i = bonds[b, 0]
            j = bonds[b, 1]
            dx = min_image(pos[j, 0] - pos[i, 0], Lx, iLx)
            dy = min_image(pos[j, 1] - pos[i, 1], Ly, iLy)
            dz = pos[j, 2] - pos[i, 2]
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            dr = r - r0
            e += 0.5 * k * dr * dr
            # force on j along -d/r * k dr; on i the opposite
            s = -k * dr / r
            fx, fy, fz = s * dx, s * dy, s * dz
            fbuf[c, j, 0] += fx
            fbuf[c, j, 1] += fy
            fbuf[c, j, 2] += fz
            fbuf[c, i, 0] -= fx
            fbuf[c, i, 1] -= fy
            fbuf[c, i, 2] -= fz
            if want_virial:
                add_virial(vbuf, c, i, 0.5, dx, dy, dz, fx, fy, fz)
                add_virial(vbuf, c, j, 0.5, dx, dy, dz, fx, fy, fz)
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
        on = scene.has_sheet
        return Decision(on, "the film's in-plane elasticity" if on else "no sheet particle")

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
        stretch_kernel(pos, box, self.bonds, self.k, self.rest_length, fbuf, ebuf, v, want)
        return float(ebuf.sum())

    def omega2_bound(self):
        return self.bound(self.k) if len(self.bonds) else 0.0

    def hessian_blocks(self, pos, box, H):
        bond_hessian(H, pos, box, self.bonds, self.k, self.rest_length, TRANSVERSE_FLOOR)

    def params(self):
        return {"youngs_2d": self.youngs_2d, "k": self.k, "rest_length": self.rest_length,
                "n_bonds": len(self.bonds)}
