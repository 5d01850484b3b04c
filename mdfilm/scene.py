"""From a validated config to a ready-to-run system: which terms this scene needs, and why.

"Simulate only the effects a scene calls for": every term has a decision — on or off — and a
one-line reason, logged in the run header. ``[physics]`` keys force a term on or off; ``auto``
decides from the depth range against the theory's scales:

* ``stretch``: on whenever there is a sheet (it is the film).
* ``liquid_springs``: on whenever there is liquid (it is the bath's surface).
* ``bending``: auto = on when ``B > 0``.
* gravity: auto = ``tilted_gravity`` when the largest slope the geometric model predicts,
  ``0.729 delta_max / l_curv`` (regime III), exceeds :data:`TILT_SLOPE` = 0.1 — linear gravity
  over-weights a tilted element by ``1/cos(theta) - 1 ~ theta^2/2``, 0.5 % at that slope —
  otherwise ``gravity_linear``.
* ``contact``: auto = on when ``delta_max >= l_curv`` (:data:`CONTACT_DEPTH`): slopes of order
  one, regime IV's folds, where the sheet can touch itself; below, wrinkles have amplitudes far
  below the spacing and self-contact cannot happen. Off costs nothing: no kernel call and no
  neighbour list.
* ``indenter``: always.

Everything here is reduced units (see :mod:`mdfilm.units`) except the config.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .forces import (AreaLiquid, Bending, Contact, GravityLinear, Indenter, LiquidSprings,
                     Stretch, TensionField, TiltedGravity)
from .lattice import Lattice, lattice_for_domain
from .system import System
from .units import ReducedUnits

TILT_SLOPE = 0.1
CONTACT_DEPTH = 1.0  # in units of l_curv
AIRY_SLOPE = 0.7290111  # -Ai'(0)/Ai(0)
#: Smallest contact radius of the indenter, in units of a (see Scene.from_config)
MIN_INDENTER_RADIUS = 2.0
#: Penetration of the indenter at the plateau force, as a fraction of a, for the auto stiffness
INDENTER_PENETRATION = 0.05


@dataclass
class Decision:
    on: bool
    reason: str


@dataclass
class Scene:
    """A config resolved into reduced-unit parameters, a lattice and the term decisions.

    Attributes
    ----------
    config : mdfilm.config.Config
    units : ReducedUnits
    lattice : Lattice
    decisions : dict[str, Decision]
        Keyed by term name, in evaluation order.
    youngs_2d, bending_modulus, weight_density : float
        ``Y/gamma``, ``B/(gamma a^2)``, ``rho g a^2/gamma``.
    indenter_radius, max_depth, indenter_stiffness, max_force : float
        Reduced (``a``, ``a``, ``gamma/a``, ``gamma a``).
    """

    config: object
    units: ReducedUnits
    lattice: Lattice
    decisions: dict = field(default_factory=dict)
    youngs_2d: float = 0.0
    bending_modulus: float = 0.0
    weight_density: float = 0.0
    indenter_radius: float = 0.0
    requested_indenter_radius: float = 0.0
    max_depth: float = 0.0
    indenter_stiffness: float = 0.0
    max_force: float = 0.0

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_config(cls, cfg) -> "Scene":
        film, liq, dom, ind, phy = cfg.film, cfg.liquid, cfg.domain, cfg.indenter, cfg.physics
        a = dom.spacing
        gamma = liq.surface_tension
        units = ReducedUnits(a, gamma)
        lat = lattice_for_domain(dom.half_width, a, film.radius)
        Y = film.youngs_modulus * film.thickness
        B = film.youngs_modulus * film.thickness**3 / (12.0 * (1.0 - film.poisson_ratio**2))
        rho_g = liq.density * liq.gravity
        lc = np.sqrt(gamma / rho_g)
        lcurv = lc ** (2.0 / 3.0) * film.radius ** (1.0 / 3.0)
        s = cls(config=cfg, units=units, lattice=lat)
        s.youngs_2d = Y / gamma
        s.bending_modulus = B / (gamma * a * a)
        s.weight_density = rho_g * a * a / gamma
        # A sphere narrower than the lattice pokes the film through a single vertex, and a
        # point load on one vertex is unstable: the film slides sideways off it or the sphere
        # slips between particles (seen at depths of 3a with a contact radius of a, 7a with
        # ~a). The lattice resolves nothing below a anyway (it cuts regime I's logarithm at
        # the larger of a and the indenter radius). So the contact sphere is never narrower
        # than MIN_INDENTER_RADIUS; its lowest point still sets the depth.
        s.requested_indenter_radius = ind.radius / a
        s.indenter_radius = max(ind.radius / a, MIN_INDENTER_RADIUS)
        s.max_depth = ind.depth / a
        plateau = 2.0 * np.pi * film.radius * gamma / units.force  # 2 pi R gamma, reduced
        s.max_force = 1.5 * plateau
        if ind.stiffness == "auto":
            # one particle carrying the plateau force sinks INDENTER_PENETRATION a into it
            s.indenter_stiffness = plateau / INDENTER_PENETRATION**2
        else:
            s.indenter_stiffness = float(ind.stiffness)
        s.decisions = s._decide(phy, ind.depth, lcurv, B)
        return s

    def _decide(self, phy, depth, lcurv, B) -> dict:
        d: dict[str, Decision] = {}
        has_sheet = self.lattice.n_sheet > 0
        has_liquid = self.lattice.n_sheet < self.lattice.n
        d["stretch"] = Decision(has_sheet, "the film's in-plane elasticity" if has_sheet
                                else "no sheet particle")
        # --- terms branch (issue 12): the film and liquid models --------------------------
        d["tension_field"] = TensionField.decide(self)
        if d["tension_field"].on:
            d["stretch"] = Decision(False, "film.model = 'tension_field' replaces the bonds")
        # --- end terms branch --------------------------------------------------------------
        d["bending"] = _forced(phy.bending, "bending") or (
            Decision(True, f"B = {B:.3g} J > 0") if B > 0 and has_sheet
            else Decision(False, "B = 0"))
        d["liquid_springs"] = Decision(has_liquid, "the bath's surface tension" if has_liquid
                                       else "no liquid particle")
        # --- terms branch (issue 12) --------------------------------------------------------
        d["area_liquid"] = AreaLiquid.decide(self)
        if d["area_liquid"].on:
            d["liquid_springs"] = Decision(False, "liquid.model = 'area' replaces the springs")
        # --- end terms branch --------------------------------------------------------------
        slope = AIRY_SLOPE * depth / lcurv
        g = phy.gravity
        if g == "auto":
            if slope > TILT_SLOPE:
                g, why = "tilted", (f"max slope ~0.729 delta/l_curv = {slope:.2f} > "
                                    f"{TILT_SLOPE}: large slopes")
            else:
                g, why = "linear", (f"max slope ~0.729 delta/l_curv = {slope:.3f} <= "
                                    f"{TILT_SLOPE}: small slopes")
        else:
            why = f"[physics] gravity = {g!r}"
        on = "interface" if phy.gravity_on == "interface" else "sheet only"
        d["gravity_linear"] = Decision(g == "linear", f"{why}; on the {on}")
        d["tilted_gravity"] = Decision(g == "tilted", f"{why}; on the {on}")
        if phy.contact == "auto":
            ratio = depth / lcurv
            d["contact"] = Decision(
                bool(ratio >= CONTACT_DEPTH and has_sheet),
                f"delta_max/l_curv = {ratio:.2f} {'>=' if ratio >= CONTACT_DEPTH else '<'} "
                f"{CONTACT_DEPTH}: self-contact {'possible' if ratio >= CONTACT_DEPTH else 'cannot happen'}")
        else:
            d["contact"] = Decision(phy.contact == "on", f"[physics] contact = {phy.contact!r}")
        if self.requested_indenter_radius < MIN_INDENTER_RADIUS:
            d["indenter"] = Decision(True, (
                f"the probe; radius {self.requested_indenter_radius:.3g} a is narrower than "
                f"the lattice: its contact sphere is raised to {MIN_INDENTER_RADIUS:g} a (a "
                "smaller sphere slips through the mesh)"))
        else:
            d["indenter"] = Decision(True, "the probe")
        return d

    # ------------------------------------------------------------------ queries
    @property
    def active(self) -> list[str]:
        return [k for k, v in self.decisions.items() if v.on]

    @property
    def gravity_term(self) -> str | None:
        for name in ("tilted_gravity", "gravity_linear"):
            if self.decisions[name].on:
                return name
        return None

    def build_terms(self) -> list:
        lat = self.lattice
        phy = self.config.physics
        sheet = np.flatnonzero(lat.is_sheet)
        terms = []
        for name in self.active:
            if name == "stretch":
                terms.append(Stretch(lat.sheet_bonds, self.youngs_2d))
            elif name == "bending":
                terms.append(Bending(lat.hinges, self.bending_modulus))
            elif name == "liquid_springs":
                terms.append(LiquidSprings(lat.liquid_bonds, 1.0))
            elif name == "gravity_linear":
                members = np.arange(lat.n) if phy.gravity_on == "interface" else sheet
                terms.append(GravityLinear(members, self.weight_density))
            elif name == "tilted_gravity":
                tris = lat.triangles if phy.gravity_on == "interface" else lat.sheet_triangles
                terms.append(TiltedGravity(tris, self.weight_density))
            elif name == "contact":
                terms.append(Contact(sheet, lat.sheet_bonds, lat.box, phy.contact_strength,
                                     phy.contact_cutoff, phy.contact_skin, n_particles=lat.n))
            elif name in ("tension_field", "area_liquid"):  # terms branch (issue 12)
                terms.append({"tension_field": TensionField,
                              "area_liquid": AreaLiquid}[name].build(self))
            elif name == "indenter":
                terms.append(Indenter(self.indenter_radius, self.indenter_stiffness, depth=0.0,
                                      max_force=self.max_force))
        return terms

    def build_system(self, threads: int | None = None) -> System:
        if threads is None:
            threads = self.config.run.threads or None
        lat = self.lattice
        return System(lat.positions, lat.box, self.build_terms(),
                      mass=self.config.integrator.mass, threads=threads,
                      is_sheet=lat.is_sheet)

    # ------------------------------------------------------------------ numerical controls
    def omega_max(self, system: System) -> float:
        return system.omega_max()

    def time_step(self, system: System) -> tuple[float, float]:
        """(dt, dt_limit): the step used and the stability limit ``2/omega_max``."""
        limit = 2.0 / system.omega_max()
        dt_cfg = self.config.integrator.dt
        if dt_cfg == "auto":
            return self.config.integrator.dt_safety / system.omega_max(), limit
        return float(dt_cfg), limit

    def gravity_frequency(self) -> float:
        """omega of a particle on its gravity spring, ``sqrt(sqrt(3)/2 rho g)`` (reduced): the
        slowest local restoring force, which sets the damping and the probe speed."""
        return float(np.sqrt(np.sqrt(3.0) / 2.0 * self.weight_density))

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


def _forced(value: str, name: str) -> Decision | None:
    if value == "on":
        return Decision(True, f"[physics] {name} = 'on'")
    if value == "off":
        return Decision(False, f"[physics] {name} = 'off'")
    return None
