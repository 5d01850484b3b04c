"""Liquid surface as zero-rest-length springs: ``U = (1/(2 sqrt(3))) gamma sum_ij r_ij^2``.

Acts on every bond with at least one liquid end. Per bond ``k/2 r^2`` with ``k = gamma/sqrt(3)``:
for an equilateral lattice of spacing ``a`` this gives an isotropic tension ``gamma`` (Giomi &
Mahadevan 2012). Zero rest length needs no square root, and is regular at ``r = 0``.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from ._hessian import bond_hessian_blocks, bond_hessian_sparse
from ._kernels import SQRT3
from .base import LammpsPart, Term, replaceable, virial_args


@nb.njit(inline="always", cache=True)
def liquid_bond(r2, k):
    """One zero-rest-length spring ``k/2 r^2``: (``c``, energy) with the force on the bond's
    first end ``c d`` (``c = k``, whatever the length). The fused stencil's all-liquid kernel
    uses it factored: ``f_p = k sum_s d_s``, ``U = (k/2) sum r^2``; the scatter kernel is
    :func:`mdfilm.forces.stretch.bond_kernel` (``zero_rest``)."""
    return k, 0.5 * k * r2


class LiquidSprings(Term):
    """Zero-rest-length springs of the liquid surface.

    Parameters
    ----------
    bonds : (nb, 2) int64
        Bonds with at least one liquid particle.
    surface_tension : float
        ``gamma`` in reduced units (1 by construction of the units; kept explicit).
    """

    name = "liquid_springs"
    internal = True

    def __init__(self, bonds: np.ndarray, surface_tension: float = 1.0):
        self.bonds = np.ascontiguousarray(bonds, dtype=np.int64)
        self.surface_tension = float(surface_tension)
        self.k = self.surface_tension / SQRT3

    @classmethod
    def decide(cls, scene):
        return replaceable(scene.has_liquid, "liquid.model", scene.config.liquid.model,
                           "springs", "the springs", "the bath's surface tension",
                           "no liquid particle")

    @classmethod
    def build(cls, scene):
        return cls(scene.lattice.liquid_bonds, 1.0)

    @staticmethod
    def bound(k: float) -> float:
        return 6.0 * k  # six springs per particle

    @classmethod
    def omega2_of(cls, params):
        if params.config.liquid.model != "springs":
            return 0.0
        return cls.bound(1.0 / SQRT3)

    @classmethod
    def lammps(cls, scene):
        return LammpsPart("bond_style harmonic (type 2)", {"K": 0.5 / SQRT3, "r0": 0.0},
                          "(ebond-c_estretch)")

    def compute(self, pos, box, fbuf, ebuf, vbuf=None):
        if len(self.bonds) == 0:
            return 0.0
        from .stretch import bond_kernel  # imported here: stretch imports liquid_bond

        v, want = virial_args(vbuf)
        bond_kernel(pos, box, self.bonds, self.k, 0.0, True, fbuf, ebuf, v, want)
        return float(ebuf.sum())

    def omega2_bound(self):
        return self.bound(self.k) if len(self.bonds) else 0.0

    def hessian_blocks(self, pos, box, H):
        bond_hessian_blocks(H, pos, box, self.bonds, self.k, 0.0, 0.0)  # zero rest length: k I

    def hessian_sparse(self, pos, box):
        return bond_hessian_sparse(pos, box, self.bonds, self.k, 0.0)  # exact: k I per spring

    def params(self):
        return {"surface_tension": self.surface_tension, "k": self.k, "n_bonds": len(self.bonds)}
