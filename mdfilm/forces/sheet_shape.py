"""A shape regulariser for the tension-field sheet's triangles (``[film] shape_regularization``).

The relaxed sheet (:mod:`.tension_field`) has no stiffness in compression, so any in-plane
motion that only shortens a triangle's edges costs nothing: along the hoop of a retracting
edge its nodes slide freely, and a triangle can collapse. Measured on the R/l_c = 8 graded
film (tension field + area, 0.65 l_curv): two edge triangles at A/A_0 = 3.6e-6 and < 1e-2,
whose dihedral bending then has a length scale of the collapsed height: a curvature of
~1e10 gamma/a^2 along the Newton step, a trust radius of 1e-10 a, and no convergence.

This term holds the mesh with the area liquid's scale-free shape energy
(:mod:`.area_liquid`, "Mesh regularisation") on the sheet's own triangles,

    ``U = kappa gamma A_0 (D / A - 1)``,   ``D = (1/4) sum cot_0 |e|^2``,

zero for any similarity (rotation, dilation) of the reference triangle, growing as ``1/A``
as a triangle degenerates. It carries no stress under isotropic stretching, so the taut
axisymmetric sheet's tension is unchanged; it resists only the mesh's shear (~kappa gamma,
against the sheet's ``Y ~ 10^3 gamma``). Off by default (``kappa = 0``: the term is absent);
its effect on the force is measured in docs/MESH.md ("Collapsed slack triangles").

Positions in ``a``, energies in ``gamma a^2`` (reduced units, :mod:`mdfilm.units`).
"""
from __future__ import annotations

import numpy as np

from .area_liquid import AreaLiquid, reference_shape
from .base import Decision, LammpsRefusal, ModelSwitch


class SheetShape(AreaLiquid):
    """The shape regulariser on the sheet's triangles: :class:`AreaLiquid` with no area
    (``w = 0``) and no edge share, its regulariser only.

    Parameters
    ----------
    triangles : (nt, 3) int64
        The sheet's triangles (all three vertices sheet).
    regularization : float
        ``kappa`` (dimensionless, in units of ``gamma A_0``).
    shape, area0 : (3, nt), (nt,) float64, optional
        The reference triangles' edge weights ``q = 4 A_0 cot_0`` and areas (``a^2``); the
        equilateral lattice's when omitted.
    """

    name = "sheet_shape"
    label = "shape"
    model_switch = ModelSwitch("film.model", "tension_field", ": the sheet bonds hold the mesh")

    def __init__(self, triangles, regularization: float, shape=None, area0=None):
        nt = len(triangles)
        super().__init__(triangles, np.zeros(nt), np.zeros(nt), regularization, 1.0, shape,
                         area0)

    @classmethod
    def from_mesh(cls, mesh, regularization: float):
        """The term on the sheet's triangles of ``mesh`` (the lattice or any
        :class:`~mdfilm.mesh.Mesh`)."""
        sheet = np.asarray(mesh.is_sheet, bool)
        tris = np.asarray(mesh.triangles, np.int64)
        tris = tris[sheet[tris].all(axis=1)]
        if getattr(mesh, "uniform", True):
            return cls(tris, regularization)
        area0, _, shape = reference_shape(mesh, tris)
        return cls(tris, regularization, shape, area0)

    @classmethod
    def from_lattice(cls, lattice, regularization: float, *args, **kwargs):
        """:meth:`from_mesh` (the area liquid's constructor would build the liquid's
        triangles)."""
        return cls.from_mesh(lattice, regularization)

    @classmethod
    def enabled(cls, config):
        d = super().enabled(config)  # the model switch
        if d is not None:
            return d
        k = config.film.shape_regularization
        return None if k > 0 else Decision(False, "film.shape_regularization = 0")

    @classmethod
    def decide(cls, scene):
        d = cls.enabled(scene.config)
        if d is not None:
            return d
        k = scene.config.film.shape_regularization
        return Decision(True, f"film.shape_regularization = {k:g}: the slack sheet's "
                              "triangles held by a scale-free shape energy")

    @classmethod
    def build(cls, scene):
        return cls.from_mesh(scene.mesh, scene.config.film.shape_regularization)

    @classmethod
    def omega2_of(cls, params):
        k = params.config.film.shape_regularization
        return cls.bound(0.0, k) if k > 0 else 0.0

    @classmethod
    def lammps(cls, scene=None):
        raise LammpsRefusal("stock LAMMPS has no triangle shape energy "
                            "(film.shape_regularization > 0)",
                            key="film.shape_regularization",
                            value=scene.config.film.shape_regularization if scene else None,
                            expected="0 for a LAMMPS export")

    def params(self):
        return {"regularization": self.regularization, "n_triangles": len(self.triangles)}
