"""Tension-field sheet: Pipkin's relaxed St Venant-Kirchhoff energy on the sheet's triangles
(``[film] model = "tension_field"``).

Each all-sheet triangle is a constant-strain element with its flat-lattice shape as reference:
``F = G D^-1`` (``G`` the current edge vectors, 3x2; ``D`` the reference ones, 2x2), Green
strain ``E = (F^T F - I)/2`` with principal values ``e1 >= e2``. With ``lambda = mu = 3Y/8``
(the lattice's own 2-D Young's modulus ``Y`` and Poisson ratio ``nu = lambda/(lambda + 2 mu)
= 1/3``) the energy per reference area is

* taut (``e2 >= -nu e1``: both principal stresses >= 0): ``lambda/2 (tr E)^2 + mu tr E^2``;
* wrinkled (``e1 > 0``, ``e2 < -nu e1``: the minor stress would be compressive):
  ``Y e1^2 / 2`` — uniaxial tension, the minor direction free to wrinkle;
* slack (``e1 <= 0``): 0.

This is the relaxation (quasi-convexification) of StVK for a membrane that cannot carry
compression: the ``epsilon -> 0`` limit of a finely wrinkled film, which is what the geometric
model assumes (Pipkin 1986; Steigmann 1990). It is C^1: at ``e2 = -nu e1`` the taut stress is
uniaxial ``S = Y e1 v1 v1`` as the wrinkled one, at ``e1 = 0`` both vanish. The second
Piola-Kirchhoff stress is ``S = lambda tr E I + 2 mu E`` (taut), ``Y e1 P1`` with
``P1 = (E - e2 I)/(e1 - e2)`` the projector on the major direction (wrinkled: ``e1 > e2``
strictly there, so it is well defined), 0 (slack); forces ``f = -A0 F S D^-T`` on the edge
vectors. It replaces the bond ``stretch``; the hinges' bending is unchanged.

Positions in ``a``, ``Y`` in ``gamma``, energies in ``gamma a^2`` (:mod:`mdfilm.units`).
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from ._kernels import add_virial, chunk_bounds
from ._triangles import edge_vectors, unit_normal
from .base import LammpsRefusal, Term, virial_args

#: The lattice's own in-plane Poisson ratio (Seung & Nelson), hence lambda = mu = 3Y/8
NU = 1.0 / 3.0


@nb.njit(inline="always", cache=True, fastmath=True)
def _relaxed_stress(a, b, c, lam, mu, Y, nu):
    """(W, S00, S01, S11) of the relaxed StVK energy for Green strain ``[[a, b], [b, c]]``."""
    m = 0.5 * (a + c)
    h = 0.5 * (a - c)
    d = np.sqrt(h * h + b * b)
    e1 = m + d
    e2 = m - d
    if e1 <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if e2 >= -nu * e1:
        tr = a + c
        W = 0.5 * lam * tr * tr + mu * (a * a + 2.0 * b * b + c * c)
        return W, lam * tr + 2.0 * mu * a, 2.0 * mu * b, lam * tr + 2.0 * mu * c
    s = Y * e1 / (e1 - e2)  # Y e1 P1, P1 = (E - e2 I)/(e1 - e2)
    return 0.5 * Y * e1 * e1, s * (a - e2), s * b, s * (c - e2)


@nb.njit(parallel=True, cache=True, fastmath=True)
def tension_field_kernel(pos, box, tris, dinv, area0, lam, mu, Y, nu, fbuf, ebuf, vbuf,
                         want_virial):
    """Relaxed StVK per triangle; ``dinv`` (nt, 4) is ``D^-1`` row-major, ``area0`` (nt,)."""
    nchunk = fbuf.shape[0]
    nt = tris.shape[0]
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    third = 1.0 / 3.0
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, nt)
        e = 0.0
        for t in range(lo, hi):
            p0 = tris[t, 0]
            p1 = tris[t, 1]
            p2 = tris[t, 2]
            g1x, g1y, g1z, g2x, g2y, g2z = edge_vectors(pos, p0, p1, p2, Lx, Ly, iLx, iLy)
            d00, d01, d10, d11 = dinv[t, 0], dinv[t, 1], dinv[t, 2], dinv[t, 3]
            # F = G D^-1: columns f0, f1
            f0x = g1x * d00 + g2x * d10
            f0y = g1y * d00 + g2y * d10
            f0z = g1z * d00 + g2z * d10
            f1x = g1x * d01 + g2x * d11
            f1y = g1y * d01 + g2y * d11
            f1z = g1z * d01 + g2z * d11
            ea = 0.5 * (f0x * f0x + f0y * f0y + f0z * f0z - 1.0)
            eb = 0.5 * (f0x * f1x + f0y * f1y + f0z * f1z)
            ec = 0.5 * (f1x * f1x + f1y * f1y + f1z * f1z - 1.0)
            W, s00, s01, s11 = _relaxed_stress(ea, eb, ec, lam, mu, Y, nu)
            A0 = area0[t]
            e += A0 * W
            if W == 0.0:
                continue
            # P = F S (3x2), dU/dG = A0 P D^-T
            q0x = f0x * s00 + f1x * s01
            q0y = f0y * s00 + f1y * s01
            q0z = f0z * s00 + f1z * s01
            q1x = f0x * s01 + f1x * s11
            q1y = f0y * s01 + f1y * s11
            q1z = f0z * s01 + f1z * s11
            fax = -A0 * (q0x * d00 + q1x * d01)  # on p1
            fay = -A0 * (q0y * d00 + q1y * d01)
            faz = -A0 * (q0z * d00 + q1z * d01)
            fbx = -A0 * (q0x * d10 + q1x * d11)  # on p2
            fby = -A0 * (q0y * d10 + q1y * d11)
            fbz = -A0 * (q0z * d10 + q1z * d11)
            fbuf[c, p1, 0] += fax
            fbuf[c, p1, 1] += fay
            fbuf[c, p1, 2] += faz
            fbuf[c, p2, 0] += fbx
            fbuf[c, p2, 1] += fby
            fbuf[c, p2, 2] += fbz
            fbuf[c, p0, 0] -= fax + fbx
            fbuf[c, p0, 1] -= fay + fby
            fbuf[c, p0, 2] -= faz + fbz
            if want_virial:
                for p in (p0, p1, p2):
                    add_virial(vbuf, c, p, third, g1x, g1y, g1z, fax, fay, faz)
                    add_virial(vbuf, c, p, third, g2x, g2y, g2z, fbx, fby, fbz)
        ebuf[c] = e


def reference_geometry(positions, box, triangles):
    """(dinv (nt, 4), area0 (nt,)) of the flat reference triangles (minimum image)."""
    X = np.asarray(positions, float)[:, :2]
    box = np.asarray(box, float)
    d1 = X[triangles[:, 1]] - X[triangles[:, 0]]
    d2 = X[triangles[:, 2]] - X[triangles[:, 0]]
    d1 -= box * np.round(d1 / box)
    d2 -= box * np.round(d2 / box)
    D = np.stack([d1, d2], axis=2)  # (nt, 2, 2), columns the reference edges
    area0 = 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    if len(area0) and area0.min() <= 0:
        raise ValueError("tension_field: a reference triangle is degenerate or clockwise")
    return np.ascontiguousarray(np.linalg.inv(D).reshape(-1, 4)), area0


def reference_stiffness(youngs_2d: float) -> np.ndarray:
    """The 6x6 in-plane stiffness matrix ``A0 B^T C B`` of the equilateral reference triangle
    (linear, taut StVK with lambda = mu = 3Y/8) — for the omega bound and the preconditioner."""
    lam = mu = 3.0 * youngs_2d / 8.0
    X = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3.0) / 2.0]])
    A0 = np.sqrt(3.0) / 4.0
    Dinv = np.linalg.inv(np.stack([X[1] - X[0], X[2] - X[0]], axis=1))
    # shape-function gradients: grad N_1,2 = rows of D^-T, grad N_0 = -(sum)
    gN = np.vstack([-(Dinv[0] + Dinv[1]), Dinv[0], Dinv[1]])  # (3, 2)
    Bm = np.zeros((3, 6))
    for v in range(3):
        Bm[0, 2 * v] = gN[v, 0]
        Bm[1, 2 * v + 1] = gN[v, 1]
        Bm[2, 2 * v] = gN[v, 1]
        Bm[2, 2 * v + 1] = gN[v, 0]
    C = np.array([[lam + 2 * mu, lam, 0.0], [lam, lam + 2 * mu, 0.0], [0.0, 0.0, mu]])
    return A0 * Bm.T @ C @ Bm


@nb.njit(cache=True)
def _tf_hessian_blocks(pos, box, tris, kdiag, H):
    """Per vertex ``kdiag (I - n n)``: the reference element's in-plane diagonal stiffness in
    the triangle's current plane (an estimate: exact for a taut, untilted, unstrained
    element; the tension's out-of-plane stiffness, of order gamma << Y, is left out)."""
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    for t in range(tris.shape[0]):
        p0 = tris[t, 0]
        p1 = tris[t, 1]
        p2 = tris[t, 2]
        ax, ay, az, bx, by, bz = edge_vectors(pos, p0, p1, p2, Lx, Ly, iLx, iLy)
        nx, ny, nz, _ = unit_normal(ax, ay, az, bx, by, bz)
        n = (nx, ny, nz)
        for p in (p0, p1, p2):
            for i in range(3):
                H[p, i, i] += kdiag
                for j in range(3):
                    H[p, i, j] -= kdiag * n[i] * n[j]


