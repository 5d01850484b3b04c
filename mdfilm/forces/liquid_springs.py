"""Liquid surface as zero-rest-length springs: ``U = (1/(2 sqrt(3))) gamma sum_ij r_ij^2``.

Acts on every bond with at least one liquid end. Per bond ``k/2 r^2`` with ``k = gamma/sqrt(3)``:
for an equilateral lattice of spacing ``a`` this gives an isotropic tension ``gamma`` (Giomi &
Mahadevan 2012). Zero rest length needs no square root, and is regular at ``r = 0``.

On any other triangulation each bond carries the cotangent weight of the Dirichlet energy
``(gamma/2) int |grad X|^2`` (its continuum limit): ``k_b = gamma (cot alpha_b + cot beta_b)/2``
(:attr:`mdfilm.mesh.Mesh.bond_cot`), ``alpha_b``, ``beta_b`` the reference angles opposite
the bond. On equilateral triangles that is ``gamma/sqrt 3``, the paper's ``k`` exactly; on a
Delaunay mesh every ``k_b >= 0``.
"""
from __future__ import annotations

import numpy as np

from ._bonds import BondTerm, bond_lammps, liquid_bond  # noqa: F401  (the stencil's)
from ._hessian import bond_hessian_blocks, bond_hessian_sparse
from ._kernels import SQRT3
from .base import ModelSwitch, StencilSlot, present_and_enabled


class LiquidSprings(BondTerm):
    """Zero-rest-length springs of the liquid surface.

    Parameters
    ----------
    bonds : (nb, 2) int64
        Bonds with at least one liquid particle.
    surface_tension : float
        ``gamma`` in reduced units (1 by construction of the units; kept explicit).
    weight : (nb,) float64, optional
        Each bond's stiffness relative to ``k = gamma/sqrt 3``: ``sqrt 3 bond_cot`` (1 on the
        lattice, the default).
    """

    name = "liquid_springs"
    #: fused by the lattice stencil's 'zero_spring' pass
    stencil = StencilSlot("zero_spring", params=("k",), topology="bonds")
    label = "liquid"
    internal = True
    zero_rest = True
    model_switch = ModelSwitch("liquid.model", "springs", " replaces the springs")

    def __init__(self, bonds: np.ndarray, surface_tension: float = 1.0, weight=None):
        self.bonds = np.ascontiguousarray(bonds, dtype=np.int64)
        self.surface_tension = float(surface_tension)
        self.k = self.surface_tension / SQRT3
        w = np.ones(len(self.bonds)) if weight is None else np.asarray(weight, float)
        self.weight = np.array(np.broadcast_to(w, (len(self.bonds),)), dtype=np.float64)
        self.uniform = bool(len(w) == 0 or np.all(self.weight == 1.0))
        #: Gershgorin's largest sum of relative weights at a particle (6 on the lattice)
        self._row = _max_row_sum(self.bonds, self.weight)

    @classmethod
    def decide(cls, scene):
        return present_and_enabled(cls, scene, scene.has_liquid, "the bath's surface tension",
                                   "no liquid particle")

    @classmethod
    def build(cls, scene):
        mesh = scene.mesh
        liquid = ~mesh.bond_is_sheet
        if mesh.uniform:
            return cls(mesh.bonds[liquid], 1.0)
        return cls(mesh.bonds[liquid], 1.0, SQRT3 * mesh.bond_cot[liquid])

    @classmethod
    def omega2_of(cls, params):
        return cls.bound(1.0 / SQRT3)

    @classmethod
    def lammps(cls, scene):
        # bond type 2: the liquid's bonds
        return bond_lammps(2, 0.5 / SQRT3, 0.0, "(ebond-c_estretch)",
                           "liquid springs (type 2)")

    def kernel_arrays(self):
        return self.weight, self.weight  # zero rest length: the kernel reads no r0

    def omega2_bound(self):
        # the lattice's "six springs per particle" bound, generalised to the largest sum of
        # the bonds' relative weights at one particle (6 on the lattice: the same number)
        if not len(self.bonds):
            return 0.0
        return self.bound(self.k) if self.uniform else self.k * self._row

    def hessian_blocks(self, pos, box, H):
        # zero rest length: k_b I per spring
        bond_hessian_blocks(H, pos, box, self.bonds, self.k * self.weight, 0.0, 0.0)

    def hessian_sparse(self, pos, box):
        return bond_hessian_sparse(pos, box, self.bonds, self.k * self.weight, 0.0)  # exact

    def params(self):
        return {"surface_tension": self.surface_tension, "k": self.k, "n_bonds": len(self.bonds)}

    @property
    def bath_stiffness(self):
        return self.k


def _max_row_sum(bonds: np.ndarray, weight: np.ndarray) -> float:
    """Largest sum of ``weight`` over the bonds at one particle."""
    if len(bonds) == 0:
        return 0.0
    n = int(bonds.max()) + 1
    return float(np.bincount(bonds.ravel(), weights=np.repeat(weight, 2), minlength=n).max())
