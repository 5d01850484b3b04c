"""Gravity for small slopes: ``F_z = -(sqrt(3)/2) a^2 rho g z`` on each particle.

Each particle carries its flat reference area ``A0 = sqrt(3)/2 a^2`` of liquid column (on any
mesh its lumped area, a third of its triangles' areas, :attr:`mdfilm.mesh.Mesh.vertex_area`): the
energy is ``sum_i (1/2) rho g A0 z_i^2`` and the lifted volume it weights is
``V = -sum_i A0 z_i``, so that at equilibrium the indenter force equals ``rho g V``
(Archimedes). Valid while the slope is small (a tilted area element lifts less liquid than its
reference area: see :mod:`mdfilm.forces.tilted_gravity`).
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from ._kernels import SQRT3, add_virial, chunk_bounds
from .base import Decision, LammpsPart, StencilSlot, Term, lammps_number, virial_args

#: Largest slope linear gravity is chosen for (``[physics] gravity = "auto"``): it over-weights
#: a tilted element by ``1/cos(theta) - 1 ~ theta^2/2``, 0.5 % at this slope
TILT_SLOPE = 0.1
#: ``-Ai'(0)/Ai(0)``: the regime-III slope is ``AIRY_SLOPE delta / l_curv`` at most
AIRY_SLOPE = 0.7290111


def _who(config) -> str:
    return "interface" if config.physics.gravity_on == "interface" else "sheet only"


def gravity_enabled(config, model: str) -> Decision | None:
    """What ``[physics] gravity`` forces on the gravity term ``model`` (``"linear"`` or
    ``"tilted"``): on when it names the model, off when it names another or ``"off"``, None
    for ``"auto"`` (the scene decides, :func:`gravity_model`)."""
    g = config.physics.gravity
    if g == "auto":
        return None
    return Decision(g == model, f"[physics] gravity = {g!r}; on the {_who(config)}")


def gravity_model(scene) -> tuple[str, str]:
    """(``"linear"`` | ``"tilted"`` | ``"off"``, why) for a scene: ``auto`` is tilted
    gravity when the largest slope the geometric model predicts, ``0.729 delta_max / l_curv``
    (regime III), exceeds :data:`TILT_SLOPE`. The reason also says who feels it."""
    phy = scene.config.physics
    g = phy.gravity
    if g == "auto":
        slope = AIRY_SLOPE * scene.max_depth / scene.curvature_length
        if slope > TILT_SLOPE:
            g, why = "tilted", (f"max slope ~0.729 delta/l_curv = {slope:.2f} > "
                                f"{TILT_SLOPE}: large slopes")
        else:
            g, why = "linear", (f"max slope ~0.729 delta/l_curv = {slope:.3f} <= "
                                f"{TILT_SLOPE}: small slopes")
    else:
        why = f"[physics] gravity = {g!r}"
    return g, f"{why}; on the {_who(scene.config)}"


def gravity_decision(scene, model: str) -> Decision:
    """The decision of the gravity term ``model`` (``"linear"`` or ``"tilted"``): what
    :func:`gravity_enabled` forces, else the scene's slopes (:func:`gravity_model`)."""
    forced = gravity_enabled(scene.config, model)
    if forced is not None:
        return forced
    g, why = gravity_model(scene)
    return Decision(g == model, why)


def gravity_omega2(params) -> float:
    """omega^2 bound ``k_g = (sqrt(3)/2) rho g`` of either gravity term: both bound a
    particle by its flat column's weight (tilted gravity's in-plane part is second order
    in z)."""
    return SQRT3 / 2.0 * params.weight_density


class GravityTerm(Term):
    """What the two gravity terms share: ``[physics] gravity`` picks one of them by its
    :attr:`model` (``"linear"`` or ``"tilted"``), and both bound omega^2 by a particle's flat
    column (:func:`gravity_omega2`)."""

    internal = False
    is_gravity = True
    model: str = ""

    @classmethod
    def enabled(cls, config):
        return gravity_enabled(config, cls.model)

    @classmethod
    def decide(cls, scene):
        return gravity_decision(scene, cls.model)

    @classmethod
    def omega2_of(cls, params):
        return gravity_omega2(params)


@nb.njit(cache=True)
def z_hessian(H, members, kz):
    """``kz[m]`` into the zz block of each member (once per membership)."""
    for m in range(members.shape[0]):
        H[members[m], 2, 2] += kz[m]


@nb.njit(inline="always", cache=True)
def gravity_force(z, kg):
    """One particle's (``f_z``, energy) ``(-k_g z, k_g z^2 / 2)``. Shared by
    :func:`gravity_linear_kernel` and the fused stencil."""
    return -kg * z, 0.5 * kg * z * z


