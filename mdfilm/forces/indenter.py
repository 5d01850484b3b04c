"""Spherical indenter, as LAMMPS ``fix indent sphere``.

A sphere of radius ``R_i`` centred on the z axis at height ``z_c`` pushes every particle
inside it outwards with ``|f| = K (R_i - r)^2`` (energy ``K (R_i - r)^3 / 3``), ``r`` the
particle's distance from the centre (minimum image in xy). The centre is moved by the
protocol; the depth is ``delta = R_i - z_c`` (how far the sphere's lowest point is below the
flat interface z = 0). The reaction ``F = -sum_i f_z,i`` is the force the film exerts on the
probe, positive when it pushes back.
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from ._hessian import block_triplets
from ._kernels import add_bond_block, add_virial, chunk_bounds, min_image
from .base import Decision, LammpsPart, StencilSlot, Term, lammps_number, virial_args

#: Smallest contact radius of the sphere, in units of a (see
#: :meth:`mdfilm.scene.SceneParameters.from_config`: a narrower sphere slips through the mesh)
MIN_INDENTER_RADIUS = 2.0


@nb.njit(cache=True)
def indenter_hessian(H, pos, box, cx, cy, cz, R, K, k_floor, margin, transverse):
    """Diagonal blocks of the sphere into ``H`` (N, 3, 3), ``gamma``: for the particles
    inside, ``2 K p`` along the radius (exact) and ``transverse K p^2 / r`` across (the exact
    transverse stiffness is ``-K p^2 / r``: ``transverse`` = 1 takes its size, 0 clips it);
    particles within ``margin`` of it get at least the normal stiffness ``k_floor`` (they
    may enter it before the next rebuild, and a light particle meeting the stiff sphere
    would blow up)."""
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    Rm = R + margin
    for i in range(pos.shape[0]):
        dz = pos[i, 2] - cz
        if dz * dz >= Rm * Rm:
            continue
        dx = min_image(pos[i, 0] - cx, Lx, iLx)
        dy = min_image(pos[i, 1] - cy, Ly, iLy)
        r = np.sqrt(dx * dx + dy * dy + dz * dz)
        if r >= Rm or r == 0.0:
            continue
        p = max(R - r, 0.0)
        add_bond_block(H, i, max(2.0 * K * p, k_floor), transverse * (K * p * p / r), dx / r,
                       dy / r, dz / r)


@nb.njit(parallel=True, cache=True)
def count_within(pos, box, cx, cy, cz, Rm):
    """How many particles of ``pos`` (N, 3) lie within ``Rm`` of the centre (an integer:
    exact, whatever the thread count)."""
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    n = 0
    for i in prange(pos.shape[0]):
        dz = pos[i, 2] - cz
        if dz * dz < Rm * Rm:
            dx = min_image(pos[i, 0] - cx, Lx, iLx)
            dy = min_image(pos[i, 1] - cy, Ly, iLy)
            if dx * dx + dy * dy + dz * dz < Rm * Rm:
                n += 1
    return n


@nb.njit(inline="always", cache=True)
def indenter_push(r2, radius, K):
    """A particle at squared distance ``r2 < radius^2`` from the centre: (``s``, energy) with
    its force ``s d`` (``d`` from the centre; ``|f| = K (R - r)^2``, ``U = K (R - r)^3 / 3``).
    Shared by :func:`indenter_kernel` and the fused stencil."""
    r = np.sqrt(r2)
    p = radius - r
    return (K * p * p / r if r > 0.0 else 0.0), K * p * p * p / 3.0


@nb.njit(parallel=True, cache=True)
def indenter_kernel(pos, box, cx, cy, cz, radius, K, fbuf, ebuf, reac, vbuf, want_virial):
    """Energy per chunk into ``ebuf``; per-chunk reaction (force on the sphere) into ``reac``."""
    nchunk = fbuf.shape[0]
    n = pos.shape[0]
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    R2 = radius * radius
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, n)
        e = 0.0
        rx = 0.0
        ry = 0.0
        rz = 0.0
        for i in range(lo, hi):
            dz = pos[i, 2] - cz
            if dz * dz >= R2:
                continue
            dx = min_image(pos[i, 0] - cx, Lx, iLx)
            dy = min_image(pos[i, 1] - cy, Ly, iLy)
            r2 = dx * dx + dy * dy + dz * dz
            if r2 >= R2:
                continue
            s, en = indenter_push(r2, radius, K)
            e += en
            fx, fy, fz = s * dx, s * dy, s * dz
            fbuf[c, i, 0] += fx
            fbuf[c, i, 1] += fy
            fbuf[c, i, 2] += fz
            rx -= fx
            ry -= fy
            rz -= fz
            if want_virial:
                add_virial(vbuf, c, i, 1.0, pos[i, 0], pos[i, 1], pos[i, 2], fx, fy, fz)
        ebuf[c] = e
        reac[c, 0] = rx
        reac[c, 1] = ry
        reac[c, 2] = rz


class Indenter(Term):
    """Spherical indenter on the z axis.

    Parameters
    ----------
    radius : float
        ``R_i`` in units of ``a``.
    stiffness : float
        ``K`` in units of ``gamma / a`` (force per length squared).
    depth : float
        Initial depth ``delta`` (``a``); the centre sits at ``z_c = R_i - delta``.
    max_force : float
        The largest reaction expected in the run (``gamma a``), for the stability bound.
    """

    name = "indenter"
    #: fused by the lattice stencil's 'sphere' pass
    stencil = StencilSlot("sphere", params=("cx", "cy", "cz", "radius", "stiffness"))
    label = "indent"
    internal = False
    is_probe = True

    def __init__(self, radius: float, stiffness: float, depth: float = 0.0,
                 max_force: float = 0.0, centre_xy=(0.0, 0.0)):
        self.radius = float(radius)
        self.stiffness = float(stiffness)
        self.max_force = float(max_force)
        self.cx, self.cy = float(centre_xy[0]), float(centre_xy[1])
        self.depth = float(depth)
        self.reaction = np.zeros(3)
        self._reac = np.zeros((1, 3))

    @property
    def depth(self) -> float:
        return self.radius - self.cz

    @depth.setter
    def depth(self, value: float) -> None:
        self.cz = self.radius - float(value)

    @property
    def force(self) -> float:
        """Last computed ``F = -sum f_z`` (the film pushing the probe up), ``gamma a``."""
        return float(self.reaction[2])

    @classmethod
    def decide(cls, scene):
        h = getattr(scene, "probe_spacing", 1.0)  # the element size at the probe (a)
        if scene.requested_indenter_radius < MIN_INDENTER_RADIUS * h:
            size = "a" if h == 1.0 else f"x the {h:.3g} a elements there"
            return Decision(True, (
                f"the probe; radius {scene.requested_indenter_radius:.3g} a is narrower than "
                f"the mesh: its contact sphere is raised to {MIN_INDENTER_RADIUS:g} {size} (a "
                "smaller sphere slips through the mesh)"))
        return Decision(True, "the probe")

    @classmethod
    def build(cls, scene):
        return cls(scene.indenter_radius, scene.indenter_stiffness, depth=0.0,
                   max_force=scene.max_force)

    @staticmethod
    def bound(stiffness: float, max_force: float) -> float:
        # d|f|/dr = 2 K p; one particle carrying the whole max force has p = sqrt(F/K)
        return 2.0 * np.sqrt(stiffness * max(max_force, 0.0))

    @classmethod
    def omega2_of(cls, params):
        return cls.bound(params.indenter_stiffness, params.max_force)

    @classmethod
    def lammps(cls, scene):
        K, R = scene.indenter_stiffness, scene.indenter_radius
        g = lammps_number

        def lines(depth):
            # fix indent's sphere pushes with F(r) = -K (r - R)^2 (E = K/3 (R - r)^3)
            return ["# indenter: F(r) = -K (r - R)^2, centre on the z axis at z = R - depth",
                    f"variable        depth equal {depth}",
                    f"variable        zc equal {g(R)}-v_depth",
                    f"fix             indent all indent {g(K)} sphere 0.0 0.0 v_zc {g(R)} "
                    "units box",
                    "fix_modify      indent energy yes"]

        return LammpsPart("fix indent ... sphere", {"K": K, "R": R}, "f_indent",
                          section="probe", lines=lines, force="f_indent[3]", size=R)

    def compute(self, pos, box, fbuf, ebuf, vbuf=None):
        nchunk = fbuf.shape[0]
        if self._reac.shape[0] != nchunk:
            self._reac = np.zeros((nchunk, 3))
        v, want = virial_args(vbuf)
        indenter_kernel(pos, box, self.cx, self.cy, self.cz, self.radius, self.stiffness,
                        fbuf, ebuf, self._reac, v, want)
        self.reaction = self._reac.sum(axis=0)
        return float(ebuf.sum())

    def omega2_bound(self):
        return self.bound(self.stiffness, self.max_force)

    #: particles within this distance (a) outside the sphere get a floor stiffness in the
    #: diagonal blocks (they may enter it before the masses are rebuilt)
    BLOCK_MARGIN = 1.0

    def hessian_blocks(self, pos, box, H):
        # normal stiffness of a particle carrying the current reaction (at least 1e-3)
        k_floor = 2.0 * np.sqrt(self.stiffness * max(abs(self.force), 1e-3))
        indenter_hessian(H, pos, box, self.cx, self.cy, self.cz, self.radius, self.stiffness,
                         k_floor, self.BLOCK_MARGIN, 1.0)

    def stiffness_key(self, pos, box):
        # the particles inside the sphere, whose blocks carry its penalty's stiffness 2 K p
        # (those in the margin only a floor: measured, following the margin's set instead
        # left the tiny test film's last two depths at 1,307 and 4,283 iterations, against
        # 320 and 2,309)
        return count_within(pos, box, self.cx, self.cy, self.cz, self.radius)

    def hessian_sparse(self, pos, box):
        # exact normal stiffness 2 K p of each particle inside; the transverse -K p^2/r
        # clipped at zero
        H = np.zeros((len(pos), 3, 3))
        indenter_hessian(H, pos, box, self.cx, self.cy, self.cz, self.radius, self.stiffness,
                         0.0, 0.0, 0.0)
        inside = np.flatnonzero(H.any(axis=(1, 2)))
        return block_triplets(inside, H[inside])

    def params(self):
        return {"radius": self.radius, "stiffness": self.stiffness, "depth": self.depth,
                "max_force": self.max_force}
