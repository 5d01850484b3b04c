"""From a validated config to a ready-to-run system: which terms this scene needs, and why.

"Simulate only the effects a scene calls for": every term of the registry
(:data:`mdfilm.forces.TERMS`, in its fixed evaluation order) decides — on or off, with a
one-line reason logged in the run header — through its own :meth:`~mdfilm.forces.base.Term.decide`;
``[physics]`` keys force a term on or off, ``auto`` decides from the depth range against the
theory's scales (each term module says how). The active terms are then built by their own
:meth:`~mdfilm.forces.base.Term.build`.

Everything here is reduced units (see :mod:`mdfilm.units`) except the config.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import time_step
from .forces import TERMS, gravity_of
from .forces.base import Decision  # noqa: F401  (re-exported: the scene's decisions)
from .forces.contact import CONTACT_DEPTH  # noqa: F401  (re-exported)
from .forces.gravity_linear import AIRY_SLOPE, TILT_SLOPE  # noqa: F401  (re-exported)
from .forces.indenter import MIN_INDENTER_RADIUS
from .mesh import Mesh, mesh_for_config
from .system import System
from .units import SQRT3, ReducedUnits

#: Penetration of the indenter at the plateau force, as a fraction of a, for the auto stiffness
INDENTER_PENETRATION = 0.05


@dataclass
class SceneParameters:
    """A config's numbers in reduced units, before any lattice is built (what the terms'
    :meth:`~mdfilm.forces.base.Term.omega2_of` read).

    Attributes
    ----------
    config : mdfilm.config.Config
    units : ReducedUnits
    youngs_2d, bending_modulus, weight_density : float
        ``Y/gamma``, ``B/(gamma a^2)``, ``rho g a^2/gamma``.
    indenter_radius, requested_indenter_radius, max_depth : float
        ``a``: the contact sphere's radius, the config's radius, the deepest depth.
    indenter_stiffness, max_force : float
        ``gamma/a`` and ``gamma a``.
    curvature_length : float
        ``l_curv / a``.
    probe_spacing : float
        ``a``: the element size at the probe (1 on the lattice).
    """

    config: object = None
    units: ReducedUnits | None = None
    youngs_2d: float = 0.0
    bending_modulus: float = 0.0
    weight_density: float = 0.0
    indenter_radius: float = 0.0
    requested_indenter_radius: float = 0.0
    max_depth: float = 0.0
    indenter_stiffness: float = 0.0
    max_force: float = 0.0
    curvature_length: float = 0.0
    probe_spacing: float = 1.0

    @classmethod
    def from_config(cls, cfg, probe_spacing: float = 1.0, **extra):
        """``probe_spacing``: the element size at the probe in ``a`` (1 on the lattice; a
        graded mesh's finest size), the length the contact sphere's floor and the auto
        indenter stiffness are measured in."""
        film, liq, dom, ind = cfg.film, cfg.liquid, cfg.domain, cfg.indenter
        a = dom.spacing
        h = float(probe_spacing)
        gamma = liq.surface_tension
        units = ReducedUnits(a, gamma)
        plateau = 2.0 * np.pi * film.radius * gamma / units.force  # 2 pi R gamma, reduced
        if ind.stiffness == "auto":
            # one particle carrying the plateau force sinks INDENTER_PENETRATION a into it
            stiffness = plateau / (INDENTER_PENETRATION * h) ** 2
        else:
            stiffness = float(ind.stiffness)
        # A sphere narrower than the lattice pokes the film through a single vertex, and a
        # point load on one vertex is unstable: the film slides sideways off it or the sphere
        # slips between particles (seen at depths of 3a with a contact radius of a, 7a with
        # ~a). The lattice resolves nothing below a anyway (it cuts regime I's logarithm at
        # the larger of a and the indenter radius). So the contact sphere is never narrower
        # than MIN_INDENTER_RADIUS; its lowest point still sets the depth.
        return cls(config=cfg, units=units,
                   youngs_2d=cfg.stretching_modulus / gamma,
                   bending_modulus=cfg.bending_modulus / (gamma * a * a),
                   weight_density=liq.density * liq.gravity * a * a / gamma,
                   indenter_radius=max(ind.radius / a, MIN_INDENTER_RADIUS * h),
                   requested_indenter_radius=ind.radius / a,
                   max_depth=ind.depth / a, indenter_stiffness=stiffness,
                   max_force=1.5 * plateau, curvature_length=cfg.curvature_length / a,
                   probe_spacing=h, **extra)


@dataclass
class Scene(SceneParameters):
    """A config resolved into reduced-unit parameters, a mesh and the term decisions.

    Attributes (besides :class:`SceneParameters`'s)
    ----------
    mesh : Mesh
        The uniform lattice (:class:`~mdfilm.lattice.Lattice`) or a graded mesh.
    decisions : dict[str, Decision]
        Keyed by term name, in the registry's evaluation order.
    """

    mesh: Mesh | None = None
    decisions: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_config(cls, cfg) -> "Scene":
        mesh = mesh_for_config(cfg)
        h = 1.0 if mesh.uniform else mesh.spacing_near(
            max(cfg.indenter.radius / cfg.domain.spacing, 3.0 * mesh.min_spacing))
        s = super().from_config(cfg, probe_spacing=h, mesh=mesh)
        s.decisions = {name: term.decide(s) for name, term in TERMS.items()}
        return s

    @property
    def lattice(self) -> Mesh:
        """The mesh (the name from when every scene was a lattice)."""
        return self.mesh

    # ------------------------------------------------------------------ queries
    @property
    def has_sheet(self) -> bool:
        return self.lattice.n_sheet > 0

    @property
    def has_liquid(self) -> bool:
        return self.lattice.n_sheet < self.lattice.n

    @property
    def active(self) -> list[str]:
        return [k for k, v in self.decisions.items() if v.on]

    @property
    def gravity_term(self) -> str | None:
        cls = gravity_of(TERMS[name] for name in self.active)
        return None if cls is None else cls.name

    def build_terms(self) -> list:
        return [TERMS[name].build(self) for name in self.active]

    def build_system(self, threads: int | None = None) -> System:
        # [run] threads = 0 (all cores, the default): the governor picks 1 or all, measured
        adaptive = not self.config.run.threads
        if threads is None:
            threads = self.config.run.threads or None
        lat = self.mesh
        return System(lat.positions, lat.box, self.build_terms(),
                      mass=self.config.integrator.mass, threads=threads,
                      adaptive_threads=adaptive,
                      is_sheet=lat.is_sheet)

    # ------------------------------------------------------------------ numerical controls
    def time_step(self, omega_max: float) -> tuple[float, float]:
        """(dt, dt_limit) for a system whose terms bound its frequencies by ``omega_max``
        (:meth:`System.omega_max`): the step used and the stability limit ``2/omega_max``."""
        dt, limit, _ = time_step(self.config.integrator, omega_max, self.config.source)
        return dt, limit

    def gravity_frequency(self) -> float:
        """omega of a particle on its gravity spring, ``sqrt(sqrt(3)/2 rho g)`` (reduced): the
        slowest local restoring force, which sets the damping and the probe speed."""
        return float(np.sqrt(SQRT3 / 2.0 * self.weight_density))

    def damping(self) -> float:
        d = self.config.integrator.damping
        return self.gravity_frequency() if d == "auto" else float(d)

    def speed(self) -> float:
        """Probe speed (a/tau) for the dynamic protocol."""
        v = self.config.protocol.speed
        if v == "auto":
            # the probe moves 1e-4 capillary lengths per radian of the gravity oscillation
            lc = 1.0 / np.sqrt(self.weight_density)
            return 1e-4 * lc * self.gravity_frequency()
        return float(v)

    def depth_schedule(self) -> np.ndarray:
        """Recorded depths (reduced), increasing; the unloading leg is added by the protocol."""
        p = self.config.protocol
        dmax = self.max_depth
        if p.min_depth == "auto":
            dmin = max(dmax * 1e-3, 0.01)
        else:
            dmin = float(p.min_depth) / self.units.length
        n = int(p.n_depths)
        if p.spacing_rule == "linear":
            return np.linspace(dmin, dmax, n)
        return np.geomspace(dmin, dmax, n)

    def describe(self) -> list[str]:
        """Log lines: the active terms and why."""
        lines = []
        for name, dec in self.decisions.items():
            lines.append(f"  {'ON ' if dec.on else 'off'} {name:<15s} {dec.reason}")
        return lines