@nb.njit(parallel=True, cache=True)
def gravity_linear_kernel(pos, members, kg, w, fbuf, ebuf, vbuf, want_virial):
    """``U = sum_m (k_g w_m / 2) z_m^2`` over ``members`` (``w`` (n,) each member's area
    relative to ``sqrt(3)/2``: 1 on the lattice)."""
    nchunk = fbuf.shape[0]
    n = members.shape[0]
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, n)
        e = 0.0
        for m in range(lo, hi):
            i = members[m]
            z = pos[i, 2]
            fz, en = gravity_force(z, kg * w[m])
            e += en
            fbuf[c, i, 2] += fz
            if want_virial:  # external: W_i = r_i (x) f_i, absolute positions
                add_virial(vbuf, c, i, 1.0, pos[i, 0], pos[i, 1], z, 0.0, 0.0, fz)
        ebuf[c] = e


@nb.njit(cache=True)
def _sum_z(pos, members, w):
    s = 0.0
    for m in range(members.shape[0]):
        s += w[m] * pos[members[m], 2]
    return s


class GravityLinear(GravityTerm):
    """Linear (per-particle) gravity.

    Parameters
    ----------
    members : (n,) int64
        Particles that feel gravity (all by default; sheet only in the paper's variant).
    weight_density : float
        ``rho g`` in units of ``gamma / a^2``, i.e. ``(a / l_c)^2``.
    area : (n,) float64, optional
        Each member's lumped reference area (``a^2``); ``sqrt(3)/2`` on the lattice (the
        default).
    """

    name = "gravity_linear"
    #: fused by the lattice stencil's 'height_spring' pass
    stencil = StencilSlot("height_spring", params=("kg",), topology="members")
    label = "grav"
    model = "linear"

    def __init__(self, members: np.ndarray, weight_density: float, area=None):
        self.members = np.ascontiguousarray(members, dtype=np.int64)
        self.weight_density = float(weight_density)
        self.area = SQRT3 / 2.0
        self.kg = self.area * self.weight_density
        n = len(self.members)
        #: (n,) each member's area relative to sqrt(3)/2 (exactly 1 on the lattice)
        self.weight = (np.ones(n) if area is None else
                       np.array(np.broadcast_to(area, (n,)), dtype=np.float64) / self.area)
        self.uniform = bool(area is None or np.all(self.weight == 1.0))

    @classmethod
    def build(cls, scene):  # every particle, or the sheet's (the paper's variant)
        everyone = scene.config.physics.gravity_on == "interface"
        mesh = scene.mesh
        members = np.arange(mesh.n) if everyone else np.flatnonzero(mesh.is_sheet)
        if mesh.uniform:
            return cls(members, scene.weight_density)
        return cls(members, scene.weight_density, mesh.vertex_area[members])

    @classmethod
    def lammps(cls, scene):
        # fix spring/self: E = K/2 dz^2 (same K as mdfilm's k_g)
        group = "all" if scene.config.physics.gravity_on == "interface" else "sheet"
        K = SQRT3 / 2.0 * scene.weight_density

        def lines(acting):
            if not acting:
                return []
            return ["# linear gravity: E = K/2 z^2 per particle, reference z = 0 (fix spring/self",
                    "# tethers to the position at definition: define it with z = 0, then "
                    "restore z)",
                    "fix             zsave all store/state 0 z",
                    "set             group all z 0.0",
                    f"fix             gravity {group} spring/self {lammps_number(K)} z",
                    "fix_modify      gravity energy yes",
                    "variable        zback atom f_zsave",
                    "set             group all z v_zback",
                    "unfix           zsave",
                    ""]

        return LammpsPart("fix spring/self ... z", {"K": K, "group": group}, "f_gravity",
                          section="fix", lines=lines, group=group)

    def compute(self, pos, box, fbuf, ebuf, vbuf=None):
        v, want = virial_args(vbuf)
        gravity_linear_kernel(pos, self.members, self.kg, self.weight, fbuf, ebuf, v, want)
        return float(ebuf.sum())

    def volume(self, pos, box) -> float:
        """Lifted volume ``-sum A0 z_i`` in ``a^3``, weighted as this term weights gravity."""
        return -self.area * _sum_z(pos, self.members, self.weight)

    def omega2_bound(self):
        if self.uniform or not len(self.members):
            return self.kg
        return self.kg * float(self.weight.max())

    def hessian_blocks(self, pos, box, H):
        z_hessian(H, self.members, self.kg * self.weight)

    def hessian_sparse(self, pos, box):
        dof = 3 * self.members + 2  # exact: k_g w_m on each member's zz
        return dof, dof.copy(), self.kg * self.weight

    def params(self):
        return {"weight_density": self.weight_density, "k": self.kg,
                "n_members": len(self.members)}
