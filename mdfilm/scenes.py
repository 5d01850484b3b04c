"""Scenes by their dimensionless groups, and the model's own predictions the studies compare to.

The studies in ``scripts/`` (accuracy, validation, regime IV, solver scaling) describe a film by
the paper's groups rather than by SI values: ``R/l_c``, ``l_c/a``, ``gamma/Y`` and
``eps = B rho g / gamma^2``, with the bath ``margin_lc`` capillary lengths beyond the film.
:class:`Groups` turns them into the SI config (:meth:`Groups.config`) and exposes the lengths
the studies place their depths by (``l_c``, ``l_curv``, ``delta_*``, ``delta_***``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .analysis.model_limits import edge_pull_annulus
from .theory import PAPER_DELTA_3STAR_PREFACTOR, PAPER_DELTA_STAR_PREFACTORS
from .units import film_from_moduli

#: water at room temperature, the studies' default bath (SI)
WATER = {"surface_tension": 0.072, "density": 1000.0, "gravity": 9.81}
#: the config's default Poisson ratio (the lattice's own)
DEFAULT_POISSON = 1.0 / 3.0


@dataclass(frozen=True)
class Groups:
    """A film on a bath by its dimensionless groups.

    ``R_over_lc`` = R/l_c, ``lc_over_a`` = l_c/a, ``gamma_over_Y`` = gamma/Y, ``eps`` =
    B rho g/gamma^2, ``margin_lc``: the bath beyond the film in l_c (the domain's half width is
    R + margin l_c). ``gamma``, ``rho``, ``g``: the bath (SI). ``poisson_ratio``: None for the
    config's default (1/3, then not written into the config).
    """

    R_over_lc: float
    lc_over_a: float
    gamma_over_Y: float
    eps: float
    margin_lc: float = 3.0
    gamma: float = WATER["surface_tension"]
    rho: float = WATER["density"]
    g: float = WATER["gravity"]
    poisson_ratio: float | None = None

    # -- derived lengths and moduli (SI) ------------------------------------------------
    @property
    def capillary_length(self) -> float:
        """l_c = sqrt(gamma / (rho g)) [m]."""
        return math.sqrt(self.gamma / (self.rho * self.g))

    @property
    def radius(self) -> float:
        """R [m]."""
        return self.R_over_lc * self.capillary_length

    @property
    def spacing(self) -> float:
        """a [m]."""
        return self.capillary_length / self.lc_over_a

    @property
    def stretching_modulus(self) -> float:
        """Y [N/m]."""
        return self.gamma / self.gamma_over_Y

    @property
    def bending_modulus(self) -> float:
        """B [J]."""
        return self.eps * self.gamma ** 2 / (self.rho * self.g)

    @property
    def film(self) -> tuple[float, float]:
        """(E, t) of the film with these Y and B (:func:`mdfilm.units.film_from_moduli`)."""
        nu = DEFAULT_POISSON if self.poisson_ratio is None else self.poisson_ratio
        return film_from_moduli(self.stretching_modulus, self.bending_modulus, nu)

    @property
    def curvature_length(self) -> float:
        """l_curv = l_c^(2/3) R^(1/3) [m]."""
        return self.capillary_length ** (2 / 3) * self.radius ** (1 / 3)

    @property
    def delta_star_low(self) -> float:
        """The low end of the paper's delta_* band, 1.25 gamma / sqrt(Y rho g) [m]."""
        return (PAPER_DELTA_STAR_PREFACTORS[0] * self.gamma
                / math.sqrt(self.stretching_modulus * self.rho * self.g))

    @property
    def delta_3star(self) -> float:
        """delta_*** = 1.37 l_curv [m]."""
        return PAPER_DELTA_3STAR_PREFACTOR * self.curvature_length

    # -- the config ---------------------------------------------------------------------
    def config(self, *, indenter_radius: float, depth: float, min_depth=None,
               n_depths: int | None = None, **tables) -> dict:
        """The SI config dict of this scene: ``[film]``, ``[liquid]``, ``[domain]``,
        ``[indenter]`` from the groups and the probe (``indenter_radius``, maximum ``depth``,
        SI), ``[protocol]`` ``min_depth``/``n_depths`` when given; each further keyword is a
        table whose keys are merged in (``film={"model": "tension_field"}``)."""
        E, t = self.film
        film = {"radius": self.radius, "thickness": t, "youngs_modulus": E}
        if self.poisson_ratio is not None:
            film["poisson_ratio"] = self.poisson_ratio
        d = {"film": film,
             "liquid": {"surface_tension": self.gamma, "density": self.rho,
                        "gravity": self.g},
             "domain": {"half_width": self.radius + self.margin_lc * self.capillary_length,
                        "spacing": self.spacing},
             "indenter": {"radius": indenter_radius, "depth": depth}}
        protocol = {}
        if n_depths is not None:
            protocol["n_depths"] = n_depths
        if min_depth is not None:
            protocol["min_depth"] = min_depth
        if protocol:
            d["protocol"] = protocol
        for k, v in tables.items():
            d.setdefault(k, {}).update(v)
        return d


def dotted(d: dict) -> dict:
    """A nested config dict as ``{"table.key": value}``."""
    return {f"{t}.{k}": v for t, body in d.items() for k, v in body.items()}


def annulus_pull(retraction_over_R, R: float, L: float):
    """Edge pull over 2 pi R gamma of a zero-rest-length spring liquid filling R < r < L, its
    inner edge retracted by ``retraction_over_R`` R and its outer edge held
    (:func:`mdfilm.analysis.model_limits.edge_pull_annulus` over its zero-retraction value)."""
    return edge_pull_annulus(retraction_over_R, R, L) / (2.0 * np.pi * R)
