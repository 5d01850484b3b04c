"""Reduced units used inside the engine.

Every physical input and output of mdfilm is SI. Inside, lengths are measured in the lattice
spacing ``a`` and energies in ``gamma * a**2`` (gamma the liquid's surface tension), so that the
numbers the kernels see are of order one:

=============  ==================  ============================================
quantity       reduced unit         SI value of one reduced unit
=============  ==================  ============================================
length         ``a``                ``a`` [m]
energy         ``gamma a^2``        ``gamma * a**2`` [J]
force          ``gamma a``          ``gamma * a`` [N]
tension        ``gamma``            ``gamma`` [N/m]  (Y and stresses)
bending        ``gamma a^2``        ``gamma * a**2`` [J]  (B)
weight/area    ``gamma / a^2``      ``gamma / a**2`` [N/m^3]  (rho g)
=============  ==================  ============================================

Masses (1 per particle), time and temperature have no physical meaning in this model — only
quasi-static equilibria are physical — so they are numerical controls given and logged in
reduced units: mass 1, time unit ``tau = sqrt(m a^2 / (gamma a^2)) = 1``, and ``kT`` in
``gamma a^2``. The "time" column of ``force.csv`` is that reduced time (or the relaxation count
in quasi-static mode) and is labelled so.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: sqrt(3), the triangular lattice's geometry (rows sqrt(3)/2 a apart, triangles sqrt(3)/4 a^2):
#: the one definition every module imports
SQRT3 = math.sqrt(3.0)


def film_moduli(youngs_modulus: float, thickness: float, poisson_ratio: float
                ) -> tuple[float, float]:
    """(Y, B) of a film of Young's modulus E, thickness t and Poisson ratio nu: the stretching
    modulus ``Y = E t`` and the bending modulus ``B = E t^3 / (12 (1 - nu^2))`` (SI in, SI
    out). The one definition; :func:`film_from_moduli` is its inverse."""
    E, t, nu = youngs_modulus, thickness, poisson_ratio
    return E * t, E * t**3 / (12.0 * (1.0 - nu**2))


def film_from_moduli(stretching_modulus: float, bending_modulus: float, poisson_ratio: float
                     ) -> tuple[float, float]:
    """(E, t) of the film with stretching modulus Y and bending modulus B: the inverse of
    :func:`film_moduli`, ``t = sqrt(12 (1 - nu^2) B / Y)``, ``E = Y / t``."""
    t = math.sqrt(12.0 * (1.0 - poisson_ratio**2) * bending_modulus / stretching_modulus)
    return stretching_modulus / t, t


@dataclass(frozen=True)
class ReducedUnits:
    """Conversion between SI and the engine's reduced units.

    Parameters
    ----------
    spacing : float
        Lattice spacing ``a`` in m.
    surface_tension : float
        Liquid surface tension ``gamma`` in N/m.
    """

    spacing: float
    surface_tension: float

    @property
    def length(self) -> float:
        """One reduced length in m."""
        return self.spacing

    @property
    def energy(self) -> float:
        """One reduced energy in J."""
        return self.surface_tension * self.spacing**2

    @property
    def force(self) -> float:
        """One reduced force in N."""
        return self.surface_tension * self.spacing

    @property
    def tension(self) -> float:
        """One reduced tension (force per length) in N/m."""
        return self.surface_tension

    @property
    def volume(self) -> float:
        """One reduced volume in m^3."""
        return self.spacing**3

    @property
    def weight_density(self) -> float:
        """One reduced rho*g (force per volume) in N/m^3."""
        return self.surface_tension / self.spacing**2