class TensionField(Term):
    """Relaxed (tension-field) StVK membrane on the sheet's triangles.

    Parameters
    ----------
    triangles : (nt, 3) int64
        The all-sheet triangles, counter-clockwise in the reference.
    dinv : (nt, 4) float64
        Inverse reference edge matrices ``D^-1`` (row-major), ``a^-1``.
    area0 : (nt,) float64
        Reference areas (``a^2``).
    youngs_2d : float
        ``Y = E t`` in units of gamma; ``lambda = mu = 3Y/8``.
    """

    name = "tension_field"
    internal = True

    def __init__(self, triangles, dinv, area0, youngs_2d: float):
        self.triangles = np.ascontiguousarray(triangles, dtype=np.int64)
        self.dinv = np.ascontiguousarray(dinv, dtype=np.float64)
        self.area0 = np.ascontiguousarray(area0, dtype=np.float64)
        self.youngs_2d = float(youngs_2d)
        self.lam = self.mu = 3.0 * self.youngs_2d / 8.0

    @classmethod
    def from_lattice(cls, lattice, youngs_2d: float):
        tris = np.asarray(lattice.sheet_triangles, np.int64)
        dinv, area0 = reference_geometry(lattice.positions, lattice.box, tris)
        return cls(tris, dinv, area0, youngs_2d)

    @classmethod
    def decide(cls, scene):
        from ..scene import Decision

        if scene.lattice.n_sheet == 0:
            return Decision(False, "no sheet particle")
        model = scene.config.film.model
        if model != "tension_field":
            return Decision(False, f"film.model = {model!r}: the sheet bonds carry the film")
        return Decision(True, "film.model = 'tension_field': relaxed StVK triangles (no "
                              "compression: the epsilon -> 0 limit of a wrinkled film), "
                              "replacing the sheet bonds")

    @classmethod
    def build(cls, scene):
        return cls.from_lattice(scene.lattice, scene.youngs_2d)

    @classmethod
    def lammps(cls, scene=None):
        raise LammpsRefusal("stock LAMMPS has no tension-field (relaxed membrane) triangle "
                            "energy (film.model = 'tension_field'); export with "
                            "film.model = 'lattice'", key="film.model", value="tension_field",
                            expected='"lattice" for a LAMMPS export')

    def compute(self, pos, box, fbuf, ebuf, vbuf=None):
        if len(self.triangles) == 0:
            return 0.0
        v, want = virial_args(vbuf)
        tension_field_kernel(pos, box, self.triangles, self.dinv, self.area0, self.lam,
                             self.mu, self.youngs_2d, NU, fbuf, ebuf, v, want)
        return float(ebuf.sum())

    def hessian_blocks(self, pos, box, H):
        K = reference_stiffness(self.youngs_2d)
        kdiag = 0.5 * float(K[0, 0] + K[1, 1])  # vertex 0's 2x2 block is isotropic by symmetry
        _tf_hessian_blocks(pos, box, self.triangles, kdiag, H)

    def omega2_bound(self):
        """Gershgorin: six triangles per particle times the largest absolute row sum of the
        reference element's stiffness, with a factor 1.2 for the StVK stiffening at strains up
        to ~5 % (the sheet's strains are ~gamma/Y << 1)."""
        if len(self.triangles) == 0:
            return 0.0
        K = reference_stiffness(self.youngs_2d)
        return 1.2 * 6.0 * float(np.abs(K).sum(axis=1).max())

    def params(self):
        return {"youngs_2d": self.youngs_2d, "lambda": self.lam, "mu": self.mu,
                "n_triangles": len(self.triangles)}
