"""Bond stretch of the sheet: ``U = (sqrt(3)/4) Y sum_ij (r_ij - a)^2``.

Acts on every bond whose two ends are sheet particles (the perimeter included). Per bond this is
a harmonic spring ``k/2 (r - r0)^2`` with ``k = (sqrt(3)/2) Y`` and ``r0 = a = 1``; the
triangular lattice of such springs has 2D Young's modulus ``2k/sqrt(3) = Y`` and Poisson ratio
1/3 (Seung & Nelson 1988).
"""
from __future__ import annotations

import numpy as np

from ._bonds import BondTerm, bond_lammps, stretch_bond  # noqa: F401  (the stencil's)
from ._hessian import bond_hessian_blocks, bond_hessian_sparse
from ._kernels import SQRT3
from .base import Decision, ModelSwitch, StencilSlot, present_and_enabled

#: The bath's spring constant ``gamma/sqrt(3)`` (reduced): the least transverse stiffness of a
#: sheet bond in the Hessian estimate (the bath's tension stretches the sheet to about that,
#: and a preconditioner built on the unstressed start would leave the out-of-plane direction
#: far too light)
TRANSVERSE_FLOOR = 1.0 / SQRT3


class Stretch(BondTerm):
    """Sheet bond stretch.

    Parameters
    ----------
    bonds : (nb, 2) int64
        Sheet bonds.
    youngs_2d : float
        Stretching modulus ``Y = E t`` in units of ``gamma`` (i.e. ``Y / gamma``).
    rest_length : float or (nb,) float64
        ``r0`` in units of ``a``: 1 (the lattice spacing), or each bond's reference length
        (:attr:`mdfilm.mesh.Mesh.rest_length`). The Seung–Nelson constant ``k`` is the
        equilateral lattice's: the bond network is isotropic only on equilateral triangles,
        so a scene runs this term only on a uniform sheet (:meth:`decide`).
    """

    name = "stretch"
    #: fused by the lattice stencil's 'spring' pass
    stencil = StencilSlot("spring", params=("k", "rest_length"), topology="bonds")
    internal = True
    model_switch = ModelSwitch("film.model", "lattice", " replaces the sheet bonds")

    def __init__(self, bonds: np.ndarray, youngs_2d: float, rest_length=1.0):
        self.bonds = np.ascontiguousarray(bonds, dtype=np.int64)
        self.youngs_2d = float(youngs_2d)
        self.k = self.spring_constant(self.youngs_2d)
        r0 = np.broadcast_to(np.asarray(rest_length, float), (len(self.bonds),))
        #: (nb,) rest lengths; ``rest_length`` the common one when all are equal
        self.rest_lengths = np.array(r0, dtype=np.float64)
        self.uniform = bool(len(r0) == 0 or np.all(r0 == r0[0]))
        self.rest_length = float(r0[0]) if len(r0) else 1.0
        self._ones = np.ones(len(self.bonds))

    @classmethod
    def decide(cls, scene):
        d = present_and_enabled(cls, scene, scene.has_sheet, "the film's in-plane elasticity",
                                "no sheet particle")
        if d.on and not _sheet_uniform(scene.mesh):
            # config validation refuses this scene before it gets here (one line, exit 2)
            return Decision(False, "a Seung-Nelson bond sheet needs equilateral triangles")
        return d

    @classmethod
    def build(cls, scene):
        mesh = scene.mesh
        return cls(mesh.sheet_bonds, scene.youngs_2d, mesh.rest_length[mesh.bond_is_sheet])

    @staticmethod
    def spring_constant(youngs_2d: float) -> float:
        """``k = (sqrt(3)/2) Y`` of one bond (reduced)."""
        return SQRT3 / 2.0 * youngs_2d

    @classmethod
    def omega2_of(cls, params):
        return cls.bound(cls.spring_constant(params.youngs_2d))

    @classmethod
    def lammps(cls, scene):
        # LAMMPS bond harmonic: E = K (r - r0)^2, so K = k/2; bond type 1: the sheet's bonds
        return bond_lammps(1, 0.5 * cls.spring_constant(scene.youngs_2d), 1.0, "c_estretch",
                           "stretch (type 1)")

    def kernel_arrays(self):
        return self._ones, self.rest_lengths

    def omega2_bound(self):
        return self.bound(self.k) if len(self.bonds) else 0.0

    def hessian_blocks(self, pos, box, H):
        bond_hessian_blocks(H, pos, box, self.bonds, self.k, self.rest_lengths,
                            TRANSVERSE_FLOOR)

    def hessian_sparse(self, pos, box):
        # exact for tensile bonds; a compressed bond's transverse stiffness clipped at zero
        return bond_hessian_sparse(pos, box, self.bonds, self.k, self.rest_lengths)

    def params(self):
        return {"youngs_2d": self.youngs_2d, "k": self.k, "rest_length": self.rest_length,
                "n_bonds": len(self.bonds)}


def _sheet_uniform(mesh, tol: float = 1e-9) -> bool:
    """Whether every sheet bond of ``mesh`` has the same rest length and every sheet triangle
    is equilateral (within ``tol`` relative): where the Seung–Nelson constants hold."""
    if getattr(mesh, "uniform", False):
        return True
    r0 = mesh.rest_length[mesh.bond_is_sheet]
    if len(r0) == 0:
        return True
    cot = mesh.triangle_cot[mesh.triangle_is_sheet]
    return bool(np.ptp(r0) <= tol * r0.max()
                and (len(cot) == 0 or np.abs(cot - 1.0 / SQRT3).max() <= tol))
